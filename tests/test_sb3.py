"""stable-baselines3 on uavho's Gymnasium environment: ``make_vec_env`` by env id, and the deep-RL
benchmark ``docs/deep_rl.py`` on a tiny map imported with ``uavho import-heatmap``, its optimum
and Q-learning rows checked against uavho's planner and agent called directly.

Skipped without stable-baselines3 (``pip install 'uavho[sb3]'`` after a CPU build of torch,
docs/install.md#sb3); CI installs both."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed: pip "
                    "install 'uavho[sb3]' after a CPU build of torch (docs/install.md#sb3)")

import torch  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402

import uavho.gym  # noqa: E402
from uavho import interop, store  # noqa: E402
from uavho.config import load_scenario  # noqa: E402
from uavho.mission import MOVE_DI, MOVE_DJ, mission_from_heatmap  # noqa: E402
from uavho.planners import plan  # noqa: E402
from uavho.rl.train import DEFAULT, train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
# one thread: as fast for these tiny networks, reproducible, and no OpenMP pool in the test process
torch.set_num_threads(1)
START_M, GOAL_M = (30.0, 30.0), (130.0, 110.0)  # grid points (0, 0) and (5, 4) of the crop


def _script():
    spec = importlib.util.spec_from_file_location("deep_rl", ROOT / "docs" / "deep_rl.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["deep_rl"] = mod
    spec.loader.exec_module(mod)
    return mod


deep_rl = _script()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 6 x 6 x 3 crop, south-west corner (20, 20) m, of a seeded 8 x 8 map with a weak band,
    imported by the benchmark's own path (crop to .npy, ``uavho import-heatmap``)."""
    tmp = tmp_path_factory.mktemp("sb3")
    rng = np.random.default_rng(7)
    rsrp = (-62.0 + 4.0 * rng.standard_normal((8, 8, 3))).astype(np.float32)
    rsrp[3:5, 1:6, :] -= 12.0  # a weak band across the direct route
    np.save(tmp / "base.npy", rsrp)
    base = interop.import_heatmap(tmp / "base.npy", altitude_m=80.0, step_m=20.0)
    corner = deep_rl.crop_to_npy(base, (20.0, 20.0), 6, tmp / "crop.npy")
    h5 = deep_rl.import_heatmap(tmp / "crop.npy", tmp / "crop.h5", altitude_m=80.0, step_m=20.0,
                                origin_m=corner)
    return h5, rsrp[1:7, 1:7, :]


def test_make_vec_env_by_id_steps_truncates_and_renders(tiny):
    h5, _ = tiny
    vec = make_vec_env(uavho.gym.ENV_ID, n_envs=2, seed=0, env_kwargs={
        "heatmap": str(h5), "start_m": START_M, "goal_m": GOAL_M, "observation": "features",
        "max_steps": 5, "render_mode": "rgb_array"})
    try:
        k = 3
        obs = vec.reset()
        assert obs.shape == (2, 5 + 9 * k) and obs.dtype == np.float32
        assert vec.action_space.n == 8 * k
        west = 1 * k  # move W at rank 0: blocked at the west border, so the UAV stays put
        for _ in range(5):
            obs, reward, done, infos = vec.step(np.array([west, west]))
            assert obs.shape == (2, 5 + 9 * k) and reward.shape == (2,) and done.shape == (2,)
            assert all(info["blocked"] and info["position"] == (0, 0) for info in infos)
        assert done.all()  # the env's own step limit, reported as a time limit
        assert all(info["TimeLimit.truncated"] and "terminal_observation" in info
                   for info in infos)
        img = vec.render()
        assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and img.std() > 0
    finally:
        vec.close()


def test_the_benchmark_rows_against_uavho_s_planner_and_agent(tiny):
    h5, crop = tiny
    hm = store.read_heatmap(h5)
    np.testing.assert_array_equal(hm.rsrp, crop)  # the crop went through import-heatmap intact
    assert hm.attrs["source"] == "imported" and tuple(hm.attrs["origin_m"]) == (20.0, 20.0)
    mission = mission_from_heatmap(hm, load_scenario("leuven"), start_m=START_M, goal_m=GOAL_M)
    best = plan(mission, "optimal").metrics
    agent = train(mission, DEFAULT, seed=3, optimum=best.objective)

    rows = deep_rl.compare(h5, start_m=START_M, goal_m=GOAL_M, steps=1_200, seconds=60, seed=3,
                           max_steps=40)
    assert [r["method"] for r in rows] == ["optimal", "Q-learning", "DQN", "PPO"]
    opt, ql = rows[0], rows[1]
    assert opt["reached"] and opt["J"] == best.objective and opt["gap_pct"] == 0.0
    assert (opt["handoffs"], opt["energy_kj"]) == (best.handoffs, best.energy_kj)
    assert ql["J"] == agent.greedy.evaluation.metrics.objective
    assert ql["train_steps"] == agent.total_steps and ql["reached"] == agent.greedy.reached
    for r in rows:
        assert set(r) == {"method", "reached", "status", "J", "gap_pct", "handoffs",
                          "disconnectivity_pct", "energy_kj", "waypoints", "train_steps",
                          "wall_s"}
        assert isinstance(r["reached"], bool) and r["status"] in (
            "reached", "loop", "step-limit", "energy")
        assert r["reached"] == (r["status"] == "reached")
        assert r["wall_s"] >= 0 and r["waypoints"] >= 1 and math.isfinite(r["J"])
        if r["reached"]:  # nothing beats the exact optimum
            assert r["J"] >= best.objective - 1e-9
            assert r["gap_pct"] == pytest.approx(100 * (r["J"] / best.objective - 1), abs=1e-9)
    for r in rows[2:]:
        assert r["train_steps"] >= 1_200  # the step budget, not the minute, ended training
    text = deep_rl.table(rows)
    assert text.count("\n") == 5 and "| optimal | yes |" in text


def test_the_greedy_rollout_measures_a_policy_exactly(tiny):
    """The optimal plan replayed as a policy through the env gives the optimum's row; a policy
    that never moves is a loop after one step: the rollout can tell right from wrong."""
    h5, _ = tiny
    hm = store.read_heatmap(h5)
    mission = mission_from_heatmap(hm, load_scenario("leuven"), start_m=START_M, goal_m=GOAL_M)
    best = plan(mission, "optimal")
    k = mission.top_k
    moves = {(int(di), int(dj)): m for m, (di, dj) in enumerate(zip(MOVE_DI, MOVE_DJ))}
    actions = iter(moves[tuple(int(v) for v in b - a)] * k + int(r) for a, b, r in
                   zip(best.trajectory[:-1], best.trajectory[1:], best.ranks[1:]))
    env = uavho.gym.CargoUavEnv(mission, observation="features", max_steps=40)
    ev, status = deep_rl.greedy_rollout(env, lambda _obs: next(actions), mission,
                                        best.metrics.objective, 40)
    assert status == "reached" and ev.metrics.objective == best.metrics.objective
    np.testing.assert_array_equal(ev.trajectory, best.trajectory)
    ev, status = deep_rl.greedy_rollout(env, lambda _obs: 1 * k, mission, None, 40)
    assert status == "loop" and not ev.metrics.reached and ev.metrics.waypoints == 2
