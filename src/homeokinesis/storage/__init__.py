"""The run directory on disk, at the bottom: every layer may use it, it uses none of them.

- :mod:`.files`: atomic writes, pickles, disk-full errors;
- :mod:`.chunks`: the Parquet chunks of a run's streams, written in the background;
- :mod:`.reading`: reading chunks and meta.json back, checked against the manifest;
- :mod:`.manifest`: every file with its size and SHA-256, and what is intact;
- :mod:`.lock`: the one writer of a run directory;
- :mod:`.tomlfile`: settings files (TOML) written and read;
- :mod:`.meta`: what a run records of where it ran (git revision).
"""
