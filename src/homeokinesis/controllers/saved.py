"""Reading a saved controller file: an npz archive of ``buf``, ``ist`` and ``meta``.

A file may be anything: truncated, edited, random bytes, another program's archive.
:func:`read_saved` reads it without trusting it. Every array's header is checked before
its data is read (a header can claim terabytes), only plain 1-d float64 / int64 arrays
and one JSON string are accepted (no pickles), and every failure is one
:class:`HomeokinesisError` naming the file and what is wrong. What the arrays must hold
for a rule (sizes, ranges, finiteness) is checked by the controller class
(:meth:`homeokinesis.controllers.base.KernelController.from_saved`).
"""

from __future__ import annotations

import json
import math
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError

FILE_FORMAT = 1

# member name -> (dtype, number of dimensions)
_ARRAYS: dict[str, tuple[np.dtype, int]] = {
    "buf": (np.dtype(np.float64), 1),
    "ist": (np.dtype(np.int64), 1),
}
_MAX_META_CHARS = 1_000_000  # the metadata is ~3 kB; more is not a controller file


def one_line(text: str) -> str:
    """``text`` on one line (an error message quoting another may hold newlines)."""
    return " ".join(str(text).split())


def _read_member(zf: zipfile.ZipFile, name: str, source: str) -> np.ndarray:
    """The array ``name`` of the archive, its header checked before any data is read."""
    try:
        info = zf.getinfo(f"{name}.npy")
    except KeyError:
        raise HomeokinesisError(f"{source}: not a controller file (no array {name!r})") from None
    with zf.open(info) as fp:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise HomeokinesisError(f"{source}: array {name!r} has npy version {version}")
        if name == "meta":
            ok = dtype.kind == "U" and shape == () and dtype.itemsize <= 4 * _MAX_META_CHARS
            want = "a text"
        else:
            want_dtype, ndim = _ARRAYS[name]
            ok = dtype == want_dtype and len(shape) == ndim
            want = f"a 1-d {want_dtype} array"
        if not ok:
            raise HomeokinesisError(
                f"{source}: array {name!r} is {dtype} of shape {shape}; a controller file "
                f"holds {want} there"
            )
        if any(d < 0 for d in shape):
            raise HomeokinesisError(f"{source}: array {name!r} has a negative shape {shape}")
        count = math.prod(shape)  # exact: a forged header's product may exceed int64
        nbytes = count * dtype.itemsize
        if nbytes > info.file_size:  # a header claiming more than the member holds
            raise HomeokinesisError(
                f"{source}: array {name!r} claims {nbytes} bytes, the file holds "
                f"{info.file_size}: truncated or damaged"
            )
        data = fp.read(nbytes)
    if len(data) != nbytes:
        raise HomeokinesisError(f"{source}: array {name!r} is truncated")
    arr = np.frombuffer(data, dtype=dtype, count=count).reshape(shape)
    return arr.copy()  # frombuffer is read-only and borrows the bytes


def read_saved(path: str | Path) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """(meta, buf, ist) of a file written by :meth:`KernelController.save`.

    Only the archive's form is checked here; the controller class checks the contents.

    Raises:
        HomeokinesisError: one line naming the file and what is wrong: it cannot be
            read, is not an npz archive, lacks an array, has an array of another type or
            shape, is truncated, or its metadata is not the JSON of a known format.
    """
    source = str(path)
    try:
        # a damaged header can make numpy's parser warn (e.g. of an invalid escape):
        # as an error, it is refused like any other damage
        with warnings.catch_warnings(), zipfile.ZipFile(path) as zf:
            warnings.simplefilter("error")
            buf = _read_member(zf, "buf", source)
            ist = _read_member(zf, "ist", source)
            text = str(_read_member(zf, "meta", source)[()])
    except HomeokinesisError:
        raise
    except OSError as exc:
        raise HomeokinesisError(
            f"{source}: cannot read the controller file ({one_line(exc.strerror or exc)})"
        ) from None
    except Exception as exc:
        # a damaged archive can fail anywhere inside zipfile, zlib or numpy's header
        # parser (BadZipFile, EOFError, zlib.error, ValueError, struct.error, ...);
        # each means the same to the caller: not a readable controller file
        raise HomeokinesisError(
            f"{source}: not a controller file ({type(exc).__name__}: {one_line(exc)})"
        ) from None
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise HomeokinesisError(
            f"{source}: not a controller file (its metadata is not JSON: {one_line(exc)})"
        ) from None
    if not isinstance(meta, dict):
        raise HomeokinesisError(f"{source}: not a controller file (metadata is not a table)")
    fmt = meta.get("format")
    if fmt != FILE_FORMAT or isinstance(fmt, bool):
        raise HomeokinesisError(
            f"{source}: unknown controller file format {fmt!r}; this version reads format "
            f"{FILE_FORMAT}"
        )
    return meta, buf, ist
