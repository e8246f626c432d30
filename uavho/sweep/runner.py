"""Running a sweep: one run (:func:`execute`, a pure function of its :class:`Task`), the executors
(local worker processes or a Dask cluster) and :func:`run_sweep`, which records every finished run
at once and rebuilds the tables at the end (also of an interrupted sweep)."""

from __future__ import annotations

import concurrent.futures as cf
import functools
import importlib
import os
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import app, planners
from .. import settings as S
from .._version import __version__
from ..config import Scenario, load_scenario
from ..errors import ConfigError, DataError
from ..mission import build_mission, heatmap_origin, snap_endpoints
from .folder import SweepDir
from .spec import CONFIG_COLUMNS, LEARNING_COLUMNS, RunSpec, SweepConfig
from .stats import write_tables

#: The training module (``uavho.rl`` exports a function of the same name), looked up at call time.
rl_train = importlib.import_module("uavho.rl.train")


@dataclass(frozen=True)
class Task:
    """What a worker needs for one run (picklable, small)."""

    spec: RunSpec
    scenario: Scenario
    heatmap_path: str  # the map to read (a cache file, or the sweep's given heatmap file)
    optimum: float | None
    start_m: tuple[float, float] | None
    goal_m: tuple[float, float] | None
    heatmap_file: str | None = None  # the file the sweep was given (--heatmap), if any


@functools.lru_cache(maxsize=4)
def _read_map(path: str, mtime_ns: int, size: int):
    """A worker reads each map once, not once per run (keyed by the file's identity, so a file
    replaced since is read again)."""
    return app.open_map(None, heatmap_file=path)[0]


def _problem(task: Task) -> app.Problem:
    spec = task.spec
    st = os.stat(task.heatmap_path)
    hm = _read_map(task.heatmap_path, st.st_mtime_ns, st.st_size)
    mission = app.make_mission(hm, task.scenario, top_k=spec.top_k,
                               threshold_dbm=spec.threshold_dbm, weights=spec.weights,
                               start_m=task.start_m, goal_m=task.goal_m)
    return app.Problem(scenario=task.scenario, heatmap=hm, mission=mission, built=False,
                       heatmap_file=task.heatmap_file)


def execute(task: Task) -> dict:
    """Run one sweep point and return its record: :func:`uavho.app.run_record` plus the run's
    id, its spec and its table row."""
    spec = task.spec
    problem = _problem(task)
    if spec.algorithm == "qlearning":
        cfg = rl_train.preset(spec.preset or "default").replace(
            top_k=spec.top_k, **S.episodes_changes(spec.episodes), **dict(spec.agent))
        res = rl_train.train(problem.mission, cfg, seed=spec.seed, optimum=task.optimum)
        if res.interrupted:  # Ctrl-C / SIGTERM inside training: this run did not finish
            raise KeyboardInterrupt
        config = app.problem_config(problem, algorithm=spec.algorithm, seed=spec.seed,
                                    preset=spec.preset, agent=cfg.to_dict())
        ev = res.greedy.evaluation
        record = app.run_record(config, ev, optimum=task.optimum, training=res,
                                status=res.greedy.status)
        episodes, total_steps, seconds = res.episodes_done, res.total_steps, res.train_seconds
        best = res.best.metrics if res.best is not None else None
        learning = {"status": res.greedy.status, "settled": res.settled,
                    "first_final_episode": res.first_final_episode,
                    "steps_to_first_final": res.steps_to_first_final,
                    "stable_episode": res.curve.stable_episode(), "best_episode": res.best_episode,
                    **{f"best_{m}": None if best is None else getattr(best, m)
                       for m in ("objective", "handoffs", "disconnectivity_pct", "battery_pct")}}
    else:
        t0 = time.perf_counter()
        assoc = spec.association or "strongest"
        ev = planners.plan(problem.mission, spec.algorithm, optimum=task.optimum,
                           association=assoc,
                           rsrp=None if assoc == "strongest" else problem.heatmap.rsrp)
        seconds = time.perf_counter() - t0
        config = app.problem_config(problem, algorithm=spec.algorithm)
        if spec.association is not None:
            config["association"] = spec.association
        record = app.run_record(config, ev, optimum=task.optimum, extra=ev.extra)
        episodes = total_steps = 0
        learning = {"status": record["status"], **dict.fromkeys(LEARNING_COLUMNS)}
    (sx, sy), (gx, gy) = config["start_m"], config["goal_m"]
    row = {**{k: getattr(spec, k) for k in CONFIG_COLUMNS},
           "start_x": sx, "start_y": sy, "goal_x": gx, "goal_y": gy, **ev.metrics.to_dict(),
           "episodes": episodes, "total_steps": total_steps, **learning,
           "train_seconds": seconds,
           "heatmap_key": problem.mission.heatmap_key, "uavho_version": __version__,
           "preset": spec.preset, "run_id": spec.run_id}
    return {**record, "run_id": spec.run_id, "spec": asdict(spec), "row": row}


def _compile_learner(top_k: int) -> None:
    """Compile (or load from Numba's cache) the Q-learning kernels in this process, on a 3 x 3
    mission, so that worker processes started next find them in the cache."""
    rsrp = np.full((3, 3, top_k), -60.0, np.float32)
    mission = build_mission(rsrp, step_m=1.0, altitude_m=40.0, top_k_cells=top_k,
                            start_m=(0.5, 0.5), goal_m=(2.5, 2.5))
    rl_train.train(mission, rl_train.DEFAULT.replace(episodes=2, top_k=top_k, max_steps=20))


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


def prepare(cfg: SweepConfig | None, out: str | os.PathLike,
            resume: bool) -> tuple[SweepDir, SweepConfig]:
    """Check ``out`` against ``cfg`` (before any work) and return the sweep to run; with
    ``resume`` and no ``cfg``, the sweep recorded in ``out``."""
    sdir = SweepDir(out)
    if sdir.path.exists() and not sdir.path.is_dir():
        raise ConfigError(f"--out {str(sdir.path)!r} is a file; give a folder")
    try:
        existing = sdir.read_config()
    except DataError as exc:
        raise DataError(f"{exc}; use another --out") from None
    if cfg is None:
        if not resume or existing is None:
            raise ConfigError(f"--out {str(sdir.path)!r} holds no sweep to resume; give the "
                              "sweep's options")
        return sdir, existing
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
        return sdir, replace(existing, heatmap_file=cfg.heatmap_file)
    if diff:
        raise ConfigError(f"--out {str(sdir.path)!r} holds another sweep (" + "; ".join(diff) +
                          "); use another --out")
    raise ConfigError(f"--out {str(sdir.path)!r} already holds this sweep; add --resume to finish "
                      "it, or use another --out")


def run_sweep(cfg: SweepConfig | None, out: str | os.PathLike, *, resume: bool = False,
              jobs: int = 1,
              scheduler: str | None = None, cache_dir=None,
              progress: Callable[[int, int, str], None] | None = None,
              on_warning: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or finish, with ``resume``) the sweep ``cfg`` into folder ``out``; ``cfg=None`` with
    ``resume`` finishes the sweep recorded there.

    Heatmaps are built once per altitude through the cache before any run starts; the optimum of
    every planning problem is computed once, here, and handed to the runs for their gaps. Each
    finished run is recorded at once; Ctrl-C or SIGTERM loses only the runs in flight, and the
    tables are regenerated from the records either way.
    """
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
    if cfg.heatmap_file is not None:
        hm, _ = app.open_map(scenario, cfg.altitudes_m[0], heatmap_file=cfg.heatmap_file,
                             expect_key=cfg.heatmap_key)
        heatmaps = {hm.altitude_m: hm}
    else:
        heatmaps = {float(h): app.open_map(scenario, h, los_mode=cfg.los_mode,
                                           cache_dir=cache_dir, on_warning=on_warning)[0]
                    for h in cfg.altitudes_m}
    for hm in heatmaps.values():  # K, and --start / --goal inside the map on distinct points
        app.make_mission(hm, scenario, top_k=cfg.top_k, start_m=cfg.start_m, goal_m=cfg.goal_m)
        for m in cfg.missions:
            snap_endpoints(m[:2], m[2:], hm.step_m, hm.rsrp.shape[0], heatmap_origin(hm))
    return heatmaps


def _endpoints(cfg: SweepConfig, spec: RunSpec):
    """The warehouse and drop-off of a run (m): its mission's, or the sweep's."""
    if spec.mission is not None:
        return tuple(spec.mission[:2]), tuple(spec.mission[2:])
    return cfg.start_m, cfg.goal_m


def _run(cfg, sdir, scenario, specs, executor, jobs, cache_dir, progress, on_warning, t_start):
    heatmaps = _heatmaps(cfg, scenario, cache_dir, on_warning)
    with sdir.lock():
        records = sdir.read_records(specs)  # a damaged record stops us here
        for rec in records:  # resuming over another map would mix two worlds in one table
            row = rec["row"]
            hm = heatmaps.get(float(row["altitude_m"]))
            if hm is not None and row["heatmap_key"] != hm.key:
                raise ConfigError(
                    f"the radio map at h = {row['altitude_m']:g} m is not the one the recorded "
                    f"runs used (key {hm.key[:16]}, recorded {row['heatmap_key'][:16]}): the "
                    "scenario changed since; use another --out")
        sdir.write_config(cfg)
        done = {r["run_id"] for r in records}
        todo = [s for s in specs if s.run_id not in done]
        # the optimum of each problem (altitude, threshold, weights), over the sweep's top-K
        optima: dict[tuple, float | None] = {}
        for s in todo:
            if s.problem not in optima:
                start_m, goal_m = _endpoints(cfg, s)
                m = app.make_mission(heatmaps[s.altitude_m], scenario, top_k=cfg.top_k,
                                     threshold_dbm=s.threshold_dbm, weights=s.weights,
                                     start_m=start_m, goal_m=goal_m)
                optima[s.problem] = planners.optimal_objective(m)
        tasks = [Task(spec=s, scenario=scenario, heatmap_path=heatmaps[s.altitude_m].path,
                      optimum=optima[s.problem], start_m=_endpoints(cfg, s)[0],
                      goal_m=_endpoints(cfg, s)[1], heatmap_file=cfg.heatmap_file)
                 for s in todo]
        n_done = len(specs) - len(todo)
        if progress:
            progress(n_done, len(specs), "")
        interrupted = False
        ran = 0
        close = lambda: None
        if executor is None and jobs > 1 and len(tasks) > 1:
            if any(t.spec.algorithm == "qlearning" for t in tasks):
                _compile_learner(cfg.top_k)  # once here, not in every worker at the same time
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
