"""Atomic, durable file writes and strict JSON: the one way uavho writes a file (a leaf module).

A file is written to a temporary file in the same folder and ``os.replace``d into place, so a
reader sees either no file or a whole one, never a half-written one. The temporary file is named
``.<name>.<host>-<pid>.<random>.tmp`` after its writer; a writer killed before its rename (SIGKILL,
a power cut) leaves it behind, and the next writer of the same file removes it once no process of
that pid runs on this host (:func:`remove_stale_temps`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import socket
import tempfile
from pathlib import Path


def probe_folder(folder: Path) -> None:
    """Raise OSError unless a new file can be created in ``folder`` (which must exist)."""
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".uavho-probe-"):
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _host() -> str:
    """This host's name as it appears in temporary file names (no dots: they separate fields)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname()) or "host"


def _running(pid: int) -> bool:
    """True unless no process ``pid`` runs on this host (one of another user counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):  # EPERM: it runs, under another user
        return True
    return True


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temporary files of ``path`` left by writers that are gone: named by
    :func:`atomic_path` on this host, for a pid that no longer runs. Files of a running pid, of
    another host (a shared folder) or named otherwise are left alone. Returns what was removed."""
    path = Path(path)
    if os.name != "posix":  # os.kill(pid, 0) is no probe elsewhere
        return []
    prefix = f".{path.name}.{_host()}-"
    removed = []
    try:
        names = [e.name for e in os.scandir(path.parent)
                 if e.name.startswith(prefix) and e.name.endswith(".tmp")]
    except OSError:
        return []
    for name in names:
        fields = name[len(prefix):].split(".")  # <pid>, <random>, tmp
        if len(fields) != 3 or not fields[0].isdigit() or _running(int(fields[0])):
            continue
        with contextlib.suppress(OSError):
            os.unlink(path.parent / name)
            removed.append(path.parent / name)
    return removed


@contextlib.contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to ``path``; on success it is renamed over ``path`` with the
    permissions a plain ``open`` would give (mkstemp's are owner-only). Stale temporary files of
    ``path`` (their writer was killed) are removed first."""
    path = Path(path)
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{_host()}-{os.getpid()}.",
                               suffix=".tmp")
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


def write_json(path: str | os.PathLike, doc, indent: int | None = 1) -> Path:
    """Write ``doc`` as strict JSON (non-finite numbers as null), atomically and durably."""
    return write_text(path, json.dumps(json_safe(doc), indent=indent, allow_nan=False) + "\n")
