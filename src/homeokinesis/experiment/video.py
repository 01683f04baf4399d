"""Deprecated: moved to :mod:`homeokinesis.watch.video` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(__name__, "homeokinesis.watch.video")
