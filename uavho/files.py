"""Atomic, durable file writes and strict JSON: the one way uavho writes a file (a leaf module).

A file is written to a temporary file in the same folder and ``os.replace``d into place, so a
reader sees either no file or a whole one, never a half-written one. The temporary file is named
after its writer, ``.<name>.<host>-<pid>.<random>.tmp`` (``<host>`` also names the pid namespace,
so that containers sharing a host name and a folder never take each other's pids for their own).
A writer killed before its rename (SIGKILL, a power cut) leaves it behind; the first write of a
process into a folder removes those left there by writers of this host that no longer run
(:func:`remove_stale_temps`).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import io
import json
import math
import os
import re
import socket
import stat
import sys
import tempfile
from pathlib import Path

import h5py

from .errors import ConfigError


def probe_folder(folder: Path) -> None:
    """Raise OSError unless a new file can be created in ``folder`` (which must exist)."""
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".uavho-probe-"):
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@functools.lru_cache(maxsize=1)
def _host() -> str:
    """Where this process's pids mean something, as it appears in temporary file names: the host
    name and, on Linux, the inode of the pid namespace (no dots: they separate fields)."""
    name = re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname()) or "host"
    with contextlib.suppress(OSError):
        name += f"-{os.stat('/proc/self/ns/pid').st_ino}"
    return name


def _running(pid: int) -> bool:
    """True unless no process ``pid`` runs here (one of another user counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):  # EPERM: it runs, under another user
        return True
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove the temporary files in ``folder`` that :func:`atomic_path` named for a writer of
    this host (and pid namespace) whose pid no longer runs. The file of a running writer, of one
    on another host (a folder shared over the network) or named otherwise is left alone. Returns
    what was removed."""
    folder = Path(folder)
    if os.name != "posix":  # os.kill(pid, 0) is no probe elsewhere
        return []
    ours = re.compile(rf"\..+\.{re.escape(_host())}-(\d+)\.[a-z0-9_]+\.tmp")
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    removed = []
    for name in names:
        m = ours.fullmatch(name)
        if m is None or _running(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(folder / name)
            removed.append(folder / name)
    return removed


#: the folders this process has cleaned already (once each: a sweep writes thousands of records
#: into one folder, and listing it each time would cost more than the writes)
_cleaned: set[str] = set()


@contextlib.contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to ``path``; on success it is renamed over ``path`` with the
    permissions a plain ``open`` would give (mkstemp's are owner-only). The first write of this
    process into a folder removes the stale temporary files there first. A ``path`` that exists
    and is neither a regular file nor a symlink (a device, a FIFO, a folder) is never replaced
    (FileExistsError); a symlink is replaced itself, its target left alone."""
    path = Path(path)
    keep = None  # the permissions of the file replaced: an owner-only file stays so
    with contextlib.suppress(FileNotFoundError):
        mode = os.lstat(path).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):  # never replace a device, FIFO, folder
            raise FileExistsError(errno.EEXIST, "exists and is not a regular file", str(path))
        if stat.S_ISREG(mode):
            keep = stat.S_IMODE(mode)
    folder = os.path.abspath(path.parent)
    if folder not in _cleaned:
        remove_stale_temps(path.parent)
        _cleaned.add(folder)
    # keep the temporary name within the 255 bytes a file name may have, whatever the final
    # name's length: ".<stem>.<host>-<pid>." + 8 random characters + ".tmp"
    writer = f"{_host()}-{os.getpid()}"
    # (cut as bytes, in any locale, and never inside a character)
    stem = os.fsencode(path.name)[:255 - len(writer) - 16].decode(
        sys.getfilesystemencoding(), errors="ignore")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{stem}.{writer}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask() if keep is None else keep)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def name_bytes(name: str, option: str) -> int:
    """The length in bytes of the file or folder name ``name`` on this system (its file-name
    encoding: a name typed under a non-UTF-8 locale arrives as surrogates of its bytes), or
    ConfigError naming ``option`` when that encoding cannot hold the name."""
    try:
        return len(os.fsencode(name))
    except UnicodeEncodeError:
        raise ConfigError(f"{option}: the name {name!r} cannot be written in this system's "
                          f"file-name encoding ({sys.getfilesystemencoding()}); use a UTF-8 "
                          "locale (LC_ALL=C.UTF-8) or a name in ASCII") from None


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
    return write_text(path, strict_json(doc, indent) + "\n")


def strict_json(doc, indent: int | None = 1) -> str:
    """``doc`` as strict JSON text, every non-finite float as null (:func:`json_safe`). The walk
    over the document runs only when the encoder finds such a float: a run record holds a few
    thousand numbers, mostly finite."""
    try:
        return json.dumps(doc, indent=indent, allow_nan=False)
    except ValueError:  # a NaN or an infinity somewhere
        return json.dumps(json_safe(doc), indent=indent, allow_nan=False)
