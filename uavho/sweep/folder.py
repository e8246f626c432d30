"""The folder of one sweep: its configuration, its records and the lock of the sweep writing it.

- ``sweep.json``: the sweep's configuration (what ``--resume`` compares against);
- ``records/<run_id>.json``: one file per finished run, written atomically the moment it finishes;
- ``.lock``: flock-ed by the sweep that is running (the kernel releases it if that process dies).

This module is the one reader of a sweep folder: the sweep that resumes it and the report that
draws it (:func:`load_sweep`) read and check it with the same code, so a damaged, missing or
foreign file is refused with the same line wherever it is met.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import stat
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..app import RUN_FORMAT
from ..errors import ConfigError, DataError
from ..store import write_json, write_text
from .spec import CONFIG_COLUMNS, METRIC_COLUMNS, RunSpec, SweepConfig

SWEEP_FORMAT = "uavho.sweep"
SWEEP_FORMAT_VERSION = 1


class SweepDir:
    """The files of one sweep (see the module docstring)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.records = self.path / "records"
        self.config_file = self.path / "sweep.json"
        self.lock_file = self.path / ".lock"

    # -- configuration
    def read_config(self) -> SweepConfig | None:
        """The sweep's configuration, or None when there is no ``sweep.json`` (a new sweep).

        Raises DataError when ``sweep.json`` is unreadable, of another format or describes no
        valid sweep."""
        if not self.config_file.exists():
            return None
        try:
            doc = json.loads(self.config_file.read_text(encoding="utf-8"))
            if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
                fmt = doc.get("format") if isinstance(doc, dict) else None
                raise ValueError(f"format is {fmt!r}, not {SWEEP_FORMAT!r}")
            return SweepConfig.from_dict(doc["config"])
        except KeyError as exc:
            raise DataError(f"{self.config_file} is damaged or not a uavho sweep (no {exc} "
                            "field)") from None
        except (ValueError, TypeError, OSError) as exc:  # UnicodeDecodeError is a ValueError
            raise DataError(f"{self.config_file} is damaged or not a uavho sweep ({exc})") from None

    def write_config(self, cfg: SweepConfig) -> None:
        self.records.mkdir(parents=True, exist_ok=True)
        doc = {"format": SWEEP_FORMAT, "format_version": SWEEP_FORMAT_VERSION,
               "uavho_version": __version__, "config": cfg.to_dict()}
        write_text(self.config_file, json.dumps(doc, indent=2, sort_keys=True) + "\n")

    # -- records
    def record_path(self, run_id: str) -> Path:
        return self.records / f"{run_id}.json"

    def write_record(self, record: dict) -> None:
        write_json(self.record_path(record["run_id"]), record, indent=None)

    def read_records(self, specs: list[RunSpec]) -> list[dict]:
        """The records of ``specs`` that exist, in the order of ``specs``, each checked by
        :func:`check_record`.

        Raises DataError when ``records/`` holds a file of no run of ``specs`` or a damaged record
        (reported, never silently replaced)."""
        files = sorted(self.records.glob("*.json")) if self.records.is_dir() else []
        ids = {s.run_id for s in specs}
        foreign = [p.name for p in files if p.stem not in ids]
        if foreign:
            raise DataError(f"{self.records} holds {len(foreign)} file(s) of no run of this sweep "
                            f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); "
                            "move them away")
        found = {p.stem: p for p in files}
        return [check_record(found[s.run_id], s.run_id) for s in specs if s.run_id in found]

    # -- what else is in the folder
    def foreign_files(self) -> list[str]:
        """The names in a folder without ``sweep.json`` that are not the leftovers of a uavho sweep
        killed before it recorded its configuration (``.lock``, an empty ``records/``, a temporary
        ``sweep.json``); empty when the folder may start a sweep."""
        if not self.path.is_dir():
            return []
        tmp = re.compile(rf"\.{re.escape(self.config_file.name)}\..+\.tmp")
        return sorted(p.name for p in self.path.iterdir()
                      if not (p.name == self.lock_file.name or tmp.fullmatch(p.name)
                              or (p == self.records and p.is_dir() and not p.is_symlink()
                                  and not any(p.iterdir()))))

    # -- lock
    def _open_lock(self, create: bool) -> int | None:
        """A descriptor of ``.lock`` (None if absent and not ``create``), never through a symbolic
        link (which would truncate its target) and only of a regular file."""
        flags = os.O_NOFOLLOW | os.O_NONBLOCK | (os.O_RDWR | os.O_CREAT if create else os.O_RDONLY)
        try:
            fd = os.open(self.lock_file, flags, 0o644)
        except FileNotFoundError:
            if create:
                raise
            return None
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise DataError(f"{self.lock_file} is a symbolic link; uavho keeps its own lock "
                                "file there: remove the link") from None
            raise DataError(f"cannot open {self.lock_file} ({exc.strerror or exc})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise DataError(f"{self.lock_file} is not a regular file; uavho keeps its own lock "
                            "file there: move it away")
        return fd

    def check_free(self) -> None:
        """Raise ConfigError naming its pid when another sweep is writing this folder now (a probe
        that creates nothing; :meth:`lock` is what holds the folder)."""
        import fcntl
        fd = self._open_lock(create=False)
        if fd is None:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(_busy(self.path, fd)) from None
        finally:
            os.close(fd)  # releases the probe at once

    @contextlib.contextmanager
    def lock(self):
        """Hold the folder for this sweep: an exclusive ``flock`` on ``.lock`` (the kernel drops
        it when the process dies, so a crashed sweep never blocks the next one); the file holds
        the owner's pid for the message a second sweep gets. Creating the folder and taking its
        lock are one step for the sweeps that race for it: one wins, the others are refused.

        Raises ConfigError naming the pid of the sweep that holds it, DataError when ``.lock`` is
        a symbolic link or not a regular file."""
        import fcntl
        self.path.mkdir(parents=True, exist_ok=True)
        fd = self._open_lock(create=True)
        try:
            for attempt in range(_LOCK_ATTEMPTS):  # check_free() holds it for a moment
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if attempt == _LOCK_ATTEMPTS - 1:
                        raise ConfigError(_busy(self.path, fd)) from None
                    time.sleep(0.05)
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock


_LOCK_ATTEMPTS = 10  #: 50 ms apart


def _busy(path: Path, lock_fd: int) -> str:
    owner = os.pread(lock_fd, 32, 0).decode(errors="replace").strip() or "?"
    return (f"another sweep (pid {owner}) is writing to {path}; wait for it to end or use "
            "another --out")


def _damaged(path: Path, why: str) -> DataError:
    return DataError(f"record {path} is damaged ({why}); move it away, then uavho sweep --out "
                     f"{path.parent.parent} --resume re-runs that point")


def check_record(p: Path, run_id: str) -> dict:
    """The record in file ``p`` of the run ``run_id``, checked: readable JSON of the run format,
    its own run_id, a row with every configuration and metric column, trajectory, cells and RSRP
    samples as numeric lists of one length, and a learning curve for Q-learning.

    Raises DataError naming ``p`` and what is wrong."""
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise _damaged(p, f"not readable JSON: {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != RUN_FORMAT:
        raise _damaged(p, "not a uavho run record")
    if rec.get("run_id") != run_id:
        raise _damaged(p, f"its run_id {rec.get('run_id')!r} does not match its file name")
    row = rec.get("row")
    if not isinstance(row, dict):
        raise _damaged(p, "no 'row'")
    missing = [c for c in CONFIG_COLUMNS + METRIC_COLUMNS if c not in row]
    if missing:
        raise _damaged(p, f"'row' lacks {', '.join(missing)}")
    lengths = set()
    for key in ("trajectory", "cells", "rsrp_dbm"):
        v = rec.get(key)
        if not isinstance(v, list):
            raise _damaged(p, f"no '{key}' list")
        lengths.add(len(v))
    if len(lengths) != 1:
        raise _damaged(p, "trajectory, cells and rsrp_dbm have different lengths")
    try:
        traj = np.asarray(rec["trajectory"], dtype=np.int64)
        np.asarray(rec["rsrp_dbm"], dtype=np.float64)
        np.asarray(rec["cells"], dtype=np.int64)
    except (ValueError, TypeError) as exc:
        raise _damaged(p, f"non-numeric samples: {exc}") from None
    if traj.size and (traj.ndim != 2 or traj.shape[1] != 2):
        raise _damaged(p, "trajectory is not a list of [i, j] grid points")
    if row.get("algorithm") == "qlearning":
        lc = rec.get("learning_curve")
        if not isinstance(lc, dict) or not isinstance(lc.get("episode_return"), list):
            raise _damaged(p, "a Q-learning record without learning_curve.episode_return")
    return rec


@dataclass
class Sweep:
    """A sweep folder, read and checked: its configuration and its run records."""

    path: Path
    config: SweepConfig
    records: list[dict]
    expected: int  #: number of runs the sweep's configuration expands to

    @property
    def complete(self) -> bool:
        return len(self.records) == self.expected

    @property
    def rows(self) -> list[dict]:
        return [r["row"] for r in self.records]


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and check the sweep folder ``path`` (finished or partial).

    Raises
    ------
    DataError
        one line saying what is missing, foreign or damaged: the folder, ``sweep.json``, a record
        (see :func:`check_record`; also a file that belongs to no run of this sweep), or no
        finished run at all.
    """
    sdir = SweepDir(path)
    root = sdir.path
    if not root.exists():
        raise DataError(f"{root} does not exist; give a folder made by uavho sweep --out")
    if not root.is_dir():
        raise DataError(f"{root} is a file, not a sweep folder; give a folder made by uavho sweep")
    if not sdir.config_file.is_file():
        raise DataError(f"{root} has no sweep.json, so it is not a uavho sweep folder; give a "
                        "folder made by uavho sweep --out")
    cfg = sdir.read_config()
    specs = cfg.expand()
    records = sdir.read_records(specs)
    if not records:
        raise DataError(f"{root} holds no finished run yet; run or resume the sweep first "
                        f"(uavho sweep --out {root} --resume)")
    return Sweep(path=root, config=cfg, records=records, expected=len(specs))
