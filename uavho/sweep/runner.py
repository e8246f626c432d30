"""Running a sweep: one run (:func:`execute`, a pure function of its :class:`Task`), the executors
(local worker processes, which die with the sweep, or a Dask cluster) and :func:`run_sweep`, which
records every finished run at once and rebuilds the tables at the end (also of an interrupted or
failed sweep)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import functools
import importlib
import os
import signal
import sys
import threading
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
from ..errors import ConfigError, DataError, UavhoError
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
    heatmap_key: str  # the key that map must have (a file replaced since is refused)
    optimum: float | None
    start_m: tuple[float, float] | None
    goal_m: tuple[float, float] | None
    heatmap_file: str | None = None  # the file the sweep was given (--heatmap), if any


@functools.lru_cache(maxsize=4)
def _read_map(path: str, key: str, mtime_ns: int, size: int):
    """A worker reads each map once, not once per run (keyed by the file's identity, so a file
    replaced since is read again), and refuses one whose key is not ``key``."""
    return app.open_map(None, heatmap_file=path, expect_key=key)[0]


def _problem(task: Task) -> app.Problem:
    spec = task.spec
    try:
        st = os.stat(task.heatmap_path)
    except OSError as exc:
        raise DataError(f"heatmap file {task.heatmap_path!r} cannot be read "
                        f"({exc.strerror or exc}); it was moved or deleted") from None
    hm = _read_map(task.heatmap_path, task.heatmap_key, st.st_mtime_ns, st.st_size)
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
    ex = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                initargs=(os.getpid(),))

    def close(stop: bool = False) -> None:
        if stop:  # Ctrl-C, SIGTERM or a failed run: the runs in flight are not waited for
            for proc in list((ex._processes or {}).values()):  # no public way before 3.14
                with contextlib.suppress(OSError):
                    proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
    return ex, close


def _worker_init(parent: int) -> None:
    """Workers leave Ctrl-C to the sweep process, which stops them and keeps what finished, and
    die with it: a sweep killed with SIGKILL leaves no worker behind (on Linux the kernel sends
    SIGKILL when the parent dies, ``prctl(PR_SET_PDEATHSIG)``; elsewhere a thread watches it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            if ctypes.CDLL(None).prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
                if os.getppid() != parent:  # it died before the prctl
                    os._exit(1)
                return
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


class _RunFailed(Exception):
    """A run raised a :class:`UavhoError` (e.g. its map was replaced by another one)."""

    def __init__(self, spec: RunSpec, error: UavhoError):
        super().__init__(str(error))
        self.spec, self.error = spec, error


def _results(tasks: list[Task], executor):
    """Yield (task, record) as runs finish: in this process when ``executor`` is None, else
    through the concurrent.futures executor (worker processes or Dask). A run that raises a
    UavhoError raises :class:`_RunFailed`."""
    if executor is None:
        for t in tasks:
            try:
                rec = execute(t)
            except UavhoError as exc:
                raise _RunFailed(t.spec, exc) from None
            yield t, rec
        return
    futures = {executor.submit(execute, t): t for t in tasks}
    for fut in cf.as_completed(futures):
        try:
            rec = fut.result()
        except UavhoError as exc:
            raise _RunFailed(futures[fut].spec, exc) from None
        yield futures[fut], rec


class _Held:
    def __init__(self):
        self.caught: list[int] = []

    def note(self, signum, frame) -> None:
        self.caught.append(signum)


@contextlib.contextmanager
def _interrupts_held():
    """Within the block, Ctrl-C and SIGTERM only note that they came (``held.caught``): for what
    must not be cut short (recording a run, writing the tables). Only signals handled by Python
    code are held (SIGTERM's default action still ends the process), and only in the main
    thread, the one Python runs signal handlers in."""
    held = _Held()
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if callable(signal.getsignal(sig)):
                old[sig] = signal.signal(sig, held.note)
        yield held
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def prepare(cfg: SweepConfig | None, out: str | os.PathLike, resume: bool,
            fields=None) -> tuple[SweepDir, SweepConfig]:
    """Check ``out`` against ``cfg`` before any work and return the folder and the sweep to run.

    - A new or empty folder, or one holding only the leftovers of a sweep killed before it
      recorded its configuration: ``cfg``.
    - A folder holding ``cfg`` already: the recorded sweep (what is missing runs; nothing, if it
      is complete).
    - ``cfg`` None: the sweep recorded in ``out``.
    - With ``resume`` and ``fields`` (the names of the SweepConfig fields the caller set): the
      recorded sweep, if ``cfg`` agrees with it on those fields (the others are the recorded
      ones).

    Raises ConfigError when another sweep is writing ``out`` (naming its pid), when ``out``
    holds a different sweep (naming what differs) or files of no sweep; DataError when its
    ``sweep.json`` is damaged. :func:`run_sweep` checks again once it holds the folder.
    """
    sdir = SweepDir(out)
    if sdir.path.exists() and not sdir.path.is_dir():
        raise ConfigError(f"--out {str(sdir.path)!r} is a file; give a folder")
    sdir.check_free()
    return sdir, _check(sdir, cfg, resume, fields)


def _check(sdir: SweepDir, cfg: SweepConfig | None, resume: bool, fields) -> SweepConfig:
    where = f"--out {str(sdir.path)!r}"
    try:
        existing = sdir.read_config()
    except DataError as exc:
        raise DataError(f"{exc}; use another --out") from None
    if existing is None:
        foreign = sdir.foreign_files()
        if foreign:
            raise ConfigError(f"{where} holds other files ({', '.join(foreign[:3])}"
                              f"{', …' if len(foreign) > 3 else ''}) and no sweep; give an empty "
                              "or new folder")
        if cfg is None:
            raise ConfigError(f"{where} holds no sweep to resume; give the sweep's options")
        return cfg
    if cfg is None:
        return existing
    partial = resume and fields is not None
    diff = existing.differences(cfg, fields if partial else None)
    if diff:
        hint = ("leave out the options that differ to finish it" if partial else
                "give the same options to finish it")
        raise ConfigError(f"{where} holds another sweep ({'; '.join(diff)}: recorded vs given); "
                          f"{hint}, or use another --out")
    if partial and "heatmap_file" not in fields:
        return existing
    return replace(existing, heatmap_file=cfg.heatmap_file)  # the file may have moved


def run_sweep(cfg: SweepConfig | None, out: str | os.PathLike, *, resume: bool = False,
              fields=None, jobs: int = 1,
              scheduler: str | None = None, cache_dir=None,
              progress: Callable[[int, int, str], None] | None = None,
              on_warning: Callable[[str], None] | None = None) -> SweepResult:
    """Run the sweep ``cfg`` into folder ``out``, or finish it there: what is recorded is not run
    again. ``cfg=None`` finishes the sweep recorded in ``out``; with ``resume``, ``fields`` names
    the fields of ``cfg`` the caller set, and only those must agree with the recorded sweep (see
    :func:`prepare`).

    Heatmaps are built once per altitude through the cache before any run starts; the optimum of
    every planning problem is computed once, here, and handed to the runs for their gaps. Each
    finished run is recorded at once; Ctrl-C or SIGTERM loses only the runs in flight, and the
    tables are regenerated from the records either way (``interrupted`` is then True). A run
    that fails (a UavhoError, e.g. its map was replaced while the sweep ran) stops the sweep the
    same way, then raises that error's class naming the run.
    """
    t_start = time.perf_counter()
    sdir, planned = prepare(cfg, out, resume, fields)
    scenario = load_scenario(planned.scenario)
    specs = planned.expand()
    executor, close = None, _no_close
    if scheduler:  # connect first: an unreachable cluster must not leave a half-made folder
        executor, close = make_executor(jobs, scheduler)
    try:
        return _run(planned, (cfg, resume, fields), sdir, scenario, specs, executor, jobs,
                    cache_dir, progress, on_warning, t_start)
    finally:
        close()


def _no_close(stop: bool = False) -> None:
    pass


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


def _run(cfg, asked, sdir, scenario, specs, executor, jobs, cache_dir, progress, on_warning,
         t_start):
    heatmaps = _heatmaps(cfg, scenario, cache_dir, on_warning)
    with sdir.lock():
        # again, holding the folder: a sweep that took it since our first look wins
        now = _check(sdir, *asked)
        if now.differences(cfg):
            raise ConfigError(f"--out {str(sdir.path)!r} changed while this sweep prepared "
                              f"({'; '.join(now.differences(cfg))}); run the command again")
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
        n_done = len(specs) - len(todo)
        interrupted, failed, ran, close = False, None, 0, _no_close
        try:
            tasks = _tasks(cfg, scenario, heatmaps, todo)
            if progress:
                progress(n_done, len(specs), "")
            if executor is None and jobs > 1 and len(tasks) > 1:
                if any(t.spec.algorithm == "qlearning" for t in tasks):
                    _compile_learner(cfg.top_k)  # once here, not in every worker at the same time
                executor, close = make_executor(min(jobs, len(tasks)), None)
            for task, rec in _results(tasks, executor):
                with _interrupts_held() as held:  # a finished run is recorded whole
                    sdir.write_record(rec)
                ran += 1
                if progress:
                    s = task.spec
                    progress(n_done + ran, len(specs), f"{s.label} h={s.altitude_m:g}")
                if held.caught:
                    raise KeyboardInterrupt
        except (KeyboardInterrupt, BrokenProcessPool):
            interrupted = True  # Ctrl-C, SIGTERM, or a worker killed: keep what finished
        except _RunFailed as exc:
            failed = exc
        rows, summary, late = _wind_up(sdir, specs, close, stop=interrupted or failed is not None)
    if failed is not None:
        s = failed.spec
        raise type(failed.error)(
            f"run {s.label} at h = {s.altitude_m:g} m failed: {failed.error}; the sweep stopped "
            f"with {n_done + ran} of {len(specs)} runs recorded and their tables written; uavho "
            f"sweep --out {sdir.path} --resume checks the maps again and runs the rest")
    return SweepResult(path=sdir.path, total=len(specs), done_before=n_done, ran=ran,
                       interrupted=interrupted or late, rows=rows, summary=summary,
                       seconds=time.perf_counter() - t_start)


def _tasks(cfg, scenario, heatmaps, todo: list[RunSpec]) -> list[Task]:
    """The tasks of the runs ``todo``, with the optimum of each of their problems (altitude,
    threshold, weights, mission) over the sweep's top-K."""
    optima: dict[tuple, float | None] = {}
    for s in todo:
        if s.problem not in optima:
            start_m, goal_m = _endpoints(cfg, s)
            m = app.make_mission(heatmaps[s.altitude_m], scenario, top_k=cfg.top_k,
                                 threshold_dbm=s.threshold_dbm, weights=s.weights,
                                 start_m=start_m, goal_m=goal_m)
            optima[s.problem] = planners.optimal_objective(m)
    return [Task(spec=s, scenario=scenario, heatmap_path=heatmaps[s.altitude_m].path,
                 heatmap_key=heatmaps[s.altitude_m].key, optimum=optima[s.problem],
                 start_m=_endpoints(cfg, s)[0], goal_m=_endpoints(cfg, s)[1],
                 heatmap_file=cfg.heatmap_file)
            for s in todo]


def _wind_up(sdir: SweepDir, specs, close, stop: bool):
    """Stop the workers (at once when ``stop``) and write the tables of what is recorded, however
    many Ctrl-C or SIGTERM arrive meanwhile. Returns the rows, the summary and whether one
    arrived."""
    caught = False
    while True:
        try:
            with _interrupts_held() as held:
                close(stop or caught)
                rows, summary = write_tables(sdir, specs)
            return rows, summary, caught or bool(held.caught)
        except KeyboardInterrupt:  # it came before the signals were held: once more, held
            caught = True
