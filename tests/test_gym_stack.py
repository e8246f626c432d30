"""The Gymnasium environment over a layer stack (docs/interop.md#gym): the MDP of the 3-D
Q-learning core step for step, the take-off choice, the features and the env id."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml
from naive import XorShift64Star
from test_interop import _core_random_episodes
from test_rl_stack import random_stack

from uavho.errors import ConfigError

gym = pytest.importorskip("gymnasium")
from uavho.gym import STACK_MOVE_NAMES, CargoUavEnv  # noqa: E402


@pytest.mark.parametrize("state, start_h, goal_h", [("position-cell", 40.0, 20.0),
                                                     ("position", 80.0, 80.0)])
def test_env_replays_the_3d_core_step_for_step(state, start_h, goal_h):
    stack = random_stack(grid=5, n_layers=3, seed=3, start_h=start_h, goal_h=goal_h)
    episodes, max_steps = 50, 40
    ret, steps, reached, s0, (best_p, best_k, best) = _core_random_episodes(
        stack, state, episodes, max_steps, 9)
    env = CargoUavEnv(stack, state=state, max_steps=max_steps)
    assert env.action_space.n == 10 * 2 and env.observation_space.n == env.tables.n_states
    rng = XorShift64Star(s0)
    moves = set()
    for e in range(episodes):
        obs, info = env.reset()
        assert info["altitude_m"] == start_h
        total, n = 0.0, 0
        while True:
            assert rng.uniform() < 1.0
            a = rng.below(env.action_space.n)
            obs, r, terminated, truncated, info = env.step(a)
            moves.add(info["move"])
            total += r
            n += 1
            assert env.observation_space.contains(obs)
            if terminated or truncated:
                break
        assert total == ret[e] and n == steps[e] and terminated == reached[e], e
        if terminated:
            assert info["altitude_m"] == goal_h
    assert reached.any() and not reached.all()
    assert {"climb", "descend"} <= moves


def test_layer_changes_and_their_blocked_forms():
    stack = random_stack(grid=4, n_layers=2, seed=1, start_h=20.0, goal_h=40.0, start=(0, 0),
                         goal=(0, 1))
    env = CargoUavEnv(stack)
    _, info = env.reset()
    climb, descend = STACK_MOVE_NAMES.index("climb"), STACK_MOVE_NAMES.index("descend")
    k = stack.base.top_k
    _, r, term, _, info = env.step(descend * k)  # blocked at the lowest layer: pays, stays
    assert info["blocked"] and info["layer"] == 0 and info["position"] == (0, 0)
    w_en = stack.base.weights.w_en
    assert r <= -(w_en * stack.descent_j[0] / stack.diagonal_move_j) + 1e-12
    _, r, term, _, info = env.step(climb * k)
    assert not info["blocked"] and info["layer"] == 1 and info["altitude_m"] == 40.0
    assert info["budget_length_m"] == pytest.approx(
        stack.descent_j[0] / stack.base.energy.j_per_m + stack.climb_j[0]
        / stack.base.energy.j_per_m)
    assert info["path_length_m"] == 0.0  # nothing flown horizontally yet
    _, _, term, _, info = env.step(2 * k)  # N to the drop-off at the landing layer
    assert term and info["position"] == (0, 1)
    assert info["path_length_m"] == stack.base.step_m


def test_free_take_off_is_drawn_or_chosen():
    stack = random_stack(grid=4, n_layers=3, seed=2, start_h="any", goal_h="any")
    env = CargoUavEnv(stack)
    seen = {env.reset(seed=s)[1]["layer"] for s in range(30)}
    assert seen == {0, 1, 2}
    a = [env.reset(seed=5)[1]["layer"] for _ in range(2)]
    b = [env.reset(seed=5)[1]["layer"] for _ in range(2)]
    assert a[0] == b[0]  # seeded
    assert env.reset(options={"start_h": 80.0})[1]["altitude_m"] == 80.0
    fixed = CargoUavEnv(random_stack(grid=4, n_layers=3, seed=2, start_h=40.0))
    with pytest.raises(ConfigError, match="take-off layer"):
        fixed.reset(options={"start_h": 80.0})
    with pytest.raises(ConfigError, match="reset options 'start' is not allowed"):
        env.reset(options={"start": 80.0})  # a misspelt option is not ignored
    assert env.reset(options={})[1]["steps"] == 0 == env.reset(options=None)[1]["steps"]


def test_features_see_the_layers_up_and_down():
    stack = random_stack(grid=5, n_layers=3, seed=4, start_h=40.0)
    env = CargoUavEnv(stack, observation="features")
    k = stack.base.top_k
    assert env.observation_space.shape == (6 + 11 * k,)
    obs, _ = env.reset()
    assert env.observation_space.contains(obs) and obs[5] == pytest.approx(0.5)  # layer 1 of 2
    t = env.tables
    p = int(t.starts[0])
    up = stack.top_rsrp.reshape(t.n_places, k)[p + t.n_plane]
    want = np.clip((up - stack.base.threshold_dbm) / 20.0, -1, 1)
    np.testing.assert_allclose(obs[6 + 9 * k:6 + 10 * k], want, rtol=1e-6)


def test_make_by_id_over_the_scenarios_layers(tmp_path, cache):
    import uavho.gym  # noqa: F401
    toml = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    env = gym.make("uavho/CargoUav-v0", scenario=str(toml), layers=(20, 40), start_h=40,
                   goal_h="any", top_k=2, render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert info["altitude_m"] == 40.0 and env.action_space.n == 20
    img = env.render()
    assert img.ndim == 3 and img.shape[2] == 3
    with pytest.raises(ConfigError, match="layers"):
        CargoUavEnv(scenario=str(toml), start_h=40)
    with pytest.raises(ConfigError, match="altitude_m"):
        CargoUavEnv(scenario=str(toml), layers=(20, 40), altitude_m=80)
    with pytest.raises(ConfigError, match="^layers lists 20 m twice"):
        CargoUavEnv(scenario=str(toml), layers=(20, 20))
