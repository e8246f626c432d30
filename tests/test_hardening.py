"""Attacks on the whole tool (issue 7): hostile input, degenerate worlds, concurrency, kills.

Quick attacks run in every CI run; the long kill schedule is marked ``slow`` (run by .ci/run too).
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import random
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavho.config import UavConfig, scenario_from_dict
from uavho.errors import ConfigError
from uavho.mission import build_mission
from uavho.planners import optimal_objective, plan
from uavho.rl.train import preset, train

ROOT = Path(__file__).resolve().parent.parent
HOSTILE_NUMBERS = ["nan", "inf", "-inf", "1e400", "-1e400", "", " ", "abc", "0x10", "1,2,3",
                   "--", "1e308", "-1e308", "None", "[]", "40;80"]

# --------------------------------------------------------------------------- hostile input


def _one_clean_line(code, err):
    assert code != 0
    assert err.count("\n") == 1, err
    assert "Traceback" not in err and err.startswith("uavho: error:")


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(["--h", "--threshold", "--top-k", "--weights", "--start", "--goal"]),
       value=st.sampled_from(HOSTILE_NUMBERS) | st.floats(allow_nan=True, allow_infinity=True)
       .filter(lambda v: not (1.5 < v <= 300)).map(repr))
def test_plan_rejects_hostile_numbers(cli, tmp_path, option, value):
    base = tmp_path / uuid.uuid4().hex  # hypothesis reuses tmp_path across examples
    out = base / "run.json"
    base.mkdir()
    args = ["plan", "--algorithm", "optimal", "--h", "40", "--out", out, "--cache-dir",
            base / "cache"]
    if option == "--h":
        args[4] = value
    else:
        args += [option, value]
    if option == "--threshold":
        try:
            if -200 <= float(value) <= 50:
                return  # a valid threshold: not an attack
        except ValueError:
            pass
    code, _, err = cli(*args)
    _one_clean_line(code, err)
    assert not out.exists() and not (base / "cache").exists()


SWEEP_ATTACKS = [(option, value) for option, values in {
    "--altitudes": ["nan", "inf", "", "abc", "40,", ",", "40,40", "0", "-1", "1e308", "1e400",
                    "40;80", ",".join(["40"] * 1000), "300.5"],
    "--thresholds": ["nan", "-inf", "", "abc", "-65,-65", "1e308", "51", "-201"],
    "--seeds": ["0", "-1", "0.5", "1e12", "", "abc", "1,1", "nan", "10001"],
    "--algorithms": ["", "astar", "shortest,shortest", ",", "qlearning,"],
    "--weights": ["1,2,3", "nan,0.5,0.5", "0.5,0.5", "", "-0.1,1,0.1", "inf,0,0"],
    "--jobs": ["0", "-1", "1e12", "abc", "", "257"],
    "--episodes": ["0", "-5", "abc", "1e12", ""],
    "--top-k": ["0", "65", "abc", "", "-3"],
    "--preset": ["fast", "", "default,paper"],
}.items() for value in values]


@pytest.mark.parametrize("option,value", SWEEP_ATTACKS)
def test_sweep_rejects_hostile_lists(cli, tmp_path, option, value):
    base = tmp_path / "attack"
    out = base / "sweep"
    code, _, err = cli("sweep", "--out", out, "--cache-dir", base / "cache", option, value)
    _one_clean_line(code, err)
    assert not base.exists()


def _paths(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        else:
            yield prefix + (k,)


_SCENARIO = small_scenario_dict()
_FIELDS = sorted(set(_paths({k: v for k, v in _SCENARIO.items() if k != "sites"}))) + [
    ("sites", 0, k) for k in _SCENARIO["sites"][0]]


@settings(max_examples=150, deadline=None)
@given(path=st.sampled_from(_FIELDS),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
                       st.text(max_size=8), st.booleans(), st.lists(st.integers(), max_size=3),
                       st.none(), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2)),
       extra_key=st.booleans())
def test_scenario_fields_either_load_or_name_the_problem(path, value, extra_key):
    """Any value in any field: the scenario loads, or one ConfigError line — never a crash."""
    d = copy.deepcopy(_SCENARIO)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is None:
        node.pop(path[-1])
    else:
        node[path[-1]] = value
    if extra_key:
        node["surprise"] = 1
    try:
        scenario_from_dict(d)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc)
    else:
        assert not extra_key


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300) | st.text(max_size=300))
def test_garbage_scenario_files_are_config_errors(tmp_path_factory, blob):
    from uavho.config import load_scenario
    path = tmp_path_factory.mktemp("toml") / "garbage.toml"
    if isinstance(blob, str):
        path.write_text(blob, encoding="utf-8")
    else:
        path.write_bytes(blob)
    with pytest.raises(ConfigError):
        load_scenario(str(path))


def test_paths_that_do_not_exist_or_cannot_be_written(cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    cases = [
        ["build-heatmap", "--scenario", tmp_path / "nope.toml"],
        ["plan", "--algorithm", "shortest", "--h", "40", "--out", blocker / "run.json"],
        ["plan", "--algorithm", "shortest", "--h", "40", "--out", tmp_path / "no" / "run.json"],
        ["train", "--weights", "0.025,0.9,0.075", "--out", tmp_path / "no" / "run.json"],
        ["rollout", tmp_path / "missing.h5"],
        ["sweep", "--out", blocker],
        ["build-heatmap", "--cache-dir", blocker / "c"],
    ]
    for args in cases:
        code, _, err = cli(*args)
        _one_clean_line(code, err)


# --------------------------------------------------------------------------- degenerate worlds

S = 20.0


def _at(i, j):
    return ((i + 0.5) * S, (j + 0.5) * S)


def _mission(rsrp, start=(0, 0), goal=None, k=3, uav=UavConfig()):
    n = rsrp.shape[0]
    goal = goal or (n - 1, n - 1)
    return build_mission(np.asarray(rsrp, np.float32), step_m=S, altitude_m=80.0, top_k_cells=k,
                         threshold_dbm=-65.0, start_m=_at(*start), goal_m=_at(*goal), uav=uav)


def _rng_map(n=10, m=4, seed=0, mean=-65.0):
    return np.random.default_rng(seed).normal(mean, 5.0, (n, n, m))


WORLDS = {
    "no coverage": lambda: _mission(np.full((10, 10, 4), -120.0)),
    "full coverage": lambda: _mission(_rng_map(mean=-30.0)),
    "single cell": lambda: _mission(_rng_map(m=1)),
    "K larger than M": lambda: _mission(_rng_map(m=2), k=5),
    "start next to goal": lambda: _mission(_rng_map(), start=(4, 4), goal=(5, 5)),
    "goal boxed in by holes": lambda: _mission(np.where(
        (np.add.outer(np.arange(10), np.arange(10)) >= 14)[:, :, None] &
        (np.add.outer(np.arange(10), np.arange(10)) <= 16)[:, :, None], -120.0, -40.0)
        * np.ones((1, 1, 3))),
}


@pytest.mark.parametrize("world", list(WORLDS))
def test_degenerate_worlds_give_honest_results(world):
    m = WORLDS[world]()
    opt = optimal_objective(m)
    assert opt is not None and opt > 0
    evs = {a: plan(m, a, opt) for a in ("shortest", "rsrp", "optimal")}
    res = train(m, preset("default").replace(top_k=m.top_k, episodes=2000), seed=0, optimum=opt)
    evs["qlearning"] = res.greedy.evaluation
    for name, ev in evs.items():
        assert ev.metrics.feasible
        if name != "qlearning" or res.greedy.reached:
            assert ev.metrics.reached and ev.metrics.objective >= opt - 1e-9
            assert ev.metrics.optimality_gap_pct >= -1e-9
    assert evs["optimal"].metrics.objective == pytest.approx(opt)
    if world == "no coverage":
        assert evs["optimal"].metrics.disconnectivity_pct == 100.0
        assert evs["optimal"].metrics.handoffs == 0
    if world == "full coverage":
        assert evs["optimal"].metrics.disconnectivity_pct == 0.0
    if world == "K larger than M":
        assert m.top_k == 2
    if world == "goal boxed in by holes":  # the ring of holes must be crossed: one step at least
        assert evs["optimal"].metrics.outage_waypoints_pct > 0


def test_an_energy_budget_too_small_for_any_path_is_reported_infeasible():
    m = _mission(_rng_map(), uav=UavConfig(energy_budget_kj=3.0))  # E_A < the octile path
    assert m.energy.max_path_m < 9 * math.sqrt(2) * S
    assert optimal_objective(m) is None
    ev = plan(m, "optimal")
    assert not ev.metrics.feasible and ev.extra["budget"] == "infeasible"
    assert ev.metrics.optimality_gap_pct is None
    for algo in ("shortest", "rsrp"):
        assert not plan(m, algo).metrics.feasible
    res = train(m, preset("default").replace(episodes=200), seed=0)
    # every episode is truncated by the budget before it can reach the drop-off
    assert res.best is None and not res.curve.episode_reached.any()


# --------------------------------------------------------------------------- concurrency and kills


def _env(cache):
    return {**os.environ, "UAVHO_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}


def test_a_second_sweep_on_the_same_out_refuses_while_the_first_runs(tmp_path, cache):
    tiny = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    out = tmp_path / "s"
    args = [sys.executable, "-m", "uavho", "sweep", "--scenario", str(tiny), "--altitudes",
            "40,80", "--seeds", "4", "--episodes", "30000", "--jobs", "1", "--out", str(out)]
    first = subprocess.Popen(args, cwd=ROOT, env=_env(cache), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / ".lock").exists() and time.time() < deadline and first.poll() is None:
        time.sleep(0.01)
    second = subprocess.run(args + ["--resume"], cwd=ROOT, env=_env(cache), capture_output=True,
                            text=True)
    first.wait(timeout=300)
    assert first.returncode == 0, first.stderr.read()
    assert second.returncode == 1 and "another sweep" in second.stderr
    assert second.stderr.count("\n") == 1


def test_a_build_killed_mid_write_is_rebuilt_not_read(tmp_path):
    """SIGKILL a heatmap build at seeded random moments; the next load is a valid map."""
    from uavho.store import load_or_build, read_heatmap
    tiny = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    cache = tmp_path / "cache"
    rng = random.Random(7)
    args = [sys.executable, "-m", "uavho", "build-heatmap", "--scenario", str(tiny), "--h",
            "20,40,80,120", "--force"]
    for _ in range(4):
        p = subprocess.Popen(args, cwd=ROOT, env=_env(cache), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, 1.5))
        p.send_signal(signal.SIGKILL)
        p.wait()
        for f in cache.glob("*.h5"):  # whatever is there under a final name is whole
            read_heatmap(f)
    from uavho.config import load_scenario
    sc = load_scenario(str(tiny))
    for h in (20.0, 40.0, 80.0, 120.0):
        hm, _ = load_or_build(sc, h, cache_dir=cache)
        read_heatmap(hm.path, expect_key=hm.key)


@pytest.mark.slow
def test_sweep_killed_at_twenty_moments_then_resumed(tmp_path, cache):
    """A seeded schedule of 20 SIGKILLs, each followed by --resume: the final tables equal an
    uninterrupted sweep's, with no run missing and none recorded twice."""
    import csv
    tiny = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    base = [sys.executable, "-m", "uavho", "sweep", "--scenario", str(tiny), "--altitudes",
            "20,40,80,120", "--seeds", "6", "--episodes", "20000", "--jobs", "2"]
    ref = tmp_path / "ref"
    r = subprocess.run(base + ["--out", str(ref)], cwd=ROOT, env=_env(cache), capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "killed"
    rng = random.Random(2024)
    resume = []
    counts = []

    def recorded():
        return len(list((out / "records").glob("*.json"))) if (out / "records").is_dir() else 0

    for _ in range(20):
        before = recorded()
        p = subprocess.Popen(base + ["--out", str(out)] + resume, cwd=ROOT, env=_env(cache),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        # a seeded moment after this process has recorded at least one new run (so that the
        # schedule lands mid-way however fast or slow the machine is)
        deadline = time.time() + 120
        while recorded() <= before and p.poll() is None and time.time() < deadline:
            time.sleep(0.005)
        time.sleep(rng.uniform(0.0, 0.4))
        with contextlib.suppress(ProcessLookupError):  # it may have finished the whole sweep
            os.killpg(p.pid, signal.SIGKILL)  # the sweep and its workers, as in a power cut
        p.wait()
        counts.append(recorded())
        resume = ["--resume"] if (out / "sweep.json").exists() else []
    r = subprocess.run(base + ["--out", str(out)] + resume, cwd=ROOT, env=_env(cache),
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr

    def rows(d):
        with open(d / "runs.csv") as f:
            return [{k: v for k, v in row.items() if k != "train_seconds"}
                    for row in csv.DictReader(f)]
    got, want = rows(out), rows(ref)
    assert len({g["run_id"] for g in got}) == len(got) == len(want)
    assert got == want
    # the schedule really interrupted the sweep mid-way, again and again
    assert len({c for c in counts if 0 < c < len(want)}) >= 3, counts


@pytest.mark.slow
def test_a_large_world_builds_and_trains_within_its_memory_bound():
    """J = 600 with 128 cells (a 184 MB tensor): one altitude builds and the default agent trains
    in a fresh process whose peak memory grows by at most 3.5x the tensor (README, Reliability)."""
    import json
    r = subprocess.run([sys.executable, str(ROOT / "tests" / "large_world.py"), "2000"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["grid"] == 600 and got["cells"] == 128 and got["steps"] > 0
    assert got["peak_increment"] <= 3.5 * got["tensor_bytes"], got


def test_file_mistakes_say_what_to_do(cli, tmp_path):
    np.save(tmp_path / "measured.npy", np.zeros((4, 4, 2), np.float32))
    for args, needle in [
        (["plan", "--algorithm", "optimal", "--heatmap", tmp_path / "nofile.h5"], "does not exist"),
        (["plan", "--algorithm", "optimal", "--heatmap", tmp_path / "measured.npy"],
         "uavho import-heatmap"),
        (["train", "--weights", "0.025,0.9,0.075", "--out", tmp_path / "x.h5", "--save-q",
          tmp_path / "x.h5"], "same file"),
    ]:
        code, _, err = cli(*args)
        _one_clean_line(code, err)
        assert needle in err
    assert not (tmp_path / "x.h5").exists()


TRAIN_OPTIONS = ["--h", "--threshold", "--top-k", "--weights", "--episodes", "--alpha",
                 "--discount", "--epsilon", "--max-steps", "--seed", "--start", "--goal"]


@pytest.mark.parametrize("value", HOSTILE_NUMBERS)
@pytest.mark.parametrize("option", TRAIN_OPTIONS)
def test_train_rejects_hostile_numbers(cli, tmp_path, option, value):
    out, q = tmp_path / "run.json", tmp_path / "q.h5"
    code, _, err = cli("train", option, value, "--out", out, "--save-q", q, "--cache-dir",
                       tmp_path / "cache")
    _one_clean_line(code, err)
    assert not out.exists() and not q.exists() and not (tmp_path / "cache").exists()


@pytest.mark.parametrize("value", HOSTILE_NUMBERS)
@pytest.mark.parametrize("option", ["--h", "--step", "--origin", "--threshold"])
def test_import_heatmap_rejects_hostile_numbers(cli, tmp_path, option, value):
    np.save(tmp_path / "m.npy", np.full((4, 4, 1), -70.0, np.float32))
    args = {"--h": "80", "--step": "20"}
    args[option] = value
    code, _, err = cli("import-heatmap", tmp_path / "m.npy", *[a for kv in args.items()
                                                                for a in kv],
                       "--out", tmp_path / "out.h5")
    _one_clean_line(code, err)
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize("kind", ["missing", "folder", "fifo", "device", "text", "empty"])
def test_rollout_and_report_reject_hostile_paths(cli, tmp_path, kind):
    p = tmp_path / "thing"
    if kind == "folder":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "device":
        p = Path("/dev/zero")
    elif kind == "text":
        p.write_text("not a table\n")
    elif kind == "empty":
        p.write_bytes(b"")
    code, _, err = cli("rollout", p, "--out", tmp_path / "ro.json")
    _one_clean_line(code, err)
    assert not (tmp_path / "ro.json").exists()
    code, _, err = cli("report", p)
    _one_clean_line(code, err)
