"""Planners (docs/planners.md): shortest, rsrp and optimal against naive references and brute
force."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import make_mission, synthetic_rsrp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from naive import (
    all_shortest_paths,
    brute_force_optimum,
    dijkstra_optimum,
    dijkstra_rsrp,
    distance_to_segment,
)

from uavho.config import UavConfig, Weights
from uavho.errors import ConfigError
from uavho.planners import optimal_objective, optimal_path, plan, shortest_path

SQ2 = math.sqrt(2.0)
WEIGHT_SETS = [Weights(0.025, 0.9, 0.075), Weights(0.04, 0.8, 0.16), Weights(0.5, 0.2, 0.3),
               Weights(1.0, 0.0, 0.0), Weights(0.0, 0.0, 1.0)]


def octile_m(a, b, step=20.0):
    dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
    return step * (max(dx, dy) - min(dx, dy) + SQ2 * min(dx, dy))


def disconnected_m(ev):
    return ev.metrics.disconnectivity_pct * ev.metrics.path_length_m / 100.0


# --------------------------------------------------------------------------- shortest


@pytest.mark.parametrize("start, goal", [((0, 0), (7, 3)), ((5, 1), (0, 4)), ((2, 6), (2, 0)),
                                         ((0, 0), (4, 4)), ((6, 2), (1, 0)), ((3, 3), (4, 3))])
def test_shortest_is_the_octile_path_closest_to_the_segment(start, goal):
    path = shortest_path(start, goal)
    assert tuple(path[0]) == start and tuple(path[-1]) == goal
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max() == 1 and steps.sum(axis=1).min() >= 1  # 8-adjacent, never standing still
    length = (np.where(steps.sum(axis=1) == 2, SQ2, 1.0)).sum()
    assert 20 * length == pytest.approx(octile_m(start, goal))

    def deviation(p):
        return [distance_to_segment(q, start, goal) for q in p]

    candidates = all_shortest_paths(start, goal)
    ours = deviation([tuple(q) for q in path])
    assert sum(ours) == pytest.approx(min(sum(deviation(c)) for c in candidates))
    assert max(ours) == pytest.approx(min(max(deviation(c)) for c in candidates))


def test_shortest_on_a_mission_uses_the_strongest_cell():
    m = make_mission(synthetic_rsrp(9, 4, seed=1), (0, 2), (8, 5), k=3)
    ev = plan(m, "shortest")
    assert ev.ranks.tolist() == [0] * len(ev.ranks)
    assert ev.cells.tolist() == m.top_ids[ev.trajectory[:, 0], ev.trajectory[:, 1], 0].tolist()
    assert ev.metrics.path_length_m == pytest.approx(octile_m((0, 2), (8, 5)))
    assert ev.metrics.reached


# --------------------------------------------------------------------------- rsrp


@pytest.mark.parametrize("seed", range(5))
def test_rsrp_matches_naive_lexicographic_dijkstra(seed):
    m = make_mission(synthetic_rsrp(10, 4, seed), (1, 0), (8, 9), k=2)
    below = m.top_rsrp[:, :, 0] < m.threshold_dbm
    # the paper's benchmark: outage waypoints (time below T_th) first, then D, then length
    ev = plan(m, "rsrp")
    o_ref, d_ref, l_ref = dijkstra_rsrp(m, outage_first=True)
    assert ev.metrics.reached
    assert int(below[tuple(ev.trajectory[1:].T)].sum()) == o_ref
    assert disconnected_m(ev) == pytest.approx(20 * d_ref, abs=1e-9)
    assert ev.metrics.path_length_m == pytest.approx(20 * l_ref)
    assert ev.ranks.tolist() == [0] * len(ev.ranks)
    # the first reading: disconnected distance first
    ev_d = plan(m, "rsrp-distance")
    d_ref, l_ref = dijkstra_rsrp(m)
    assert disconnected_m(ev_d) == pytest.approx(20 * d_ref, abs=1e-9)
    assert ev_d.metrics.path_length_m == pytest.approx(20 * l_ref)
    assert int(below[tuple(ev_d.trajectory[1:].T)].sum()) >= o_ref


def test_rsrp_avoids_an_isolated_outage_point_that_costs_no_disconnected_distance():
    # one weak point on the straight row: crossing it costs no disconnected distance (its
    # neighbours are covered) but one outage waypoint; the paper's RSRP goes around it
    rsrp = np.full((7, 7, 2), -50.0, dtype=np.float32)
    rsrp[3, 1, :] = -90.0
    m = make_mission(rsrp, (0, 1), (6, 1), k=1)
    by_d, by_time = plan(m, "rsrp-distance"), plan(m, "rsrp")
    assert (3, 1) in map(tuple, by_d.trajectory) and disconnected_m(by_d) == 0.0
    assert (3, 1) not in map(tuple, by_time.trajectory)
    assert by_time.metrics.outage_waypoints_pct == 0.0 < by_d.metrics.outage_waypoints_pct
    assert by_time.metrics.path_length_m > by_d.metrics.path_length_m


def test_rsrp_detours_around_a_hole():
    # a wall of weak signal across the middle with one gap at the top: rsrp goes through the gap
    rsrp = np.full((9, 9, 2), -50.0, dtype=np.float32)
    rsrp[4, :8, :] = -90.0
    rsrp[3, :8, :] = -90.0
    m = make_mission(rsrp, (0, 0), (8, 0), k=1)
    sh, rs = plan(m, "shortest"), plan(m, "rsrp")
    assert disconnected_m(sh) > 0
    assert disconnected_m(rs) == 0.0
    assert rs.metrics.path_length_m > sh.metrics.path_length_m


# --------------------------------------------------------------------------- optimal


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("weights", WEIGHT_SETS[:3])
def test_optimal_equals_brute_force_3x3(seed, weights):
    rsrp = synthetic_rsrp(3, 3, seed, spread_db=4.0)
    m = make_mission(rsrp, (0, 0), (2, 2), k=2, weights=weights)
    ev = plan(m, "optimal")
    assert ev.metrics.objective == pytest.approx(brute_force_optimum(m), abs=1e-12)
    assert ev.metrics.optimality_gap_pct == 0.0


def test_optimal_equals_brute_force_4x4():
    # 96 371 simple paths from corner to corner: associations by a per-path DP
    m = make_mission(synthetic_rsrp(4, 3, 0, spread_db=4.0), (0, 0), (3, 3), k=2)
    assert optimal_objective(m) == pytest.approx(brute_force_optimum(m, association="viterbi"),
                                                 abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_optimal_matches_naive_dijkstra_on_larger_maps(seed):
    w = WEIGHT_SETS[seed % len(WEIGHT_SETS)]
    m = make_mission(synthetic_rsrp(12, 6, seed + 10), (0, 5), (11, 2), k=3, weights=w)
    ev = plan(m, "optimal")
    assert ev.metrics.reached and ev.extra["budget"] == "not binding"
    assert ev.metrics.objective == pytest.approx(dijkstra_optimum(m), abs=1e-9)


def test_optimal_trades_handoffs_for_distance():
    # cell 0 is good everywhere but rank 1; rank 0 alternates between cells 1 and 2 by column.
    # With a heavy w_ho the optimum keeps cell 0 all the way (0 handoffs after the start's rank 0
    # at (0,0) is cell 1: exactly one handoff); shortest (rank 0) hands off at every column.
    n = 8
    rsrp = np.full((n, n, 3), -100.0, dtype=np.float32)
    rsrp[:, :, 0] = -60.0
    rsrp[0::2, :, 1] = -55.0
    rsrp[1::2, :, 2] = -55.0
    m = make_mission(rsrp, (0, 0), (n - 1, 0), k=2, weights=Weights(0.1, 0.1, 0.8))
    opt, sh = plan(m, "optimal"), plan(m, "shortest")
    assert sh.metrics.handoffs == n - 1
    assert opt.metrics.handoffs == 1
    assert opt.metrics.objective == pytest.approx((n - 1) * 0.1 / SQ2 + 0.8)


def test_optimal_with_binding_budget_equals_constrained_brute_force():
    # A strong corridor along the border pulls the unconstrained optimum into a detour; a budget
    # a little above the octile length forbids it.
    n = 4
    rsrp = np.full((n, n, 2), -90.0, dtype=np.float32)
    rsrp[0, :, 0] = -50.0
    rsrp[:, n - 1, 0] = -50.0
    uav = UavConfig()
    free = make_mission(rsrp, (0, 0), (n - 1, n - 1), k=1, weights=Weights(0.02, 0.98, 0.0))
    path, _, extra = optimal_path(free)
    assert extra["budget"] == "not binding"
    detour_m = plan(free, "optimal").metrics.path_length_m
    assert detour_m == pytest.approx(20.0 * (4 + SQ2))  # up the west edge, cut the corner, east
    # budget: the octile length (3 diagonals) plus one straight step
    max_len_m = 20 * (3 * SQ2) + 20.0 + 1e-6
    em = free.energy
    budget_kj = (2 * em.vertical_j + em.j_per_m * max_len_m) / 1e3
    tight = make_mission(rsrp, (0, 0), (n - 1, n - 1), k=1, weights=Weights(0.02, 0.98, 0.0),
                         uav=dataclasses.replace(uav, energy_budget_kj=budget_kj))
    ev = plan(tight, "optimal")
    assert ev.extra["budget"] == "binding"
    assert ev.metrics.feasible and ev.metrics.path_length_m <= max_len_m
    assert ev.extra["unconstrained_objective"] < ev.metrics.objective
    ref = brute_force_optimum(tight, max_len_steps=max_len_m / 20.0)
    assert ev.metrics.objective == pytest.approx(ref, abs=1e-12)
    assert optimal_objective(tight) == pytest.approx(ref, abs=1e-12)


@pytest.mark.parametrize("seed", [3, 8, 50, 51])
@pytest.mark.parametrize("slack_steps", [0.0, 1.18])
def test_binding_budget_random_maps_match_brute_force(seed, slack_steps):
    # Seed 8 with 1.18 steps of slack catches a search that settles each state only once: there,
    # the cheapest way into some state is too long to finish within the budget.
    w = Weights(0.05, 0.8, 0.15)
    rsrp = synthetic_rsrp(5, 3, seed, spread_db=10.0)
    base = make_mission(rsrp, (0, 0), (4, 2), k=2, weights=w)
    max_len_m = octile_m((0, 0), (4, 2)) + 20.0 * slack_steps + 1e-6
    em = base.energy
    budget_kj = (2 * em.vertical_j + em.j_per_m * max_len_m) / 1e3
    m = make_mission(rsrp, (0, 0), (4, 2), k=2, weights=w,
                     uav=dataclasses.replace(UavConfig(), energy_budget_kj=budget_kj))
    ev = plan(m, "optimal")
    assert ev.metrics.feasible and ev.metrics.path_length_m <= max_len_m
    ref = brute_force_optimum(m, max_len_steps=max_len_m / 20.0, association="viterbi")
    assert ev.metrics.objective == pytest.approx(ref, abs=1e-12)


def test_infeasible_budget_is_reported():
    rsrp = synthetic_rsrp(5, 3, 0)
    base = make_mission(rsrp, k=2)
    uav = dataclasses.replace(UavConfig(), energy_budget_kj=2 * base.energy.vertical_j / 1e3 + 0.1)
    m = make_mission(rsrp, k=2, uav=uav)
    ev = plan(m, "optimal")
    assert ev.extra["budget"] == "infeasible"
    assert not ev.metrics.feasible and ev.metrics.reached
    assert ev.metrics.optimality_gap_pct is None
    assert optimal_objective(m) is None
    sh = plan(m, "shortest", optimum=optimal_objective(m))
    assert sh.metrics.optimality_gap_pct is None


def test_optimal_is_deterministic():
    m = make_mission(synthetic_rsrp(15, 8, 3), (0, 0), (14, 9), k=3)
    a, b = plan(m, "optimal"), plan(m, "optimal")
    assert a.trajectory.tolist() == b.trajectory.tolist()
    assert a.ranks.tolist() == b.ranks.tolist()


def test_optimal_breaks_ties_towards_the_shorter_path():
    # all cells strong and equal: J is w_en·length/√2 + handoffs; with w_en = 0 every path ties on
    # J, and the tie-break must pick a shortest one (octile length), not a wandering one.
    rsrp = np.full((6, 6, 1), -50.0, dtype=np.float32)
    m = make_mission(rsrp, (0, 0), (5, 2), k=1, weights=Weights(0.0, 0.5, 0.5))
    ev = plan(m, "optimal")
    assert ev.metrics.objective == 0.0
    assert ev.metrics.path_length_m == pytest.approx(octile_m((0, 0), (5, 2)))


def test_unknown_algorithm():
    m = make_mission(synthetic_rsrp(3, 2, 0), k=1)
    with pytest.raises(ConfigError, match="shortest, rsrp, rsrp-distance, optimal"):
        plan(m, "dijkstra")


# --------------------------------------------------------------------------- random maps


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 12), k=st.integers(1, 3),
       w=st.sampled_from(WEIGHT_SETS), thr=st.sampled_from([-75.0, -65.0, -58.0]))
def test_optimal_is_never_beaten_and_rsrp_never_more_disconnected(seed, n, k, w, thr):
    rng = np.random.default_rng(seed)
    start = (int(rng.integers(n)), int(rng.integers(n)))
    goal = start
    while goal == start:
        goal = (int(rng.integers(n)), int(rng.integers(n)))
    m = make_mission(synthetic_rsrp(n, 4, seed), start, goal, k=k, weights=w, threshold_dbm=thr)
    j_opt = optimal_objective(m)
    sh = plan(m, "shortest", optimum=j_opt)
    rs = plan(m, "rsrp", optimum=j_opt)
    op = plan(m, "optimal")
    for ev in (sh, rs, op):
        assert ev.metrics.reached
    assert op.metrics.objective == pytest.approx(j_opt)
    assert sh.metrics.objective >= j_opt - 1e-12
    assert rs.metrics.objective >= j_opt - 1e-12
    assert sh.metrics.optimality_gap_pct >= -1e-9 and rs.metrics.optimality_gap_pct >= -1e-9
    assert disconnected_m(rs) <= disconnected_m(sh) + 1e-9
    assert sh.metrics.path_length_m <= rs.metrics.path_length_m + 1e-9
