"""Q-learning over a stack of altitude layers (docs/qlearning.md#stack): the one jitted core on
the 3-D state (l, i, j, k) against the pure-Python reference, bit for bit, and against the exact
3-D optimum."""

import json
import math

import h5py
import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml
from naive import bellman_ford_stack, naive_q_learning
from rl_maps import STEP_M, at

from uavho import app
from uavho.config import PAPER_ALTITUDES_M, Weights
from uavho.errors import ConfigError
from uavho.mission import build_mission
from uavho.planners import plan_stack
from uavho.rl._kernels import LANDING
from uavho.rl.train import (
    CLIMB,
    DESCEND,
    AgentConfig,
    build_tables,
    check_step_limit,
    initial_q,
    move_blocks,
    next_places,
    relaxed_cost_to_go,
    rollout,
    seed_rng,
    train,
    training_bytes,
)
from uavho.stack import single_layer, stack_mission

ALTS = (20.0, 40.0, 80.0, 120.0)


def random_stack(grid=5, n_layers=3, seed=0, k=2, cells=5, weights=(0.025, 0.9, 0.075),
                 start=(0, 1), goal=None, start_h=None, goal_h=None, spread_db=8.0):
    """One random map per layer around the threshold (about half the points covered)."""
    rng = np.random.default_rng(seed)
    goal = goal if goal is not None else (grid - 1, grid - 2)
    missions = []
    for layer in range(n_layers):
        rsrp = (-70.0 + spread_db * rng.standard_normal((grid, grid, cells))).astype(np.float32)
        missions.append(build_mission(rsrp, step_m=STEP_M, altitude_m=ALTS[layer],
                                      top_k_cells=k, threshold_dbm=-65.0,
                                      weights=Weights(*weights), start_m=at(*start),
                                      goal_m=at(*goal)))
    return stack_mission(missions, start_h, goal_h)


CASES = [  # n_layers, start_h, goal_h
    (2, None, None), (3, 40.0, 40.0), (3, "any", "any"), (3, 20.0, 80.0), (4, "any", 120.0)]


@pytest.mark.parametrize("n_layers, start_h, goal_h", CASES)
@pytest.mark.parametrize("state, replay, alpha", [("position-cell", "none", 0.5),
                                                  ("position-cell", "backward", 1.0),
                                                  ("position-cell", "sweep", 1.0),
                                                  ("position", "backward", 0.5)])
def test_core_is_the_reference_bit_for_bit(n_layers, start_h, goal_h, state, replay, alpha):
    stack = random_stack(grid=4, n_layers=n_layers, seed=n_layers, start_h=start_h,
                         goal_h=goal_h)
    cfg = AgentConfig(episodes=30, alpha=alpha, discount=0.95, epsilon=0.9, epsilon_min=0.05,
                      epsilon_decay=1e-3, max_steps=25, top_k=2, state=state, q_init="relaxed",
                      chunk_episodes=7, replay=replay, stop="episodes")
    res = train(stack, cfg, seed=3)
    q_ref = initial_q(stack, cfg)
    _, ret, steps, reached, eps = naive_q_learning(
        stack, q_ref, episodes=cfg.episodes, alpha=cfg.alpha, beta=cfg.discount,
        epsilon=cfg.epsilon, epsilon_min=cfg.epsilon_min, epsilon_decay=cfg.epsilon_decay,
        max_steps=cfg.max_steps, state=state, rng_state=int(seed_rng(3)[0]), replay=replay)
    assert reached.any() and not reached.all()  # both episode ends are compared
    np.testing.assert_array_equal(res.q, q_ref)
    np.testing.assert_array_equal(res.curve.episode_steps, steps)
    np.testing.assert_array_equal(res.curve.episode_reached, reached)
    np.testing.assert_allclose(res.curve.episode_return, ret, rtol=0, atol=1e-12)
    assert res.epsilon_final == eps


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("replay", ["none", "backward", "sweep"])
def test_core_is_the_reference_bit_for_bit_for_every_k(k, replay):
    """A = 10 K over a stack: the kernels' vector argmax at K = 3 (A = 30), the scalar one
    otherwise; the same Q-table as the reference, bit for bit."""
    stack = random_stack(grid=4, n_layers=3, seed=10 + k, k=k, cells=6, start_h="any",
                         goal_h="any")
    cfg = AgentConfig(episodes=30, alpha=0.5 if replay == "none" else 1.0, discount=0.95,
                      epsilon=0.9, epsilon_min=0.05, epsilon_decay=1e-3, max_steps=30, top_k=k,
                      q_init="relaxed", chunk_episodes=7, replay=replay, stop="episodes")
    res = train(stack, cfg, seed=k)
    q_ref = initial_q(stack, cfg)
    _, ret, steps, reached, eps = naive_q_learning(
        stack, q_ref, episodes=cfg.episodes, alpha=cfg.alpha, beta=cfg.discount,
        epsilon=cfg.epsilon, epsilon_min=cfg.epsilon_min, epsilon_decay=cfg.epsilon_decay,
        max_steps=cfg.max_steps, state="position-cell", rng_state=int(seed_rng(k)[0]),
        replay=replay)
    assert reached.any() and q_ref.shape[1] == 10 * k
    np.testing.assert_array_equal(res.q.view(np.uint32), q_ref.view(np.uint32))
    np.testing.assert_array_equal(res.curve.episode_steps, steps)
    assert res.epsilon_final == eps


def test_the_reference_takes_layer_changes_and_their_blocked_forms():
    # the comparison above means something only if climbs, descents and their blocked forms at
    # the top and the lowest layer are in the core's tables as documented (tests/test_gym_stack.py
    # checks that a replayed random walk takes them)
    stack = random_stack(grid=4, n_layers=3, seed=1)
    t = build_tables(stack)
    plane = t.n_plane
    nxt = t.next_pos.reshape(3, plane, t.n_moves)
    assert (nxt[0, :, CLIMB] == np.arange(plane) + plane).all()
    assert (nxt[2, :, CLIMB] == np.arange(plane) + 2 * plane).all()  # blocked at the top
    assert (nxt[0, :, DESCEND] == np.arange(plane)).all()  # blocked at the lowest
    assert (nxt[1, :, DESCEND] == np.arange(plane)).all()
    r = t.r_move.reshape(3, t.n_moves)
    w_en = stack.base.weights.w_en
    assert r[1, CLIMB] == -(w_en * (stack.climb_j[0] / stack.diagonal_move_j))
    assert r[2, CLIMB] == -(w_en * (stack.climb_j[1] / stack.diagonal_move_j))
    # a descent arriving at layer 0 (from 1, or blocked at 0) pays the 1 -> 0 descent
    assert r[0, DESCEND] == -(w_en * (stack.descent_j[0] / stack.diagonal_move_j))
    assert r[1, DESCEND] == -(w_en * (stack.descent_j[1] / stack.diagonal_move_j))
    assert t.n_actions == 10 * 2 and t.terminal.sum() == 1


@pytest.mark.parametrize("grid, n_layers", [(1, 1), (2, 1), (5, 1), (4, 3), (3, 2), (1, 4)])
def test_the_kernels_border_flags_make_the_moves_of_the_next_place_table(grid, n_layers):
    # the learner's kernel moves by place_flags / move_block / move_off, the other kernels and
    # the reference by next_places: both must give the same place after every move, blocked ones
    # included, and only landing places carry the landing bit
    stack = random_stack(grid=max(grid, 2), n_layers=n_layers, seed=2)
    t = build_tables(stack) if grid > 1 else None
    flags, block, off = move_blocks(grid, n_layers)
    nxt = next_places(grid, n_layers).reshape(-1, block.size)
    places = np.arange(n_layers * grid * grid)
    blocked = (flags[:, None] & block[None, :]) != 0
    made = np.where(blocked, places[:, None], places[:, None] + off[None, :])
    np.testing.assert_array_equal(made, nxt)
    assert block.size == (8 if n_layers == 1 else 10)
    if t is not None:
        assert ((t.place_flags & LANDING) != 0).tolist() == (t.terminal == 1).tolist()
        below = t.r_sig < 0
        np.testing.assert_array_equal(t.code >> 1, t.cell)
        np.testing.assert_array_equal((t.code & 1) == 1, below)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n_layers, start_h, goal_h", CASES)
def test_default_preset_settles_on_the_3d_optimum(seed, n_layers, start_h, goal_h):
    w = [(0.025, 0.9, 0.075), (0.04, 0.8, 0.16), (0.5, 0.2, 0.3)][seed]
    stack = random_stack(grid=5, n_layers=n_layers, seed=10 + seed, k=2, weights=w,
                         start_h=start_h, goal_h=goal_h)
    best = bellman_ford_stack(stack)
    opt = plan_stack(stack).metrics.objective
    assert opt == pytest.approx(best, abs=1e-12)
    res = train(stack, AgentConfig(top_k=2, max_steps=200), seed=seed, optimum=opt)
    ev = res.greedy.evaluation
    assert res.settled and res.greedy.reached
    assert ev.metrics.objective == pytest.approx(opt, rel=1e-9)
    assert ev.layers[0] in stack.start_layers and ev.layers[-1] in stack.goal_layers
    assert res.best is not None and res.best.metrics.objective >= opt - 1e-9


def test_q_learning_climbs_over_a_hole_like_the_planner():
    # a band with no coverage at the low layer between warehouse and drop-off; the high layer is
    # covered everywhere: the optimum climbs, crosses, and descends to land at the low layer
    grid = 6
    low = np.full((grid, grid, 2), -60.0, np.float32)
    low[:, 2:4, :] = -120.0
    high = np.full((grid, grid, 2), -60.0, np.float32)
    missions = [build_mission(r, step_m=STEP_M, altitude_m=h, top_k_cells=2, threshold_dbm=-65.0,
                              weights=Weights(0.025, 0.9, 0.075), start_m=at(2, 0),
                              goal_m=at(2, grid - 1)) for r, h in ((low, 40.0), (high, 80.0))]
    stack = stack_mission(missions, 40.0, 40.0)
    opt = plan_stack(stack)
    assert opt.extra["layer_changes"] == 2
    res = train(stack, AgentConfig(top_k=2, max_steps=200), seed=0,
                optimum=opt.metrics.objective)
    assert res.settled and res.greedy.evaluation.metrics.optimality_gap_pct == pytest.approx(0)
    layers = res.greedy.evaluation.layers
    assert layers[0] == 0 and layers.max() == 1 and layers[-1] == 0


def test_one_layer_stack_is_the_mission_bit_for_bit():
    stack = random_stack(grid=5, n_layers=1, seed=4)
    cfg = AgentConfig(episodes=40, top_k=2, max_steps=60, stop="episodes", epsilon=0.5)
    a = train(stack.base, cfg, seed=2)
    b = train(single_layer(stack.base), cfg, seed=2)
    np.testing.assert_array_equal(a.q, b.q)
    assert build_tables(stack.base).n_moves == 8 and a.q.shape == (25 * 2, 8 * 2)


def test_tables_and_memory_grow_with_the_layers():
    one = random_stack(grid=20, n_layers=1, seed=0)
    four = random_stack(grid=20, n_layers=4, seed=0)
    cfg = AgentConfig(top_k=2, episodes=10)  # the tables, not the learning curve
    t1, t4 = build_tables(one), build_tables(four)
    assert t4.n_states == 4 * t1.n_states and t4.n_actions == t1.n_actions * 10 // 8
    ratio = training_bytes(four, cfg) / training_bytes(one, cfg)
    assert 4.0 <= ratio <= 4 * 10 / 8 + 0.01  # L times one layer, 10 moves instead of 8


def test_relaxed_cost_to_go_is_a_lower_bound_of_the_3d_optimum():
    stack = random_stack(grid=5, n_layers=3, seed=7, start_h="any", goal_h="any")
    t = build_tables(stack)
    h = relaxed_cost_to_go(stack, t)
    assert (h[t.terminal.astype(bool)] == 0).all()
    assert h[t.starts].min() <= bellman_ford_stack(stack) + 1e-12


def test_take_off_choice_and_rollout_of_a_free_start():
    stack = random_stack(grid=5, n_layers=3, seed=5, start_h="any", goal_h="any")
    cfg = AgentConfig(top_k=2, max_steps=200)
    res = train(stack, cfg, seed=1, optimum=plan_stack(stack).metrics.objective)
    again = rollout(stack, res.q, cfg)
    assert again.evaluation.metrics.objective == res.greedy.evaluation.metrics.objective
    np.testing.assert_array_equal(again.evaluation.layers, res.greedy.evaluation.layers)
    with pytest.raises(ConfigError, match="shape"):
        rollout(stack.base, res.q, cfg)  # a 3-D table does not fit one layer


def test_step_limit_counts_the_layer_changes():
    stack = random_stack(grid=5, n_layers=4, seed=0, start_h=20.0, goal_h=120.0,
                         start=(0, 0), goal=(2, 2))
    check_step_limit(stack, AgentConfig(top_k=2, max_steps=5))  # 2 moves + 3 climbs
    with pytest.raises(ConfigError, match="at least 5"):
        check_step_limit(stack, AgentConfig(top_k=2, max_steps=4))


def test_budget_of_a_dear_take_off_layer_is_spent():
    stack = random_stack(grid=5, n_layers=3, seed=0, start_h="any")
    t = build_tables(stack)
    to = [stack.takeoff_j(lay) for lay in range(3)]
    assert t.start_len[0] == 0.0
    assert t.start_len[2] == pytest.approx((to[2] - to[0]) / stack.base.energy.j_per_m)
    assert math.isclose(t.max_len_m, stack.max_path_m)


# --------------------------------------------------------------------------- the CLI


@pytest.fixture
def tiny_toml(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


@pytest.mark.parametrize("start_h, goal_h", [("40", "40"), ("any", "20")])
def test_train_over_layers_reaches_the_3d_optimum_and_rollout_replays_it(
        cli, tiny_toml, cache, tmp_path, start_h, goal_h):
    run, qf = tmp_path / "run.json", tmp_path / "q.h5"
    code, out, err = cli("train", "--layers", "20,40,80", "--start-h", start_h, "--goal-h",
                         goal_h, "--scenario", tiny_toml, "--top-k", "2", "--seed", "1",
                         "--out", run, "--save-q", qf)
    assert code == 0, err
    assert "layer changes" in out and "altitudes flown" in out and "layers 20,40,80 m" in out
    doc = json.loads(run.read_text())
    cfg = doc["config"]
    assert cfg["layers_m"] == [20.0, 40.0, 80.0] and cfg["altitude_m"] is None
    assert cfg["start_h"] == (start_h if start_h == "any" else float(start_h))
    assert cfg["seed"] == 1 and cfg["preset"] == "default" and cfg["agent"]["top_k"] == 2
    assert len(cfg["heatmap_keys"]) == 3
    assert doc["metrics"]["optimality_gap_pct"] == pytest.approx(0.0, abs=1e-9)
    assert doc["layers"][-1] == [20.0, 40.0, 80.0].index(float(goal_h))
    assert doc["altitudes_m"] == [[20.0, 40.0, 80.0][x] for x in doc["layers"]]
    with h5py.File(qf, "r") as f:
        assert f["q"].shape == (3 * 20 * 20 * 2, 10 * 2)
    code, _, err = cli("rollout", qf, "--out", tmp_path / "replay.json")
    assert code == 0, err
    replay = json.loads((tmp_path / "replay.json").read_text())
    for key in ("trajectory", "layers", "ranks", "metrics", "status"):
        assert replay[key] == doc[key], key
    maps = sorted(cache.glob("*.h5"))
    with h5py.File(qf, "r+") as f:  # one layer's altitude changed: refused, no map built
        kept = f.attrs["config_json"]
        f.attrs["config_json"] = json.dumps({**json.loads(kept), "layers_m": [20.0, 40.0, 90.0]})
    code, _, err = cli("rollout", qf)
    assert code == 1 and "maps of Q-table file" in err and "no longer the ones" in err
    assert sorted(cache.glob("*.h5")) == maps
    with h5py.File(qf, "r+") as f:
        f.attrs["config_json"] = kept
    # a layer's map gone from the cache: rebuilt (the same key), and said so
    victim = next(cache.rglob("*.h5"))
    victim.unlink()
    code, _, err = cli("rollout", qf, "--out", tmp_path / "again.json")
    assert code == 0 and "built and cached" in err, err
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["trajectory"] == doc["trajectory"] and again["metrics"] == doc["metrics"]
    code, out, _ = cli("rollout", qf, "--json", "-q")
    summary = json.loads(out)["stack"]
    assert code == 0 and summary["take_off_m"] == doc["altitudes_m"][0]
    assert summary["landing_m"] == doc["altitudes_m"][-1] == float(goal_h)
    assert summary["altitudes_flown_m"] == sorted(set(doc["altitudes_m"]))


@pytest.mark.parametrize("args, needle", [
    (["--h", "40"], "--layers and --h are exclusive"),
    (["--heatmap", "map.h5"], "--layers and --heatmap are exclusive"),
    (["--layers", "20,20"], "twice"),
    (["--start-h", "30"], "--start-h = 30"),
    (["--layers", None, "--goal-h", "40"], "--goal-h applies to a layer stack"),
    (["--layers", ",".join(str(20 + 10 * i) for i in range(17))], "at most 16 layers"),
])
def test_bad_layer_options_of_train_are_one_line(cli, tiny_toml, cache, tmp_path, args, needle):
    base = {"--layers": "20,40", "--scenario": str(tiny_toml), "--out": str(tmp_path / "r.json")}
    given = dict(zip(args[::2], args[1::2]))
    merged = {k: v for k, v in {**base, **given}.items() if v is not None}
    code, _, err = cli("train", *[x for k, v in merged.items() for x in (k, v)])
    assert code != 0 and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "r.json").exists() and not cache.exists()


# --------------------------------------------------------------------------- the default scenario


@pytest.mark.slow
@pytest.mark.parametrize("h, weights", [(20.0, "prop1"), (120.0, "prop2")])
def test_reaches_the_3d_optimum_on_the_default_scenario(shared_cache, h, weights):
    w = {"prop1": (0.025, 0.9, 0.075), "prop2": (0.04, 0.8, 0.16)}[weights]
    problem = app.prepare_stack("leuven", PAPER_ALTITUDES_M, start_h=h, goal_h=h,
                                cache_dir=shared_cache, weights=w)
    exact = plan_stack(problem.stack)
    res = train(problem.stack, seed=0, optimum=exact.metrics.objective)
    gap = res.greedy.evaluation.metrics.optimality_gap_pct
    assert res.greedy.reached and gap is not None and gap <= 1.0
    assert res.settled and gap == pytest.approx(0.0, abs=1e-9)  # settled: proven optimal
    assert res.total_steps <= 3_000_000
