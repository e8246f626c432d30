"""The folder of one sweep: its configuration, its records and the lock of the sweep writing it.

- ``sweep.json``: the sweep's configuration (what ``--resume`` compares against);
- ``records/<run_id>.json``: one file per finished run, written atomically the moment it finishes;
- ``.lock``: flock-ed by the sweep that is running (the kernel releases it if that process dies).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from .. import __version__
from ..errors import ConfigError, DataError
from ..store import write_json, write_text
from .spec import RunSpec, SweepConfig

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
        if not self.config_file.exists():
            return None
        try:
            d = json.loads(self.config_file.read_text())
            if d.get("format") != SWEEP_FORMAT:
                raise ValueError("not a uavho sweep")
            return SweepConfig.from_dict(d["config"])
        except (ValueError, KeyError, TypeError) as exc:
            raise DataError(f"{self.config_file} is damaged or not a uavho sweep ({exc}); "
                            "use another --out") from None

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
        """The records of ``specs`` that exist, in the order of ``specs``; a damaged record is
        reported, never silently replaced."""
        out = []
        for spec in specs:
            p = self.record_path(spec.run_id)
            if not p.exists():
                continue
            try:
                rec = json.loads(p.read_text())
                if rec.get("run_id") != spec.run_id or rec.get("format") != "uavho.run":
                    raise ValueError("it does not belong to this run")
            except (ValueError, OSError) as exc:
                raise DataError(f"record {p} is damaged ({exc}); move it away to re-run that "
                                "point with --resume") from None
            out.append(rec)
        return out

    # -- lock
    @contextlib.contextmanager
    def lock(self):
        """Hold the folder for this sweep: an exclusive ``flock`` on ``.lock`` (the kernel drops
        it when the process dies, so a crashed sweep never blocks the next one); the file holds
        the owner's pid for the message a second sweep gets."""
        import fcntl
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_file, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise ConfigError(f"another sweep (pid {owner}) is writing to {self.path}; wait "
                                  "for it or use another --out") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock
