"""The baseline planners and the exact optimum of problem P1 (docs/planners.md).

- ``shortest`` ("Sh. Path"): the shortest 8-connected path q_w -> q_d closest to the straight
  segment; the strongest cell (rank 0) at every point.
- ``rsrp`` ("RSRP", the paper's benchmark: "the lowest cellular disconnectivity time while
  ignoring handoff events"): exact graph search minimising the outage waypoints (the time below
  T_th) first, the disconnected distance second and the path length third; rank 0 everywhere;
  handoffs ignored.
- ``rsrp-distance`` ("RSRP (D)", uavho's first reading of it): the disconnected distance first and
  the path length second; it may thread isolated outage waypoints that cost no disconnected
  distance.
- ``optimal``: the exact minimum of the objective J (docs/qlearning.md#mdp, in the reward's units)
  over every path and every top-K association, with the energy budget of P1.a.

Every planner reports through :func:`uavho.mission.evaluate` (docs/metrics.md#definitions).

Tie-breaking (deterministic)
----------------------------
- ``shortest``: the waypoint t of the minor axis is the straight segment's coordinate rounded to the
  nearest integer, halves away from the start's side (``floor(x + 1/2)`` on |offset|).
- ``rsrp``, ``rsrp-distance``: among paths equal in their first keys, the shortest; among those,
  the first one the search creates, with moves tried in the order E, W, N, S, NE, NW, SE, SW.
- ``optimal``: among paths of equal J, the shortest; then the first created, with moves in the
  order above and, for each move, the serving ranks k' = 0, 1, ..., K - 1.
Costs and lengths are recomputed from integer move and event counts, so two paths with the same
counts tie exactly; paths whose J agree only up to floating-point rounding are ordered by it.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..handover import A3, a3_cells, check_association
from ..mission import MOVE_DI, MOVE_DJ, Evaluation, Mission, evaluate
from ..settings import PLANNERS as ALGORITHMS
from ..settings import WEIGHT_FREE, check_choice
from . import _kernels

__all__ = ["ALGORITHMS", "plan", "optimal_objective", "shortest_path", "rsrp_path",
           "optimal_path"]


def check_algorithm(name: str) -> str:
    """Validate a planner name (one of :data:`ALGORITHMS`)."""
    return check_choice("algorithm", name, ALGORITHMS)


# --------------------------------------------------------------------------- shortest


def _round_half_away(num: np.ndarray, den: int) -> np.ndarray:
    """round(num / den) with halves away from zero, exactly, on integers (den > 0)."""
    mag = (2 * np.abs(num) + den) // (2 * den)
    return np.sign(num) * mag


def shortest_path(start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """The shortest 8-connected path from ``start`` to ``goal`` closest to the straight segment.

    Every shortest path has n = max(|Δi|, |Δj|) moves, each advancing the major axis by exactly
    one, so waypoint t sits at major coordinate t; rounding the segment's minor coordinate there (a
    digital straight line, Bresenham 1965) minimises every waypoint's distance to the line at
    once, and consecutive rounded values differ by at most one, so the result is a valid path.
    Its length is the octile distance (n - m + √2 m steps, m = min(|Δi|, |Δj|)).

    Returns
    -------
    ndarray(int64, (n + 1, 2)), grid points (i, j).
    """
    (i0, j0), (i1, j1) = start, goal
    di, dj = int(i1) - int(i0), int(j1) - int(j0)
    n = max(abs(di), abs(dj))
    t = np.arange(n + 1, dtype=np.int64)
    if n == 0:
        return np.array([[i0, j0]], dtype=np.int64)
    path = np.empty((n + 1, 2), dtype=np.int64)
    path[:, 0] = i0 + _round_half_away(t * di, n)
    path[:, 1] = j0 + _round_half_away(t * dj, n)
    return path


# --------------------------------------------------------------------------- rsrp


def rsrp_path(mission: Mission, outage_first: bool = True) -> np.ndarray:
    """The path minimising (outage waypoints, disconnected distance, length) lexicographically —
    without ``outage_first`` (disconnected distance, length) — with rank 0 everywhere.

    An outage waypoint is a waypoint after the start where the strongest cell is below T_th; a
    step is disconnected when it is below T_th at both of its endpoints
    (docs/metrics.md#definitions). Exact: Dijkstra on the J x J grid with lexicographic keys.

    Returns
    -------
    ndarray(int64, (T, 2)), grid points (i, j) from q_w to q_d.
    """
    below = np.ascontiguousarray(~mission.covered()[:, :, 0])
    (si, sj), (gi, gj) = mission.start, mission.goal
    path, _ = _kernels.rsrp_search(below, si, sj, gi, gj, MOVE_DI, MOVE_DJ, bool(outage_first))
    return path


# --------------------------------------------------------------------------- optimal


def _octile_steps(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Octile distance between grid points, in grid steps (the shortest 8-connected length)."""
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    return max(dx, dy) - min(dx, dy) + math.sqrt(2.0) * min(dx, dy)


def _search(mission: Mission, max_len_steps: float, pareto: bool):
    w = mission.weights
    (si, sj), (gi, gj) = mission.start, mission.goal
    ids = np.ascontiguousarray(mission.top_ids, dtype=np.int32)
    covered = np.ascontiguousarray(mission.covered())
    return _kernels.optimal_search(ids, covered, si, sj, gi, gj, float(w.w_en), float(w.w_sig),
                                   float(w.w_ho), MOVE_DI, MOVE_DJ, float(max_len_steps),
                                   bool(pareto))


def optimal_path(mission: Mission) -> tuple[np.ndarray, np.ndarray, dict]:
    """The exact minimum of J over all paths and top-K associations, within the energy budget.

    First the unconstrained problem is solved by A* on the product graph (i, j, k) (see
    :func:`uavho.planners._kernels.optimal_search`). If that path is longer than the budget allows
    (``mission.energy.max_path_m``, constraint P1.a), the length-constrained problem is solved
    exactly by bi-objective label setting. If even the shortest possible path (the octile distance)
    breaks the budget, no feasible path exists: the unconstrained optimum is returned and flagged.

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points.
    ranks : ndarray(int64, (T,)), serving ranks among the top-K.
    extra : dict with ``budget`` ('not binding' | 'binding' | 'infeasible'), ``max_path_m``,
        ``unconstrained_objective`` (J of the unconstrained optimum, by :func:`evaluate`),
        ``labels`` (search labels created, summed over the searches run).
    """
    max_len_steps = mission.energy.max_path_m / mission.step_m
    path, ranks, counts, n_lab = _search(mission, math.inf, False)  # the grid has no obstacles
    extra = {"budget": "not binding", "max_path_m": float(mission.energy.max_path_m),
             "labels": int(n_lab)}
    length_steps = counts[0] + math.sqrt(2.0) * counts[1]
    if mission.energy.feasible(length_steps * mission.step_m):
        return path, ranks, extra
    extra["unconstrained_objective"] = evaluate(mission, path, ranks).metrics.objective
    if _octile_steps(mission.start, mission.goal) > max_len_steps * (1 + 1e-9):
        extra["budget"] = "infeasible"
        return path, ranks, extra
    # the octile check above guarantees that some path fits the budget
    cpath, cranks, _, n_lab2 = _search(mission, max_len_steps, True)
    extra["labels"] += int(n_lab2)
    extra["budget"] = "binding"
    return cpath, cranks, extra


def optimal_objective(mission: Mission) -> float | None:
    """J_opt, the exact minimum of J subject to the energy budget; None if no path is feasible.

    The value is :func:`evaluate`'s objective of the optimal path, so an optimal trajectory has a
    gap of exactly 0.
    """
    path, ranks, extra = optimal_path(mission)
    if extra["budget"] == "infeasible":
        return None
    return evaluate(mission, path, ranks).metrics.objective


# --------------------------------------------------------------------------- public entry point


def plan(mission: Mission, algorithm: str, optimum: float | None = None,
         association: str = "strongest", rsrp: np.ndarray | None = None,
         a3: A3 | None = None) -> Evaluation:
    """Plan a trajectory and association with ``algorithm`` and measure it
    (docs/metrics.md#definitions).

    Parameters
    ----------
    mission : the planning problem.
    algorithm : 'shortest', 'rsrp', 'rsrp-distance' or 'optimal'.
    optimum : J_opt of the same mission (from :func:`optimal_objective`), for the optimality gap.
        Ignored for 'optimal', whose gap is 0 (or None when no path fits the budget).
    association : how a baseline's serving cells follow its trajectory: 'strongest' (the
        paper's) or 'a3' (the LTE A3 event, :mod:`uavho.handover`; needs ``rsrp``, the map's
        (J, J, M) tensor, since every cell is a candidate). 'optimal' chooses its own.
    a3 : the A3 event's settings (default :class:`uavho.handover.A3`).

    Returns
    -------
    Evaluation, with planner facts in ``extra`` (``budget`` etc. for 'optimal', ``association``).
    """
    check_algorithm(algorithm)
    check_association(association)
    if association != "strongest":
        if algorithm not in WEIGHT_FREE:
            raise ConfigError(f"association = {association} applies to the baselines "
                              f"({', '.join(WEIGHT_FREE)}); {algorithm} chooses its own cells")
        if rsrp is None or np.shape(rsrp)[:2] != mission.top_ids.shape[:2]:
            raise ConfigError(f"association = {association} needs every cell's RSRP on the "
                              "mission's grid (the heatmap's rsrp tensor)")
    extra: dict = {}
    if algorithm == "shortest":
        path = shortest_path(mission.start, mission.goal)
        ranks = np.zeros(len(path), dtype=np.int64)
    elif algorithm in ("rsrp", "rsrp-distance"):
        path = rsrp_path(mission, outage_first=algorithm == "rsrp")
        ranks = np.zeros(len(path), dtype=np.int64)
    else:
        path, ranks, extra = optimal_path(mission)
        optimum = None
        if extra["budget"] != "infeasible":
            optimum = evaluate(mission, path, ranks).metrics.objective
    if association == "a3":
        n_axes = np.abs(np.diff(path, axis=0)).sum(axis=1)
        step_s = np.where(n_axes == 2, math.sqrt(2.0), 1.0) * mission.step_m \
            / mission.energy.uav.speed_mps
        cells = a3_cells(rsrp, path, step_s, a3 if a3 is not None else A3())
        ev = evaluate(mission, path, None, optimum=optimum, cells=cells,
                      rsrp_dbm=np.asarray(rsrp)[path[:, 0], path[:, 1], cells])
    else:
        ev = evaluate(mission, path, ranks, optimum=optimum)
    ev.extra.update(extra)
    if algorithm in WEIGHT_FREE:
        ev.extra["association"] = association
    return ev
