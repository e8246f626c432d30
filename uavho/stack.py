"""Altitude as a decision: the mission over a stack of per-altitude radio maps
(docs/planners.md#stack, docs/energy.md#layers).

The state of the 3-D problem is (l, i, j, k): the altitude layer l (0 = the lowest), the grid
point and the serving rank k among that point's top-K cells *at that layer*. Besides the 8
horizontal moves, a UAV may climb or descend to the next layer at the same (i, j), with a serving
rank there. Every layer is one :class:`uavho.mission.Mission` on the same grid, with the same
warehouse, drop-off, weights, threshold, K and UAV; a handoff is a change of the serving cell *id*
(different layers may have different top-K cells), as in one layer.

A layer change from h to h' costs, in the objective J, w_en · |W_mo| with
|W_mo| = E(h -> h') / E_diag, where E(h -> h') is the axial-momentum energy of the vertical leg
(:func:`uavho.energy.layer_change_energy_j`) and E_diag = P(v) √2 Δ / v the energy of a diagonal
move: the normalisation that gives a horizontal move its |W_mo| (1 for a diagonal, E_str / E_diag
= 1/√2 for a straight move). It also pays w_sig and w_ho at the new point, like a move. Take-off and
landing are not in J (as in the paper); they are in the energy, the battery and the budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .energy import layer_change_energy_j, vertical_energy_j
from .errors import ConfigError
from .mission import Evaluation, Mission, Vertical, evaluate

#: ``start_h`` / ``goal_h`` value that leaves the take-off / landing layer to the planner.
ANY = "any"


@dataclass(frozen=True, eq=False)
class StackMission:
    """One planning problem over L altitude layers (docs/planners.md#stack).

    Attributes
    ----------
    missions : the per-layer missions, in ascending altitude (layer l is ``missions[l]``).
    start_layers : the layers the UAV may take off to (one, or all with ``start_h = 'any'``).
    goal_layers : the layers it may land from.
    """

    missions: tuple[Mission, ...]
    start_layers: tuple[int, ...]
    goal_layers: tuple[int, ...]

    @property
    def base(self) -> Mission:
        """Layer 0's mission: the grid, endpoints, weights, threshold and UAV of every layer."""
        return self.missions[0]

    @property
    def n_layers(self) -> int:
        return len(self.missions)

    @cached_property
    def altitudes_m(self) -> np.ndarray:
        """ndarray(float64, (L,)), the layer altitudes, m, ascending."""
        return np.array([m.altitude_m for m in self.missions], dtype=np.float64)

    @cached_property
    def top_ids(self) -> np.ndarray:
        """ndarray(int32, (L, J, J, K)), serving-cell ids by rank at every layer."""
        return np.ascontiguousarray(np.stack([m.top_ids for m in self.missions]), dtype=np.int32)

    @cached_property
    def top_rsrp(self) -> np.ndarray:
        """ndarray(float32, (L, J, J, K)), their RSRP, dBm."""
        return np.ascontiguousarray(np.stack([m.top_rsrp for m in self.missions]))

    def covered(self) -> np.ndarray:
        """ndarray(bool, (L, J, J, K)): :meth:`uavho.mission.Mission.covered` of every layer."""
        return np.ascontiguousarray(np.stack([m.covered() for m in self.missions]))

    # ------------------------------------------------------------------ energy of layer changes

    @property
    def diagonal_move_j(self) -> float:
        """E_diag = P(v) √2 Δ / v [J], the energy of a diagonal move: |W_mo| = 1."""
        return self.base.energy.j_per_m * math.sqrt(2.0) * self.base.step_m

    @cached_property
    def climb_j(self) -> np.ndarray:
        """ndarray(float64, (L - 1,)), J: the climb from layer l to l + 1."""
        h, uav = self.altitudes_m, self.base.energy.uav
        return np.array([layer_change_energy_j(h[p], h[p + 1], uav) for p in range(len(h) - 1)])

    @cached_property
    def descent_j(self) -> np.ndarray:
        """ndarray(float64, (L - 1,)), J: the descent from layer l + 1 to l."""
        h, uav = self.altitudes_m, self.base.energy.uav
        return np.array([layer_change_energy_j(h[p + 1], h[p], uav) for p in range(len(h) - 1)])

    def takeoff_j(self, layer: int) -> float:
        """E(v, h) of the take-off to ``layer`` (and of a landing from it) [J]
        (:func:`uavho.energy.vertical_energy_j`, the scenario's ``climb_model``)."""
        return vertical_energy_j(float(self.altitudes_m[layer]), self.base.energy.uav)

    @property
    def available_j(self) -> float:
        """The energy left for flight (horizontal and layer changes) after the cheapest allowed
        take-off and landing [J]: (E_C - E_S) - (min_s E(v, h_s) + min_g E(v, h_g))."""
        low = (min(self.takeoff_j(s) for s in self.start_layers)
               + min(self.takeoff_j(g) for g in self.goal_layers))
        return self.base.energy.budget_j - low

    @property
    def max_path_m(self) -> float:
        """The longest horizontal path the budget allows without a layer change, from and to the
        cheapest allowed layers [m] (for L = 1, ``Mission.energy.max_path_m``)."""
        return max(self.available_j, 0.0) / self.base.energy.j_per_m

    def config(self) -> dict:
        """The settings that define this stack (for run records), on top of the layer's."""
        return {"layers_m": self.altitudes_m.tolist(),
                "start_h": _h_of(self, self.start_layers), "goal_h": _h_of(self, self.goal_layers),
                "climb_speed_mps": self.base.energy.uav.climb_speed_mps,
                "heatmap_keys": [m.heatmap_key for m in self.missions]}


def _h_of(stack: StackMission, layers: tuple[int, ...]):
    return float(stack.altitudes_m[layers[0]]) if len(layers) == 1 else ANY


def layer_of(h, altitudes_m, name: str) -> tuple[int, ...]:
    """The layers a ``start_h`` / ``goal_h`` setting allows: the one at altitude ``h`` [m], or
    every layer for ``'any'``; None means the lowest layer."""
    alts = [float(a) for a in altitudes_m]
    if h is None:
        return (0,)
    if isinstance(h, str) and h.strip().lower() == ANY:
        return tuple(range(len(alts)))
    try:
        v = float(h)
    except (TypeError, ValueError):
        v = math.nan
    for layer, a in enumerate(alts):
        if math.isclose(v, a, rel_tol=0.0, abs_tol=1e-9):
            return (layer,)
    shown = ",".join(f"{a:g}" for a in alts)
    given = h if str(h).strip() else repr(h)  # an empty value shown as ''
    raise ConfigError(f"{name} = {given} is not allowed: give one of the layers ({shown}) or "
                      "any")


def stack_mission(missions, start_h=None, goal_h=None) -> StackMission:
    """Make a :class:`StackMission` from per-layer missions (any order; sorted by altitude).

    Parameters
    ----------
    missions : sequence of :class:`uavho.mission.Mission`, one per altitude, all on the same grid
        (size, step) with the same start, goal, weights, threshold, K and UAV.
    start_h, goal_h : the take-off / landing altitude in m (one of the layers), ``'any'`` (the
        planner chooses), or None (the lowest layer).
    """
    ms = sorted(missions, key=lambda m: m.altitude_m)
    if not ms:
        raise ConfigError("layers: give at least one altitude")
    alts = [m.altitude_m for m in ms]
    for a, b in zip(alts[:-1], alts[1:]):
        if math.isclose(a, b, rel_tol=0.0, abs_tol=1e-9):
            raise ConfigError(f"layers: altitude {a:g} m is given twice; give each layer once")
    m0 = ms[0]
    for m in ms[1:]:
        for what, x, y in (("grid size", m.grid_size, m0.grid_size), ("grid step", m.step_m,
                           m0.step_m), ("start", m.start, m0.start), ("goal", m.goal, m0.goal),
                           ("weights", m.weights, m0.weights), ("top_k", m.top_k, m0.top_k),
                           ("threshold", m.threshold_dbm, m0.threshold_dbm),
                           ("UAV", m.energy.uav, m0.energy.uav)):
            if x != y:
                raise ConfigError(f"layers: the map at {m.altitude_m:g} m has another {what} "
                                  f"({y} at {m0.altitude_m:g} m, {x} at {m.altitude_m:g} m); "
                                  "every layer must share it")
    return StackMission(missions=tuple(ms), start_layers=layer_of(start_h, alts, "start_h"),
                        goal_layers=layer_of(goal_h, alts, "goal_h"))


def single_layer(mission: Mission) -> StackMission:
    """The one-layer stack of a mission (the L = 1 case of the 3-D problem)."""
    return StackMission(missions=(mission,), start_layers=(0,), goal_layers=(0,))


def evaluate_stack(stack: StackMission, trajectory, layers, ranks,
                   optimum: float | None = None) -> Evaluation:
    """Measure a 3-D trajectory with :func:`uavho.mission.evaluate` (docs/metrics.md, with the
    layer changes of docs/planners.md#stack).

    Parameters
    ----------
    trajectory : array-like(int, (T, 2)), grid points; a step that changes layer stays in place.
    layers : array-like(int, (T,)), the layer of every waypoint (consecutive ones differ by at
        most one); the first in ``stack.start_layers`` and the last in ``stack.goal_layers`` for a
        trajectory that respects the take-off and landing settings (not checked here).
    ranks : array-like(int, (T,)), the serving rank among the top K of the waypoint's layer.
    optimum : J_opt of the same stack, for the optimality gap.
    """
    path = np.asarray(trajectory, dtype=np.int64).reshape(-1, 2)
    lay = np.asarray(layers, dtype=np.int64).reshape(-1)
    rk = np.asarray(ranks, dtype=np.int64).reshape(-1)
    n, kk, nl = stack.base.grid_size, stack.base.top_k, stack.n_layers
    if len(path) == 0 or not len(path) == len(lay) == len(rk):
        raise ValueError("trajectory, layers and ranks must be non-empty and of the same length")
    if (path.min() < 0 or path.max() >= n or rk.min() < 0 or rk.max() >= kk or lay.min() < 0
            or lay.max() >= nl):
        raise ValueError("trajectory, layers or ranks outside the stack's grid, layers or top-K")
    dl = np.diff(lay)
    if len(dl) and np.abs(dl).max() > 1:
        raise ValueError("consecutive waypoints may change layer by one at most")
    cells = stack.top_ids[lay, path[:, 0], path[:, 1], rk].astype(np.int64)
    rsrp = stack.top_rsrp[lay, path[:, 0], path[:, 1], rk]
    lower = np.minimum(lay[:-1], lay[1:])
    climb = np.concatenate([stack.climb_j, [0.0]])[lower]
    descent = np.concatenate([stack.descent_j, [0.0]])[lower]
    leg_j = np.where(dl > 0, climb, np.where(dl < 0, descent, 0.0))
    alt = stack.altitudes_m[lay]
    vertical = Vertical(
        layers=lay, altitudes_m=alt, move_cost=leg_j / stack.diagonal_move_j, energy_j=leg_j,
        time_s=np.abs(np.diff(alt)) / stack.base.energy.uav.climb_speed_mps,
        endpoint_j=stack.takeoff_j(int(lay[0])) + stack.takeoff_j(int(lay[-1])))
    ev = evaluate(stack.base, path, rk, optimum, cells=cells, rsrp_dbm=rsrp, vertical=vertical)
    if int(lay[-1]) not in stack.goal_layers:  # at q_d, but not at a landing layer
        ev = replace(ev, metrics=replace(ev.metrics, reached=False, optimality_gap_pct=None))
    return ev
