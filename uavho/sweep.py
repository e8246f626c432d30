"""Sweeps: expand a grid of configurations, run every point (local processes or a Dask cluster),
record each finished run durably, and regenerate the result tables (SPEC §9).

A sweep directory holds:

- ``sweep.json``: the sweep's configuration (what ``--resume`` compares against);
- ``records/<run_id>.json``: one file per finished run, written atomically the moment it finishes;
- ``runs.csv``, ``summary.csv``, ``summary.md``, ``runs.h5``: derived from the records, rebuilt at the
  end of every (also interrupted) sweep;
- ``.lock``: flock-ed by the sweep that is running (the kernel releases it if that process dies).

Results never depend on the executor or the number of workers: every run is a pure function of its
:class:`RunSpec` (seeds included) and the heatmap file.
"""

from __future__ import annotations

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
import contextlib
import csv
import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .config import (DEFAULT_THRESHOLD_DBM, PAPER_ALTITUDES_M, PAPER_WEIGHTS, Scenario, Weights,
                     check_altitude, check_threshold)
from .errors import ConfigError, DataError
from .store import atomic_path, write_text

ALGORITHMS = ("shortest", "rsrp", "qlearning", "optimal")
BASELINE_LABELS = {"shortest": "Sh. Path", "rsrp": "RSRP", "optimal": "Optimal"}
SWEEP_FORMAT = "uavho.sweep"
SWEEP_FORMAT_VERSION = 1

CONFIG_COLUMNS = ["algorithm", "label", "altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho",
                  "top_k", "seed"]
METRIC_COLUMNS = ["reached", "feasible", "waypoints", "handoffs", "disconnectivity_pct",
                  "outage_waypoints_pct", "path_length_m", "flight_time_s", "energy_kj",
                  "battery_pct", "objective", "optimality_gap_pct"]
TAIL_COLUMNS = ["episodes", "total_steps", "train_seconds", "heatmap_key", "uavho_version",
                "preset", "run_id"]
RUN_COLUMNS = CONFIG_COLUMNS + METRIC_COLUMNS + TAIL_COLUMNS
#: columns that hold wall-clock measurements (the only ones allowed to differ between executors)
TIMING_COLUMNS = ("train_seconds",)


def weights_label(w: Weights) -> str:
    """'Prop. 1' / 'Prop. 2' for the paper's weight sets, else 'w=(w_en,w_sig,w_ho)'."""
    for name, pw in PAPER_WEIGHTS.items():
        if pw.as_tuple() == w.as_tuple():
            return name
    return f"w=({w.text})"


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything that determines its result."""

    algorithm: str
    label: str
    altitude_m: float
    threshold_dbm: float
    w_en: float
    w_sig: float
    w_ho: float
    top_k: int
    seed: int | None = None
    preset: str | None = None
    episodes: int | None = None

    @property
    def weights(self) -> Weights:
        return Weights(self.w_en, self.w_sig, self.w_ho)

    @property
    def run_id(self) -> str:
        text = json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def problem(self) -> tuple:
        """The planning problem (altitude, threshold, weights): its optimum is computed once."""
        return (self.altitude_m, self.threshold_dbm, self.w_en, self.w_sig, self.w_ho)


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: the cross product altitudes × thresholds × weight sets × algorithms (× seeds and
    presets for Q-learning; the deterministic algorithms run once per configuration)."""

    scenario: str = "leuven"
    los_mode: str = "geometric"
    altitudes_m: tuple[float, ...] = PAPER_ALTITUDES_M
    thresholds_dbm: tuple[float, ...] = (DEFAULT_THRESHOLD_DBM,)
    weights: tuple[tuple[float, float, float], ...] = tuple(
        w.as_tuple() for w in PAPER_WEIGHTS.values())
    algorithms: tuple[str, ...] = ALGORITHMS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    presets: tuple[str, ...] = ("default",)
    top_k: int = 3
    episodes: int | None = None
    start_m: tuple[float, float] | None = None
    goal_m: tuple[float, float] | None = None
    #: a heatmap file (built or imported) used instead of building the scenario's maps; its key is
    #: what a resumed sweep compares (the file may move), its altitude the only one of the sweep.
    heatmap_file: str | None = None
    heatmap_key: str | None = None

    def __post_init__(self):
        def distinct(name, values):
            if len(values) == 0:
                raise ConfigError(f"{name} is empty: give at least one value")
            if len(set(values)) != len(values):
                raise ConfigError(f"{name} lists a value twice: {', '.join(map(str, values))}")

        distinct("--altitudes", self.altitudes_m)
        if (self.heatmap_file is None) != (self.heatmap_key is None):
            raise ConfigError("heatmap_file and heatmap_key go together: give both or neither")
        if self.heatmap_file is not None and len(self.altitudes_m) != 1:
            raise ConfigError("a sweep over --heatmap FILE has one altitude, the file's; drop "
                              "--altitudes")
        for h in self.altitudes_m:
            check_altitude(h, "--altitudes")
        distinct("--thresholds", self.thresholds_dbm)
        for t in self.thresholds_dbm:
            check_threshold(t, "--thresholds")
        distinct("--weights", self.weights)
        for w in self.weights:
            Weights(*w)
        distinct("--algorithms", self.algorithms)
        for a in self.algorithms:
            if a not in ALGORITHMS:
                raise ConfigError(f"--algorithms: {a!r} is not allowed: choose from "
                                  f"{', '.join(ALGORITHMS)}")
        distinct("--seeds", self.seeds)
        for s in self.seeds:
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise ConfigError(f"--seeds: {s!r} is not allowed: seeds are integers >= 0")
        distinct("--preset", self.presets)
        for p in self.presets:
            if p not in ("default", "paper"):
                raise ConfigError(f"--preset {p!r} is not allowed: choose default, paper or both")
        if not isinstance(self.top_k, int) or not 1 <= self.top_k <= 64:
            raise ConfigError(f"--top-k {self.top_k!r} is not allowed: give an integer in [1, 64]")
        if self.episodes is not None and (not isinstance(self.episodes, int)
                                          or not 1 <= self.episodes <= 10**8):
            raise ConfigError(f"--episodes {self.episodes!r} is not allowed: give an integer in "
                              "[1, 100000000]")

    def expand(self) -> list[RunSpec]:
        """Every run of the sweep, in a stable order."""
        runs = []
        for h in self.altitudes_m:
            for t in self.thresholds_dbm:
                for w in self.weights:
                    wl = weights_label(Weights(*w))
                    for algo in self.algorithms:
                        base = dict(algorithm=algo, altitude_m=float(h), threshold_dbm=float(t),
                                    w_en=w[0], w_sig=w[1], w_ho=w[2], top_k=self.top_k)
                        if algo != "qlearning":
                            k_base = 1 if algo != "optimal" else self.top_k
                            runs.append(RunSpec(label=BASELINE_LABELS[algo],
                                                **{**base, "top_k": k_base}))
                            continue
                        for preset in self.presets:
                            label = wl if len(self.presets) == 1 or preset == "default" \
                                else f"{wl} (paper)"
                            for seed in self.seeds:
                                runs.append(RunSpec(label=label, seed=seed, preset=preset,
                                                    episodes=self.episodes, **base))
        return runs

    def to_dict(self) -> dict:
        d = asdict(self)
        return json.loads(json.dumps(d))  # tuples -> lists, canonical JSON types

    @classmethod
    def from_dict(cls, d: dict) -> "SweepConfig":
        def tup(v):
            return tuple(tuple(x) if isinstance(x, list) else x for x in v)
        kw = dict(d)
        for key in ("altitudes_m", "thresholds_dbm", "weights", "algorithms", "seeds", "presets"):
            kw[key] = tup(kw[key])
        for key in ("start_m", "goal_m"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    #: fields that do not change a result (where the heatmap file is does not; its key does)
    _NOT_COMPARED = ("heatmap_file",)

    def differences(self, other: "SweepConfig") -> list[str]:
        a, b = self.to_dict(), other.to_dict()
        return [f"{k}: {a.get(k)} vs {b.get(k)}" for k in a
                if k not in self._NOT_COMPARED and a.get(k) != b.get(k)]


# --------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run (picklable, small)."""

    spec: RunSpec
    scenario: Scenario
    heatmap_path: str
    optimum: float | None
    start_m: tuple[float, float] | None
    goal_m: tuple[float, float] | None


def _mission(task: Task, top_k: int):
    from .mission import mission_from_heatmap
    from .store import read_heatmap
    hm = read_heatmap(task.heatmap_path)
    spec = task.spec
    return mission_from_heatmap(hm, task.scenario, top_k_cells=top_k,
                                threshold_dbm=spec.threshold_dbm, weights=spec.weights,
                                start_m=task.start_m, goal_m=task.goal_m)


def execute(task: Task) -> dict:
    """Run one sweep point and return its record (a JSON-ready dict)."""
    from . import __version__
    spec = task.spec
    mission = _mission(task, spec.top_k)
    extra: dict = {}
    episodes = total_steps = 0
    seconds = 0.0
    if spec.algorithm == "qlearning":
        from .rl.train import preset as agent_preset
        from .rl.train import train
        cfg = agent_preset(spec.preset or "default").replace(top_k=spec.top_k)
        if spec.episodes is not None:
            cfg = cfg.replace(episodes=spec.episodes)
        res = train(mission, cfg, seed=spec.seed, optimum=task.optimum)
        if res.interrupted:  # Ctrl-C / SIGTERM inside training: this run did not finish
            raise KeyboardInterrupt
        ev = res.greedy.evaluation
        episodes, total_steps, seconds = res.episodes_done, res.total_steps, res.train_seconds
        extra = {"agent": cfg.to_dict(), "rollout_status": res.greedy.status,
                 "learning_curve": {"episode_return": res.curve.episode_return.tolist(),
                                    "episode_steps": res.curve.episode_steps.tolist()},
                 "best_episode": None if res.best is None else res.best.to_dict()}
    else:
        from .planners import plan
        t0 = time.perf_counter()
        ev = plan(mission, spec.algorithm, optimum=task.optimum)
        seconds = time.perf_counter() - t0
        extra = {k: v for k, v in ev.extra.items() if _jsonable(v)}
    row = {**{k: getattr(spec, k) for k in CONFIG_COLUMNS}, **ev.metrics.to_dict(),
           "episodes": episodes, "total_steps": total_steps, "train_seconds": seconds,
           "heatmap_key": mission.heatmap_key, "uavho_version": __version__,
           "preset": spec.preset, "run_id": spec.run_id}
    return {"format": "uavho.run", "run_id": spec.run_id, "spec": asdict(spec), "row": row,
            "trajectory": ev.trajectory.tolist(), "cells": ev.cells.tolist(),
            "rsrp_dbm": [float(r) for r in ev.rsrp_dbm], **extra}


def _jsonable(v) -> bool:
    try:
        json.dumps(v)
        return True
    except TypeError:
        return False


# --------------------------------------------------------------------------- the sweep directory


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
        from . import __version__
        self.records.mkdir(parents=True, exist_ok=True)
        doc = {"format": SWEEP_FORMAT, "format_version": SWEEP_FORMAT_VERSION,
               "uavho_version": __version__, "config": cfg.to_dict()}
        write_text(self.config_file, json.dumps(doc, indent=2, sort_keys=True) + "\n")

    # -- records
    def record_path(self, run_id: str) -> Path:
        return self.records / f"{run_id}.json"

    def write_record(self, record: dict) -> None:
        from .store import write_json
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


# --------------------------------------------------------------------------- tables


_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042]


def mean_ci95(values) -> tuple[float, float]:
    """Mean and half-width of the 95 % Student-t interval (0 for a single value; NaNs dropped)."""
    v = np.array([x for x in values if x is not None and not (isinstance(x, float)
                                                              and math.isnan(x))], dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), 0.0
    t = _T975[v.size - 2] if v.size - 2 < len(_T975) else 1.960
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(v.size))


SUMMARY_KEYS = ["algorithm", "label", "altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho",
                "top_k"]
SUMMARY_METRICS = ["reached", "handoffs", "disconnectivity_pct", "outage_waypoints_pct",
                   "path_length_m", "energy_kj", "battery_pct", "objective", "optimality_gap_pct"]


def reached_only(rows: list[dict]) -> list[dict]:
    """The runs whose trajectory ended at the drop-off: the only ones whose path metrics mean
    anything (a loop cut short has a small J and battery use because it went nowhere)."""
    return [r for r in rows if r["reached"] in (True, "True")]


def summarize(rows: list[dict]) -> list[dict]:
    """Per configuration: the share of runs that reached the drop-off, and the mean and 95 %
    interval over those runs of every other metric (NaN when none reached)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in SUMMARY_KEYS), []).append(r)
    out = []
    for key, rs in groups.items():
        s = dict(zip(SUMMARY_KEYS, key))
        s["runs"] = len(rs)
        ok = reached_only(rs)
        s["reached_runs"] = len(ok)
        for m in SUMMARY_METRICS:
            vals = [float(r[m]) if r[m] is not None else None for r in (rs if m == "reached"
                                                                       else ok)]
            s[f"{m}_mean"], s[f"{m}_ci95"] = mean_ci95(vals)
        out.append(s)
    return out


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def format_mean_ci(s: dict, metric: str, digits: int) -> str:
    """'mean ± ci' of a summary row's metric, at ``digits`` decimals ('–' when undefined); an
    interval that rounds to zero is left out."""
    m, ci = s[f"{metric}_mean"], s[f"{metric}_ci95"]
    if isinstance(m, float) and math.isnan(m):
        return "–"
    v = round(m, digits)
    text = f"{v if v != 0 else 0.0:.{digits}f}"  # no '-0.00'
    if s["runs"] > 1 and round(ci, digits) > 0:
        text += f" ± {ci:.{digits}f}"
    return text


def summary_markdown(summary: list[dict]) -> str:
    cols = [("algorithm", "label", "{}"), ("h [m]", "altitude_m", "{:g}"),
            ("T_th [dBm]", "threshold_dbm", "{:g}"), ("weights", None, None), ("runs", "runs", "{}")]
    mets = [("reached", "reached", 2), ("handoffs", "handoffs", 1),
            ("disconn. %", "disconnectivity_pct", 1), ("battery %", "battery_pct", 2),
            ("path [m]", "path_length_m", 0), ("objective J", "objective", 3),
            ("gap %", "optimality_gap_pct", 2)]
    head = [c[0] for c in cols] + [m[0] for m in mets]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in sorted(summary, key=lambda s: (s["altitude_m"], s["threshold_dbm"], s["w_en"],
                                            s["w_sig"], s["w_ho"],
                                            ALGORITHMS.index(s["algorithm"]), s["label"])):
        cells = [s["label"], f"{s['altitude_m']:g}", f"{s['threshold_dbm']:g}",
                 f"{s['w_en']:g}, {s['w_sig']:g}, {s['w_ho']:g}", str(s["runs"])]
        cells += [format_mean_ci(s, key, nd) for _, key, nd in mets]
        lines.append("| " + " | ".join(cells) + " |")
    note = ("\nMean over seeds ± half-width of the 95 % Student-t interval. `reached`: share of "
            "runs whose trajectory ends at the drop-off; every other column is over those runs "
            "only (– when none reached); `gap %`: (J − J_opt) / J_opt on the same weights, K and "
            "threshold.\n")
    return "\n".join(lines) + "\n" + note


def write_tables(sdir: SweepDir, specs: list[RunSpec]) -> tuple[list[dict], list[dict]]:
    """Regenerate ``runs.csv``, ``summary.csv``, ``summary.md`` and ``runs.h5`` from the records."""
    import h5py
    records = sdir.read_records(specs)
    rows = [r["row"] for r in records]
    summary = summarize(rows)
    write_text(sdir.path / "runs.csv", _csv_text(rows, RUN_COLUMNS))
    scols = SUMMARY_KEYS + ["runs", "reached_runs"] + [f"{m}_{s}" for m in SUMMARY_METRICS
                                                       for s in ("mean", "ci95")]
    write_text(sdir.path / "summary.csv", _csv_text(summary, scols))
    write_text(sdir.path / "summary.md", summary_markdown(summary))
    with atomic_path(sdir.path / "runs.h5") as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = "uavho.sweep-runs"
            for rec in records:
                g = f.create_group(f"runs/{rec['run_id']}")
                g.attrs["row_json"] = json.dumps(rec["row"])
                g.create_dataset("trajectory", data=np.array(rec["trajectory"], np.int64))
                g.create_dataset("cells", data=np.array(rec["cells"], np.int64))
                g.create_dataset("rsrp_dbm", data=np.array(rec["rsrp_dbm"], np.float64))
                lc = rec.get("learning_curve")
                if lc:
                    g.create_dataset("episode_return",
                                     data=np.array(lc["episode_return"], np.float64))
                    g.create_dataset("episode_steps", data=np.array(lc["episode_steps"], np.int64))
    return rows, summary


# --------------------------------------------------------------------------- running a sweep


@dataclass
class SweepResult:
    path: Path
    total: int
    done_before: int
    ran: int
    interrupted: bool
    rows: list[dict] = field(default_factory=list)
    summary: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def make_executor(jobs: int, scheduler: str | None):
    """A concurrent.futures executor: local worker processes, or a Dask cluster's executor."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs dask's distributed package: pip install "
                              "'uavho[dask]'") from None
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                              f"({exc})") from None
        return client.get_executor(), client.close
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds Numba threads
    ex = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init)
    return ex, lambda: ex.shutdown(wait=True, cancel_futures=True)


def _worker_init() -> None:
    """Workers leave Ctrl-C to the sweep process, which stops them and keeps what finished."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _results(tasks: list[Task], executor):
    """Yield (task, record) as runs finish: in this process when ``executor`` is None, else
    through the concurrent.futures executor (worker processes or Dask)."""
    if executor is None:
        for t in tasks:
            yield t, execute(t)
        return
    futures = {executor.submit(execute, t): t for t in tasks}
    for fut in cf.as_completed(futures):
        yield futures[fut], fut.result()


def prepare(cfg: SweepConfig, out: str | os.PathLike, resume: bool) -> tuple[SweepDir, SweepConfig]:
    """Check ``out`` against ``cfg`` (before any work) and return the sweep to run."""
    sdir = SweepDir(out)
    if sdir.path.exists() and not sdir.path.is_dir():
        raise ConfigError(f"--out {str(sdir.path)!r} is a file; give a folder")
    existing = sdir.read_config()
    if existing is None:
        if sdir.path.is_dir() and any(p.name != ".lock" for p in sdir.path.iterdir()):
            raise ConfigError(f"--out {str(sdir.path)!r} holds other files and no sweep; give an "
                              "empty or new folder")
        return sdir, cfg
    diff = existing.differences(cfg)
    if resume:
        if diff:
            raise ConfigError(f"--out {str(sdir.path)!r} holds a different sweep (" +
                              "; ".join(diff) + "); give the same options or another --out")
        from dataclasses import replace
        return sdir, replace(existing, heatmap_file=cfg.heatmap_file)
    if diff:
        raise ConfigError(f"--out {str(sdir.path)!r} holds another sweep (" + "; ".join(diff) +
                          "); use another --out")
    raise ConfigError(f"--out {str(sdir.path)!r} already holds this sweep; add --resume to finish "
                      "it, or use another --out")


def run_sweep(cfg: SweepConfig, out: str | os.PathLike, *, resume: bool = False, jobs: int = 1,
              scheduler: str | None = None, cache_dir=None,
              progress: Callable[[int, int, str], None] | None = None,
              on_warning: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or finish, with ``resume``) the sweep ``cfg`` into folder ``out``.

    Heatmaps are built once per altitude through the cache before any run starts; the optimum of
    every planning problem is computed once, here, and handed to the runs for their gaps. Each
    finished run is recorded at once; Ctrl-C or SIGTERM loses only the runs in flight, and the
    tables are regenerated from the records either way.
    """
    from .config import load_scenario

    t_start = time.perf_counter()
    sdir, cfg = prepare(cfg, out, resume)
    scenario = load_scenario(cfg.scenario)
    specs = cfg.expand()
    executor, close = None, (lambda: None)
    if scheduler:  # connect first: an unreachable cluster must not leave a half-made folder
        executor, close = make_executor(jobs, scheduler)
    try:
        return _run(cfg, sdir, scenario, specs, executor, jobs, cache_dir, progress, on_warning,
                    t_start)
    finally:
        close()


def _heatmaps(cfg: SweepConfig, scenario, cache_dir, on_warning) -> dict:
    """The sweep's maps by altitude (built through the cache if needed), checked against the
    sweep's start, goal and K — before anything is written to the sweep folder."""
    from .mission import mission_from_heatmap
    from .store import load_or_build, read_heatmap

    heatmaps = {}
    if cfg.heatmap_file is not None:
        hm = read_heatmap(cfg.heatmap_file, expect_key=cfg.heatmap_key)
        if float(cfg.altitudes_m[0]) != hm.altitude_m:
            raise ConfigError(f"the sweep's altitude {cfg.altitudes_m[0]:g} m is not the "
                              f"altitude of {cfg.heatmap_file!r} ({hm.altitude_m:g} m)")
        heatmaps[hm.altitude_m] = hm
    for h in cfg.altitudes_m if cfg.heatmap_file is None else ():
        hm, _ = load_or_build(scenario, h, cfg.los_mode, cache_dir=cache_dir,
                              on_warning=on_warning)
        heatmaps[float(h)] = hm
    for hm in heatmaps.values():
        if cfg.top_k > hm.n_cells:
            raise ConfigError(f"--top-k {cfg.top_k} is not allowed: the map has only "
                              f"{hm.n_cells} cells")
        # snaps and checks --start / --goal (inside the map, distinct points)
        mission_from_heatmap(hm, scenario, top_k_cells=1, start_m=cfg.start_m, goal_m=cfg.goal_m)
    return heatmaps


def _run(cfg, sdir, scenario, specs, executor, jobs, cache_dir, progress, on_warning, t_start):
    from .mission import mission_from_heatmap
    from .planners import optimal_objective

    heatmaps = _heatmaps(cfg, scenario, cache_dir, on_warning)
    with sdir.lock():
        records = sdir.read_records(specs)  # a damaged record stops us here
        for rec in records:  # resuming over another map would mix two worlds in one table
            row = rec["row"]
            hm = heatmaps.get(float(row["altitude_m"]))
            if hm is not None and row["heatmap_key"] != hm.key:
                raise ConfigError(
                    f"the radio map at h = {row['altitude_m']:g} m is not the one the recorded runs "
                    f"used (key {hm.key[:16]}, recorded {row['heatmap_key'][:16]}): the scenario "
                    "changed since; use another --out")
        sdir.write_config(cfg)
        done = {r["run_id"] for r in records}
        todo = [s for s in specs if s.run_id not in done]
        # the optimum of each problem (altitude, threshold, weights), over the sweep's top-K
        optima: dict[tuple, float | None] = {}
        for s in todo:
            if s.problem not in optima:
                m = mission_from_heatmap(heatmaps[s.altitude_m], scenario, top_k_cells=cfg.top_k,
                                         threshold_dbm=s.threshold_dbm, weights=s.weights,
                                         start_m=cfg.start_m, goal_m=cfg.goal_m)
                optima[s.problem] = optimal_objective(m)
        tasks = [Task(spec=s, scenario=scenario, heatmap_path=heatmaps[s.altitude_m].path,
                      optimum=optima[s.problem], start_m=cfg.start_m, goal_m=cfg.goal_m)
                 for s in todo]
        n_done = len(specs) - len(todo)
        if progress:
            progress(n_done, len(specs), "")
        interrupted = False
        ran = 0
        close = lambda: None  # noqa: E731
        if executor is None and jobs > 1 and len(tasks) > 1:
            executor, close = make_executor(min(jobs, len(tasks)), None)
        try:
            for task, rec in _results(tasks, executor):
                sdir.write_record(rec)
                ran += 1
                if progress:
                    s = task.spec
                    progress(n_done + ran, len(specs), f"{s.label} h={s.altitude_m:g}")
        except (KeyboardInterrupt, BrokenProcessPool):
            interrupted = True  # Ctrl-C, SIGTERM, or a worker killed: keep what finished
        finally:
            close()
        rows, summary = write_tables(sdir, specs)
    return SweepResult(path=sdir.path, total=len(specs), done_before=n_done, ran=ran,
                       interrupted=interrupted, rows=rows, summary=summary,
                       seconds=time.perf_counter() - t_start)
