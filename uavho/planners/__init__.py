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
from ..stack import StackMission, evaluate_stack, single_layer
from . import _kernels

__all__ = ["ALGORITHMS", "plan", "optimal_objective", "shortest_path", "rsrp_path",
           "optimal_path", "optimal_stack_path", "plan_stack", "fixed_altitude_optima"]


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


def _layer_mask(layers: tuple[int, ...], n_layers: int) -> np.ndarray:
    mask = np.zeros(n_layers, dtype=np.bool_)
    mask[list(layers)] = True
    return mask


def _expect(mission, kind: type, fn: str) -> None:
    """A planning entry point given the other kind of problem: one ConfigError saying which."""
    if isinstance(mission, kind):
        return
    if isinstance(mission, StackMission):
        raise ConfigError(f"{fn} takes a Mission (one altitude); this is a StackMission (a layer "
                          "stack): use plan_stack, optimal_stack_path or fixed_altitude_optima")
    if isinstance(mission, Mission):
        raise ConfigError(f"{fn} takes a StackMission (a layer stack); this is a Mission (one "
                          "altitude): use plan, optimal_path or optimal_objective, or "
                          "uavho.stack.single_layer(mission)")
    raise ConfigError(f"{fn} takes a {kind.__name__}, not {type(mission).__name__}")


def _search_inputs(stack: StackMission) -> dict:
    """The kernel's energy arrays of a stack (docs/planners.md#stack), every resource in grid steps
    of horizontal flight energy, every cost in |W_mo| (the energy over a diagonal move's)."""
    m0 = stack.base
    step_j = m0.energy.j_per_m * m0.step_m  # the energy of one straight step: resource unit
    to_j = np.array([stack.takeoff_j(layer) for layer in range(stack.n_layers)])
    low_start = min(to_j[list(stack.start_layers)])
    low_goal = min(to_j[list(stack.goal_layers)])
    arrays = {"start_ok": _layer_mask(stack.start_layers, stack.n_layers),
              "start_res": (to_j - low_start) / step_j,
              "goal_ok": _layer_mask(stack.goal_layers, stack.n_layers),
              "goal_res": (to_j - low_goal) / step_j,
              "up_cost": stack.climb_j / stack.diagonal_move_j,
              "down_cost": stack.descent_j / stack.diagonal_move_j,
              "up_res": stack.climb_j / step_j, "down_res": stack.descent_j / step_j}
    zero = np.zeros(stack.n_layers)
    arrays["h_cost"] = _to_landing(arrays["up_cost"], arrays["down_cost"], stack.goal_layers,
                                   zero)
    arrays["h_res"] = _to_landing(arrays["up_res"], arrays["down_res"], stack.goal_layers,
                                  arrays["goal_res"])
    return arrays


def _to_landing(up: np.ndarray, down: np.ndarray, goal_layers, landing: np.ndarray) -> np.ndarray:
    """The least cost from each layer to a landing: min over the landing layers g of the climbs or
    descents from l to g (the only way between two layers is through those between) plus
    ``landing[g]``. A shortest-path distance, so a consistent heuristic of the search."""
    n_layers = len(landing)
    out = np.full(n_layers, np.inf)
    for layer in range(n_layers):
        for g in goal_layers:
            legs = up[layer:g] if g > layer else down[g:layer]
            out[layer] = min(out[layer], float(np.sum(legs)) + landing[g])
    return out


def _search(stack: StackMission, arrays: dict, max_len_steps: float, pareto: bool):
    if stack.top_ids.size >= 2**31:  # the kernel's labels hold a state as an int32
        raise ConfigError(f"the exact search handles fewer than 2**31 states (layers x J x J x "
                          f"K); this stack has {stack.top_ids.size}: use fewer layers or a "
                          "smaller top-K")
    m0 = stack.base
    w = m0.weights
    (si, sj), (gi, gj) = m0.start, m0.goal
    return _kernels.optimal_search(
        stack.top_ids, stack.covered(), si, sj, gi, gj, arrays["start_ok"], arrays["start_res"],
        arrays["goal_ok"], arrays["goal_res"], np.ascontiguousarray(arrays["up_cost"]),
        np.ascontiguousarray(arrays["down_cost"]), np.ascontiguousarray(arrays["up_res"]),
        np.ascontiguousarray(arrays["down_res"]), arrays["h_cost"], arrays["h_res"],
        float(w.w_en), float(w.w_sig), float(w.w_ho),
        MOVE_DI, MOVE_DJ, float(max_len_steps), bool(pareto))


def _least_vertical_res(stack: StackMission, arrays: dict) -> float:
    """The least resource any path spends on take-off, landing and layer changes [grid steps]:
    min over allowed (start s, goal g) of start_res[s] + goal_res[g] + the monotone climb or
    descent from s to g."""
    best = math.inf
    for s in stack.start_layers:
        for g in stack.goal_layers:
            lo, hi = min(s, g), max(s, g)
            legs = arrays["up_res"][lo:hi] if g > s else arrays["down_res"][lo:hi]
            best = min(best, arrays["start_res"][s] + arrays["goal_res"][g] + float(np.sum(legs)))
    return best


def _feasible(stack: StackMission, counts: np.ndarray) -> bool:
    """Constraint P1.a for a path found by the kernel, from its integer counts: horizontal flight
    and layer changes within the budget left after its take-off and landing."""
    m0, nl = stack.base, stack.n_layers
    horizontal_m = (counts[0] + math.sqrt(2.0) * counts[1]) * m0.step_m
    up, down = counts[6:6 + nl - 1], counts[6 + nl - 1:6 + 2 * (nl - 1)]
    vertical_j = float(np.dot(up, stack.climb_j) + np.dot(down, stack.descent_j)) if nl > 1 \
        else 0.0
    return bool(m0.energy.j_per_m * horizontal_m + vertical_j
                <= m0.energy.budget_j - (stack.takeoff_j(int(counts[5]))
                                         + stack.takeoff_j(_last_layer(stack, counts))))


def _last_layer(stack: StackMission, counts: np.ndarray) -> int:
    nl = stack.n_layers
    up, down = counts[6:6 + nl - 1], counts[6 + nl - 1:6 + 2 * (nl - 1)]
    return int(counts[5] + up.sum() - down.sum())


def optimal_stack_path(stack: StackMission) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The exact minimum of J over all 3-D paths (moves, climbs, descents) and top-K associations
    of a layer stack, within the energy budget (docs/planners.md#stack).

    First the unconstrained problem is solved by A* on the product graph (l, i, j, k) (see
    :func:`uavho.planners._kernels.optimal_search`). If that path breaks the budget (constraint
    P1.a: horizontal flight and layer changes within what take-off and landing leave), the
    constrained problem is solved exactly by bi-objective label setting. If even the least
    energy any path needs (the octile distance, the least layer change from a take-off to a
    landing layer and their take-off and landing) breaks it, no feasible path exists: the
    unconstrained optimum is returned and flagged. One layer is :func:`optimal_path`.

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points.
    layers : ndarray(int64, (T,)), the layer of every waypoint.
    ranks : ndarray(int64, (T,)), serving ranks among the top-K of that layer.
    extra : dict with ``budget`` ('not binding' | 'binding' | 'infeasible'), ``max_path_m``,
        ``unconstrained_objective`` (J of the unconstrained optimum, by :func:`evaluate`),
        ``labels`` (search labels created, summed over the searches run).
    """
    _expect(stack, StackMission, "optimal_stack_path")
    arrays = _search_inputs(stack)
    max_path_m = stack.max_path_m
    max_len_steps = max_path_m / stack.base.step_m
    path, layers, ranks, counts, n_lab = _search(stack, arrays, math.inf, False)
    extra = {"budget": "not binding", "max_path_m": float(max_path_m), "labels": int(n_lab)}
    if _feasible(stack, counts):
        return path, layers, ranks, extra
    extra["unconstrained_objective"] = _evaluate(stack, path, layers, ranks).metrics.objective
    least = _octile_steps(stack.base.start, stack.base.goal) + _least_vertical_res(stack, arrays)
    if least > max_len_steps * (1 + 1e-9):
        extra["budget"] = "infeasible"
        return path, layers, ranks, extra
    # the check above guarantees that some path fits the budget
    cpath, clayers, cranks, _, n_lab2 = _search(stack, arrays, max_len_steps, True)
    extra["labels"] += int(n_lab2)
    extra["budget"] = "binding"
    return cpath, clayers, cranks, extra


def _evaluate(stack: StackMission, path, layers, ranks, optimum=None) -> Evaluation:
    if stack.n_layers == 1:
        return evaluate(stack.base, path, ranks, optimum)
    return evaluate_stack(stack, path, layers, ranks, optimum)


def optimal_path(mission: Mission) -> tuple[np.ndarray, np.ndarray, dict]:
    """The exact minimum of J over all paths and top-K associations, within the energy budget:
    :func:`optimal_stack_path` on the one-layer stack of ``mission``.

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points.
    ranks : ndarray(int64, (T,)), serving ranks among the top-K.
    extra : as :func:`optimal_stack_path`'s.
    """
    _expect(mission, Mission, "optimal_path")
    path, _, ranks, extra = optimal_stack_path(single_layer(mission))
    return path, ranks, extra


def optimal_objective(mission: Mission) -> float | None:
    """J_opt, the exact minimum of J subject to the energy budget; None if no path is feasible.

    The value is :func:`evaluate`'s objective of the optimal path, so an optimal trajectory has a
    gap of exactly 0.
    """
    _expect(mission, Mission, "optimal_objective")
    path, ranks, extra = optimal_path(mission)
    if extra["budget"] == "infeasible":
        return None
    return evaluate(mission, path, ranks).metrics.objective


def plan_stack(stack: StackMission) -> Evaluation:
    """The exact optimum of a layer stack, measured (docs/planners.md#stack): an Evaluation with
    ``layers`` and ``altitudes_m`` per waypoint, its gap 0 (None when no path fits the budget),
    and in ``extra`` the budget handling of :func:`optimal_stack_path` and ``layer_changes``."""
    _expect(stack, StackMission, "plan_stack")
    path, layers, ranks, extra = optimal_stack_path(stack)
    ev = evaluate_stack(stack, path, layers, ranks)
    if extra["budget"] != "infeasible":
        ev = evaluate_stack(stack, path, layers, ranks, optimum=ev.metrics.objective)
    ev.extra.update(extra)
    ev.extra["layer_changes"] = int(np.count_nonzero(np.diff(layers)))
    return ev


def fixed_altitude_optima(stack: StackMission) -> list[Evaluation]:
    """The exact optimum of every layer flown alone (take-off to it, no layer change, landing from
    it): ``plan(stack.missions[l], 'optimal')`` for l = 0..L-1."""
    _expect(stack, StackMission, "fixed_altitude_optima")
    return [plan(m, "optimal") for m in stack.missions]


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
    _expect(mission, Mission, "plan")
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
