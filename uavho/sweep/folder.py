"""The folder of one sweep: its configuration, its records and the lock of the sweep writing it.

- ``sweep.json``: the sweep's configuration (what ``--resume`` compares against);
- ``records/<run_id>.json``: one file per finished run, written atomically the moment it finishes;
- ``.lock``: flock-ed by the sweep that is running (the kernel releases it if that process dies).

This module is the one reader of a sweep folder: the sweep that resumes it and the report that
draws it (:func:`load_sweep`) read and check it with the same code, so a damaged, missing or
foreign file is refused with the same line wherever it is met. Both files are read as untrusted
input (:mod:`uavho.inputs`): regular files only (a FIFO named like a record would block the reader,
a link to ``/dev/zero`` never ends), of bounded size (:data:`MAX_RECORD_BYTES`,
:data:`MAX_SWEEP_JSON_BYTES`), strict JSON (no ``NaN`` or ``Infinity``; nesting too deep for the
parser is refused, not a ``RecursionError``), and every field that the sweep, its tables and the
report use is checked for its type and range when the record is read (:func:`check_record`).
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import json
import os
import re
import stat
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from shlex import quote

from .. import __version__
from .. import settings as S
from ..app import RUN_FORMAT
from ..errors import ConfigError, DataError
from ..files import remove_stale_temps
from ..inputs import brief, read_text, shown
from ..store import write_json, write_text
from .spec import (
    COLUMN_CHECKS,
    CONFIG_COLUMNS,
    LAYERS_COLUMN,
    METRIC_COLUMNS,
    RunSpec,
    SweepConfig,
)

SWEEP_FORMAT = "uavho.sweep"
SWEEP_FORMAT_VERSION = 1

#: The largest run record read: a Q-learning record keeps its whole learning curve, about 35 bytes
#: per episode, so 256 MiB hold some 7 million episodes (the default sweep's take 0.1–1 MiB).
MAX_RECORD_BYTES = 256 << 20
#: The largest ``sweep.json`` read (10⁵ missions take 8 MiB).
MAX_SWEEP_JSON_BYTES = 64 << 20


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
        if not os.path.lexists(self.config_file):
            return None
        where = f"{self.config_file}"
        try:
            doc = read_json(self.config_file, where, MAX_SWEEP_JSON_BYTES)
            if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
                fmt = doc.get("format") if isinstance(doc, dict) else None
                raise ValueError(f"format is {shown(fmt)}, not {SWEEP_FORMAT!r}")
            if not isinstance(doc.get("config"), dict):
                raise KeyError("config")
            return SweepConfig.from_dict(doc["config"])
        except _NotJson as exc:
            raise DataError(f"{where} is damaged or not a uavho sweep ({exc})") from None
        except KeyError as exc:
            raise DataError(f"{where} is damaged or not a uavho sweep (no {brief(exc, 40)} "
                            "field)") from None
        except (ValueError, TypeError, AttributeError, RecursionError) as exc:
            raise DataError(f"{where} is damaged or not a uavho sweep ({brief(exc)})") from None

    def write_config(self, cfg: SweepConfig, uav: dict | None = None) -> None:
        """Write ``sweep.json``: the sweep's settings, and ``uav``, the scenario's UAV settings its
        runs flew with (checked on resume: they are in no map's key or run's id)."""
        self.records.mkdir(parents=True, exist_ok=True)
        doc = {"format": SWEEP_FORMAT, "format_version": SWEEP_FORMAT_VERSION,
               "uavho_version": __version__, "config": cfg.to_dict()}
        if uav is not None:
            doc["uav"] = uav
        write_text(self.config_file, json.dumps(doc, indent=2, sort_keys=True) + "\n")

    def read_uav(self) -> dict | None:
        """The UAV settings ``sweep.json`` recorded (None: none, a sweep of an older uavho)."""
        if not os.path.lexists(self.config_file):
            return None
        try:
            doc = read_json(self.config_file, str(self.config_file), MAX_SWEEP_JSON_BYTES)
        except _NotJson as exc:
            raise DataError(f"{self.config_file} is damaged or not a uavho sweep ({exc})") from None
        uav = doc.get("uav") if isinstance(doc, dict) else None
        if uav is not None and not (isinstance(uav, dict) and all(
                isinstance(k, str) and isinstance(v, (int, float, str)) for k, v in uav.items())):
            raise DataError(f"{self.config_file} is damaged (its uav field is not a table of "
                            "settings)")
        return uav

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
        if self.records.is_dir():  # a killed writer's leftovers, also where nothing is written
            remove_stale_temps(self.records)  # now (a complete sweep's resume)
        files = sorted(self.records.glob("*.json")) if self.records.is_dir() else []
        ids = {s.run_id: s for s in specs}
        foreign = [p.name for p in files if p.stem not in ids]
        if foreign:
            names = ", ".join(brief(n, 40) for n in foreign[:3]) + (", …" if len(foreign) > 3
                                                                     else "")
            raise DataError(f"{self.records} holds {len(foreign)} file(s) of no run of this sweep "
                            f"({names}); move them away")
        found = {p.stem: p for p in files}
        return [check_record(found[i], s) for i, s in ids.items() if i in found]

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
            raise DataError(f"cannot open {self.lock_file} ({exc.strerror or exc}); nothing was "
                            "written") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise DataError(f"{self.lock_file} is not a regular file; uavho keeps its own lock "
                            "file there: move it away")
        return fd

    def check_free(self) -> None:
        """Raise ConfigError naming its pid when another sweep is writing this folder now (a probe
        that creates nothing; :meth:`lock` is what holds the folder)."""
        pid = self.writer()
        if pid is not None:
            raise ConfigError(_busy(self.path, pid))

    def writer(self) -> str | None:
        """The pid of the sweep writing this folder now, or None (a probe that creates
        nothing)."""
        import fcntl
        fd = self._open_lock(create=False)
        if fd is None:
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _owner(fd)
        finally:
            os.close(fd)  # releases the probe at once
        return None

    @contextlib.contextmanager
    def lock(self):
        """Hold the folder for this sweep: an exclusive ``flock`` on ``.lock`` (the kernel drops
        it when the process dies, so a crashed sweep never blocks the next one); the file holds
        the owner's pid for the message a second sweep gets. Creating the folder and taking its
        lock are one step for the sweeps that race for it: one wins, the others are refused.

        Raises ConfigError naming the pid of the sweep that holds it, DataError when ``.lock`` is
        a symbolic link or not a regular file."""
        import fcntl
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DataError(f"cannot create the sweep folder {self.path} "
                            f"({exc.strerror or exc}); nothing was written") from None
        fd = self._open_lock(create=True)
        try:
            for attempt in range(_LOCK_ATTEMPTS):  # check_free() holds it for a moment
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if attempt == _LOCK_ATTEMPTS - 1:
                        raise ConfigError(_busy(self.path, _owner(fd))) from None
                    time.sleep(0.05)
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock


_LOCK_ATTEMPTS = 10  #: 50 ms apart


def _owner(lock_fd: int) -> str:
    """The pid the sweep holding the lock wrote into it ("?" if none yet)."""
    return os.pread(lock_fd, 32, 0).decode(errors="replace").strip() or "?"


def _busy(path: Path, owner: str) -> str:
    return (f"another sweep (pid {owner}) is writing to {path}; wait for it to end or use "
            "another --out")


class _NotJson(ValueError):
    """A file that is not strict JSON a reader can take (the reason, without the file name)."""


def _no_constant(name: str):
    raise _NotJson(f"{name} is not a JSON number; uavho writes strict JSON")


def read_json(path: Path, where: str, max_bytes: int):
    """The JSON document of the regular file ``path`` of at most ``max_bytes``, strict: ``NaN``
    and ``Infinity`` are refused, and nesting too deep for the parser too.

    Raises DataError (not a regular file, too large, not UTF-8: :func:`uavho.inputs.read_text`)
    or :class:`_NotJson` (the reason, for the caller to name the file)."""
    text = read_text(path, where, max_bytes)
    try:
        return json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise _NotJson("nested deeper than a JSON reader takes") from None
    except _NotJson:
        raise
    except ValueError as exc:  # json.JSONDecodeError, an integer of more than 4300 digits
        raise _NotJson(f"not readable JSON: {brief(exc, 80)}") from None


def resume_command(folder) -> str:
    """The command that finishes the sweep in ``folder``, ready to paste (the path quoted)."""
    return f"uavho sweep --out {quote(str(folder))} --resume"


def _refused(path: Path, why: str) -> DataError:
    return DataError(f"record {path} {why}; move it away, then "
                     f"{resume_command(path.parent.parent)} re-runs that point")


def damaged_record(path: Path, why: str) -> DataError:
    """The error of a damaged record: names the file, why, and how to re-run its point."""
    return _refused(path, f"is damaged ({why})")


# ------------------------------------------------------------------ what a record must hold
#: the largest count a record holds (episodes, steps, handoffs): exact as a float
MAX_COUNT = 2**53


def _number(v) -> bool:
    return type(v) in (int, float)  # never bool, never a string


#: the largest magnitude of a number in a record (costs, returns, lengths, times): far above any
#: run's, far below what would overflow a sum or an axis of a figure
MAX_VALUE = 1e15
#: serving RSRP samples lie within ±1000 dBm (a heatmap's are at most 50 dBm)
MAX_ABS_DBM = 1000.0


def _finite(v, lo: float = -MAX_VALUE, hi: float = MAX_VALUE) -> bool:
    return _number(v) and lo <= v <= hi  # False for NaN


#: kind -> (test, what is allowed); a trailing "?" also allows null
_KINDS = {
    "bool": (lambda v: type(v) is bool, "true or false"),
    "count": (lambda v: type(v) is int and 0 <= v <= MAX_COUNT, "an integer in [0, 2^53]"),
    "pct": (lambda v: _finite(v, 0, 100), "a number in [0, 100]"),
    "nonneg": (lambda v: _finite(v, 0), "a number in [0, 1e15]"),
    "finite": (_finite, "a number in [-1e15, 1e15]"),
    "text": (lambda v: type(v) is str and len(v) <= 200, "a text of at most 200 characters"),
    "key": (lambda v: type(v) is str and re.fullmatch(r"[0-9a-f]{64}", v) is not None,
            "64 hexadecimal digits (a heatmap key)"),
}

#: what every record's row must have besides its configuration (the sweep compares the key of a
#: resumed run's map with the map it would use now)
_REQUIRED = set(METRIC_COLUMNS) | {"heatmap_key"}


def _kind_ok(kind: str, v) -> bool:
    if kind.endswith("?"):
        return v is None or _KINDS[kind[:-1]][0](v)
    return _KINDS[kind][0](v)


def _kind_text(kind: str) -> str:
    return _KINDS[kind.rstrip("?")][1] + (" or null" if kind.endswith("?") else "")


def _what(v) -> str:
    """A value from the file as a message shows it: its kind, and the value if it is short."""
    if v is None or type(v) is bool:
        return json.dumps(v)
    if _number(v):
        if v != v:
            return "NaN"
        return repr(v) if -MAX_VALUE <= v <= MAX_VALUE else "a huge number"
    kind = {str: "a text", list: "a list", dict: "an object"}.get(type(v), "a value")
    return f"{kind} {shown(v)}" if type(v) is str else kind


def _same(v, want) -> bool:
    """``v`` (read from JSON) is ``want`` (a run's setting), of the same JSON type."""
    if isinstance(want, (tuple, list)):
        return (type(v) is list and len(v) == len(want)
                and all(_same(a, b) for a, b in zip(v, want)))
    return type(v) is type(want) and v == want


def _list_of(v, test, lo=-MAX_VALUE, hi=MAX_VALUE) -> bool:
    """``v`` is a list whose items all have the types of ``test`` (a set of types) and lie in
    [lo, hi] (null items skipped, NaN refused); fast for the long lists of a learning curve."""
    if type(v) is not list or not set(map(type, v)) <= test:
        return False
    vals = [x for x in v if x is not None] if type(None) in test else v
    if float in test and any(x != x for x in vals):  # NaN (ints compare exactly, never overflow)
        return False
    return not vals or (min(vals) >= lo and max(vals) <= hi)


def _stack_problem(rec: dict, spec: RunSpec, n: int) -> str | None:
    """What is wrong with the 3-D fields of the record ``rec`` of a 3-D run ``spec`` whose
    trajectory has ``n`` points, or None: its layers (``config.layers_m``), the layer index of
    every point, the altitude of every point (its layer's), the count of layer changes."""
    cfg = rec.get("config", {})
    layers_m = [float(h) for h in spec.layers]
    if "layers_m" in cfg and not _same(cfg["layers_m"], layers_m):
        return f"config.layers_m is {_what(cfg['layers_m'])}, not this run's {layers_m}"
    index, alts = rec.get("layers"), rec.get("altitudes_m")
    if not (_list_of(index, {int}, 0, len(layers_m) - 1) and len(index) == n):
        return (f"layers is not a list of {n} layer indices (integers in [0, "
                f"{len(layers_m) - 1}]), one per point of the trajectory")
    if not (_list_of(alts, {int, float}) and len(alts) == n
            and all(float(a) == layers_m[i] for a, i in zip(alts, index))):
        return ("altitudes_m is not the altitude of each point's layer "
                f"({', '.join(f'{h:g}' for h in layers_m)} m)")
    extra = rec.get("extra")
    if isinstance(extra, dict) and "layer_changes" in extra:
        changes = sum(a != b for a, b in zip(index, index[1:]))
        if not (type(extra["layer_changes"]) is int and extra["layer_changes"] == changes):
            return (f"extra.layer_changes is {_what(extra['layer_changes'])}, not the "
                    f"{changes} changes of its layers")
    return None


def _problem(rec: dict, spec: RunSpec) -> str | None:
    """What is wrong with record ``rec`` of run ``spec`` ('field: why'), or None."""
    row = rec.get("row")
    if not isinstance(row, dict):
        return "no 'row'"
    missing = [c for c in CONFIG_COLUMNS + METRIC_COLUMNS if c not in row]
    if missing:
        return f"'row' lacks {', '.join(missing)}"
    for c in CONFIG_COLUMNS + ["preset"]:
        want = getattr(spec, c)
        if c in row and not _same(row[c], want):
            return f"row.{c} is {_what(row[c])}, not this run's {json.dumps(want)}"
    if row.get(LAYERS_COLUMN, "") != spec.layers_text:
        return (f"row.{LAYERS_COLUMN} is {_what(row.get(LAYERS_COLUMN))}, not this run's "
                f"{json.dumps(spec.layers_text)}")
    if row.get("run_id") != spec.run_id:
        return f"row.run_id is {_what(row.get('run_id'))}, not {spec.run_id}"
    for c, kind in COLUMN_CHECKS.items():
        if (c in row or c in _REQUIRED) and not _kind_ok(kind, row.get(c)):
            return f"row.{c} is {_what(row.get(c))}; it must be {_kind_text(kind)}"
    if "spec" in rec:
        if not isinstance(rec["spec"], dict):
            return f"spec is {_what(rec['spec'])}, not an object"
        mine = asdict(spec)
        for k, v in rec["spec"].items():
            if k in mine and not _same(v, mine[k]):
                return (f"spec.{brief(k, 40)} is {_what(v)}, not this run's "
                        f"{brief(json.dumps(mine[k]), 80)}")
    cfg = rec.get("config", {})
    if not isinstance(cfg, dict):
        return f"config is {_what(cfg)}, not an object"
    if "step_m" in cfg and not (_finite(cfg["step_m"], 0) and cfg["step_m"] > 0):
        return f"config.step_m is {_what(cfg['step_m'])}; it must be a number in (0, 1e15]"
    for key in ("start", "goal"):
        v = cfg.get(key)
        if v is not None and not (type(v) is list and len(v) == 2
                                  and _list_of(v, {int}, 0, S.GRID_SIZE.hi - 1)):
            return f"config.{key} is {_what(v)}; it must be a grid point [i, j]"
    for key in ("start_m", "goal_m"):
        v = cfg.get(key)
        if v is not None and not (type(v) is list and len(v) == 2
                                  and _list_of(v, {int, float})):
            return f"config.{key} is {_what(v)}; it must be a point [x, y] in m"
    traj, cells, rsrp = rec.get("trajectory"), rec.get("cells"), rec.get("rsrp_dbm")
    if type(traj) is not list or not (set(map(type, traj)) <= {list}
                                      and set(map(len, traj)) <= {2}):
        return "trajectory is not a list of [i, j] grid points"
    if not _list_of(list(itertools.chain.from_iterable(traj)), {int}, 0, S.GRID_SIZE.hi - 1):
        return (f"trajectory holds points that are not grid indices (integers in [0, "
                f"{int(S.GRID_SIZE.hi) - 1}])")
    if not _list_of(cells, {int}, -1, S.N_CELLS.hi):
        return f"cells is not a list of cell ids (integers in [-1, {int(S.N_CELLS.hi)}])"
    if not _list_of(rsrp, {int, float, type(None)}, -MAX_ABS_DBM, MAX_ABS_DBM):
        return f"rsrp_dbm is not a list of numbers in ±{MAX_ABS_DBM:g} dBm or null"
    if not len(traj) == len(cells) == len(rsrp):
        return "trajectory, cells and rsrp_dbm have different lengths"
    if spec.layers is not None:
        why = _stack_problem(rec, spec, len(traj))
        if why is not None:
            return why
    lc = rec.get("learning_curve")
    if row["algorithm"] == "qlearning" and lc is None:
        return "a Q-learning record without learning_curve"
    if lc is not None:
        if not isinstance(lc, dict):
            return f"learning_curve is {_what(lc)}, not an object"
        ret, steps = lc.get("episode_return"), lc.get("episode_steps")
        if not _list_of(ret, {int, float}):
            return "learning_curve.episode_return is not a list of numbers in [-1e15, 1e15]"
        if not _list_of(steps, {int}, 0, MAX_COUNT):
            return "learning_curve.episode_steps is not a list of integers >= 0"
        reached = lc.get("episode_reached", [True] * len(ret))
        if not _list_of(reached, {bool}):
            return "learning_curve.episode_reached is not a list of true / false"
        if not len(ret) == len(steps) == len(reached):
            return "learning_curve's lists have different lengths"
    return None


def check_record(p: Path, spec: RunSpec) -> dict:
    """The record in file ``p`` of the run ``spec``, checked: a regular file of at most
    :data:`MAX_RECORD_BYTES`, strict JSON of the run format, its own run_id, a row whose
    configuration columns are the run's own and whose other columns have their types and ranges
    (``spec.COLUMNS``: counts are integers >= 0, percentages in [0, 100], …), trajectory
    (grid indices), cells and RSRP samples (finite dBm or null) of one length, and for Q-learning
    a learning curve of numbers.

    Raises DataError naming ``p`` and the field that is wrong."""
    try:
        rec = read_json(p, f"record {p}", MAX_RECORD_BYTES)
    except _NotJson as exc:
        raise damaged_record(p, str(exc)) from None
    except DataError as exc:  # not a regular file, too large, not UTF-8
        raise DataError(f"{exc}; move it away, then {resume_command(p.parent.parent)} "
                        "re-runs that point") from None
    if not isinstance(rec, dict) or rec.get("format") != RUN_FORMAT:
        raise damaged_record(p, "not a uavho run record")
    if rec.get("run_id") != spec.run_id:
        raise damaged_record(p, f"its run_id {_what(rec.get('run_id'))} does not match its file "
                                "name")
    why = _problem(rec, spec)
    if why is not None:
        raise damaged_record(p, why)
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
        """The runs' table rows (a record made before 3-D runs existed has ``layers`` '')."""
        return [{LAYERS_COLUMN: "", **r["row"]} for r in self.records]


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
    if not os.path.lexists(sdir.config_file):
        raise DataError(f"{root} has no sweep.json, so it is not a uavho sweep folder; give a "
                        "folder made by uavho sweep --out")
    cfg = sdir.read_config()
    specs = cfg.expand()
    records = sdir.read_records(specs)
    if not records:
        raise DataError(f"{root} holds no finished run yet; run or resume the sweep first "
                        f"({resume_command(root)})")
    return Sweep(path=root, config=cfg, records=records, expected=len(specs))
