"""``uavho train`` / ``uavho rollout`` as a user runs them, and the training loop's edges."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml
from rl_maps import random_mission
from test_app import RUN_KEYS

from uavho.errors import ConfigError
from uavho.rl.train import DEFAULT, PAPER, AgentConfig, preset, train

W = "0.025,0.9,0.075"


@pytest.fixture
def tiny_toml(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


def test_train_writes_run_json_and_q_table_and_rollout_replays_it(cli, tiny_toml, cache, tmp_path):
    run, qf = tmp_path / "run.json", tmp_path / "q.h5"
    code, out, err = cli("train", "--weights", W, "--scenario", tiny_toml, "--episodes", "400",
                         "--epsilon-decay", "1e-4", "--max-steps", "300", "--seed", "2",
                         "--out", run, "--save-q", qf)
    assert code == 0, err
    assert "greedy rollout" in out and "best episode" in out and "ns/step" in out
    doc = json.loads(run.read_text())
    assert set(doc) == set(RUN_KEYS)
    for key in ("episodes", "total_steps", "train_seconds", "steps_per_second", "best_episode",
                "interrupted"):
        assert key in doc["training"]
    assert doc["algorithm"] == "qlearning"
    cfg = doc["config"]
    assert cfg["seed"] == 2 and cfg["agent"]["episodes"] == 400 and cfg["heatmap_key"]
    assert cfg["agent"]["epsilon_decay"] == 1e-4 and cfg["uavho_version"]
    assert len(doc["learning_curve"]["episode_return"]) == 400
    assert doc["training"]["total_steps"] == sum(doc["learning_curve"]["episode_steps"])
    assert doc["metrics"]["optimality_gap_pct"] is None or doc["metrics"]["reached"]
    with h5py.File(qf, "r") as f:
        assert f.attrs["format"] == "uavho.qtable" and f["q"].dtype == np.float32
        assert f["q"].shape == (20 * 20 * 3, 24)
    code, out2, err = cli("rollout", qf, "--out", tmp_path / "replay.json")
    assert code == 0, err
    replay = json.loads((tmp_path / "replay.json").read_text())
    assert replay["trajectory"] == doc["trajectory"] and replay["cells"] == doc["cells"]
    assert replay["metrics"] == doc["metrics"]
    assert replay["status"] == doc["status"] and set(replay) == set(RUN_KEYS)
    assert replay["config"]["heatmap_key"] == cfg["heatmap_key"]


def test_an_energy_weight_the_q_table_cannot_hold_is_one_line(cli, cache, tmp_path):
    """w_en = 1e-9 is refused on the mission (its size sets the float32 bound), after the map
    is built and cached (a note the first time), without training; the planners take it."""
    args = ["train", "--weights", "1e-9,0.5,0.5", "--out", tmp_path / "run.json"]
    cli(*args)  # builds the map
    code, out, err = cli(*args)
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "Q-learning needs w_en >= 2.2e-05 on this mission" in err and "120 moves" in err
    assert not (tmp_path / "run.json").exists()
    code, out, err = cli("plan", "--algorithm", "optimal", "--weights", "1e-9,0.5,0.5")
    assert code == 0, err


@pytest.mark.parametrize("args, words", [
    (["--weights", "0.5,0.5,0.5"], "sum to 1"),
    (["--weights", "1,0"], "three numbers"),
    (["--weights", "0,1,0"], "Q-learning needs w_en > 0"),
    (["--weights", W, "--alpha", "0"], "alpha"),
    (["--weights", W, "--discount", "1.5"], "discount"),
    (["--weights", W, "--epsilon", "0.1", "--epsilon-min", "0.2"], "--epsilon-min"),
    (["--weights", W, "--episodes", "0"], "episodes"),
    (["--weights", W, "--episodes", "many"], "auto"),
    (["--weights", W, "--state", "position"], "--replay"),
    (["--weights", W, "--max-steps", "-3"], "--max-steps"),
    (["--weights", W, "--state", "cell"], "position-cell"),
    (["--weights", W, "--preset", "fast"], "--preset"),
    (["--weights", W, "--q-init", "random"], "--q-init"),
    (["--weights", W, "--h", "500"], "--h"),
    (["--weights", W, "--seed", "-1"], "seed"),
    (["--weights", W, "--los", "magic"], "--los"),
    (["--weights", W, "--scenario", "atlantis"], "atlantis"),
    (["--weights", W, "--out", "/no/such/dir/run.json"], "--out"),
])
def test_bad_input_is_one_clear_line_and_writes_nothing(cli, cache, tmp_path, args, words):
    out_file = tmp_path / "run.json"
    extra = [] if "--out" in args else ["--out", out_file]
    code, out, err = cli("train", *args, *extra)
    assert code != 0
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and words in lines[0], err
    assert not out_file.exists()
    assert not any(cache.glob("*.h5")) if cache.exists() else True  # failed before any map


def test_rollout_rejects_a_file_that_is_not_a_q_table(cli, tmp_path):
    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f.attrs["format"] = "uavho.heatmap"
    code, _, err = cli("rollout", bad)
    assert code == 1 and "not a uavho Q-table" in err
    code, _, err = cli("rollout", tmp_path / "missing.h5")
    assert code == 1 and "does not exist" in err


def test_rollout_refuses_an_altered_q_table_and_a_map_it_was_not_trained_on(cli, tiny_toml,
                                                                             cache, tmp_path):
    folder = tmp_path / "maps"
    assert cli("build-heatmap", "--scenario", tiny_toml, "--h", "40,60", "--cache-dir",
               folder)[0] == 0
    maps = {h: next(folder.glob(f"*_h{h}m_*.h5")) for h in (40, 60)}
    qf = tmp_path / "q.h5"
    code, _, err = cli("train", "--heatmap", maps[40], "--scenario", tiny_toml, "--episodes",
                       "50", "--save-q", qf)
    assert code == 0, err
    code, _, err = cli("rollout", qf, "--heatmap", maps[60])
    assert code == 1 and f"--heatmap '{maps[60]}' is not the map" in err, err
    assert cli("rollout", qf, "--heatmap", maps[40])[0] == 0
    with h5py.File(qf, "r+") as f:
        f["q"][5, 3] = np.nan
    code, _, err = cli("rollout", qf)
    assert code == 1 and "non-finite value (nan at state 5, action 3)" in err, err
    assert len(err.strip().splitlines()) == 1


def test_a_tampered_altitude_is_refused_before_any_map_is_built(cli, tiny_toml, cache, tmp_path):
    qf = tmp_path / "q.h5"
    code, _, err = cli("train", "--scenario", tiny_toml, "--h", "40", "--episodes", "20",
                       "--save-q", qf)
    assert code == 0, err
    maps = sorted(cache.glob("*.h5"))
    with h5py.File(qf, "r+") as f:  # a settings change the key check must catch
        cfg = json.loads(f.attrs["config_json"])
        f.attrs["config_json"] = json.dumps({**cfg, "altitude_m": 41.0})
    code, out, err = cli("rollout", qf)
    assert code == 1 and err.count("\n") == 1 and out == ""
    assert "is no longer the one it was trained on" in err
    assert sorted(cache.glob("*.h5")) == maps  # no 41 m map was built to find that out


@pytest.mark.parametrize("key, value, words", [
    ("top_k", 99, "(config.top_k = 99 is out of range"),
    ("los_mode", "unknown", "(config.los_mode = 'unknown' is not allowed"),
    ("threshold_dbm", 5000.0, "(config.threshold_dbm = 5000.0 is out of range"),
    ("w_en", 0.5, "(config weights 0.5,0.9,0.075 sum to 1.475"),
    ("step_m", 7.0, "its stored config.step_m = 7 is not the 20 m step of its map"),
])
def test_a_stored_setting_is_named_as_the_table_s_not_as_an_option(cli, tiny_toml, cache,
                                                                   tmp_path, key, value, words):
    qf = tmp_path / "q.h5"
    assert cli("train", "--scenario", tiny_toml, "--episodes", "20", "--save-q", qf)[0] == 0
    with h5py.File(qf, "r+") as f:
        f.attrs["config_json"] = json.dumps({**json.loads(f.attrs["config_json"]), key: value})
    code, out, err = cli("rollout", qf)
    assert code == 1 and err.count("\n") == 1 and out == "" and words in err, err
    assert "--" not in err.split("train it again")[0]  # no option the user did not give


def test_a_table_of_a_scenario_file_given_relative_replays_from_another_folder(
        cli, tiny_toml, cache, tmp_path, monkeypatch):
    monkeypatch.chdir(tiny_toml.parent)
    assert cli("train", "--scenario", tiny_toml.name, "--episodes", "20", "--save-q",
               "q.h5")[0] == 0
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    code, _, err = cli("rollout", tmp_path / "q.h5")
    assert code == 0, err


def test_ctrl_c_between_chunks_keeps_what_was_learned():
    mission = random_mission(grid=8, seed=0)
    cfg = AgentConfig(episodes=100, chunk_episodes=10, max_steps=100)
    seen = []

    def progress(p):
        seen.append(p)
        if p["episodes"] >= 30:
            raise KeyboardInterrupt

    res = train(mission, cfg, seed=0, progress=progress)
    assert res.interrupted and res.episodes_done == 30 and len(res.curve.episode_return) == 30
    full = train(mission, cfg, seed=0)
    assert not full.interrupted
    np.testing.assert_array_equal(res.curve.episode_steps, full.curve.episode_steps[:30])
    assert [p["episodes"] for p in seen] == [10, 20, 30]
    assert 0.0 <= seen[0]["reached_share"] <= 1.0 and seen[0]["total"] == 100


def test_presets_are_the_documented_values():
    assert (PAPER.alpha, PAPER.discount, PAPER.epsilon, PAPER.epsilon_min, PAPER.episodes,
            PAPER.top_k, PAPER.q_init, PAPER.replay, PAPER.stop) == (
        0.01, 0.9, 0.99, 0.01, 10_000, 3, "zero", "none", "episodes")
    assert (DEFAULT.alpha, DEFAULT.discount, DEFAULT.q_init, DEFAULT.replay, DEFAULT.epsilon,
            DEFAULT.epsilon_min, DEFAULT.epsilon_decay, DEFAULT.episodes, DEFAULT.max_steps,
            DEFAULT.stop) == (1.0, 1.0, "relaxed", "sweep", 0.02, 0.0, 1e-7, 30_000, 2000,
                              "converged")
    assert preset("paper") is PAPER and preset("default") is DEFAULT
    with pytest.raises(ConfigError, match="paper"):
        preset("fastest")
    with pytest.raises(ConfigError, match="unknown agent setting"):
        DEFAULT.replace(gamma=0.5)


def test_mission_and_agent_must_agree_on_k():
    mission = random_mission(grid=6, k=2)
    with pytest.raises(ConfigError, match="top_k"):
        train(mission, AgentConfig(top_k=3), seed=0)


def test_episodes_auto_stops_when_the_rollout_settles(cli, tiny_toml, cache, tmp_path):
    run = tmp_path / "run.json"
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", "auto", "--out", run)
    assert code == 0, err
    assert "the greedy rollout settled" in out and "warning" not in err
    doc = json.loads(run.read_text())
    tr = doc["training"]
    assert tr["settled"] and tr["converged_episode"] == tr["episodes"] < 30_000
    assert tr["converged_episode"] % 100 == 0 and tr["planning_updates"] > 0
    assert doc["metrics"]["optimality_gap_pct"] == 0.0
    assert len(doc["learning_curve"]["episode_return"]) == tr["episodes"]
    # the paper preset with auto: with α = 0.01 nothing settles; it runs to its cap and says so
    code, out, err = cli("train", "--scenario", tiny_toml, "--preset", "paper", "--episodes",
                         "auto", "--max-steps", "50", "--out", run)
    assert code == 0, err
    tr = json.loads(run.read_text())["training"]
    assert tr["converged_episode"] is None and tr["episodes"] == 10_000
    assert err.count("warning:") == 1 and ("not settled" in err or "does not reach" in err)


def test_episodes_auto_n_stops_when_settled_and_never_runs_past_n(cli, tiny_toml, cache,
                                                                   tmp_path):
    from uavho.rl.train import REFERENCE_STATES, episode_cap
    run = tmp_path / "run.json"
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", "auto:5000",
                         "--out", run)
    assert code == 0, err
    doc = json.loads(run.read_text())
    tr, agent = doc["training"], doc["config"]["agent"]
    assert tr["settled"] and tr["converged_episode"] == tr["episodes"] < 5000
    assert agent["stop"] == "converged" and agent["episodes"] == 5000 and not agent["scale_cap"]
    # cut at N on a run that cannot settle in N: says so, and offers a larger cap
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", " AUTO:3 ",
                         "--q-init", "zero", "--out", run)
    assert code == 0, err
    assert json.loads(run.read_text())["training"]["episodes"] == 3
    assert "--episodes auto:6" in err and err.count("warning:") == 1
    # N is the cap on every problem; plain auto scales its cap with the states
    fixed = DEFAULT.replace(episodes=1000, scale_cap=False)
    assert episode_cap(fixed, 10 * REFERENCE_STATES) == 1000
    assert episode_cap(fixed.replace(scale_cap=True), 10 * REFERENCE_STATES) == 10_000
    for bad in ("auto:0", "auto:", "auto:1.5", "auto:\u0663", "auto:many", "autox:5"):
        code, _, err = cli("train", "--scenario", tiny_toml, "--episodes", bad, "--out", run)
        assert code == 1 and err.count("\n") == 1 and "episodes" in err, (bad, err)


def test_a_policy_that_does_not_reach_says_what_to_change(cli, tiny_toml, cache):
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", "1", "--q-init", "zero")
    assert code == 0, err
    assert "does not reach the drop-off" in err and "--episodes auto" in err
    assert err.count("warning:") == 1
    # a setting that more episodes cannot fix is named, with its fix
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", "2", "--q-init", "zero",
                         "--discount", "0.5")
    assert code == 0, err
    assert "--discount 0.5 < 1" in err and "try --discount 1" in err
    # auto cannot stop early without a proof: it says so instead of claiming convergence
    code, out, err = cli("train", "--scenario", tiny_toml, "--episodes", "auto",
                         "--discount", "0.999", "--max-steps", "200")
    assert code == 0, err
    assert "settled" not in out and "may not be optimal" in err
    # a step limit below the shortest path is refused before training
    code, out, err = cli("train", "--scenario", tiny_toml, "--max-steps", "3")
    assert code == 1 and "--max-steps = 3 is too small" in err and err.count("\n") == 1


def test_sweep_counts_runs_that_did_not_reach(cli, tiny_toml, cache, tmp_path):
    code, out, err = cli("sweep", "--scenario", tiny_toml, "--altitudes", "40", "--algorithms",
                         "qlearning", "--seeds", "2", "--episodes", "1", "--jobs", "1",
                         "--presets", "paper",
                         "--weights", W, "--no-report", "--out", tmp_path / "s")
    assert code == 0, err
    assert "0/2" in out  # the reached column counts runs
    # paper-preset runs: more episodes are no cure (its rollout still loops at 50 000)
    assert "2 runs did not reach the drop-off" in err and "--preset default" in err


def test_sweep_takes_the_agent_options_of_train(cli, tiny_toml, cache, tmp_path):
    out = tmp_path / "s"
    code, _, err = cli("sweep", "--scenario", tiny_toml, "--state", "position", "--out", out)
    assert code == 1 and err.count("\n") == 1 and "--replay" in err and not out.exists()
    code, o, err = cli("sweep", "--scenario", tiny_toml, "--altitudes", "40", "--algorithms",
                       "qlearning", "--seeds", "1", "--weights", W, "--episodes", "20",
                       "--discount", "0.9", "--no-report", "--out", out)
    assert code == 0, err
    assert "Prop. 1 (discount=0.9)" in o


def _result(reached=True, feasible=True, interrupted=False, done=300, status="reached",
            layers=None, gap=None, settled=False, allowed=30_000, states=150 * 150 * 3):
    from types import SimpleNamespace as NS
    metrics = NS(feasible=feasible, battery_pct=101.7, optimality_gap_pct=gap)
    return NS(greedy=NS(reached=reached, status=status,
                        evaluation=NS(metrics=metrics, layers=layers)),
              interrupted=interrupted, episodes_done=done, converged_episode=None,
              settled=settled, episodes_allowed=allowed, q=np.zeros((states, 1), np.float32))


def test_the_warnings_give_advice_that_fits_the_run():
    from uavho.cli.train import _warnings
    over = _warnings(DEFAULT, _result(feasible=False), "default")
    assert len(over) == 1 and "exceeds the energy budget (battery 101.7 %)" in over[0]
    assert "more" not in over[0] and "uavho plan --algorithm optimal" in over[0]
    assert "state (i, j, k)" in over[0]
    over3d = _warnings(DEFAULT, _result(feasible=False, layers=[0, 1]), "default")
    assert "state (l, i, j, k)" in over3d[0]
    # over the budget, and no path is within it: the exact planner cannot help either
    for layers in (None, [0, 1]):
        lost = _warnings(DEFAULT, _result(feasible=False, layers=layers), "default",
                         feasible=False)
        assert len(lost) == 1 and "no path is within it (the exact planner finds none)" in lost[0]
        assert "uavho plan" not in lost[0] and "raise the budget" in lost[0]
    # the paper preset: more episodes do not help it, the default preset does
    paper = _warnings(PAPER, _result(reached=False, status="loop", done=10_000), "paper")
    assert "--preset default" in paper[0] and "more episodes" not in paper[0]
    # cut short: run what was asked for, not twice what was done
    cut = _warnings(DEFAULT, _result(reached=False, status="loop", interrupted=True, done=900),
                    "default")
    assert "letting it run its 30000 episodes" in cut[0] and "1800" not in cut[0]
    # no path within the energy budget at all: no number of episodes helps
    none = _warnings(DEFAULT, _result(reached=False, status="loop"), "default", feasible=False)
    assert "no path does within the energy budget" in none[0] and "episodes" not in none[0]
    # a budget that binds: the state does not hold the energy spent, episodes do not help
    tight = _warnings(DEFAULT, _result(reached=False, status="loop"), "default", binding=True)
    assert "within the energy budget, which binds" in tight[0]
    assert "more episodes are unlikely to help" in tight[0] and "--episodes" not in tight[0]
    # auto cut at its cap: a larger cap that keeps the early stop (auto:N), not N exact episodes
    short = _warnings(DEFAULT.replace(episodes=500), _result(reached=False, status="loop",
                                                             done=500, allowed=500), "default")
    assert "more episodes (e.g. --episodes auto:1000)" in short[0]
    # ... unless the early stop cannot act (β < 1): then exactly more episodes
    disc = _warnings(DEFAULT.replace(episodes=500, discount=0.9),
                     _result(reached=False, status="loop", done=500, allowed=500), "default")
    assert "(e.g. --episodes 1000)" in disc[0] and "auto:" not in disc[0]
    # an explicit count at or above what auto allows: auto is no advice, more episodes are
    explicit = DEFAULT.replace(episodes=60_000, stop="episodes")
    loop = _warnings(explicit, _result(reached=False, status="loop", done=60_000), "default")
    assert "more episodes (e.g. --episodes 120000)" in loop[0] and "auto" not in loop[0]
    few = _warnings(DEFAULT.replace(episodes=500, stop="episodes"),
                    _result(reached=False, status="loop", done=500), "default")
    assert "--episodes auto (train until the greedy rollout settles, at most 30000 episodes " \
        "here)" in few[0]
    big = _warnings(DEFAULT.replace(episodes=60_000, stop="episodes"),
                    _result(reached=False, status="loop", done=60_000, states=4 * 150 * 150 * 5),
                    "default")  # a 4-layer stack with K = 5: auto allows 200 000
    assert "at most 200000 episodes here" in big[0]
    # an explicit count that reached without settling, far from the optimum: said, with the gap
    far = _warnings(explicit, _result(done=60_000, gap=407.3), "default")
    assert len(far) == 1 and "had not settled after 60000 episodes: its J is 407.3 % above" in \
        far[0] and "--episodes 120000" in far[0]
    assert _warnings(explicit, _result(done=60_000, gap=0.0), "default") == []
    cap = _warnings(DEFAULT, _result(done=200_000, gap=43.7, allowed=200_000), "default")
    assert "after the 200000 episodes allowed: its J is 43.7 % above" in cap[0]
    assert "allow more (e.g. --episodes auto:400000)" in cap[0]


def test_rollout_of_a_table_whose_heatmap_file_moved_or_was_tampered_with(cli, tiny_toml, cache,
                                                                          tmp_path):
    code, _, err = cli("build-heatmap", "--scenario", tiny_toml, "--h", "40")
    assert code == 0, err
    mapfile = tmp_path / "map.h5"
    mapfile.write_bytes(next(cache.glob("*.h5")).read_bytes())
    qf = tmp_path / "q.h5"
    code, _, err = cli("train", "--heatmap", mapfile, "--episodes", "50", "--save-q", qf,
                       "--start", "30,30", "--goal", "370,350")
    assert code == 0, err
    kept = mapfile.read_bytes()
    code, _, err = cli("rollout", qf, "--out", mapfile)  # the map the table names: an input
    assert code == 1 and err.count("\n") == 1 and mapfile.read_bytes() == kept, err
    assert "is the command's input (the table's heatmap file)" in err
    mapfile.rename(tmp_path / "moved.h5")
    code, _, err = cli("rollout", qf)
    assert code == 1 and err.count("\n") == 1, err
    assert "which is no longer there: give it with --heatmap FILE" in err
    assert cli("rollout", qf, "--heatmap", tmp_path / "moved.h5")[0] == 0
    with h5py.File(qf, "r+") as f:  # the redundant root key no longer the config's
        f.attrs["heatmap_key"] = "0" * 64
    code, _, err = cli("rollout", qf, "--heatmap", tmp_path / "moved.h5")
    assert code == 1 and "is damaged: its heatmap_key attribute differs" in err
    with h5py.File(qf, "r+") as f:  # a start off the map, named as the table's, not --start
        cfg = json.loads(f.attrs["config_json"])
        f.attrs["heatmap_key"] = cfg["heatmap_key"]
        f.attrs["config_json"] = json.dumps({**cfg, "start": [500, 500]})
    code, _, err = cli("rollout", qf, "--heatmap", tmp_path / "moved.h5")
    assert code == 1 and "its stored warehouse [500, 500] is not a grid point" in err
    assert "--start" not in err
