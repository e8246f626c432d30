"""The one metrics function (docs/metrics.md#definitions): a hand-worked trajectory and a naive
reference."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import make_mission
from naive import naive_metrics

from uavho.config import Weights
from uavho.mission import MOVE_DI, MOVE_DJ, evaluate
from uavho.stack import evaluate_stack, stack_mission


def hand_mission():
    """3 x 3 grid, 3 cells; only the four points of the hand-worked trajectory matter."""
    rsrp = np.full((3, 3, 3), -100.0, dtype=np.float32)
    rsrp[0, 0] = [-60, -70, -80]   # ranks: c0 (-60), c1 (-70)
    rsrp[1, 1] = [-70, -62, -75]   # ranks: c1 (-62), c0 (-70)
    rsrp[1, 2] = [-68, -69, -90]   # ranks: c0 (-68), c1 (-69)
    rsrp[2, 2] = [-90, -66, -50]   # ranks: c2 (-50), c1 (-66)
    return make_mission(rsrp, (0, 0), (2, 2), k=2)


def test_hand_worked_trajectory():
    m = hand_mission()
    # a blocked move at (0, 0) (stay, switch to rank 1), NE, N, E
    traj = [(0, 0), (0, 0), (1, 1), (1, 2), (2, 2)]
    ranks = [0, 1, 1, 0, 0]
    ev = evaluate(m, traj, ranks)
    assert ev.cells.tolist() == [0, 1, 0, 0, 2]
    assert ev.rsrp_dbm.tolist() == [-60, -70, -70, -68, -50]
    mt = ev.metrics
    # steps 0, 20√2, 20, 20 m; disconnected: the diagonal and the N step (both ends < -65 dBm)
    total = 20 * (2 + math.sqrt(2))
    assert mt.path_length_m == pytest.approx(total)
    assert mt.disconnectivity_pct == pytest.approx(100 * (20 * math.sqrt(2) + 20) / total)
    assert mt.handoffs == 3  # c0 -> c1, c1 -> c0, c0 -> c2
    assert mt.outage_waypoints_pct == pytest.approx(60.0)
    assert mt.waypoints == 5 and mt.reached and mt.feasible
    # J: blocked w_en/√2 + w_sig + w_ho; diagonal w_en + w_sig + w_ho; N w_en/√2 + w_sig;
    #    E w_en/√2 + w_ho  ->  3·0.025/√2 + 0.025 + 3·0.9 + 3·0.075
    assert mt.objective == pytest.approx(3 * 0.025 / math.sqrt(2) + 0.025 + 2.7 + 0.225)
    assert mt.flight_time_s == pytest.approx(total / 30.0)
    assert mt.energy_kj == pytest.approx(m.energy.mission_energy_j(total) / 1e3)
    assert mt.battery_pct == pytest.approx(m.energy.battery_pct(total))
    gap = evaluate(m, traj, ranks, optimum=2.0).metrics.optimality_gap_pct
    assert gap == pytest.approx(100 * (mt.objective - 2.0) / 2.0)


def test_not_reached_has_no_gap():
    m = hand_mission()
    ev = evaluate(m, [(0, 0), (1, 1)], [0, 0], optimum=1.0)
    assert not ev.metrics.reached
    assert ev.metrics.optimality_gap_pct is None


def test_a_path_over_the_energy_budget_has_no_gap():
    """J_opt is the best J within the budget: a path that breaks it gets no gap (a negative one
    would say it beat the optimum)."""
    import dataclasses
    m = hand_mission()
    traj, ranks = [(0, 0), (1, 1), (2, 2)], [0, 0, 0]
    ok = evaluate(m, traj, ranks, optimum=1e-3).metrics
    assert ok.reached and ok.feasible and ok.optimality_gap_pct > 0
    tight = dataclasses.replace(m.energy, uav=dataclasses.replace(
        m.energy.uav, energy_budget_kj=0.999 * ok.energy_kj))
    over = evaluate(dataclasses.replace(m, energy=tight), traj, ranks, optimum=1e-3).metrics
    assert over.reached and not over.feasible and over.optimality_gap_pct is None
    assert over.objective == ok.objective


def random_walk(rng, n, k, steps, start):
    """A walk under the boundary rule of docs/qlearning.md#mdp (a move off the grid stays in
    place)."""
    p = list(start)
    traj, ranks = [tuple(p)], [0]
    for _ in range(steps):
        mv = rng.integers(8)
        q = (p[0] + MOVE_DI[mv], p[1] + MOVE_DJ[mv])
        if 0 <= q[0] < n and 0 <= q[1] < n:
            p = list(q)
        traj.append(tuple(p))
        ranks.append(int(rng.integers(k)))
    return traj, ranks


@pytest.mark.parametrize("seed", range(6))
def test_evaluate_matches_naive(seed):
    rng = np.random.default_rng(seed)
    n, kk = 6, 3
    rsrp = (-66 + 6 * rng.standard_normal((n, n, 5))).astype(np.float32)
    m = make_mission(rsrp, (0, 0), (n - 1, n - 1), k=kk)
    traj, ranks = random_walk(rng, n, kk, int(rng.integers(1, 40)), (0, 0))
    ev = evaluate(m, traj, ranks)
    ref = naive_metrics(m, traj, ranks)
    assert ev.cells.tolist() == ref["cells"]
    assert ev.rsrp_dbm.tolist() == pytest.approx(ref["rsrp_dbm"])
    for name in ("handoffs", "reached"):
        assert getattr(ev.metrics, name) == ref[name]
    for name in ("path_length_m", "disconnectivity_pct", "outage_waypoints_pct", "objective"):
        assert getattr(ev.metrics, name) == pytest.approx(ref[name], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3, 7, 9])
def test_top_k_kernel_matches_a_stable_sort(k):
    """Ties (rounded values), NaN (no signal) and K > M against tests/naive.py's stable argsort."""
    import naive

    from uavho.mission import top_k
    rng = np.random.default_rng(k)
    rsrp = np.round(rng.normal(-65, 6, (9, 11, 7))).astype(np.float32)  # many exact ties
    rsrp[rng.random(rsrp.shape) < 0.15] = np.nan
    rsrp[0, 0, :] = np.nan
    ids, vals = top_k(rsrp, k)
    want_ids, want_vals = naive.top_k(rsrp, k)
    np.testing.assert_array_equal(ids, want_ids)
    np.testing.assert_array_equal(vals, want_vals)


def test_one_definition_of_below_the_threshold():
    """An RSRP exactly at float32(T_th) for a T_th that float32 cannot hold: the planners, the
    metrics, the Q-learning tables and the Gymnasium env all call it connected."""
    from uavho.config import Weights
    from uavho.mission import build_mission
    from uavho.planners import plan
    from uavho.rl.train import build_tables
    thr = -65.3
    rsrp = np.full((6, 6, 3), np.float32(thr), dtype=np.float32)
    assert float(np.float32(thr)) != thr
    m = build_mission(rsrp, step_m=20.0, altitude_m=80.0, threshold_dbm=thr,
                      weights=Weights(0.025, 0.9, 0.075), start_m=(10, 10), goal_m=(110, 110))
    assert m.covered().all()
    for algo in ("shortest", "rsrp", "optimal"):
        assert plan(m, algo).metrics.disconnectivity_pct == 0.0
    assert not build_tables(m).r_sig.any()


@pytest.mark.parametrize("n_steps", [1, 3, 7, 10, 19, 31, 44])
def test_a_path_wholly_below_the_threshold_is_exactly_100_percent_disconnected(n_steps):
    """100 · disc / flown rounded to 100 + 1 ulp on some lengths (a sweep then refused its own
    record as out of [0, 100]): the share is taken first."""
    n = n_steps + 1
    rsrp = np.full((n, n, 3), -90.0, np.float32)
    m = make_mission(rsrp, (0, 0), (n - 1, n_steps // 2), k=2)
    traj = [(i, min(i, n_steps // 2)) for i in range(n)]
    for step in (20.0, 7.3, 0.3, 41.0):
        ev = evaluate(dataclasses.replace(m, step_m=step), traj, [0] * n)
        assert ev.metrics.disconnectivity_pct == 100.0


def test_paths_with_the_same_counts_have_the_same_objective_to_the_last_bit():
    """J is summed from the counts in one order (docs/planners.md#ties), not step by step: a
    learned path that flies the optimum's moves in another order has exactly J_opt, never a
    last-digit less (a sum over the steps rounds differently for each order)."""
    n = 24
    m = make_mission(np.full((n, n, 2), -60.0, dtype=np.float32), (0, 0), (n - 1, 9),
                     weights=Weights(0.0371, 0.8517, 0.1112))
    moves = [4] * 9 + [0] * (n - 1 - 9)  # 9 NE (+1, +1), then E (+1, 0): 23 moves
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(40):
        order = rng.permutation(moves)
        path = [(0, 0)]
        for mv in order:
            path.append((path[-1][0] + MOVE_DI[mv], path[-1][1] + MOVE_DJ[mv]))
        assert path[-1] == (n - 1, 9)
        seen.add(evaluate(m, path, [0] * len(path)).metrics.objective)
    w = m.weights
    assert seen == {w.w_en / math.sqrt(2.0) * (n - 1 - 9) + w.w_en * 9}


def test_a_layer_stack_path_has_the_same_objective_whatever_the_order_of_its_moves():
    uniform = [make_mission(np.full((6, 6, 2), -60.0, dtype=np.float32), (0, 0), (5, 3),
                            weights=Weights(0.0371, 0.8517, 0.1112), altitude_m=h)
               for h in (20.0, 40.0, 80.0)]
    stack = stack_mission(uniform, 20.0, 80.0)
    flat = [(0, 0), (1, 1), (2, 2), (3, 3), (4, 3), (5, 3)]
    climb_first = [(0, 0)] * 2 + flat, [0, 1, 2] + [2] * 5
    climb_between = flat[:3] + [(2, 2)] + flat[3:4] + [(3, 3)] + flat[4:], \
        [0, 0, 0, 1, 1, 2, 2, 2]
    climb_last = flat + [(5, 3)] * 2, [0] * 6 + [1, 2]
    js = {evaluate_stack(stack, path, layers, [0] * len(path)).metrics.objective
          for path, layers in (climb_first, climb_between, climb_last)}
    assert len(js) == 1
