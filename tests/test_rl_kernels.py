"""The Q-learning kernels against the slow reference, and the MDP's rules
(docs/qlearning.md#mdp)."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from naive import XorShift64Star, naive_optimal_objective, naive_q_learning
from rl_maps import at, random_mission

from uavho.config import Weights
from uavho.errors import ConfigError
from uavho.mission import MOVE_COST, build_mission
from uavho.rl import _kernels as K_
from uavho.rl.train import (
    AgentConfig,
    build_tables,
    check_learnable,
    initial_q,
    least_w_en,
    next_positions,
    rollout,
    seed_rng,
    train,
)


def test_rng_matches_reference_stream():
    state = seed_rng(7)
    ref = XorShift64Star(int(state[0]))
    for _ in range(50):
        assert int(K_.rng_next(state)) == ref.next()
    u = K_.rng_uniform(state)
    assert u == ref.uniform() and 0.0 <= u < 1.0
    for n in (1, 3, 24, 40):
        v = K_.rng_below(state, n)
        assert v == ref.below(n) and 0 <= v < n


@pytest.mark.parametrize("n", [8, 16, 24, 40])
def test_row_argmax_is_first_maximum(n):
    rng = np.random.default_rng(n)
    for _ in range(300):
        row = rng.integers(-3, 3, size=n).astype(np.float32)  # many ties
        q = np.concatenate([np.full(5, 99, np.float32), row, np.full(5, 99, np.float32)])
        mx, a = K_.row_argmax(q, 5, n)
        assert a == int(np.argmax(row)) and mx == row.max()


@numba.njit
def _argmax_both(q, base, n):
    return K_.argmax_row(q, base, n), K_.row_argmax(q, base, n)


# values that make exact argmax hard: ties, ±0.0, ±inf, the extremes of float32 and subnormals
_HARD = np.array([0.0, -0.0, 1.0, -1.0, 2.5, -2.5, -np.inf, np.inf, 3.4028235e38, -3.4028235e38,
                  1e-45, -1e-45, 1.1754944e-38, -7.0], np.float32)


def _hard_rows(rng, n, count):
    for r in range(count):
        if r % 5 == 0:  # from a few of the hard values: many ties
            row = rng.choice(rng.choice(_HARD, size=3), size=n)
        elif r % 5 == 1:  # the whole palette
            row = rng.choice(_HARD, size=n)
        elif r % 5 == 2:  # a zero maximum: the first one's sign is the one returned
            row = rng.choice(_HARD[[0, 1, 0, 1, 3, 6]], size=n)
        elif r % 5 == 3:  # ordinary Q-values, rounded to make ties
            row = np.round(rng.normal(-5.0, 3.0, n), 1)
        else:  # all equal, or a single maximum at a random place
            row = np.full(n, rng.choice(_HARD))
            row[rng.integers(n)] = rng.choice(_HARD)
        yield row.astype(np.float32)


def _same_bits(x, y):
    return np.float32(x).view(np.uint32) == np.float32(y).view(np.uint32)


@pytest.mark.parametrize("n", [8, 10, 16, 20, 24, 30, 40, 50])
def test_argmax_row_is_row_argmax_bit_for_bit(n):
    """The kernels' argmax (the vector code for A = 24 and 30, the scalar one otherwise) against
    the reference, value bits and index, at every alignment of the row (16 floats = 64 bytes)."""
    rng = np.random.default_rng(100 + n)
    for row in _hard_rows(rng, n, 200):
        for base in range(16):
            q = np.concatenate([np.full(base, np.inf, np.float32), row,
                                np.full(9, np.inf, np.float32)])  # inf around: out of the row
            (v, a), (v_ref, a_ref) = _argmax_both(q, base, n)
            assert a == a_ref == int(np.argmax(row)) and _same_bits(v, v_ref)
            assert _same_bits(v, row[a])


@pytest.mark.parametrize("n", [8, 9, 15, 16, 17, 23, 24, 25, 30, 31, 32, 40, 50, 63, 64])
def test_vector_argmax_of_any_width_is_row_argmax(n):
    """The vector code itself for every kind of width (8 | n or not, up to 64 bits of mask)."""
    vec = K_.vector_argmax(n)

    @numba.njit
    def both(q, base):
        return vec(q, base), K_.row_argmax(q, base, n)

    rng = np.random.default_rng(n)
    for row in _hard_rows(rng, n, 120):
        for base in (0, 1, 3, 7, 13):
            q = np.concatenate([np.full(base, np.inf, np.float32), row,
                                np.full(3, np.inf, np.float32)])
            (v, a), (v_ref, a_ref) = both(q, base)
            assert a == a_ref and _same_bits(v, v_ref)


def test_vector_argmax_stays_in_the_row_with_nan():
    """NaN is never a Q-value; should one appear, the index still lies in the row."""
    q = np.full(24, np.nan, np.float32)
    v, a = _argmax_both(q, 0, 24)[0]
    assert 0 <= a < 24
    with pytest.raises(ValueError):
        K_.vector_argmax(65)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("replay", ["none", "backward", "sweep"])
def test_kernel_matches_naive_reference_for_every_k(k, replay):
    """The whole run bit for bit for K = 1 ... 5: A = 8 K, the vector argmax but at K = 4 (the
    scalar path)."""
    mission = random_mission(grid=6, cells=6, seed=k, k=k)
    cfg = AgentConfig(episodes=25, alpha=0.5 if replay == "none" else 1.0, discount=0.9,
                      epsilon=0.9, epsilon_min=0.05, epsilon_decay=1e-3, max_steps=30, top_k=k,
                      q_init="relaxed", chunk_episodes=7, replay=replay, stop="episodes")
    assert (8 * k in K_.SIMD_ROW_LENGTHS) == (k != 4)
    res = train(mission, cfg, seed=k)
    q_ref = initial_q(mission, cfg)
    _, ret, steps, reached, eps = naive_q_learning(
        mission, q_ref, episodes=cfg.episodes, alpha=cfg.alpha, beta=cfg.discount,
        epsilon=cfg.epsilon, epsilon_min=cfg.epsilon_min, epsilon_decay=cfg.epsilon_decay,
        max_steps=cfg.max_steps, state="position-cell", rng_state=int(seed_rng(k)[0]),
        replay=replay)
    assert reached.any()
    np.testing.assert_array_equal(res.q.view(np.uint32), q_ref.view(np.uint32))
    np.testing.assert_array_equal(res.curve.episode_steps, steps)
    assert res.epsilon_final == eps


@pytest.mark.parametrize("state,replay", [("position-cell", "none"), ("position", "none"),
                                          ("position-cell", "backward"), ("position", "backward"),
                                          ("position-cell", "sweep")])
@pytest.mark.parametrize("q_init", ["zero", "octile", "relaxed"])
def test_kernel_matches_naive_reference(state, q_init, replay):
    mission = random_mission(grid=6, cells=4, seed=3, k=2)
    cfg = AgentConfig(episodes=25, alpha=0.5, discount=0.9, epsilon=0.9, epsilon_min=0.05,
                      epsilon_decay=1e-3, max_steps=14, top_k=2, state=state, q_init=q_init,
                      chunk_episodes=7, replay=replay, stop="episodes")
    res = train(mission, cfg, seed=11)
    q_ref = initial_q(mission, cfg)
    _, ret, steps, reached, eps = naive_q_learning(
        mission, q_ref, episodes=cfg.episodes, alpha=cfg.alpha, beta=cfg.discount,
        epsilon=cfg.epsilon, epsilon_min=cfg.epsilon_min, epsilon_decay=cfg.epsilon_decay,
        max_steps=cfg.max_steps, state=state, rng_state=int(seed_rng(11)[0]), replay=replay)
    assert reached.any() and not reached.all()  # the comparison covers both episode ends
    np.testing.assert_array_equal(res.q, q_ref)
    np.testing.assert_array_equal(res.curve.episode_steps, steps)
    np.testing.assert_array_equal(res.curve.episode_reached, reached)
    np.testing.assert_allclose(res.curve.episode_return, ret, rtol=0, atol=1e-12)
    assert res.epsilon_final == eps
    assert res.total_steps == steps.sum()


def test_epsilon_decays_after_every_action_down_to_the_floor():
    mission = random_mission(grid=6, seed=1)
    cfg = AgentConfig(episodes=3, epsilon=0.5, epsilon_min=0.2, epsilon_decay=1e-3,
                      max_steps=40, q_init="zero")
    res = train(mission, cfg, seed=0)
    eps = 0.5
    for _ in range(res.total_steps):
        eps = max(0.2, eps - 1e-3)
    assert res.epsilon_final == eps
    assert 0.2 < eps < 0.5 - 1e-3 * (res.total_steps - 1)  # the floor is not hit yet in 3x40 steps
    long = train(mission, cfg.replace(episodes=20), seed=0)
    assert long.epsilon_final == 0.2


def _corridor_rsrp():
    grid = 7
    rsrp = np.full((grid, grid, 2), -120.0, np.float32)  # rows j >= 3: no coverage at all
    for i in range(grid):
        for j in range(3):
            rsrp[i, j, 0] = -50.0 - 5 * i  # west cell: strong in the west, fades east
            rsrp[i, j, 1] = -80.0 + 5 * i  # east cell
    return rsrp


def _corridor(weights=(0.1, 0.8, 0.1)):
    """A 7 × 3 corridor: cell 0 serves the west half, cell 1 the east half (a forced handoff), and
    the middle row has a coverage hole at i = 2, 3, 4 that the top and bottom rows avoid."""
    rsrp = _corridor_rsrp()
    rsrp[2:5, 1, :] = -100.0  # the hole in the middle row
    return build_mission(rsrp, step_m=20.0, altitude_m=80.0, top_k_cells=2, threshold_dbm=-65.0,
                         weights=Weights(*weights), start_m=at(0, 1), goal_m=at(6, 1))


def test_corridor_learns_the_known_optimal_policy():
    mission = _corridor()
    # by hand: the straight row j = 1 costs 6 straight moves + 3 disconnected waypoints; the
    # detour NE, E, E, E, E, SE (or via j = 0) costs 4/√2 + 2 moves and no outage; exactly one
    # handoff from the west to the east cell is forced (cell 0 is below T_th for i >= 4, cell 1
    # below it for i <= 2), and it is free of outage only at i = 3 (both -65 dBm).
    opt = 0.1 * (4 / math.sqrt(2) + 2) + 0.1 * 1
    assert naive_optimal_objective(mission) == pytest.approx(opt)
    for state in ("position-cell", "position"):
        cfg = AgentConfig(episodes=400, alpha=1.0, discount=1.0, epsilon=0.5, epsilon_min=0.0,
                          epsilon_decay=1e-4, max_steps=100, top_k=2, state=state,
                          q_init="octile", replay="backward", stop="episodes")
        res = train(mission, cfg, seed=0, optimum=opt)
        m = res.greedy.evaluation.metrics
        assert res.greedy.status == "reached", state
        assert m.objective == pytest.approx(opt), state
        assert m.handoffs == 1 and m.outage_waypoints_pct == 0.0
        assert len(res.greedy.evaluation.trajectory) == 7
        assert res.best is not None and res.best.metrics.objective == pytest.approx(opt)


def test_reaching_the_goal_terminates_without_bootstrapping():
    mission = _corridor()
    cfg = AgentConfig(episodes=1, alpha=1.0, discount=1.0, epsilon=0.0, epsilon_min=0.0,
                      epsilon_decay=0.0, max_steps=10, top_k=2, q_init="zero")
    # put the UAV next to the goal and make 'E with the east cell' greedy; make the goal's row huge
    near = build_mission(np.ascontiguousarray(_corridor_rsrp()), step_m=20.0, altitude_m=80.0,
                         top_k_cells=2, threshold_dbm=-65.0, weights=mission.weights,
                         start_m=at(5, 1), goal_m=at(6, 1))
    t = build_tables(near)
    q0 = np.zeros((t.n_states, t.n_actions), np.float32)
    s0 = t.start_p * 2
    q0[s0, 0 * 2 + 0] = 1.0  # E, strongest cell at the new point
    q0[t.goal_p * 2:(t.goal_p + 1) * 2, :] = 1000.0
    res = train(near, cfg, seed=0, q0=q0)
    assert res.curve.episode_reached[0] and res.curve.episode_steps[0] == 1
    r = -0.1 * MOVE_COST[0] + (-0.1 if near.top_ids[6, 1, 0] != near.top_ids[5, 1, 0] else 0.0)
    assert res.q[s0, 0] == np.float32(r)  # target = W alone: terminal value 0



def test_step_limit_truncates_but_bootstraps():
    mission = random_mission(grid=6, seed=2, k=2)
    t = build_tables(mission)
    cfg = AgentConfig(episodes=1, alpha=1.0, discount=0.5, epsilon=0.0, epsilon_min=0.0,
                      epsilon_decay=0.0, max_steps=1, top_k=2, q_init="zero", replay="none")
    q0 = np.zeros((t.n_states, t.n_actions), np.float32)
    s0 = t.start_p * 2
    q0[s0, 2 * 2 + 1] = 5.0  # greedy: N, second cell
    i, j = mission.start
    s1 = ((i * 6) + j + 1) * 2 + 1
    q0[s1, 3] = 8.0  # the next state's best value
    res = train(mission, cfg, seed=0, q0=q0)
    assert not res.curve.episode_reached[0] and res.curve.episode_steps[0] == 1
    w = mission.weights
    r = -(w.w_en * MOVE_COST[2])
    r += -w.w_sig if float(mission.top_rsrp[i, j + 1, 1]) < mission.threshold_dbm else 0.0
    r += -w.w_ho if mission.top_ids[i, j + 1, 1] != mission.top_ids[i, j, 0] else 0.0
    assert res.q[s0, 5] == np.float32(r + 0.5 * 8.0)


def test_energy_budget_truncates():
    mission = random_mission(grid=6, seed=2)
    cfg = AgentConfig(episodes=5, epsilon=1.0, epsilon_min=1.0, epsilon_decay=0.0,
                      max_steps=1000, q_init="zero")
    import dataclasses

    from uavho.config import UavConfig
    from uavho.energy import EnergyModel
    # a budget of about 3 straight moves of 20 m: E_A / (J/m) = 60 m
    e = mission.energy
    budget_kj = (2 * e.vertical_j + 61.0 * e.j_per_m) / 1e3
    tight = dataclasses.replace(mission, energy=EnergyModel(
        UavConfig(energy_budget_kj=budget_kj), mission.altitude_m))
    assert 60.0 < tight.energy.max_path_m < 62.0
    res = train(tight, cfg, seed=1)
    assert res.curve.episode_steps.max() <= 4  # 3 diagonal-or-straight moves pass 61 m at most


def test_boundary_moves_stay_in_place_and_pay():
    nxt = next_positions(4).reshape(4, 4, 8)
    # corner (0, 0): W, S, NW, SE, SW leave the grid
    here = 0
    assert [int(v) for v in nxt[0, 0]] == [1 * 4 + 0, here, 1, here, 5, here, here, here]
    assert [int(v) for v in nxt[3, 3]][0] == 15  # E from the east edge stays
    mission = random_mission(grid=5, seed=4, k=2, start=(0, 0), goal=(4, 4))
    t = build_tables(mission)
    cfg = AgentConfig(episodes=1, alpha=1.0, discount=1.0, epsilon=0.0, epsilon_min=0.0,
                      epsilon_decay=0.0, max_steps=1, top_k=2, q_init="zero", replay="none")
    q0 = np.zeros((t.n_states, t.n_actions), np.float32)
    q0[0, 7 * 2 + 0] = 1.0  # SW from the corner, strongest cell: blocked, same state
    res = train(mission, cfg, seed=0, q0=q0)
    w = mission.weights
    r = -(w.w_en * 1.0) + (-w.w_sig if float(mission.top_rsrp[0, 0, 0]) < -65.0 else 0.0)
    # s' == s: the target bootstraps from the row before the update (max = 1.0)
    assert res.q[0, 14] == np.float32(r + 1.0)
    assert res.curve.episode_return[0] == pytest.approx(r)


def test_position_state_has_the_papers_table_size():
    mission = random_mission(grid=6, seed=0, k=3)
    for state, rows in (("position-cell", 6 * 6 * 3), ("position", 6 * 6)):
        res = train(mission, AgentConfig(episodes=5, max_steps=50, state=state,
                                         replay="backward"), seed=0)
        assert res.q.shape == (rows, 24) and res.q.dtype == np.float32
        assert res.q.flags.c_contiguous


def test_same_seed_same_everything_and_chunking_does_not_matter():
    mission = random_mission(grid=8, seed=5)
    cfg = AgentConfig(episodes=60, epsilon=0.5, epsilon_decay=1e-3, max_steps=200)
    a = train(mission, cfg.replace(chunk_episodes=60), seed=3)
    b = train(mission, cfg.replace(chunk_episodes=7), seed=3)
    c = train(mission, cfg, seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.curve.episode_return, b.curve.episode_return)
    np.testing.assert_array_equal(a.curve.episode_steps, b.curve.episode_steps)
    np.testing.assert_array_equal(a.greedy.evaluation.trajectory, b.greedy.evaluation.trajectory)
    np.testing.assert_array_equal(a.greedy.evaluation.ranks, b.greedy.evaluation.ranks)
    assert a.best_episode == b.best_episode
    assert not np.array_equal(a.curve.episode_steps, c.curve.episode_steps)


@pytest.mark.parametrize("stop", ["episodes", "converged"])
def test_calls_cut_anywhere_train_the_same(monkeypatch, stop):
    """A call's work is bounded (steps plus model-sweep pops, about CALL_S: Ctrl-C acts between
    calls): bounded to almost nothing, every call runs at most one episode and the model sweeps
    are cut into many calls, each ended by the next before anything reads the table; the table,
    the curve, the planning updates and the stop are the same."""
    import importlib
    T = importlib.import_module("uavho.rl.train")
    mission = random_mission(grid=8, seed=5)
    cfg = AgentConfig(episodes=250 if stop == "episodes" else 3000, max_steps=200, epsilon=0.3,
                      stop=stop)
    a = train(mission, cfg, seed=3)
    calls = []
    kernel = T.K_.train_episodes
    n_args = len(T.episode_args(build_tables(mission), cfg, np.zeros(1)))

    def counted(*args):
        counters, qinfo = args[n_args + 6], args[-2]
        before = int(counters[0]), int(qinfo[2])
        out = kernel(*args)
        calls.append((int(counters[0]) - before[0], int(qinfo[2]) - before[1]))
        return out

    monkeypatch.setattr(T, "CALL_S", 1e-12)
    monkeypatch.setattr(T, "FIRST_CALL_WORK", 1)
    monkeypatch.setattr(T.K_, "train_episodes", counted)
    b = train(mission, cfg, seed=3)
    assert all(episodes <= 1 for episodes, _ in calls)
    assert sum(1 for episodes, pops in calls if episodes == 0 and pops > 0) > 100  # cut sweeps
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.curve.episode_return, b.curve.episode_return)
    np.testing.assert_array_equal(a.curve.episode_steps, b.curve.episode_steps)
    assert (a.best_episode, a.planning_updates, a.episodes_done, a.converged_episode) == \
        (b.best_episode, b.planning_updates, b.episodes_done, b.converged_episode)
    assert stop == "episodes" or a.converged_episode is not None


def test_greedy_rollout_reports_loops_as_not_reached():
    mission = random_mission(grid=6, seed=0, k=2)
    t = build_tables(mission)
    q = np.zeros((t.n_states, t.n_actions), np.float32)  # ties -> always E, then stuck at the edge
    cfg = AgentConfig(top_k=2, max_steps=50)
    r = rollout(mission, q, cfg)
    assert r.status == "loop" and not r.evaluation.metrics.reached
    # a policy that never repeats a state but is cut by the step limit
    short = rollout(mission, initial_q(mission, AgentConfig(top_k=2)), cfg.replace(max_steps=2))
    assert short.status == "step-limit" and not short.evaluation.metrics.reached
    q[3, 5] = np.nan  # NaN never compares: refused, as a saved table holding one is
    with pytest.raises(ConfigError, match="holds nan at state 3, action 5"):
        rollout(mission, q, cfg)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_learned_return_reaches_the_exact_optimum_on_small_maps(seed):
    from rl_maps import smooth_mission
    mission = smooth_mission(seed=seed)
    opt = naive_optimal_objective(mission)
    cfg = AgentConfig(episodes=3000, epsilon_decay=2e-5, max_steps=500)
    res = train(mission, cfg, seed=seed, optimum=opt)
    m = res.greedy.evaluation.metrics
    assert res.greedy.status == "reached"
    assert m.objective >= opt - 1e-9
    assert m.optimality_gap_pct <= 1.0
    # the best reaching episode is a real trajectory of the mission: never better than the optimum
    assert res.best is not None and res.best.metrics.reached
    assert res.best.metrics.objective >= opt - 1e-9


def test_paper_preset_runs_and_reports_what_it_gets():
    from uavho.rl.train import PAPER
    mission = random_mission(grid=8, seed=1)
    res = train(mission, PAPER.replace(episodes=50), seed=0)
    assert res.episodes_done == 50 and len(res.curve.episode_return) == 50
    # whatever the literal preset gets, the report is honest: "reached" means the drop-off
    assert res.greedy.evaluation.metrics.reached == (res.greedy.status == "reached")
    if res.greedy.status != "reached":
        assert tuple(res.greedy.evaluation.trajectory[-1]) != mission.goal


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_relaxed_cost_to_go_is_the_naive_dijkstra(seed):
    from naive import naive_relaxed_cost_to_go

    from uavho.rl.train import relaxed_cost_to_go
    mission = random_mission(grid=9, cells=4, seed=seed, k=2)
    got = relaxed_cost_to_go(mission, build_tables(mission))
    np.testing.assert_allclose(got, naive_relaxed_cost_to_go(mission), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_relaxed_initial_table_is_admissible_and_tight_without_handoffs(seed):
    """Q₀ ≥ Q* everywhere (optimism keeps the optimal policy), and the bound is tighter than the
    octile table's (it knows the coverage holes)."""
    from naive import naive_q_star
    mission = random_mission(grid=5, cells=3, seed=seed, k=2)
    cfg = AgentConfig(top_k=2, q_init="relaxed")
    q0 = initial_q(mission, cfg).astype(np.float64)
    q_star = naive_q_star(mission)
    assert (q0 >= q_star - 1e-5).all()
    octile = initial_q(mission, cfg.replace(q_init="octile")).astype(np.float64)
    assert (q0 <= octile + 1e-5).all() and (q0 < octile - 1e-3).any()  # tighter than octile


def test_prev_positions_inverts_next_positions():
    from uavho.rl.train import prev_positions
    nxt = next_positions(5)
    prev = prev_positions(nxt)
    for p in range(25):
        for m in range(8):
            src = [q for q in range(25) if q != p and nxt[q * 8 + m] == p]
            assert ([int(prev[p * 8 + m])] if prev[p * 8 + m] >= 0 else []) == src


@pytest.mark.parametrize("grid, k, seed, weights", [(6, 1, 0, (0.025, 0.9, 0.075)),
                                                     (7, 2, 1, (0.04, 0.8, 0.16)),
                                                     (8, 3, 2, (0.3, 0.3, 0.4)),
                                                     (6, 5, 3, (0.5, 0.1, 0.4)),
                                                     (9, 4, 4, (0.1, 0.8, 0.1))])
def test_default_stops_when_settled_and_settled_means_optimal(grid, k, seed, weights):
    """A settled rollout (β = 1, optimistic table) is the exact optimum, on maps of any K."""
    mission = random_mission(grid=grid, cells=6, seed=seed, k=k, weights=weights)
    opt = naive_optimal_objective(mission)
    res = train(mission, AgentConfig(top_k=k, max_steps=400), seed=seed, optimum=opt)
    assert res.converged_episode is not None and res.converged_episode % 100 == 0
    assert res.episodes_done == res.converged_episode < 30_000
    assert res.settled and res.greedy.status == "reached"
    assert res.greedy.evaluation.metrics.objective == pytest.approx(opt, rel=1e-6, abs=1e-9)
    assert res.planning_updates > 0
    f = res.first_final_episode
    if f is not None:  # the first training episode with the final return, and its steps
        assert res.curve.episode_return[f] == pytest.approx(-opt, rel=1e-6)
        assert res.steps_to_first_final == res.curve.episode_steps[:f + 1].sum()


def test_an_unsettled_table_is_not_taken_for_converged():
    # the relaxed table ignores handoffs: before any learning its greedy rollout is not settled
    # wherever a handoff is on the way; a table trained exactly N episodes reports no convergence
    mission = random_mission(grid=8, cells=6, seed=7, k=3, weights=(0.1, 0.4, 0.5))
    cfg = AgentConfig(top_k=3, max_steps=400)
    t = build_tables(mission)
    q0 = initial_q(mission, cfg, t)
    visited = np.zeros(t.n_states, np.bool_)
    assert not K_.rollout_settled(q0.reshape(-1), t.n_actions, t.n_moves, t.act_move,
                                  t.act_rank, t.next_pos, t.move_dl, t.cell, t.r_sig, t.r_move,
                                  t.r_ho, t.step_len, t.pos_stride, t.rank_stride, t.n_ranks,
                                  t.starts, t.start_layer, t.start_len, 0, t.terminal,
                                  t.goal_len, 1.0, 400, t.max_len_m, visited)
    res = train(mission, cfg.replace(episodes=3, stop="episodes"), seed=0)
    assert res.episodes_done == 3 and res.converged_episode is None


def test_converged_stop_does_not_depend_on_the_chunk_size():
    mission = random_mission(grid=8, seed=5)
    cfg = AgentConfig(epsilon=0.3, epsilon_decay=1e-4, max_steps=200)
    a = train(mission, cfg.replace(chunk_episodes=500), seed=4)
    b = train(mission, cfg.replace(chunk_episodes=30), seed=4)
    assert a.converged_episode == b.converged_episode is not None
    np.testing.assert_array_equal(a.q, b.q)
    assert a.planning_updates == b.planning_updates


def test_sweep_replay_needs_the_markov_state():
    with pytest.raises(ConfigError, match="replay = backward"):
        AgentConfig(state="position")
    assert AgentConfig(state="position", replay="backward").replay == "backward"


@pytest.mark.parametrize("k", [1, 9])  # 9 ranks: 72 transition bits per state, two words
def test_model_sweeps_match_the_reference_for_any_k(k):
    mission = random_mission(grid=5, cells=10, seed=8, k=k)
    cfg = AgentConfig(episodes=12, alpha=1.0, discount=1.0, epsilon=0.7, epsilon_min=0.1,
                      epsilon_decay=1e-3, max_steps=30, top_k=k, stop="episodes")
    res = train(mission, cfg, seed=5)
    q_ref = initial_q(mission, cfg)
    _, ret, steps, reached, _ = naive_q_learning(
        mission, q_ref, episodes=cfg.episodes, alpha=cfg.alpha, beta=cfg.discount,
        epsilon=cfg.epsilon, epsilon_min=cfg.epsilon_min, epsilon_decay=cfg.epsilon_decay,
        max_steps=cfg.max_steps, state="position-cell", rng_state=int(seed_rng(5)[0]),
        replay="sweep")
    assert res.planning_updates > 0
    np.testing.assert_array_equal(res.q, q_ref)
    np.testing.assert_array_equal(res.curve.episode_steps, steps)


def test_the_least_energy_weight_is_where_float32_returns_stop_holding_a_move():
    """check_learnable refuses w_en whose straight-move term w_en/sqrt 2 vanishes in a float32
    return of the mission's size: just below the bound a quarter of it adds nothing there, at
    the bound a move still changes the value."""
    for moves in (8, 120, 149, 1000):
        least = least_w_en(moves)
        q = np.float32(-moves)
        assert q - np.float32(least / math.sqrt(2)) != q
        assert q - np.float32(least / 4 / math.sqrt(2)) == q
        check_learnable(Weights(least, 0.5, 0.5 - least), moves)
        with pytest.raises(ConfigError, match="on this mission") as err:
            check_learnable(Weights(least / 2, 0.5, 0.5 - least / 2), moves)
        shown = float(str(err.value).split("needs w_en >= ")[1].split()[0])
        assert least <= shown <= 1.1 * least  # rounded up, to two digits
    check_learnable(Weights(1e-9, 0.5, 0.5 - 1e-9))  # without a mission: only w_en > 0


def test_a_rollout_learns_nothing_so_takes_any_energy_weight():
    """The float32 bound on w_en is the learner's: a rollout of a table (e.g. one saved by an
    older uavho) only replays it."""
    import dataclasses
    mission = dataclasses.replace(random_mission(grid=6, seed=1),
                                  weights=Weights(1e-9, 0.5, 0.5 - 1e-9))
    cfg = AgentConfig(episodes=10)
    with pytest.raises(ConfigError, match="float32 Q-table"):
        train(mission, cfg, seed=0)
    t = build_tables(mission)
    ro = rollout(mission, initial_q(mission, cfg, t), cfg)
    assert ro.status in ("reached", "loop", "step-limit")


def test_the_least_energy_weight_shown_is_one_that_is_allowed():
    least = least_w_en(130)  # 4.3158e-05: "4.3e-05" would be refused
    with pytest.raises(ConfigError, match="needs w_en >= 4.4e-05"):
        check_learnable(Weights(4.3e-5, 0.5, 0.5 - 4.3e-5), 130)
    check_learnable(Weights(4.4e-5, 0.5, 0.5 - 4.4e-5), 130)
    assert least < 4.4e-5
