"""The mission on the grid: top-K tables, the 8 moves, and the metrics of
docs/metrics.md#definitions.

Every algorithm (shortest, rsrp, optimal, qlearning) works on one :class:`Mission` and reports its
result through :func:`evaluate`, so that all of them are measured by the same function.

Conventions (docs/radio.md#grid, docs/qlearning.md#mdp):
- arrays are indexed ``[i, j]`` = ``[x, y]``; grid point (i, j) is at ((i + ½)Δ, (j + ½)Δ);
- the moves are, in this order, E, W, N, S, NE, NW, SE, SW (move index m = 0..7);
- a move that would leave the grid keeps the UAV in place (it still pays its cost);
- a serving cell is given by its *rank* k among the point's top-K cells (k = 0 strongest);
- the action index of the Q-learning core is ``a = m * K + k'``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ._topk import top_k_kernel
from .config import DEFAULT_THRESHOLD_DBM, PAPER_WEIGHTS, UavConfig, Weights, check_threshold
from .energy import EnergyModel
from .errors import ConfigError
from .handover import ping_pongs as count_ping_pongs
from .settings import MIN_STAY_S

MOVE_NAMES = ("E", "W", "N", "S", "NE", "NW", "SE", "SW")
#: x (i) and y (j) displacement of each move, in grid steps.
MOVE_DI = np.array([1, -1, 0, 0, 1, -1, 1, -1], dtype=np.int64)
MOVE_DJ = np.array([0, 0, 1, -1, 1, 1, -1, -1], dtype=np.int64)
#: |W_mo| of each move (eq. (6)): 1/√2 for N, S, E, W; 1 for diagonals.
MOVE_COST = np.array([1 / math.sqrt(2)] * 4 + [1.0] * 4, dtype=np.float64)
#: Length of each move in grid steps (multiply by Δ for metres).
MOVE_STEPS = np.array([1.0] * 4 + [math.sqrt(2)] * 4, dtype=np.float64)
N_MOVES = 8


def top_k(rsrp: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The K strongest cells at every grid point.

    Parameters
    ----------
    rsrp : ndarray(float, (J, J, M)), dBm. NaN means "no signal" and ranks last.
    k : int, 1 <= k; if k > M, only M ranks exist and K = M is used.

    Returns
    -------
    top_ids : ndarray(int32, (J, J, K)), cell ids, k = 0 strongest; ties go to the lower cell id.
    top_rsrp : ndarray(float32, (J, J, K)), dBm (-inf where the input was NaN).
    """
    if k < 1:
        raise ConfigError(f"top_k = {k} is not allowed: it must be at least 1")
    n0, n1, m = rsrp.shape
    k = min(k, m)
    ids = np.empty((n0, n1, k), dtype=np.int32)
    vals = np.empty((n0, n1, k), dtype=np.float32)
    top_k_kernel(np.ascontiguousarray(rsrp, dtype=np.float32), k, ids, vals)
    return ids, vals


def snap_to_grid(point_m, step_m: float, grid_size: int, name: str,
                 origin_m=(0.0, 0.0)) -> tuple[int, int]:
    """The grid point (i, j) whose square contains ``point_m`` = (x, y) [m]; validated.

    ``origin_m`` is the south-west corner of the grid (0, 0 for built maps; an imported map may
    sit elsewhere, see :mod:`uavho.interop`)."""
    try:
        x, y = (float(v) for v in point_m)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {point_m!r} is not allowed: give x,y in metres") from None
    ox, oy = (float(v) for v in origin_m)
    area = step_m * grid_size
    if not (math.isfinite(x) and math.isfinite(y) and ox <= x <= ox + area
            and oy <= y <= oy + area):
        raise ConfigError(f"{name} = {x:.10g},{y:.10g} is outside the area: x must be in "
                          f"[{ox:.10g}, {ox + area:.10g}] m and y in [{oy:.10g}, "
                          f"{oy + area:.10g}] m")
    i = min(int((x - ox) // step_m), grid_size - 1)
    j = min(int((y - oy) // step_m), grid_size - 1)
    return i, j


@dataclass(frozen=True, eq=False)
class Mission:
    """One planning problem: a top-K radio view, the start and goal, the weights and the energy.

    Attributes
    ----------
    top_ids : ndarray(int32, (J, J, K)) serving-cell ids by rank.
    top_rsrp : ndarray(float32, (J, J, K)) their RSRP, dBm.
    step_m : grid step Δ, m.
    start, goal : grid points (i, j) of q_w and q_d.
    threshold_dbm : T_th, dBm.
    weights : (w_en, w_sig, w_ho).
    energy : the energy model at this altitude.
    heatmap_key : the cache key of the heatmap it was made from ("" for synthetic maps).
    """

    top_ids: np.ndarray
    top_rsrp: np.ndarray
    step_m: float
    start: tuple[int, int]
    goal: tuple[int, int]
    threshold_dbm: float
    weights: Weights
    energy: EnergyModel
    heatmap_key: str = ""

    @property
    def grid_size(self) -> int:
        return self.top_ids.shape[0]

    @property
    def top_k(self) -> int:
        return self.top_ids.shape[2]

    @property
    def altitude_m(self) -> float:
        return self.energy.altitude_m

    def covered(self) -> np.ndarray:
        """ndarray(bool, (J, J, K)): rank k at (i, j) reaches the threshold.

        The one definition of "connected" that every algorithm and metric uses: the float32 RSRP
        compared with the threshold rounded to float32 (a missing sample, -inf, is never covered).
        """
        return self.top_rsrp >= np.float32(self.threshold_dbm)

    def config(self) -> dict:
        """The settings that define this mission (for run records)."""
        return {"altitude_m": self.altitude_m, "threshold_dbm": self.threshold_dbm,
                "w_en": self.weights.w_en, "w_sig": self.weights.w_sig, "w_ho": self.weights.w_ho,
                "top_k": self.top_k, "start": list(self.start), "goal": list(self.goal),
                "step_m": self.step_m, "grid_size": self.grid_size,
                "heatmap_key": self.heatmap_key}


def snap_endpoints(start_m, goal_m, step_m: float, grid_size: int, origin_m=(0.0, 0.0),
                   names=("start_m", "goal_m")) -> tuple[tuple[int, int], tuple[int, int]]:
    """The grid points of the warehouse and the drop-off; validated inside the grid and distinct.
    ``names``: what the messages call the two points."""
    start = snap_to_grid(start_m, step_m, grid_size, names[0], origin_m)
    goal = snap_to_grid(goal_m, step_m, grid_size, names[1], origin_m)
    if start == goal:
        raise ConfigError(f"{names[0]} and {names[1]} snap to the same grid point {start}: they "
                          "must differ (also over a layer stack: a climb or descent in place, "
                          "from one altitude to another, is not a mission)")
    return start, goal


def grid_moves(start, goal) -> int:
    """The fewest moves between grid points ``start`` and ``goal`` (i, j), diagonals included."""
    return max(abs(goal[0] - start[0]), abs(goal[1] - start[1]))


def grid_centre_m(point: tuple[int, int], step_m: float, origin_m=(0.0, 0.0)) -> list[float]:
    """The centre (x, y) in m of grid point ``point`` = (i, j): origin + ((i + ½)Δ, (j + ½)Δ)."""
    return [float(origin_m[0]) + (point[0] + 0.5) * step_m,
            float(origin_m[1]) + (point[1] + 0.5) * step_m]


def build_mission(rsrp: np.ndarray, *, step_m: float, altitude_m: float, top_k_cells: int = 3,
                  threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
                  weights: Weights = PAPER_WEIGHTS["Prop. 1"],
                  start_m=(300.0, 500.0), goal_m=(2700.0, 2500.0), uav: UavConfig = UavConfig(),
                  heatmap_key: str = "", origin_m=(0.0, 0.0), tables=None) -> Mission:
    """Make a :class:`Mission` from a full RSRP tensor ``rsrp`` (J, J, M) in dBm.

    ``start_m`` and ``goal_m`` are in the map's frame, whose south-west corner is ``origin_m``.
    ``tables``: ``top_k(rsrp, top_k_cells)`` when already computed (the missions of one map and
    K share them: a sweep of many missions builds them once)."""
    if rsrp.ndim != 3 or rsrp.shape[0] != rsrp.shape[1]:
        raise ConfigError(f"the RSRP tensor must have shape (J, J, M), got {rsrp.shape}")
    start, goal = snap_endpoints(start_m, goal_m, step_m, rsrp.shape[0], origin_m)
    ids, vals = top_k(rsrp, top_k_cells) if tables is None else tables
    if ids.shape != (*rsrp.shape[:2], min(top_k_cells, rsrp.shape[2])) or \
            vals.shape != ids.shape:  # (K larger than M: M ranks, as top_k gives)
        raise ValueError(f"top-K tables of shape {ids.shape} do not fit the map and K")
    return Mission(top_ids=ids, top_rsrp=vals, step_m=float(step_m), start=start, goal=goal,
                   threshold_dbm=check_threshold(threshold_dbm), weights=weights,
                   energy=EnergyModel(uav, float(altitude_m)), heatmap_key=heatmap_key)


# ------------------------------------------------------------ metrics (docs/metrics.md#definitions)


@dataclass(frozen=True)
class Metrics:
    """The metrics of one trajectory (docs/metrics.md#definitions). Units are in the names."""

    reached: bool
    feasible: bool
    waypoints: int
    handoffs: int
    ping_pongs: int
    disconnectivity_pct: float
    outage_waypoints_pct: float
    path_length_m: float
    flight_time_s: float
    energy_kj: float
    battery_pct: float
    objective: float
    optimality_gap_pct: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Evaluation:
    """A trajectory with its serving cells, RSRP samples and metrics (the run JSON's core)."""

    trajectory: np.ndarray  # int64 (T, 2) grid points
    ranks: np.ndarray  # int64 (T,) rank of the serving cell among the top-K
    cells: np.ndarray  # int64 (T,) serving cell ids
    rsrp_dbm: np.ndarray  # float64 (T,) serving RSRP
    metrics: Metrics
    extra: dict = field(default_factory=dict)
    layers: np.ndarray | None = None  # int64 (T,) altitude layer of a 3-D trajectory (uavho.stack)
    altitudes_m: np.ndarray | None = None  # float64 (T,) its altitude, m

    def to_dict(self) -> dict:
        d = {"trajectory": self.trajectory.tolist(), "cells": self.cells.tolist(),
             "rsrp_dbm": [float(r) for r in self.rsrp_dbm], "metrics": self.metrics.to_dict()}
        if self.layers is not None:
            d["layers"] = self.layers.tolist()
            d["altitudes_m"] = self.altitudes_m.tolist()
        return d


@dataclass(frozen=True)
class Vertical:
    """The altitudes of a 3-D trajectory and what its layer changes cost (docs/energy.md#layers);
    :func:`uavho.stack.evaluate_stack` makes it, :func:`evaluate` measures with it.

    Attributes
    ----------
    layers : ndarray(int64, (T,)), the layer of every waypoint.
    altitudes_m : ndarray(float64, (T,)), its altitude, m.
    move_cost : ndarray(float64, (T - 1,)), |W_mo| of every step that changes layer (its energy
        over the energy of a diagonal move), 0 for the others.
    energy_j : ndarray(float64, (T - 1,)), the energy of every layer change, J (0 for the others).
    time_s : ndarray(float64, (T - 1,)), its duration, s.
    endpoint_j : float, take-off to the first waypoint's altitude plus landing from the last's, J.
    """

    layers: np.ndarray
    altitudes_m: np.ndarray
    move_cost: np.ndarray
    energy_j: np.ndarray
    time_s: np.ndarray
    endpoint_j: float


def _objective(w, n_axes, below, handoff, vertical, changes) -> float:
    """J of eq. (6) from the path's integer counts, term by term in the exact search's order
    (``optimal_search``: straight moves and self-loops, diagonal moves, disconnected waypoints,
    handoffs, then the layer changes boundary by boundary), so that two paths with the same
    counts have the same J to the last bit, whatever the order of their moves
    (docs/planners.md#ties) — a sum over the steps would round differently for each order.
    ``changes``: the steps that change layer."""
    n_str = int(np.count_nonzero((n_axes == 1) | ((n_axes == 0) & ~changes)))  # (self-loops too)
    n_diag = int(np.count_nonzero(n_axes == 2))
    j = (w.w_en / math.sqrt(2.0) * n_str + w.w_en * n_diag + w.w_sig * int(np.count_nonzero(
        below[1:])) + w.w_ho * int(np.count_nonzero(handoff)))
    if vertical is None or not changes.any():
        return float(j)
    layers = np.asarray(vertical.layers, dtype=np.int64)
    lower = np.minimum(layers[:-1], layers[1:])
    up = changes & (layers[1:] > layers[:-1])
    acc = 0.0
    for q in range(int(lower[changes].max()) + 1):  # boundary q: between layers q and q + 1
        ups, downs = up & (lower == q), changes & ~up & (lower == q)
        up_cost = float(vertical.move_cost[ups][0]) if ups.any() else 0.0
        down_cost = float(vertical.move_cost[downs][0]) if downs.any() else 0.0
        acc += int(np.count_nonzero(ups)) * up_cost + int(np.count_nonzero(downs)) * down_cost
    return float(j + w.w_en * acc)


def evaluate(mission: Mission, trajectory, ranks, optimum: float | None = None, *,
             cells=None, rsrp_dbm=None, min_stay_s: float = MIN_STAY_S,
             vertical: Vertical | None = None) -> Evaluation:
    """Measure a trajectory and its association with the metrics of docs/metrics.md#definitions.

    Parameters
    ----------
    mission : the mission it was planned on.
    trajectory : array-like(int, (T, 2)), grid points p_1..p_T, consecutive ones 8-adjacent (or
        equal, for a move blocked at the border).
    ranks : array-like(int, (T,)), rank k_t of the serving cell at p_t among its top-K; None when
        ``cells`` are given.
    optimum : the exact optimum J_opt of the same mission, for ``optimality_gap_pct``.
    cells, rsrp_dbm : array-like (T,), the serving cell ids and their RSRP, for an association
        that may leave the top K (the A3 event of :mod:`uavho.handover`); ``ranks`` then holds
        each cell's rank among the top K, or -1.
    min_stay_s : the minimum time of stay of the ping-pong count.
    vertical : the layers of a 3-D trajectory (from :func:`uavho.stack.evaluate_stack`, which
        passes ``cells``, ``rsrp_dbm`` and ``ranks`` of every waypoint's own layer). A step that
        changes layer stays at its grid point and is charged ``vertical.move_cost`` instead of a
        move's |W_mo|; its height counts in the distance flown (D), its duration in the flight
        time, its energy in the energy, and take-off and landing are at the end altitudes.

    The objective is J = Σ_t [w_en |W_mo,t| + w_sig [r_{t+1} < T_th] + w_ho [c_{t+1} ≠ c_t]]
    over the T - 1 steps, the negated undiscounted return of eq. (6); a blocked move (p_{t+1} = p_t)
    is charged as a straight move, the cheapest way to stay in place.
    """
    path = np.asarray(trajectory, dtype=np.int64).reshape(-1, 2)
    grid, k = mission.grid_size, mission.top_k
    if cells is not None and vertical is not None:
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        rsrp32 = np.asarray(rsrp_dbm, dtype=np.float32).reshape(-1)
        ranks = np.asarray(ranks, dtype=np.int64).reshape(-1)
        if not (len(cells) == len(rsrp32) == len(ranks) == len(path) == len(vertical.layers)):
            raise ValueError("trajectory, layers, ranks, cells and rsrp_dbm must be of the same "
                             "length")
    elif cells is not None:
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        rsrp32 = np.asarray(rsrp_dbm, dtype=np.float32).reshape(-1)
        if len(cells) != len(path) or len(rsrp32) != len(path):
            raise ValueError("trajectory, cells and rsrp_dbm must be of the same length")
        top = mission.top_ids[path[:, 0], path[:, 1], :] if len(path) and path.min() >= 0 \
            and path.max() < grid else None
        if top is None:
            raise ValueError("trajectory outside the mission's grid")
        hit = top == cells[:, None]
        ranks = np.where(hit.any(axis=1), hit.argmax(axis=1), -1).astype(np.int64)
    else:
        ranks = np.asarray(ranks, dtype=np.int64).reshape(-1)
        if len(path) == 0 or len(path) != len(ranks):
            raise ValueError("trajectory and ranks must be non-empty and of the same length")
        if path.min() < 0 or path.max() >= grid or ranks.min() < 0 or ranks.max() >= k:
            raise ValueError("trajectory or ranks outside the mission's grid or top-K")
        cells = mission.top_ids[path[:, 0], path[:, 1], ranks].astype(np.int64)
        rsrp32 = mission.top_rsrp[path[:, 0], path[:, 1], ranks]
    steps = np.diff(path, axis=0)
    if len(steps) and np.abs(steps).max() > 1:
        raise ValueError("consecutive waypoints must be 8-adjacent")
    rsrp = rsrp32.astype(np.float64)
    below = ~(rsrp32 >= np.float32(mission.threshold_dbm))  # as Mission.covered

    n_axes = np.abs(steps).sum(axis=1) if len(steps) else np.zeros(0, dtype=np.int64)
    d = np.where(n_axes == 2, math.sqrt(2.0), np.where(n_axes == 1, 1.0, 0.0)) * mission.step_m
    handoff = cells[1:] != cells[:-1]
    total = float(d.sum())
    w = mission.weights
    en = mission.energy
    changes = np.zeros(len(n_axes), dtype=bool)  # the steps that change layer
    if vertical is None:
        flown = d
        step_s = d / en.uav.speed_mps
        energy_j = en.mission_energy_j(total)
        feasible = bool(en.feasible(total))
    else:
        changes = np.diff(np.asarray(vertical.layers, dtype=np.int64)) != 0
        if np.any(changes & (n_axes != 0)):
            raise ValueError("a step that changes layer must stay at its grid point")
        flown = d + np.abs(np.diff(np.asarray(vertical.altitudes_m, dtype=np.float64)))
        step_s = d / en.uav.speed_mps + vertical.time_s
        flight_j = en.j_per_m * total + float(np.sum(vertical.energy_j))
        energy_j = vertical.endpoint_j + flight_j
        feasible = bool(flight_j <= en.budget_j - vertical.endpoint_j)
    disc = float((flown * (below[:-1] & below[1:])).sum())
    flown_m = float(flown.sum())
    objective = _objective(w, n_axes, below, handoff, vertical, changes)
    reached = bool(tuple(path[-1]) == tuple(mission.goal))
    gap = None  # only a path within the budget compares with J_opt, the best J within it
    if optimum is not None and reached and feasible:
        if math.isclose(objective, optimum, rel_tol=1e-12, abs_tol=1e-12):
            gap = 0.0  # the same J summed in another order: not a negative gap
        elif optimum > 0:
            gap = 100.0 * (objective - optimum) / optimum
        else:
            gap = 0.0 if objective <= optimum else math.inf
    if vertical is None:
        times = np.concatenate([[0.0], np.cumsum(d)]) / en.uav.speed_mps
        flight_s = total / en.uav.speed_mps
    else:
        times = np.concatenate([[0.0], np.cumsum(step_s)])
        flight_s = float(step_s.sum())
    metrics = Metrics(
        reached=reached, feasible=feasible, waypoints=int(len(path)),
        handoffs=int(handoff.sum()), ping_pongs=count_ping_pongs(cells, times, min_stay_s),
        # (a share first: 100 * disc / flown can round to 100 + 1 ulp when every step is below)
        disconnectivity_pct=100.0 * (disc / flown_m) if flown_m > 0 else 0.0,
        outage_waypoints_pct=100.0 * float(below.mean()),
        path_length_m=total, flight_time_s=flight_s,
        energy_kj=energy_j / 1e3, battery_pct=100.0 * energy_j / en.budget_j,
        objective=objective, optimality_gap_pct=gap)
    if vertical is None:
        return Evaluation(trajectory=path, ranks=ranks, cells=cells, rsrp_dbm=rsrp,
                          metrics=metrics)
    return Evaluation(trajectory=path, ranks=ranks, cells=cells, rsrp_dbm=rsrp, metrics=metrics,
                      layers=np.asarray(vertical.layers, dtype=np.int64),
                      altitudes_m=np.asarray(vertical.altitudes_m, dtype=np.float64))


def mission_from_heatmap(heatmap, scenario, *, top_k_cells: int = 3,
                         threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
                         weights: Weights = PAPER_WEIGHTS["Prop. 1"], start_m=None,
                         goal_m=None, tables=None) -> Mission:
    """The mission over a heatmap (built or imported) with the UAV of ``scenario``, and its
    warehouse and drop-off unless ``start_m`` / ``goal_m`` (x, y in metres, in the map's frame)
    are given."""
    origin = heatmap_origin(heatmap)
    grid = heatmap.rsrp.shape[0]
    for given, default, option in ((start_m, scenario.warehouse_m, "start_m"),
                                   (goal_m, scenario.dropoff_m, "goal_m")):
        if given is None:  # a scenario default on a map of another area: say where it came from
            snap_to_grid(default, heatmap.step_m, grid,
                         f"{option} (the default of scenario {scenario.name!r}; give "
                         f"{option} for this map)", origin)
    return build_mission(heatmap.rsrp, step_m=heatmap.step_m, altitude_m=heatmap.altitude_m,
                         top_k_cells=top_k_cells, threshold_dbm=threshold_dbm, weights=weights,
                         start_m=scenario.warehouse_m if start_m is None else start_m,
                         goal_m=scenario.dropoff_m if goal_m is None else goal_m,
                         uav=scenario.uav, heatmap_key=heatmap.key, origin_m=origin,
                         tables=tables)


def heatmap_origin(heatmap) -> tuple[float, float]:
    """The south-west corner (x, y) [m] of a heatmap's grid: (0, 0) for built maps, the
    ``--origin`` of an imported one (grid point (i, j) sits at origin + ((i + ½)Δ, (j + ½)Δ))."""
    x, y = getattr(heatmap, "x", None), getattr(heatmap, "y", None)
    if x is None or y is None or len(x) == 0:  # a bare tensor holder: the built-map convention
        return 0.0, 0.0
    half = 0.5 * heatmap.step_m
    return float(x[0]) - half, float(y[0]) - half
