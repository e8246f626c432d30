"""The exact optimum over a stack of per-altitude maps (docs/planners.md#stack) against
Bellman-Ford on the explicit 3-D graph, exhaustive search, and today's one-layer optimum."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import make_mission, synthetic_rsrp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from naive import bellman_ford_stack, brute_force_stack, naive_axial_power_w, naive_layer_change_j

from uavho.config import UavConfig, Weights
from uavho.energy import layer_change_energy_j
from uavho.errors import ConfigError
from uavho.mission import evaluate
from uavho.planners import fixed_altitude_optima, optimal_path, plan, plan_stack
from uavho.stack import evaluate_stack, single_layer, stack_mission

ALTS = (20.0, 40.0, 80.0)
WEIGHTS = [Weights(0.025, 0.9, 0.075), Weights(0.04, 0.8, 0.16), Weights(0.5, 0.2, 0.3)]


def make_stack(n, n_layers, seed, *, k=2, start=(0, 0), goal=None, weights=WEIGHTS[0],
               start_h=None, goal_h=None, uav=UavConfig(), cells=3, alts=ALTS):
    """Seeded random maps, one per layer (so each layer has its own top-K cells)."""
    missions = [make_mission(synthetic_rsrp(n, cells, 100 * seed + layer, spread_db=6.0), start,
                             goal, k=k, weights=weights, altitude_m=alts[layer], uav=uav)
                for layer in range(n_layers)]
    return stack_mission(missions, start_h, goal_h)


def test_layer_change_energy_is_axial_momentum_theory():
    uav = UavConfig()
    up, down = naive_axial_power_w(5.0, uav)
    assert up == pytest.approx(239.0, abs=0.5) and down == pytest.approx(129.0, abs=0.5)
    assert layer_change_energy_j(40.0, 80.0, uav) == pytest.approx(up * 40.0 / 5.0, rel=1e-12)
    assert layer_change_energy_j(80.0, 40.0, uav) == pytest.approx(down * 40.0 / 5.0, rel=1e-12)
    fast = dataclasses.replace(uav, climb_speed_mps=10.0)
    assert layer_change_energy_j(20.0, 40.0, fast) == pytest.approx(
        naive_axial_power_w(10.0, uav)[0] * 2.0, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n_layers, start_h, goal_h", [(2, None, None), (3, 40.0, 40.0),
                                                       (3, "any", "any"), (3, 20.0, 80.0)])
def test_stack_optimum_equals_bellman_ford(seed, n_layers, start_h, goal_h):
    w = WEIGHTS[seed % len(WEIGHTS)]
    stack = make_stack(4, n_layers, seed, weights=w, start=(0, 1), goal=(3, 2), start_h=start_h,
                       goal_h=goal_h)
    ev = plan_stack(stack)
    assert ev.metrics.reached and ev.metrics.optimality_gap_pct == 0.0
    assert ev.layers[0] in stack.start_layers and ev.layers[-1] in stack.goal_layers
    assert ev.metrics.objective == pytest.approx(bellman_ford_stack(stack), abs=1e-12)


@pytest.mark.parametrize("seed", range(2))
def test_stack_optimum_equals_exhaustive_search(seed):
    # every simple 3-D path of at most 3 kJ (the optimum's energy is below that), every
    # association
    stack = make_stack(3, 2, seed + 7, weights=WEIGHTS[2], start=(0, 0), goal=(2, 2),
                       start_h="any", goal_h=20.0)
    ev = plan_stack(stack)
    assert ev.metrics.energy_kj <= 3.0
    assert ev.metrics.objective == pytest.approx(brute_force_stack(stack, budget_j=3000.0),
                                                 abs=1e-12)


def test_the_optimum_climbs_over_a_hole_and_measures_the_legs():
    # layer 0 (20 m) is dead in the middle column, layer 1 (40 m) covers everything with one
    # cell: start and goal at 20 m, the optimum climbs, crosses and descends
    n = 5
    low = np.full((n, n, 2), -50.0, dtype=np.float32)
    low[2, :, :] = -90.0
    high = np.full((n, n, 2), -50.0, dtype=np.float32)
    missions = [make_mission(rsrp, (0, 2), (4, 2), k=1, weights=Weights(0.025, 0.9, 0.075),
                             altitude_m=h) for rsrp, h in ((low, 20.0), (high, 40.0))]
    stack = stack_mission(missions, 20.0, 20.0)
    ev = plan_stack(stack)
    # at 20 m alone, crossing the dead column costs one outage waypoint
    assert plan(missions[0], "optimal").metrics.objective == pytest.approx(
        0.025 * 4 / math.sqrt(2) + 0.9, abs=1e-12)
    assert ev.extra["layer_changes"] == 2 and len(ev.layers) == 7
    assert ev.layers[0] == ev.layers[-1] == 0 and set(ev.altitudes_m.tolist()) == {20.0, 40.0}
    assert ev.metrics.outage_waypoints_pct == 0.0
    uav = missions[0].energy.uav
    climb, descent = (naive_layer_change_j(20, 40, uav), naive_layer_change_j(40, 20, uav))
    e_diag = missions[0].energy.j_per_m * math.sqrt(2) * 20.0
    # J: four straight moves, the two legs as their energy over a diagonal move's, no handoff
    assert ev.metrics.objective == pytest.approx(
        0.025 * (4 / math.sqrt(2) + (climb + descent) / e_diag), abs=1e-12)
    takeoff = missions[0].energy.vertical_j  # both ends at 20 m
    assert ev.metrics.energy_kj * 1e3 == pytest.approx(
        2 * takeoff + missions[0].energy.j_per_m * 80.0 + climb + descent, rel=1e-12)
    assert ev.metrics.flight_time_s == pytest.approx(80.0 / 30.0 + 2 * 20.0 / 5.0)
    assert ev.metrics.path_length_m == pytest.approx(80.0)
    rec = ev.to_dict()
    assert rec["layers"] == ev.layers.tolist() and rec["altitudes_m"][0] == 20.0


@pytest.mark.parametrize("seed", range(4))
def test_one_layer_is_todays_optimum(seed):
    m = make_mission(synthetic_rsrp(9, 5, seed), (0, 3), (8, 6), k=3,
                     weights=WEIGHTS[seed % len(WEIGHTS)])
    ev2, ev3 = plan(m, "optimal"), plan_stack(stack_mission([m], "any", "any"))
    assert ev3.trajectory.tolist() == ev2.trajectory.tolist()
    assert ev3.ranks.tolist() == ev2.ranks.tolist() and ev3.layers.tolist() == [0] * len(ev3.ranks)
    assert ev3.metrics == ev2.metrics  # bit for bit, every metric
    assert ev3.extra["labels"] == ev2.extra["labels"] and ev3.extra["layer_changes"] == 0
    assert ev3.extra["max_path_m"] == m.energy.max_path_m


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 9), n_layers=st.integers(2, 3),
       k=st.integers(1, 3), w=st.sampled_from(WEIGHTS))
def test_never_worse_than_a_fixed_altitude(seed, n, n_layers, k, w):
    rng = np.random.default_rng(seed)
    start = (int(rng.integers(n)), int(rng.integers(n)))
    goal = start
    while goal == start:
        goal = (int(rng.integers(n)), int(rng.integers(n)))
    free = make_stack(n, n_layers, seed % 1000, k=k, start=start, goal=goal, weights=w,
                      start_h="any", goal_h="any")
    fixed = [ev.metrics.objective for ev in fixed_altitude_optima(free)]
    assert plan_stack(free).metrics.objective <= min(fixed) + 1e-12
    for layer, j_fixed in enumerate(fixed):
        h = float(free.altitudes_m[layer])
        at_h = stack_mission(free.missions, h, h)
        ev = plan_stack(at_h)
        assert ev.metrics.objective <= j_fixed + 1e-12
        assert ev.layers[0] == layer and ev.layers[-1] == layer


@pytest.mark.parametrize("seed", [2, 8, 12])
@pytest.mark.parametrize("slack_j", [0.0, 500.0])
def test_binding_budget_matches_constrained_brute_force(seed, slack_j):
    # A budget a little above the least energy of any path (take-off to 40 m, the octile length,
    # landing). On these maps the unconstrained optimum takes off to 20 m and climbs to 40 m
    # (718 J more than taking off to 40 m): 500 J of slack forbid that climb.
    w = Weights(0.05, 0.8, 0.15)
    base = make_stack(4, 2, seed, weights=w, start=(0, 0), goal=(3, 2), start_h="any",
                      goal_h=40.0)
    en = base.base.energy
    octile_m = 20.0 * (1 + 2 * math.sqrt(2))
    least_j = 2 * base.takeoff_j(1) + en.j_per_m * octile_m  # straight to 40 m, shortest path
    budget_kj = (least_j + slack_j + 1e-3) / 1e3
    uav = dataclasses.replace(UavConfig(), energy_budget_kj=budget_kj)
    stack = make_stack(4, 2, seed, weights=w, start=(0, 0), goal=(3, 2), start_h="any",
                       goal_h=40.0, uav=uav)
    ev = plan_stack(stack)
    assert ev.extra["budget"] == "binding"
    assert ev.extra["unconstrained_objective"] < ev.metrics.objective
    assert ev.metrics.feasible and ev.metrics.energy_kj <= budget_kj * (1 + 1e-12)
    ref = brute_force_stack(stack, budget_j=budget_kj * 1e3)
    assert ev.metrics.objective == pytest.approx(ref, abs=1e-12)


@pytest.mark.parametrize("seed", [4, 6, 9])
@pytest.mark.parametrize("slack_j", [0.0, 300.0])
def test_binding_budget_rations_the_take_off_and_landing_layers(seed, slack_j):
    # free take-off and landing: the unconstrained optimum lands from 40 m (475 J at the level
    # model, 237.5 J from 20 m); a budget near the least energy at 20 m forbids that
    w = Weights(0.05, 0.8, 0.15)
    kw = {"weights": w, "start": (0, 0), "goal": (3, 2), "start_h": "any", "goal_h": "any"}
    base = make_stack(4, 2, seed, **kw)
    assert plan_stack(base).layers[-1] == 1
    least_j = 2 * base.takeoff_j(0) + base.base.energy.j_per_m * 20.0 * (1 + 2 * math.sqrt(2))
    budget_kj = (least_j + slack_j + 1e-3) / 1e3
    stack = make_stack(4, 2, seed, **kw,
                       uav=dataclasses.replace(UavConfig(), energy_budget_kj=budget_kj))
    ev = plan_stack(stack)
    assert ev.extra["budget"] == "binding" and ev.metrics.feasible
    assert ev.metrics.objective == pytest.approx(
        brute_force_stack(stack, budget_j=budget_kj * 1e3), abs=1e-12)


def test_infeasible_budget_is_reported():
    base = make_stack(4, 2, 0, start_h=20.0, goal_h=40.0)
    need_j = base.takeoff_j(0) + base.takeoff_j(1) + base.climb_j[0]  # no horizontal flight yet
    uav = dataclasses.replace(UavConfig(), energy_budget_kj=need_j / 1e3)
    stack = make_stack(4, 2, 0, start_h=20.0, goal_h=40.0, uav=uav)
    ev = plan_stack(stack)
    assert ev.extra["budget"] == "infeasible" and not ev.metrics.feasible
    assert ev.metrics.optimality_gap_pct is None and ev.metrics.reached


def test_deterministic_and_evaluated_by_the_one_metrics_function():
    stack = make_stack(8, 3, 5, k=3, start=(0, 0), goal=(7, 5), start_h="any", goal_h="any")
    a, b = plan_stack(stack), plan_stack(stack)
    assert a.trajectory.tolist() == b.trajectory.tolist()
    assert a.layers.tolist() == b.layers.tolist() and a.ranks.tolist() == b.ranks.tolist()
    again = evaluate_stack(stack, a.trajectory, a.layers, a.ranks)
    assert again.metrics.objective == a.metrics.objective


def test_a_single_layer_stack_is_the_mission():
    m = make_mission(synthetic_rsrp(6, 3, 2), (0, 0), (5, 4), k=2)
    path, ranks, _ = optimal_path(m)
    ev = evaluate_stack(single_layer(m), path, np.zeros(len(path), dtype=int), ranks)
    assert ev.metrics == evaluate(m, path, ranks).metrics


@pytest.mark.parametrize("change, needle", [
    ({"alts": (40.0, 40.0)}, "given twice"),
    ({"start_h": 30.0}, "start_h = 30"),
    ({"goal_h": "high"}, "goal_h = high"),
])
def test_bad_stacks_are_refused(change, needle):
    kw = {"alts": (20.0, 40.0), "start_h": None, "goal_h": None, **change}
    with pytest.raises(ConfigError, match=needle):
        make_stack(3, 2, 0, alts=kw["alts"], start_h=kw["start_h"], goal_h=kw["goal_h"])


def test_layers_on_different_grids_are_refused():
    a = make_mission(synthetic_rsrp(4, 3, 0), (0, 0), (3, 3), altitude_m=20.0)
    b = make_mission(synthetic_rsrp(5, 3, 0), (0, 0), (3, 3), altitude_m=40.0)
    with pytest.raises(ConfigError, match="grid size"):
        stack_mission([a, b])


def test_a_planner_given_the_other_kind_of_problem_says_which_to_use():
    from uavho.planners import optimal_objective, optimal_stack_path
    stack = make_stack(4, 2, 0)
    mission = stack.missions[0]
    for fn in (plan, optimal_path, optimal_objective):
        with pytest.raises(ConfigError, match="this is a StackMission .*use plan_stack"):
            fn(stack, "optimal") if fn is plan else fn(stack)
    for fn in (plan_stack, optimal_stack_path, fixed_altitude_optima):
        with pytest.raises(ConfigError, match=r"this is a Mission .*single_layer\(mission\)"):
            fn(mission)
    assert plan_stack(single_layer(mission)).metrics.objective == pytest.approx(
        plan(mission, "optimal").metrics.objective)
