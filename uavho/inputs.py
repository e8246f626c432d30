"""Reading files uavho did not write: regular files only, sizes bounded before anything is read,
HDF5 without references to other files, and error messages that never quote the file.

Every reader of user input (``import-heatmap``'s arrays and CSVs, ``--heatmap``, a Q-table for
``rollout``, a city raster, a missions or sites CSV, a sweep's records) goes through here:

- :func:`check_regular` refuses what is not a regular file (a FIFO would block the reader forever,
  ``/dev/zero`` never ends) and what is larger than the reader allows;
- :func:`open_hdf5` opens an HDF5 file read-only and walks its whole tree first, refusing external
  links, user-defined links, datasets with external storage (``H5Pset_external``: raw data taken
  from another file, e.g. ``/etc/passwd``) and virtual datasets (data mapped from other files);
- :func:`read_dataset` checks a dataset's dtype and declared size against the caller's bound and
  the machine's memory *before* reading it (a 1 KB chunked file can declare terabytes of fill
  value; a compressed one can decompress to gigabytes);
- :func:`brief` shortens a text that goes into an error message (names listed from a file, a
  library's exception text), so that a refused file is never echoed at length.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import stat
import tomllib
from pathlib import Path

import h5py
import numpy as np

from . import settings
from .errors import ConfigError, DataError, UavhoError
from .resources import check_memory

#: The most objects (groups, datasets, links) walked in an untrusted HDF5 file.
MAX_HDF5_OBJECTS = 10_000
#: The longest text taken from a file or a library into an error message.
MAX_MESSAGE_CHARS = 160
#: The most values a radio map may hold, J²·M (float32: 1 GiB, plus as much again for its LoS and
#: shadowing layers): a 2048² grid with 64 cells. The default scenario's map holds 1.4 M.
MAX_MAP_VALUES = 2**28


def brief(text, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` as one line of at most ``limit`` characters (control characters removed)."""
    s = " ".join(str(text).split())
    s = "".join(ch for ch in s if ch.isprintable())
    return s if len(s) <= limit else s[:limit - 1] + "…"


def shown(value, limit: int = 32, path: bool = False) -> str:
    """A value taken from a user's file as a message may show it: quoted when it looks like a
    name or a number (letters, digits, ``_ .+-``, and ``/`` between the names of an HDF5 path
    with ``path``; at most ``limit`` characters), else ``(not shown)`` — a message never
    reproduces a line of a file that is not what it claims."""
    v = str(value)
    name = r"[\w .+\-]+"
    pattern = rf"/?{name}(?:/{name})*" if path else name
    if 0 < len(v) <= limit and re.fullmatch(pattern, v, flags=re.ASCII):
        return repr(v)
    return "(not shown)"


def check_regular(path: str | os.PathLike, where: str, max_bytes: int | None = None
                  ) -> os.stat_result:
    """The ``stat`` of ``path`` if it is a regular file (after symlinks) of at most ``max_bytes``;
    else :class:`DataError` naming what it is."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DataError(f"{where} does not exist") from None
    except OSError as exc:
        raise DataError(f"{where} cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise DataError(f"{where} is {kind}; uavho reads only regular files")
    if max_bytes is not None and st.st_size > max_bytes:
        raise DataError(f"{where} is {size_text(st.st_size)}; at most {size_text(max_bytes)} "
                        "are allowed for this kind of file")
    return st


def read_text(path: str | os.PathLike, where: str, max_bytes: int) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes`` (a BOM is dropped)."""
    check_regular(path, where, max_bytes)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise DataError(f"{where} cannot be read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:  # it grew since the check
        raise DataError(f"{where} is larger than the {size_text(max_bytes)} allowed")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(f"{where} is not UTF-8 text") from None


def parse_toml(text: str, where: str, error: type[Exception] = DataError) -> dict:
    """``text`` parsed as TOML; a syntax error or too deep a nesting is one ``error`` naming
    ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{where} is not valid TOML: {brief(exc, 100)}") from None
    except RecursionError:
        raise error(f"{where} nests its tables or arrays too deeply") from None


def _refuse_dataset(ds: h5py.Dataset, where: str, name: str) -> None:
    dcpl = ds.id.get_create_plist()
    if dcpl.get_layout() == h5py.h5d.VIRTUAL:
        raise DataError(f"{where}: dataset {brief(name, 60)!r} is a virtual dataset (its data "
                        "come from other files); uavho reads only data stored in the file itself")
    if dcpl.get_external_count() > 0:
        raise DataError(f"{where}: dataset {brief(name, 60)!r} keeps its data in external files; "
                        "uavho reads only data stored in the file itself")


def check_hdf5_tree(f: h5py.File, where: str) -> None:
    """Refuse a file whose tree holds an external or user-defined link, a dataset with external
    storage or a virtual dataset (anywhere, used or not); soft links are not followed (what they
    name is checked where it lives)."""
    seen: set = set()
    count = 0
    stack: list[tuple[h5py.Group, str]] = [(f, "")]
    while stack:
        group, prefix = stack.pop()
        for key in group:
            count += 1
            if count > MAX_HDF5_OBJECTS:
                raise DataError(f"{where} holds more than {MAX_HDF5_OBJECTS} objects; not a file "
                                "uavho reads")
            name = f"{prefix}/{key}"
            link = group.get(key, getlink=True)
            if isinstance(link, h5py.SoftLink):
                continue
            if not isinstance(link, h5py.HardLink):
                kind = "an external link" if isinstance(link, h5py.ExternalLink) else \
                    "a user-defined link"
                raise DataError(f"{where}: {brief(name, 60)!r} is {kind} to another file; uavho "
                                "reads only data stored in the file itself")
            obj = group.get(key)
            addr = h5py.h5o.get_info(obj.id).addr
            if addr in seen:
                continue
            seen.add(addr)
            if isinstance(obj, h5py.Group):
                stack.append((obj, name))
            elif isinstance(obj, h5py.Dataset):
                _refuse_dataset(obj, where, name)


@contextlib.contextmanager
def open_hdf5(path: str | os.PathLike, where: str):
    """An untrusted HDF5 file, open read-only, its tree checked (:func:`check_hdf5_tree`).
    Library errors while opening or reading become :class:`DataError`."""
    check_regular(path, where)
    if not h5py.is_hdf5(path):
        raise DataError(f"{where} is not an HDF5 file")
    try:
        with h5py.File(path, "r") as f:
            check_hdf5_tree(f, where)
            yield f
    except UavhoError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise DataError(f"{where} cannot be read (truncated or damaged?): {brief(exc)}") from None


def read_dataset(ds, where: str, *, kinds: str = "fiu", max_bytes: int | None = None,
                 shape: tuple | None = None) -> np.ndarray:
    """The whole of dataset ``ds`` after checking, before reading, that its dtype kind is one of
    ``kinds``, that its shape is ``shape`` (None entries: any length) and that its declared size
    fits ``max_bytes`` and the machine's memory."""
    if not isinstance(ds, h5py.Dataset):
        raise DataError(f"{where} is not a dataset")
    dt = ds.dtype
    if dt.kind not in kinds or dt.fields is not None or dt == np.bool_:
        raise DataError(f"{where} holds {dt} values; expected numbers")
    if shape is not None and (len(ds.shape) != len(shape) or any(
            want is not None and got != want for got, want in zip(ds.shape, shape))):
        raise DataError(f"{where} has shape {ds.shape}; expected "
                        f"({', '.join('any' if s is None else str(s) for s in shape)})")
    check_size(ds.shape, dt.itemsize, where, max_bytes)
    return ds[()]


def size_text(nbytes: int) -> str:
    """``nbytes`` in GiB, MiB or KiB, whichever reads best."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20)):
        if nbytes >= scale:
            return f"{nbytes / scale:.2f} {unit}"
    return f"{nbytes / 1024:.1f} KiB"


def check_size(shape, itemsize: int, where: str, max_bytes: int | None = None) -> int:
    """The bytes an array of ``shape`` takes; :class:`DataError` above ``max_bytes``, or above
    what this machine has free (:func:`uavho.resources.check_memory`)."""
    nbytes = int(math.prod(int(s) for s in shape)) * int(itemsize)
    if max_bytes is not None and nbytes > max_bytes:
        raise DataError(f"{where} declares {tuple(int(s) for s in shape)} values "
                        f"({size_text(nbytes)}); at most {size_text(max_bytes)} are allowed here")
    try:
        check_memory(nbytes, f"reading {where}", "free memory or use a smaller file")
    except ConfigError as exc:  # for a file it is a data problem
        raise DataError(str(exc)) from None
    return nbytes


def check_map_shape(shape, itemsize: int, where: str) -> None:
    """Before an RSRP array is read: refuse more than MAX_MAP_VALUES values, a grid of more than
    ``settings.GRID_SIZE`` points per side or more than ``settings.N_CELLS`` cells (3-D shapes;
    other shapes are refused after reading, by their dimension count), or more than free memory."""
    shape = tuple(int(v) for v in shape)
    n = math.prod(shape)
    if len(shape) == 3:
        if max(shape[0], shape[1]) > settings.GRID_SIZE.hi:
            raise DataError(f"{where} has shape {shape}: at most {int(settings.GRID_SIZE.hi)} grid "
                            "points per side are allowed (the planners and the learner work on "
                            "J² states per serving cell)")
        if shape[2] > settings.N_CELLS.hi:
            raise DataError(f"{where} has shape {shape}: at most {int(settings.N_CELLS.hi)} "
                            "cells are allowed")
    if n > MAX_MAP_VALUES:
        raise DataError(f"{where} declares {n:.3g} values {shape}; a radio map may hold at most "
                        f"{MAX_MAP_VALUES:.3g} (J² · M, e.g. 2048² points × 64 cells)")
    check_size(shape, itemsize, where)


def npy_header(f, where: str):
    """(shape, dtype) from a .npy stream's header, read without reading the data."""
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"version {version}")
    except (ValueError, OSError, EOFError, SyntaxError) as exc:
        raise DataError(f"{where} is not a readable NumPy array ({brief(exc, 80)})") from None
    if dtype.hasobject:
        raise DataError(f"{where} holds Python objects; uavho reads plain numeric arrays only "
                        "(pickled data is never loaded)")
    return shape, dtype


def read_npy(path: str | os.PathLike, where: str, check=None) -> np.ndarray:
    """The array of a ``.npy`` file, never unpickled; ``check(shape, dtype)`` runs on its header
    before the data are read (to refuse a wrong or oversized shape without allocating it)."""
    check_regular(path, where)
    try:
        with open(path, "rb") as f:
            shape, dtype = npy_header(f, where)
            if check is not None:
                check(shape, dtype)
            f.seek(0)  # read_array reads the header again
            return np.lib.format.read_array(f, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"{where} is not a readable NumPy file ({brief(exc, 80)})") from None


def path_text(path: str | os.PathLike) -> str:
    """A path as it goes into a message: quoted, shortened if very long."""
    return repr(brief(str(Path(path)), 200))
