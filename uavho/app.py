"""The application layer: "scenario or heatmap file + altitude -> radio map -> mission", and
"result -> run record", each written once.

Every entry point — the CLI commands, the sweep, the report, the Gymnasium environment and
Python users — opens its map with :func:`open_map`, makes its mission with :func:`make_mission`
(or both at once with :func:`prepare`) and records a run with :func:`run_record`, so that they
check the same things with the same messages and write records of one schema
(``docs/formats.md``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import store
from ._version import __version__
from .config import (
    DEFAULT_THRESHOLD_DBM,
    PAPER_WEIGHTS,
    Scenario,
    Weights,
    check_altitude,
    check_layers,
    check_los_mode,
    check_threshold,
    load_scenario,
)
from .errors import ConfigError, UavhoError
from .heatmap import Heatmap
from .mission import (
    Evaluation,
    Mission,
    grid_centre_m,
    heatmap_origin,
    mission_from_heatmap,
    snap_endpoints,
)
from .settings import (
    DEFAULT_ALTITUDE_M,
    DEFAULT_LOS_MODE,
    DEFAULT_SCENARIO,
    DEFAULT_TOP_K,
    TOP_K,
)
from .stack import StackMission, layer_of, stack_mission

#: The weights of the paper's first proposal, the default of every command.
DEFAULT_WEIGHTS = PAPER_WEIGHTS["Prop. 1"]
#: The format of a run record (plan, train, rollout and every sweep run).
RUN_FORMAT = "uavho.run"
RUN_FORMAT_VERSION = 2

Warn = Callable[[str], None]
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Problem:
    """A scenario, the radio map it is planned on, and the mission over that map."""

    scenario: Scenario
    heatmap: Heatmap
    mission: Mission
    built: bool  # the map was built now (not read from the cache or a file)
    heatmap_file: str | None  # the file the user gave, if any (absolute path)


def scenario_of(scenario: str | os.PathLike | Scenario, scene=()) -> Scenario:
    """A :class:`Scenario` from a preset name, a TOML path, ``sionna:<scene>`` (with the scene
    settings ``scene``, (name, value) pairs: :func:`uavho.config.load_scenario`), or a Scenario
    (returned as is)."""
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario, scene)


def check_map_altitude(altitude_m: float | None, hm: Heatmap, what: str) -> None:
    """An altitude given with a map of one's own must be the map's (None: nothing given)."""
    if altitude_m is not None and abs(check_altitude(altitude_m) - hm.altitude_m) > 1e-9:
        raise ConfigError(f"altitude_m = {altitude_m:g} differs from the altitude of {what} "
                          f"({hm.altitude_m:g} m); leave it out")


def open_map(scenario: Scenario, altitude_m: float | None = None, *,
             los_mode: str = DEFAULT_LOS_MODE, heatmap_file: str | os.PathLike | None = None,
             expect_key: str | None = None, cache_dir: str | os.PathLike | None = None,
             progress: Progress | None = None, on_warning: Warn | None = None,
             raster=None, force: bool = False, parallel: bool = True) -> tuple[Heatmap, bool]:
    """The radio map: the given ``heatmap_file`` (built or imported; its altitude is the map's),
    else the scenario's map at ``altitude_m`` from the cache, built there if missing (or
    rebuilt, with ``force``); ``parallel = False`` builds with the serial kernels (the same
    numbers, no thread pool: a process that will fork must not start GNU OpenMP's).

    Returns ``(heatmap, built)``; ``built`` is True when the map was computed now.
    """
    if heatmap_file is not None:
        hm = store.read_heatmap(heatmap_file, expect_key=expect_key)
        check_map_altitude(altitude_m, hm, f"heatmap file {str(heatmap_file)!r}")
        file_mode = hm.attrs.get("los_mode")
        if los_mode != DEFAULT_LOS_MODE and file_mode is not None and los_mode != file_mode:
            raise ConfigError(f"los_mode = {los_mode!r} differs from the LoS mode of heatmap file "
                              f"{str(heatmap_file)!r} ({file_mode!r}); leave it out")
        return hm, False
    if altitude_m is None:
        raise ConfigError("altitude_m is required (the UAV altitude in m), unless a heatmap file "
                          "gives the map")
    check_los_mode(los_mode)
    return store.load_or_build(scenario, check_altitude(altitude_m), los_mode, cache_dir=cache_dir,
                               force=force, progress=progress, on_warning=on_warning, raster=raster,
                               parallel=parallel)


def check_top_k(top_k: int, n_cells: int) -> int:
    """``top_k`` if it is allowed for a map of ``n_cells`` cells (1 <= K <= M)."""
    k = TOP_K.check("top_k", top_k)
    if k > n_cells:
        cells = f"only {n_cells} cell" + ("s" if n_cells > 1 else "")
        default = f"; {DEFAULT_TOP_K} is the default K" if k == DEFAULT_TOP_K else ""
        raise ConfigError(f"top_k = {k} is not allowed: the radio map has {cells} "
                          f"(give {'1' if n_cells == 1 else f'1 to {n_cells}'}{default})")
    return k


def weights_of(weights) -> Weights:
    """:class:`Weights` from Weights, a (w_en, w_sig, w_ho) sequence or 'w_en,w_sig,w_ho'."""
    if isinstance(weights, Weights):
        return weights
    if isinstance(weights, str):
        return Weights.parse(weights)
    try:
        w_en, w_sig, w_ho = weights
    except (TypeError, ValueError):
        raise ConfigError(f"weights = {weights!r} is not allowed: give three numbers w_en, "
                          "w_sig, w_ho summing to 1") from None
    return Weights(w_en, w_sig, w_ho)


def _check_ends(sc: Scenario, start_m, goal_m) -> None:
    """The start and goal inside the scenario's grid and distinct; named as the user gave them
    (the scenario file's warehouse and drop-off, or --start / --goal)."""
    snap_endpoints(sc.warehouse_m if start_m is None else start_m,
                   sc.dropoff_m if goal_m is None else goal_m, sc.step_m, sc.grid_size,
                   names=("scenario.warehouse_m" if start_m is None else "start_m",
                          "scenario.dropoff_m" if goal_m is None else "goal_m"))


def make_mission(heatmap: Heatmap, scenario: Scenario, *, top_k: int = DEFAULT_TOP_K,
                 threshold_dbm: float = DEFAULT_THRESHOLD_DBM, weights=DEFAULT_WEIGHTS,
                 start_m=None, goal_m=None, tables=None) -> Mission:
    """The mission over ``heatmap`` with the UAV of ``scenario``; ``start_m`` / ``goal_m`` (x, y in
    metres, in the map's frame) default to the scenario's warehouse and drop-off; ``tables``:
    the map's top-K tables (:func:`uavho.mission.top_k`) when already computed."""
    return mission_from_heatmap(heatmap, scenario, top_k_cells=check_top_k(top_k, heatmap.n_cells),
                                threshold_dbm=threshold_dbm, weights=weights_of(weights),
                                start_m=start_m, goal_m=goal_m, tables=tables)


def prepare(scenario: str | os.PathLike | Scenario = DEFAULT_SCENARIO,
            altitude_m: float | None = None, *, los_mode: str = DEFAULT_LOS_MODE,
            heatmap_file: str | os.PathLike | None = None, cache_dir=None,
            top_k: int = DEFAULT_TOP_K, threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
            weights=DEFAULT_WEIGHTS, start_m=None, goal_m=None,
            progress: Progress | None = None, on_warning: Warn | None = None,
            parallel: bool = True) -> Problem:
    """Scenario (or heatmap file) + altitude -> radio map -> mission, in one call. Without a file
    the altitude defaults to :data:`uavho.settings.DEFAULT_ALTITUDE_M`; with one it is the file's.

    Everything cheap is checked before a map is built: the settings, and when no file is given,
    K against the scenario's cells and the start and goal against its grid."""
    sc = scenario_of(scenario)
    w = weights_of(weights)
    check_threshold(threshold_dbm)
    check_los_mode(los_mode)
    if heatmap_file is None:
        altitude_m = DEFAULT_ALTITUDE_M if altitude_m is None else altitude_m
        check_top_k(top_k, sc.n_cells)
        _check_ends(sc, start_m, goal_m)
    hm, built = open_map(sc, altitude_m, los_mode=los_mode, heatmap_file=heatmap_file,
                         cache_dir=cache_dir, progress=progress, on_warning=on_warning,
                         parallel=parallel)
    mission = make_mission(hm, sc, top_k=top_k, threshold_dbm=threshold_dbm, weights=w,
                           start_m=start_m, goal_m=goal_m)
    _say_other_scenario(hm, sc, heatmap_file, start_m, goal_m, on_warning)
    return Problem(scenario=sc, heatmap=hm, mission=mission, built=built,
                   heatmap_file=None if heatmap_file is None else str(Path(heatmap_file).resolve()))


def _say_other_scenario(hm: Heatmap, sc: Scenario, heatmap_file, start_m, goal_m,
                        on_warning: Warn | None) -> None:
    """A map file built for another scenario than the one whose warehouse or drop-off the
    mission takes: say so (the endpoints of one city flown over another's map). Not for a map
    this scenario would build itself (the same key: another name of the same city)."""
    built_for = hm.attrs.get("scenario")
    if (heatmap_file is None or on_warning is None or "source_format" in hm.attrs
            or not isinstance(built_for, str) or built_for == sc.name
            or (start_m is not None and goal_m is not None)):
        return
    try:
        own = store.heatmap_identity(sc, hm.altitude_m,
                                     str(hm.attrs.get("los_mode", DEFAULT_LOS_MODE)))[1]
    except (UavhoError, ValueError, TypeError):
        own = None
    if own == hm.key:
        return
    which = " and ".join(n for n, v in (("warehouse", start_m), ("drop-off", goal_m))
                         if v is None)
    on_warning(f"the map of {str(heatmap_file)!r} was built for scenario {built_for!r}; the "
               f"{which} {'are' if ' and ' in which else 'is'} taken from scenario {sc.name!r}: "
               "give the map's own scenario with --scenario, or --start and --goal")


@dataclass(frozen=True)
class StackProblem:
    """A scenario, its radio maps at the layer altitudes, and the 3-D mission over them
    (docs/planners.md#stack)."""

    scenario: Scenario
    heatmaps: tuple[Heatmap, ...]  # in ascending altitude, one per layer
    stack: StackMission
    built: tuple[bool, ...]  # each map was built now

    @property
    def mission(self) -> Mission:
        """The mission of layer 0 (grid, endpoints, weights, UAV of every layer)."""
        return self.stack.base


def prepare_stack(scenario: str | os.PathLike | Scenario = DEFAULT_SCENARIO, layers_m=(), *,
                  start_h=None, goal_h=None, los_mode: str = DEFAULT_LOS_MODE, cache_dir=None,
                  top_k: int = DEFAULT_TOP_K, threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
                  weights=DEFAULT_WEIGHTS, start_m=None, goal_m=None,
                  progress: Callable[[int, int, float], None] | None = None,
                  on_warning: Warn | None = None, parallel: bool = True) -> StackProblem:
    """Scenario + layer altitudes -> one radio map per altitude (cache, built if missing) -> the
    3-D mission (:func:`uavho.stack.stack_mission`). ``start_h`` / ``goal_h``: the take-off and
    landing altitude (one of the layers), ``'any'``, or None (the lowest layer). Every setting
    is checked before a map is built; ``progress(done, total, altitude_m)`` reports each build."""
    sc = scenario_of(scenario)
    w = weights_of(weights)
    alts = check_layers(layers_m)
    layer_of(start_h, alts, "start_h")
    layer_of(goal_h, alts, "goal_h")
    check_threshold(threshold_dbm)
    check_los_mode(los_mode)
    check_top_k(top_k, sc.n_cells)
    _check_ends(sc, start_m, goal_m)
    heatmaps, built, missions = [], [], []
    for h in alts:
        report = None if progress is None else (lambda d, n, h=h: progress(d, n, h))
        hm, b = open_map(sc, h, los_mode=los_mode, cache_dir=cache_dir, progress=report,
                         on_warning=on_warning, parallel=parallel)
        heatmaps.append(hm)
        built.append(b)
        missions.append(make_mission(hm, sc, top_k=top_k, threshold_dbm=threshold_dbm,
                                     weights=w, start_m=start_m, goal_m=goal_m))
    return StackProblem(scenario=sc, heatmaps=tuple(heatmaps),
                        stack=stack_mission(missions, start_h, goal_h), built=tuple(built))


# --------------------------------------------------------------------------- run records


def _absolute(path) -> str | None:
    """A scenario file's path made absolute, so that a record or Q-table names it from any
    folder (a path as typed is relative to where the command ran)."""
    return str(Path(path).resolve()) if path else None


def problem_config(problem: Problem, *, algorithm: str, seed: int | None = None,
                   preset: str | None = None, agent: dict | None = None) -> dict:
    """The settings of a run: everything needed to reproduce it (record key ``config``)."""
    sc, hm, mission = problem.scenario, problem.heatmap, problem.mission
    return {"algorithm": algorithm, "scenario": sc.name,
            "scenario_file": _absolute(sc.source), "heatmap_file": problem.heatmap_file,
            "los_mode": str(hm.attrs.get("los_mode", DEFAULT_LOS_MODE)),
            **mission.config(),
            "start_m": grid_centre_m(mission.start, hm.step_m, heatmap_origin(hm)),
            "goal_m": grid_centre_m(mission.goal, hm.step_m, heatmap_origin(hm)),
            "seed": seed, "preset": preset, "agent": agent,
            "speed_mps": sc.uav.speed_mps, "energy_budget_kj": sc.uav.energy_budget_kj,
            "uavho_version": __version__}


def stack_config(problem: StackProblem, *, algorithm: str = "optimal", **run) -> dict:
    """:func:`problem_config` of a 3-D run: the keys of every run, with ``altitude_m`` and
    ``heatmap_key`` null (there is one per layer), and ``layers_m``, ``start_h``, ``goal_h``
    (an altitude or 'any'), ``climb_speed_mps`` and ``heatmap_keys`` (docs/formats.md#run-json).
    ``run``: ``seed``, ``preset``, ``agent`` of a Q-learning run, as :func:`problem_config`'s."""
    one = Problem(scenario=problem.scenario, heatmap=problem.heatmaps[0],
                  mission=problem.stack.base, built=False, heatmap_file=None)
    return {**problem_config(one, algorithm=algorithm, **run), "altitude_m": None,
            "heatmap_key": None, **problem.stack.config()}


def run_record(config: dict, evaluation: Evaluation, *, optimum: float | None,
               training=None, status: str | None = None, extra: dict | None = None) -> dict:
    """The run record of one result, the same schema for plan, train, rollout and sweep runs.

    Parameters
    ----------
    config : :func:`problem_config` of the run.
    evaluation : the trajectory, its cells and metrics.
    optimum : J_opt of the mission (None when it has no feasible path).
    training : the :class:`uavho.rl.TrainResult` of a training run (adds ``training`` and
        ``learning_curve``).
    status : how the trajectory ended ("reached", "loop", "step-limit"; planners: "reached" or
        "unreached").
    extra : algorithm-specific JSON-able details (e.g. the planner's energy-budget handling).
    """
    m = evaluation.metrics
    rec = {"format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION,
           "algorithm": config["algorithm"], "config": config,
           "status": status or ("reached" if m.reached else "unreached"),
           "metrics": {**m.to_dict(), "optimal_objective": optimum},
           "trajectory": evaluation.trajectory.tolist(), "ranks": evaluation.ranks.tolist(),
           "cells": evaluation.cells.tolist(),
           "rsrp_dbm": [float(r) for r in evaluation.rsrp_dbm],
           "training": None, "learning_curve": None, "extra": dict(extra or {})}
    if evaluation.layers is not None:  # a 3-D trajectory: the layer and altitude of each waypoint
        rec["layers"] = evaluation.layers.tolist()
        rec["altitudes_m"] = evaluation.altitudes_m.tolist()
    if training is not None:
        r = training
        rec["training"] = {
            "episodes": r.episodes_done, "interrupted": r.interrupted,
            "total_steps": r.total_steps, "train_seconds": r.train_seconds,
            "steps_per_second": r.steps_per_second, "epsilon_final": r.epsilon_final,
            "settled": r.settled, "converged_episode": r.converged_episode,
            "first_final_episode": r.first_final_episode,
            "steps_to_first_final": r.steps_to_first_final,
            "planning_updates": r.planning_updates,
            "stable_episode": r.curve.stable_episode(),
            "best_episode": None if r.best is None else {
                **r.best.to_dict(), "episode": r.best_episode}}
        rec["learning_curve"] = r.curve.to_dict()
    return rec
