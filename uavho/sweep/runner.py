"""Running a sweep: one run (:func:`execute`, a pure function of its :class:`Task`), the executors
(local worker processes, which die with the sweep, or a Dask cluster: :mod:`.cluster`) and
:func:`run_sweep`, which records every finished run at once and rebuilds the tables at the end
(also of an interrupted or failed sweep). A write that fails (a full or read-only disk) stops the
sweep with one line naming the file and saying what is kept."""

from __future__ import annotations

import concurrent.futures as cf
import concurrent.futures.process as cfp
import contextlib
import ctypes
import functools
import hashlib
import importlib
import json
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import app, interrupts, planners, store
from .. import settings as S
from .._version import __version__
from ..config import Scenario, Weights
from ..errors import ClusterError, ConfigError, DataError, UavhoError
from ..inputs import brief
from ..mission import build_mission, grid_centre_m, grid_moves, heatmap_origin, snap_endpoints
from ..mission import top_k as top_k_tables
from ..stack import stack_mission
from . import cluster
from .folder import SweepDir, resume_command
from .spec import CONFIG_COLUMNS, LAYERS_COLUMN, LEARNING_COLUMNS, RunSpec, SweepConfig
from .stats import TABLES, mission_key, write_tables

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
    #: a 3-D run's maps, one per layer in ascending altitude, and the keys they must have
    layer_paths: tuple[str, ...] = ()
    layer_keys: tuple[str, ...] = ()


def _read_map(path: str, key: str, mtime_ns: int, size: int):
    """A serial sweep's runs, and workers forked from the sweep, take the maps the sweep lends
    them (:func:`uavho.store.sharing`); otherwise a worker reads each map once, not once per run
    (:func:`_read_map_file`)."""
    lent = store.lent_heatmap(path, key)
    return lent if lent is not None else _read_map_file(path, key, mtime_ns, size)


@functools.lru_cache(maxsize=8)
def _read_map_file(path: str, key: str, mtime_ns: int, size: int):
    """A map read by a worker, kept by its file's identity (so a file replaced since is read
    again); a file whose key is not ``key`` is refused."""
    return app.open_map(None, heatmap_file=path, expect_key=key)[0]


@functools.lru_cache(maxsize=8)
def _tables_of(path: str, key: str, mtime_ns: int, size: int, top_k: int):
    """A worker builds a map's top-K tables once: every mission over it shares them."""
    return top_k_tables(_read_map(path, key, mtime_ns, size).rsrp, top_k)


@functools.lru_cache(maxsize=8)
def _mission_of(path: str, key: str, mtime_ns: int, size: int, scenario: Scenario, top_k: int,
                threshold_dbm: float, weights, start_m, goal_m):
    """A worker builds each mission once, not once per run: the runs of one altitude,
    threshold, K, weight set and mission (the seeds, the planners) share it. Missions are only
    read after they are built."""
    return app.make_mission(_read_map(path, key, mtime_ns, size), scenario, top_k=top_k,
                            threshold_dbm=threshold_dbm, weights=weights, start_m=start_m,
                            goal_m=goal_m, tables=_tables_of(path, key, mtime_ns, size, top_k))


def _stat(path: str):
    try:
        return os.stat(path)
    except OSError as exc:
        raise DataError(f"heatmap file {path!r} cannot be read ({exc.strerror or exc}); it was "
                        "moved or deleted") from None


def _mission_keys(task: Task) -> tuple:
    """The :func:`_mission_of` arguments of each map of a run (one, or one per layer)."""
    spec = task.spec
    pairs = (zip(task.layer_paths, task.layer_keys) if spec.layers is not None
             else [(task.heatmap_path, task.heatmap_key)])
    out = []
    for path, key in pairs:
        st = _stat(path)
        out.append((path, key, st.st_mtime_ns, st.st_size, task.scenario, spec.top_k,
                    spec.threshold_dbm, spec.weights, task.start_m, task.goal_m))
    return tuple(out)


def _mission(keys: tuple, altitude_m: float, stacked: bool):
    """A run's mission, or its layer stack taking off and landing at ``altitude_m``."""
    if not stacked:
        return _mission_of(*keys[0])
    return stack_mission([_mission_of(*k) for k in keys], altitude_m, altitude_m)


def _problem(task: Task, keys: tuple) -> app.Problem:
    k = keys[0]
    return app.Problem(scenario=task.scenario, heatmap=_read_map(*k[:4]),
                       mission=_mission(keys, task.spec.altitude_m, False), built=False,
                       heatmap_file=task.heatmap_file)


def _stack_problem(task: Task, keys: tuple) -> app.StackProblem:
    """The layer stack of a 3-D run, taking off and landing at its ``altitude_m``."""
    maps = tuple(_read_map(*k[:4]) for k in keys)
    return app.StackProblem(scenario=task.scenario, heatmaps=maps,
                            stack=_mission(keys, task.spec.altitude_m, True),
                            built=(False,) * len(maps))


@functools.lru_cache(maxsize=2)
def _learner_start(keys: tuple, altitude_m: float, stacked: bool, cfg) -> tuple:
    """The learner's tables and initial Q-table on one mission with one agent, built once for
    the seeds a worker trains there (each run copies the Q-table; the tables are only read)."""
    mission = _mission(keys, altitude_m, stacked)
    tables = rl_train.build_tables(mission, cfg.state)
    return tables, rl_train.initial_q(mission, cfg, tables)


def stack_key(keys) -> str:
    """The ``heatmap_key`` of a 3-D run's row: a digest of its layers' map keys, so that a
    resumed sweep sees when any of them changed."""
    return hashlib.sha256(("stack:" + ",".join(keys)).encode()).hexdigest()


def execute(task: Task) -> dict:
    """Run one sweep point and return its record: :func:`uavho.app.run_record` plus the run's
    id, its spec and its table row."""
    spec = task.spec
    stacked = spec.layers is not None
    keys = _mission_keys(task)
    problem = _stack_problem(task, keys) if stacked else _problem(task, keys)
    mission = problem.stack if stacked else problem.mission
    if spec.algorithm == "qlearning":
        cfg = rl_train.preset(spec.preset or "default").replace(
            top_k=spec.top_k, **S.episodes_changes(spec.episodes), **dict(spec.agent))
        rl_train.check_mission(mission, cfg)  # before the shared start is built on it
        tables, q_start = _learner_start(keys, spec.altitude_m, stacked, cfg)
        res = rl_train.train(mission, cfg, seed=spec.seed, optimum=task.optimum, q0=q_start,
                             tables=tables)
        if res.interrupted:  # Ctrl-C / SIGTERM inside training: this run did not finish
            raise KeyboardInterrupt
        run = {"seed": spec.seed, "preset": spec.preset, "agent": cfg.to_dict()}
        config = (app.stack_config(problem, algorithm=spec.algorithm, **run) if stacked
                  else app.problem_config(problem, algorithm=spec.algorithm, **run))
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
        _planners_loaded()  # a run's seconds are its search, not the kernels' first load
        t0 = time.perf_counter()
        assoc = spec.association or "strongest"
        if stacked:  # the exact 3-D optimum (only optimal runs over a stack)
            ev = planners.plan_stack(mission)
        else:
            ev = planners.plan(mission, spec.algorithm, optimum=task.optimum,
                               association=assoc,
                               rsrp=None if assoc == "strongest" else problem.heatmap.rsrp)
        seconds = time.perf_counter() - t0
        config = (app.stack_config(problem, algorithm=spec.algorithm) if stacked
                  else app.problem_config(problem, algorithm=spec.algorithm))
        if spec.association is not None:
            config["association"] = spec.association
        record = app.run_record(config, ev, optimum=task.optimum, extra=ev.extra)
        episodes = total_steps = 0
        learning = {"status": record["status"], **dict.fromkeys(LEARNING_COLUMNS)}
    (sx, sy), (gx, gy) = config["start_m"], config["goal_m"]
    row = {**{k: getattr(spec, k) for k in CONFIG_COLUMNS}, LAYERS_COLUMN: spec.layers_text,
           "start_x": sx, "start_y": sy, "goal_x": gx, "goal_y": gy, **ev.metrics.to_dict(),
           "episodes": episodes, "total_steps": total_steps, **learning,
           "train_seconds": seconds,
           "heatmap_key": stack_key(task.layer_keys) if stacked
           else problem.mission.heatmap_key, "uavho_version": __version__,
           "preset": spec.preset, "run_id": spec.run_id}
    return {**record, "run_id": spec.run_id, "spec": asdict(spec), "row": row}


def _compile_learner(top_k: int) -> None:
    """Compile (or load from Numba's cache) the Q-learning kernels in this process, on a 3 x 3
    mission: one worker's warm-up (:meth:`LocalPool.warm_up`), so that the others find them in
    the cache."""
    rl_train.train(_tiny_mission(top_k),
                   rl_train.DEFAULT.replace(episodes=2, top_k=top_k, max_steps=20))


def _tiny_mission(top_k: int):
    """A 3 x 3 mission of ``top_k`` cells: what the warm-ups run the kernels on."""
    return build_mission(np.full((3, 3, top_k), -60.0, np.float32), step_m=1.0, altitude_m=40.0,
                         top_k_cells=top_k, start_m=(0.5, 0.5), goal_m=(2.5, 2.5))


@functools.cache
def _planners_loaded() -> None:
    """:func:`_warm_planners`, once per process."""
    _warm_planners()


def _warm_planners(algorithms=("shortest", "rsrp", "optimal")) -> None:
    """Load (or compile, into Numba's cache) the planners' kernels on a 3 x 3 mission."""
    mission = _tiny_mission(1)
    for algorithm in algorithms:
        planners.plan(mission, algorithm)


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
    #: with ``run_sweep(keep_workers=True)``, the sweep's local worker processes, still running
    #: (None without them): the caller closes them (``workers.close()``)
    workers: LocalPool | None = None
    #: interrupted because a local worker process died (killed from outside: by a user, the
    #: out-of-memory killer), not by a signal to the sweep
    worker_lost: bool = False
    #: the maps the sweep used (read, or built), by altitude — a 3-D sweep's layers' too: its
    #: report takes them instead of reading them again (``write_report(..., maps=res.heatmaps)``)
    heatmaps: dict = field(default_factory=dict, repr=False)


class LocalPool:
    """Local worker processes as a sweep uses them: ``executor``, :meth:`close`; nothing to watch.

    With ``fork`` they are forked from the sweep process when they start (:meth:`warm_up`; until
    then ``executor`` is None), if it can be then (:func:`_fork_safe`): they begin with what it
    has loaded — the library, Numba and its target, the maps it lends them
    (:func:`uavho.store.sharing`) — instead of importing and reading them again (about a
    second of two cores at the start of every sweep), and load the kernels from Numba's cache
    in a few hundredths of a second. Otherwise (a process holding threads, which a fork would
    copy broken; another platform) they are spawned; ``forked`` says which."""

    remote = False

    def __init__(self, jobs: int, fork: bool = False):
        _quiet_pool_race()
        self.jobs = jobs
        self.fork = fork
        self.forked = False
        self.executor = None
        self._dead_since = None
        self._warming: list = []
        if not fork:
            self._start()

    @property
    def started(self) -> bool:
        return self.executor is not None

    def _start(self) -> None:
        import multiprocessing
        self.forked = self.fork and _fork_safe()
        ctx = multiprocessing.get_context("fork" if self.forked else "spawn")
        self.executor = cf.ProcessPoolExecutor(
            max_workers=self.jobs, mp_context=ctx, initializer=_worker_init,
            initargs=(os.getpid(), self.forked))

    def watch(self) -> None:
        """Raise BrokenProcessPool when a worker has died and the pool has not noticed within
        :data:`LOST_WORKER_S`: killed (SIGKILL, the out-of-memory killer) half-way through
        sending a result, it leaves the pool's reader waiting for the rest forever."""
        procs = getattr(self.executor, "_processes", None) or {}
        dead = [p for p in list(procs.values())
                if p.exitcode is not None]
        if not dead:
            self._dead_since = None
        elif self._dead_since is None:
            self._dead_since = time.monotonic()
        elif time.monotonic() - self._dead_since > LOST_WORKER_S:
            raise BrokenProcessPool(f"worker process {dead[0].pid} died")

    def warm_up(self, top_k: int | None) -> None:
        """Start the workers now, while the sweep prepares: one loads (with an empty Numba cache:
        compiles) the exact planner's kernels, another the learner's at ``top_k`` (if given),
        and the first of them done the other planners' (the three compiles of a fresh install
        take about 5, 5 and 2 s: so they end together); the others only import the library
        (forked, they have it). The compiles run side by side with the sweep building its maps;
        :meth:`ready` waits for them."""
        # the workers are started here (on submit), with Ctrl-C ignored from their first line:
        # a terminal's Ctrl-C reaches the whole process group, and a worker still importing
        # the library would print a traceback (their initializer comes only after the imports)
        # forked, they are born with this process's handlers of SIGTERM and SIGHUP, which
        # would raise in them (a traceback) until their initializer resets them: blocked over
        # the fork, those signals wait in them until then, and here until the workers are born
        ctrl_c = signal.getsignal(signal.SIGINT) if _main_thread() else None
        if ctrl_c is not None:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        held = _TERMINATING if self.executor is None and self.fork else set()
        if held:
            signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            if self.executor is None:
                self._start()
            with _main_left_alone():
                jobs = [self.executor.submit(_warm_planners, ("optimal",))]
                if top_k is not None:
                    jobs.append(self.executor.submit(_compile_learner, top_k))
                jobs.append(self.executor.submit(_warm_planners, ("shortest", "rsrp")))
                jobs += [self.executor.submit(int) for _ in range(self.jobs - len(jobs))]
        finally:
            if ctrl_c is not None:
                signal.signal(signal.SIGINT, ctrl_c)
            if held:  # (last: a signal that waited is acted on now)
                signal.pthread_sigmask(signal.SIG_UNBLOCK, held)
        self._warming = jobs

    def ready(self, planners_only: bool = False) -> None:
        """Wait for the warm-up: the exact planner's (``planners_only``: the sweep's optima),
        else all of it. Every worker then finds the kernels in the cache: none compiles what
        another is compiling."""
        for job in self._warming[:1] if planners_only else self._warming:
            job.result()

    def close(self, stop: bool = False) -> None:
        """End the workers at once. With ``stop`` (Ctrl-C, SIGTERM, a failed run) the runs in
        flight are dropped; without, nothing is in flight (the sweep has every result it asked
        for), and waiting for the workers to exit on their own — Python unloading Numba and
        LLVM, 0.3–0.7 s — would only delay the sweep's tables. Workers write no file of a run
        (the sweep process writes the records), so ending them loses nothing."""
        ex = self.executor
        if ex is None:  # never started
            return
        # (no public way before 3.14; shutdown drops these attributes, so they are kept first)
        procs = ex._processes if ex._processes is not None else {}
        thread = getattr(ex, "_executor_manager_thread", None)
        results = getattr(ex, "_result_queue", None)
        for proc in list(procs.values()):
            with contextlib.suppress(OSError):
                proc.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        if thread is not None and thread.ident is not None:  # (a signal can stop its start)
            thread.join(LOST_WORKER_S)
            if thread.is_alive():  # its reader waits for the rest of a killed worker's result:
                for proc in list(procs.values()):  # with every writer of the pipe closed, it
                    with contextlib.suppress(OSError):  # reads the end and gives up
                        proc.kill()
                    proc.join(LOST_WORKER_S)
                with contextlib.suppress(AttributeError, OSError):
                    results._writer.close()
                thread.join(LOST_WORKER_S)


#: Seconds a dead local worker may go unnoticed by the pool before the sweep stops (the pool
#: itself notices within milliseconds, unless the worker died half-way through a result).
LOST_WORKER_S = 3.0


def _quiet_pool_race() -> None:
    """Silence one known race of Python 3.11's process pool (fixed in 3.12): when its workers die
    (a SIGTERM to the whole process group) while the sweep cancels the futures it no longer
    needs, the pool's thread sets an exception on a cancelled future and dies with an
    InvalidStateError traceback. What it would have settled is given up by the caller anyway
    (:func:`uavho.report.document._settle`); everything else keeps Python's hook."""
    if getattr(threading.excepthook, "uavho_pool_race", False):
        return
    previous = threading.excepthook

    def hook(args):
        if (args.exc_type is cf.InvalidStateError
                and type(args.thread).__name__ == "_ExecutorManagerThread"):
            return
        previous(args)

    hook.uavho_pool_race = True
    threading.excepthook = hook


def make_executor(jobs: int, scheduler: str | None, *,
                  connect_timeout: float = cluster.CONNECT_TIMEOUT_S,
                  worker_timeout: float = cluster.WORKER_TIMEOUT_S, on_warning=None):
    """The pool a sweep runs on: ``jobs`` local worker processes (:class:`LocalPool`), or the Dask
    cluster of ``scheduler`` (:class:`uavho.sweep.cluster.DaskPool`, checked within
    ``connect_timeout`` s, stopped after ``worker_timeout`` s without a worker)."""
    if scheduler:
        return cluster.DaskPool(scheduler, connect_timeout=connect_timeout,
                                worker_timeout=worker_timeout, on_warning=on_warning)
    return LocalPool(jobs)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _fork_safe() -> bool:
    """Whether this process may fork its workers now: on Linux (where ``fork`` is what it says;
    macOS spawns by default for good reasons), with no other thread running (a fork copies the
    locks another thread holds, locked for ever: Rich's progress display, a caller's threads)
    and no thread pool started that a fork would copy broken — Numba's (started by a parallel
    kernel: a map built here; ``numba.np.ufunc.parallel`` sets ``_is_initialized`` when it
    starts its threads), or a ray tracer's."""
    import multiprocessing
    if not (sys.platform.startswith("linux")
            and "fork" in multiprocessing.get_all_start_methods()):
        return False
    if threading.active_count() > 1:
        return False
    if any(m in sys.modules for m in ("tensorflow", "drjit", "mitsuba", "torch")):
        return False
    par = sys.modules.get("numba.np.ufunc.parallel")
    return par is None or getattr(par, "_is_initialized", True) is False


@contextlib.contextmanager
def _main_left_alone():
    """Meanwhile, spawned workers start without running the caller's script again: the spawn
    start method imports the main script in each worker, where its code outside ``if __name__
    == "__main__":`` runs once more (a script calling ``run_sweep`` unguarded started a sweep
    in every worker, which died, and the sweep said its workers were killed). The workers need
    only uavho's functions; a script run as a module (``python -m``) is imported by name, as
    multiprocessing does."""
    main = sys.modules.get("__main__")
    path = None
    if main is not None and getattr(main, "__spec__", None) is None:
        path = vars(main).pop("__file__", None)
    try:
        yield
    finally:
        if path is not None:
            main.__file__ = path


#: the signals a sweep stops on, besides Ctrl-C: blocked while its workers are forked
_TERMINATING = {signal.SIGTERM, *interrupts.HANGUP}


def _worker_init(parent: int, forked: bool = False) -> None:
    """Workers leave Ctrl-C to the sweep process, which stops them and keeps what finished, and
    die with it: a sweep killed with SIGKILL leaves no worker behind (on Linux the kernel sends
    SIGKILL when the parent dies, ``prctl(PR_SET_PDEATHSIG)``; elsewhere a thread watches it).
    A closed terminal's SIGHUP, which reaches them too, is the sweep's to act on as well. A
    forked worker also drops the sweep's handling of SIGTERM (a worker told to stop ends; the
    signal was blocked from the fork until here) and takes standard streams of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in interrupts.HANGUP:
        signal.signal(sig, signal.SIG_IGN)
    if forked:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _TERMINATING)
        sys.stdout, sys.stderr = _own_stream(sys.stdout), _own_stream(sys.stderr)
    _whole_results()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            if ctypes.CDLL(None).prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
                if os.getppid() != parent:  # it died before the prctl
                    os._exit(1)
                return
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _own_stream(stream):
    """A new text stream on ``stream``'s file descriptor, with its encoding and error handler
    (``stream`` itself when it has none: closed, or not a file)."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return stream
    return open(fd, "w", buffering=1, encoding=stream.encoding, errors=stream.errors,
                closefd=False)  # (line-buffered)


def _whole_results() -> None:
    """A worker sends each result whole: a SIGTERM (the sweep stopping its workers on Ctrl-C)
    that comes while a result is written to the pool's pipe ends the worker only after the
    write. Killed half-way through it, a worker would leave a partial message that the
    executor's reader thread waits on forever, and the stopped sweep would hang at its shutdown
    (tests/test_sweep.py reproduces it with a large result). A running run is still stopped at
    once: only the write is shielded, by a Python handler that notes the signal (blocking it
    would not do: the process's native threads would take it)."""
    send = getattr(cfp, "_sendback_result", None)
    if send is None:
        return

    def sendback(*args, **kwargs):
        stopped = []
        old = signal.signal(signal.SIGTERM, lambda *_: stopped.append(True))
        try:
            return send(*args, **kwargs)
        finally:
            signal.signal(signal.SIGTERM, old)
            if stopped:
                os._exit(1)  # the stop that waited for the write
    cfp._sendback_result = sendback


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


class _RunFailed(Exception):
    """A run raised a :class:`UavhoError` (e.g. its map was replaced by another one), or failed on
    every try on a Dask cluster."""

    def __init__(self, spec: RunSpec, error: UavhoError):
        super().__init__(str(error))
        self.spec, self.error = spec, error


class _Stopped(Exception):
    """The sweep cannot go on (the cluster is lost, a record cannot be written): ``error`` says
    why; ``tables`` whether the tables are still written."""

    def __init__(self, error: UavhoError, tables: bool = True):
        super().__init__(str(error))
        self.error, self.tables = error, tables


def _outcome(fut, task: Task, remote: bool) -> dict:
    """The record of a finished future, or :class:`_RunFailed` / :class:`_Stopped`."""
    try:
        return fut.result()
    except UavhoError as exc:
        raise _RunFailed(task.spec, exc) from None
    except cf.CancelledError:  # only the cluster cancels: its scheduler is gone
        if remote:
            raise _Stopped(cluster.SchedulerLost("lost the Dask scheduler (it cancelled the "
                                                 "runs in flight)")) from None
        raise
    except Exception as exc:
        if not remote:  # a bug in a local worker: its traceback
            raise
        raise _RunFailed(task.spec, ClusterError(
            f"it failed on each of its {cluster.RETRIES + 1} tries on the Dask cluster "
            f"({type(exc).__name__}: {brief(exc, 120)})")) from None


def _results(tasks: list[Task], pool, after=(), maps=()):
    """Yield (task, record) as runs finish: in this process when ``pool`` is None, else through
    the pool's concurrent.futures executor (worker processes or Dask), watching a Dask cluster
    while waiting. A run that raises a UavhoError raises :class:`_RunFailed`; a cluster that
    cannot go on, :class:`_Stopped`. ``after``: functions handed to the pool behind the runs
    (not waited for); ``maps``: the sweep's maps, which runs in this process share."""
    if pool is None:
        with store.sharing(maps):
            for t in tasks:
                try:
                    rec = execute(t)
                except UavhoError as exc:
                    raise _RunFailed(t.spec, exc) from None
                yield t, rec
        return
    # the learner's runs first: they take 10-100 times longer than a planner's, so the workers
    # end together instead of one finishing a long run alone (records are written as they come)
    order = sorted(tasks, key=lambda t: t.spec.algorithm != "qlearning")
    futures = {pool.executor.submit(execute, t): t for t in order}
    for fn in after:  # queued behind the runs: run by each worker that has no run left
        pool.executor.submit(fn)
    pending = set(futures)
    timeout = None if getattr(pool, "watch", None) is None else cluster.WATCH_INTERVAL_S
    while pending:
        done, pending = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        for fut in done:
            yield futures[fut], _outcome(fut, futures[fut], pool.remote)
        if pending and pool.watch is not None:
            try:
                pool.watch()
            except ClusterError as exc:
                raise _Stopped(exc) from None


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
              on_warning: Callable[[str], None] | None = None,
              on_note: Callable[[str], None] | None = None,
              connect_timeout: float = cluster.CONNECT_TIMEOUT_S,
              worker_timeout: float = cluster.WORKER_TIMEOUT_S,
              keep_workers: bool = False) -> SweepResult:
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

    On a Dask cluster (``scheduler``, :mod:`.cluster`): the scheduler must answer within
    ``connect_timeout`` s; the sweep stops (ClusterError) when it has had no worker for
    ``worker_timeout`` s or stops answering, after writing the tables of what is recorded.
    ``on_note`` is told the cluster's dashboard address. A record, ``sweep.json`` or the tables
    that cannot be written (a full or read-only disk) stop the sweep with a DataError naming the
    file and saying which runs are recorded.

    ``keep_workers``: a sweep that ran to its end on local workers leaves them running in
    ``SweepResult.workers``, with matplotlib loaded, for the caller to draw the report on
    (``write_report(..., executor=res.workers.executor)``) and then close; any other ending
    closes them as usual.
    """
    t_start = time.perf_counter()
    sdir, planned = prepare(cfg, out, resume, fields)
    scenario = planned.load_scenario()
    specs = planned.expand()
    pool = None
    if scheduler:  # connect first: an unreachable cluster must not leave a half-made folder
        pool = make_executor(jobs, scheduler, connect_timeout=connect_timeout,
                             worker_timeout=worker_timeout, on_warning=on_warning)
        if on_note is not None:
            on_note(f"Dask scheduler {pool.address}: dashboard at {pool.dashboard}"
                    if pool.dashboard else
                    f"Dask scheduler {pool.address} runs no dashboard (it needs bokeh>=3.1 where "
                    "the scheduler runs: pip install 'uavho[dask]')")
    try:
        return _run(planned, (cfg, resume, fields), sdir, scenario, specs, pool, jobs,
                    cache_dir, progress, on_warning, t_start, keep_workers)
    finally:
        if pool is not None:
            pool.close()


class _Keeper:
    """How a sweep's end closes its local pool: at once, or — asked to keep it, and not told to
    stop — not yet, leaving it in ``pool`` for the caller."""

    def __init__(self, local, keep: bool):
        self.local, self.keep, self.pool = local, keep, None

    def close(self, stop: bool = False) -> None:
        if self.local is None:
            return
        if self.keep and not stop:
            self.pool = self.local
            return
        self.pool = None
        self.local.close(stop)


def _load_figures() -> None:
    """Import matplotlib's Agg figures in a worker that may draw the report's figures next (run
    after the sweep's runs, while the other workers finish theirs)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401


def _heatmaps(cfg: SweepConfig, scenario, cache_dir, on_warning, learning: bool = True,
              tables: dict | None = None, ends: dict | None = None) -> dict:
    """The sweep's maps by altitude (built through the cache if needed), checked against the
    sweep's start, goal and K — before anything is written to the sweep folder. ``tables``
    receives each map's top-K tables by altitude (the check builds them; :func:`_tasks` uses
    them); ``ends``, in a sweep of one mission, its warehouse and drop-off centres by altitude
    (what every record's row must hold)."""
    if cfg.heatmap_file is not None:
        if not os.path.lexists(cfg.heatmap_file):  # moved since: say how to name its new place
            raise DataError(f"the sweep ran over the heatmap file {cfg.heatmap_file!r}, which "
                            "is no longer there: give its new place with --heatmap FILE (the "
                            "same map: its key is checked)")
        hm, _ = app.open_map(scenario, cfg.altitudes_m[0], heatmap_file=cfg.heatmap_file,
                             expect_key=cfg.heatmap_key)
        heatmaps = {hm.altitude_m: hm}
    else:
        heatmaps = {float(h): app.open_map(scenario, h, los_mode=cfg.los_mode,
                                           cache_dir=cache_dir, on_warning=on_warning)[0]
                    for h in sorted({*cfg.altitudes_m, *cfg.layers_m})}
    moves = set()  # the missions' least moves, of every map (the learners' float32 bound)
    with interrupts.deferred():  # the top-K kernel's first call
        # K, and --start / --goal (or the first mission's) inside the map on distinct points
        start_m, goal_m = ((cfg.missions[0][:2], cfg.missions[0][2:]) if cfg.missions
                           else (cfg.start_m, cfg.goal_m))
        for h, hm in heatmaps.items():
            flown: dict[tuple, int] = {}  # (first: a bad row is named as the file's)
            for i, m in enumerate(cfg.missions, start=1):  # the i-th row of a missions file
                pair = snap_endpoints(
                    m[:2], m[2:], hm.step_m, hm.rsrp.shape[0], heatmap_origin(hm),
                    names=(f"the warehouse of mission {i}", f"the drop-off of mission {i}"))
                if pair in flown:  # one mission flown twice would count twice in every mean
                    (wx, wy), (dx, dy) = (grid_centre_m(e, hm.step_m, heatmap_origin(hm))
                                          for e in pair)
                    raise ConfigError(
                        f"missions {flown[pair]} and {i} fly between the same grid points "
                        f"(warehouse ({wx:g}, {wy:g}) m, drop-off ({dx:g}, {dy:g}) m on the "
                        f"{hm.step_m:g} m grid); keep one of them")
                flown[pair] = i
                moves.add(grid_moves(*pair))
            mission = app.make_mission(hm, scenario, top_k=cfg.top_k, start_m=start_m,
                                       goal_m=goal_m)
            if tables is not None:
                tables[h] = (mission.top_ids, mission.top_rsrp)
            if ends is not None and not cfg.missions:
                ends[h] = tuple(c for p in (mission.start, mission.goal)
                                for c in grid_centre_m(p, hm.step_m, heatmap_origin(hm)))
            if not cfg.missions:
                moves.add(grid_moves(mission.start, mission.goal))
    if learning and "qlearning" in cfg.algorithms:
        for w in cfg.weights:
            for n in sorted(moves):
                rl_train.check_learnable(Weights(*w), n)
        for p in cfg.presets:  # (a 3-D run takes off and lands at its altitude: no more moves)
            rl_train.check_max_steps(rl_train.preset(p).replace(**dict(cfg.agent)).max_steps,
                                     max(moves), farthest=len(cfg.missions) > 1)
    return heatmaps


def _learner_k(cfg: SweepConfig, specs) -> int | None:
    """The K of the learner's kernels a sweep's workers load first (None: no Q-learning run)."""
    return cfg.top_k if any(s.algorithm == "qlearning" for s in specs) else None


def _maps_cached(cfg: SweepConfig, scenario, cache_dir) -> bool:
    """Whether the sweep reads all its maps (from the cache, or the given file) and builds none:
    its workers can then be forked once the maps are read (:class:`LocalPool`)."""
    if cfg.heatmap_file is not None:
        return True
    try:
        return all(store.cache_path(scenario, h, cfg.los_mode, cache_dir).is_file()
                   for h in {*cfg.altitudes_m, *cfg.layers_m})
    except (UavhoError, OSError):  # (said by the map's own check next)
        return False


def _endpoints(cfg: SweepConfig, spec: RunSpec):
    """The warehouse and drop-off of a run (m): its mission's, or the sweep's."""
    if spec.mission is not None:
        return tuple(spec.mission[:2]), tuple(spec.mission[2:])
    return cfg.start_m, cfg.goal_m


def _run(cfg, asked, sdir, scenario, specs, pool, jobs, cache_dir, progress, on_warning,
         t_start, keep_workers=False):
    local = None
    if pool is None and jobs > 1 and len(specs) > 1:
        local = LocalPool(min(jobs, len(specs)),
                          fork=_maps_cached(cfg, scenario, cache_dir) and _fork_safe())
        if not local.fork:  # spawned, they start while we build the maps
            local.warm_up(_learner_k(cfg, specs))
    try:
        return _run_in(cfg, asked, sdir, scenario, specs, pool, local, cache_dir, progress,
                       on_warning, t_start, keep_workers)
    except BaseException:
        if local is not None:  # refused before a run started; closed twice is harmless
            local.close(stop=True)
        raise


def _run_in(cfg, asked, sdir, scenario, specs, pool, local, cache_dir, progress, on_warning,
            t_start, keep_workers=False):
    # a new sweep's learners must be able to hold its energy weights; a recorded sweep made by
    # an older uavho is finished as it is (its runs still to do check it one by one)
    tables: dict[float, tuple] = {}  # each map's top-K tables: built once, by the check
    ends: dict[float, tuple] = {}
    heatmaps = _heatmaps(cfg, scenario, cache_dir, on_warning,
                         learning=not sdir.config_file.exists(), tables=tables, ends=ends)
    if local is not None and not local.started:  # forked now, with the maps' checks done,
        with store.sharing(heatmaps.values()):  # and the maps read: a worker reads none again
            local.warm_up(_learner_k(cfg, specs))  # (unless its file changes meanwhile)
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
            if row.get(LAYERS_COLUMN):
                now_key = stack_key([heatmaps[h].key for h in cfg.layers_m])
                if row["heatmap_key"] != now_key:
                    raise ConfigError(
                        f"the radio maps of the layers {row[LAYERS_COLUMN]} m are not the ones "
                        "the recorded 3-D runs used: the scenario changed since (or this uavho "
                        "models its maps otherwise); use another --out")
            elif hm is not None and row["heatmap_key"] != hm.key:
                raise ConfigError(
                    f"the radio map at h = {row['altitude_m']:g} m is not the one the recorded "
                    f"runs used (key {hm.key[:16]}, recorded {row['heatmap_key'][:16]}): the "
                    "scenario changed since (or this uavho models its maps otherwise, or the "
                    "record was altered); use another --out")
        _check_world(sdir, records, scenario, ends)  # (after the maps: their change says more)
        try:
            sdir.write_config(cfg, uav=asdict(scenario.uav))
        except OSError as exc:
            raise DataError(f"cannot write {sdir.config_file} ({_why(exc)}); no run was started "
                            f"and {len(records)} of {len(specs)} runs are recorded; with space "
                            "again (or a writable folder) run the same command") from None
        done = {r["run_id"] for r in records}
        todo = [s for s in specs if s.run_id not in done]
        n_done = len(specs) - len(todo)
        interrupted, failed, stopped, ran, lost = False, None, None, 0, False
        if local is not None and len(todo) < 2:  # nothing to share between workers
            local.close(stop=True)
            local = None
        try:
            if local is not None:
                pool = local
                local.ready(planners_only=True)  # the optima below load them, not compile
            tasks = _tasks(cfg, scenario, heatmaps, todo, tables)
            if local is not None:
                local.ready()  # and the learner's, before any run may need it
            if progress:
                progress(n_done, len(specs), "")
            after = (_load_figures,) * local.jobs if keep_workers and local is not None else ()
            for task, rec in _results(tasks, pool, after, heatmaps.values()):
                with interrupts.held() as held:  # a finished run is recorded whole
                    try:
                        sdir.write_record(rec)
                    except OSError as exc:  # a full disk: the tables would not fit either
                        raise _Stopped(DataError(
                            f"cannot write record {sdir.record_path(rec['run_id'])} "
                            f"({_why(exc)})"), tables=False) from None
                    ran += 1  # counted with the signals held: a record on disk is a run done
                if progress:
                    s = task.spec
                    progress(n_done + ran, len(specs), f"{s.label} h={s.altitude_m:g}")
                held.replay()
        except KeyboardInterrupt:
            interrupted = True  # Ctrl-C, SIGTERM: keep what finished
        except BrokenProcessPool:  # a worker killed (from outside, or out of memory): the same
            interrupted = lost = True
        except _RunFailed as exc:
            failed = exc
        except _Stopped as exc:
            stopped = exc
        kept = _Keeper(local, keep_workers)
        tables = stopped is None or stopped.tables
        rows, summary, late, unwritten = _wind_up(
            sdir, specs, kept.close, stop=interrupted or failed is not None or stopped is not None,
            tables=tables)
    if failed is not None or stopped is not None or unwritten is not None or interrupted or late:
        kept.close(stop=True)  # the caller gets workers only with a finished sweep
    n = n_done + ran
    if failed is not None:
        s = failed.spec
        raise type(failed.error)(_stopped(
            f"run {s.label} at h = {s.altitude_m:g} m failed: {failed.error}", sdir, n,
            len(specs), unwritten, f"{resume_command(sdir.path)} checks "
                                   "the maps again and runs the rest"))
    if stopped is not None and not sdir.records.is_dir():  # the folder removed meanwhile
        raise DataError(f"the sweep folder {sdir.path} (or its records/) was removed while the "
                        f"sweep ran ({stopped.error}); no record of it is left to resume: run "
                        "the sweep again")
    if stopped is not None:
        where = getattr(pool, "address", "ADDRESS")
        if isinstance(stopped.error, cluster.SchedulerLost):
            then = (f"start the scheduler again (or give another --scheduler, or none to run "
                    f"here), then {resume_command(sdir.path)} runs the rest")
        elif isinstance(stopped.error, cluster.WorkerUnfit):
            then = f"then {resume_command(sdir.path)} runs the rest"
        elif isinstance(stopped.error, ClusterError):
            then = (f"start Dask workers (dask worker {where}), or give another --scheduler or "
                    f"none, then {resume_command(sdir.path)} runs the rest")
        else:
            then = (f"with space again (or a writable folder), {resume_command(sdir.path)} "
                    "finishes the sweep")
        raise type(stopped.error)(_stopped(str(stopped.error), sdir, n, len(specs),
                                           False if not tables else unwritten, then))
    if unwritten is not None:
        head = "interrupted" if interrupted or late else "the tables cannot be written"
        raise DataError(_stopped(head, sdir, n, len(specs), unwritten,
                                 f"with space again (or a writable folder), "
                                 f"{resume_command(sdir.path)} writes them"
                                 + (" and runs the rest" if n < len(specs) else "")))
    return SweepResult(path=sdir.path, total=len(specs), done_before=n_done, ran=ran,
                       interrupted=interrupted or late, rows=rows, summary=summary,
                       seconds=time.perf_counter() - t_start, workers=kept.pool,
                       worker_lost=lost, heatmaps=heatmaps)


def _check_world(sdir: SweepDir, records: list[dict], scenario, ends: dict) -> None:
    """Refuse to add runs to recorded ones of another mission or UAV: the scenario file's
    warehouse, drop-off and ``[uav]`` are not part of a map's key nor of a run's id, so an edit
    since the recorded runs would otherwise pool two experiments in one table."""
    if not records:  # nothing recorded to pool with
        return
    uav = json.loads(json.dumps(asdict(scenario.uav)))
    then = sdir.read_uav()
    # (a setting one of them lacks — of another uavho — is not a change)
    changed = sorted(k for k in set(uav) & set(then or {}) if then[k] != uav[k])
    for rec in records if then is None else ():  # a folder recorded before sweep.json held it
        conf = rec.get("config") or {}
        changed = [k for k in ("speed_mps", "energy_budget_kj")
                   if k in conf and conf[k] != uav[k]]
        if changed:
            break
    if changed:
        raise ConfigError(f"the scenario's UAV changed since the recorded runs "
                          f"({', '.join(changed)}): new runs would pool with them in one table; "
                          "use another --out (or undo the change in the scenario file)")
    for rec in records:
        row = rec["row"]
        want = ends.get(float(row["altitude_m"]))
        have = mission_key(row)
        if want is not None and None not in have and have != want:  # (older rows lack them)
            raise ConfigError(
                f"the recorded runs flew from ({have[0]:g}, {have[1]:g}) m to ({have[2]:g}, "
                f"{have[3]:g}) m, and the scenario's warehouse and drop-off are now ({want[0]:g}, "
                f"{want[1]:g}) m and ({want[2]:g}, {want[3]:g}) m: new runs would pool with them "
                "in one table; use another --out (or undo the change in the scenario file)")


def _why(exc: OSError) -> str:
    """An OSError as a message shows it: its reason, and the file when it is not the one named
    already (a temporary file is shown as the file it was to become)."""
    why = exc.strerror or brief(exc, 120)
    if exc.filename:
        name = Path(str(exc.filename)).name
        m = re.fullmatch(r"\.(.+)\.[^.]+\.[a-z0-9_]+\.tmp", name)
        why = f"{m.group(1) if m else brief(name, 60)}: {why}"
    return why


def _stopped(reason: str, sdir: SweepDir, done: int, total: int, unwritten, then: str) -> str:
    """The one line a sweep that stopped ends with: why, which runs are recorded, whether their
    tables are written (``unwritten``: None if they are, False if they were not tried, else
    (the tables not written, why)), and what finishes the sweep."""
    kept = (f"all {total} runs recorded" if done == total else
            f"{done} of {total} runs recorded")
    if unwritten is None:
        tables = "and their tables written"
    elif unwritten is False:
        tables = "(the tables were not rewritten: --resume writes them)"
    else:
        names, why = unwritten
        tables = (f"but their tables ({', '.join(names)}) not written ({why})"
                  if list(names) == list(TABLES) else
                  f"and their tables written except {', '.join(names)} ({why})")
    return f"{reason}; the sweep stopped with {kept} in {sdir.records} {tables}; {then}"


def _tasks(cfg, scenario, heatmaps, todo: list[RunSpec], tables=None) -> list[Task]:
    """The tasks of the runs ``todo``, with the optimum of each of their problems (altitude,
    threshold, weights, mission; for a 3-D run, over its layer stack) over the sweep's top-K."""
    optima: dict[tuple, float | None] = {}
    tables = {} if tables is None else tables  # each map's top-K tables, shared by its missions

    def mission(h, s, start_m, goal_m):
        if h not in tables:
            tables[h] = top_k_tables(heatmaps[h].rsrp, cfg.top_k)
        return app.make_mission(heatmaps[h], scenario, top_k=cfg.top_k,
                                threshold_dbm=s.threshold_dbm, weights=s.weights,
                                start_m=start_m, goal_m=goal_m, tables=tables[h])

    for s in todo:
        if s.problem not in optima:
            start_m, goal_m = _endpoints(cfg, s)
            # Ctrl-C and SIGTERM act between problems (thousands of missions take minutes)
            with interrupts.deferred():  # loading the planners, and their searches
                if s.layers is None:
                    optima[s.problem] = planners.optimal_objective(
                        mission(s.altitude_m, s, start_m, goal_m))
                else:
                    ms = [mission(h, s, start_m, goal_m) for h in s.layers]
                    ev = planners.plan_stack(stack_mission(ms, s.altitude_m, s.altitude_m))
                    optima[s.problem] = (None if ev.extra["budget"] == "infeasible"
                                         else ev.metrics.objective)
    return [Task(spec=s, scenario=scenario, heatmap_path=heatmaps[s.altitude_m].path,
                 heatmap_key=heatmaps[s.altitude_m].key, optimum=optima[s.problem],
                 start_m=_endpoints(cfg, s)[0], goal_m=_endpoints(cfg, s)[1],
                 heatmap_file=cfg.heatmap_file,
                 layer_paths=() if s.layers is None else tuple(heatmaps[h].path
                                                              for h in s.layers),
                 layer_keys=() if s.layers is None else tuple(heatmaps[h].key
                                                             for h in s.layers))
            for s in todo]


def _wind_up(sdir: SweepDir, specs, close, stop: bool, tables: bool = True):
    """Stop the workers (at once when ``stop``) and write the tables of what is recorded (unless
    not ``tables``), however many Ctrl-C or SIGTERM arrive meanwhile. Returns the rows, the
    summary, whether a signal arrived and why the tables could not be written (None if they
    were)."""
    caught = False
    while True:
        try:
            with interrupts.held() as held:
                close(stop or caught)
                rows, summary, unwritten = [], [], False
                if tables:
                    try:
                        rows, summary = write_tables(sdir, specs)
                        unwritten = None
                    except OSError as exc:
                        names = getattr(exc, "uavho_unwritten", None) or list(TABLES)
                        unwritten = (names, _why(exc))  # (those before were written anew)
            with contextlib.suppress(KeyboardInterrupt):
                held.replay()  # tell the handlers (the sweep stops either way)
            return rows, summary, caught or bool(held.caught), unwritten
        except KeyboardInterrupt:  # it came before the signals were held: once more, held
            caught = True
