"""Atomic, durable file writes and strict JSON: the one way uavho writes a file (a leaf module).

A file is written to a temporary file in the same folder and ``os.replace``d into place, so a
reader sees either no file or a whole one, never a half-written one.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
import stat
import tempfile
from pathlib import Path

import h5py


def probe_folder(folder: Path) -> None:
    """Raise OSError unless a new file can be created in ``folder`` (which must exist)."""
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".uavho-probe-"):
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to ``path``; on success it is renamed over ``path`` with the
    permissions a plain ``open`` would give (mkstemp's are owner-only). A ``path`` that exists and
    is neither a regular file nor a symlink (a device, a FIFO, a folder) is never replaced
    (FileExistsError); a symlink is replaced itself, its target left alone."""
    path = Path(path)
    with contextlib.suppress(FileNotFoundError):
        mode = os.lstat(path).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):  # never replace a device, FIFO, folder
            raise FileExistsError(errno.EEXIST, "exists and is not a regular file", str(path))
    # the temporary name is the final one with a dot, 8 random characters and ".tmp": keep it
    # within the 255 bytes a file name may have, whatever the final name's length
    stem = path.name.encode()[:255 - 16].decode(errors="ignore")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{stem}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def json_safe(v):
    """``v`` with every non-finite float (a missing sample's -inf RSRP, an infinite gap) as None:
    strict JSON has neither NaN nor infinities."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically and durably (fsync before the rename)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


def write_bytes(path: str | os.PathLike, data) -> Path:
    """Write ``data`` (bytes or a buffer) to ``path`` atomically and durably."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return path


def write_hdf5(path: str | os.PathLike, fill) -> Path:
    """Write an HDF5 file atomically: ``fill(f)`` builds it in memory, then its bytes are written
    as one file (:func:`write_bytes`). The HDF5 library never touches the disk, so a full disk,
    a quota or a read-only folder is an ordinary ``OSError`` of the final write (libhdf5 can
    crash the process when a flush fails on a full disk)."""
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        fill(f)
    return write_bytes(path, buf.getbuffer())


def write_json(path: str | os.PathLike, doc, indent: int | None = 1) -> Path:
    """Write ``doc`` as strict JSON (non-finite numbers as null), atomically and durably."""
    return write_text(path, json.dumps(json_safe(doc), indent=indent, allow_nan=False) + "\n")
