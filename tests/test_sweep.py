"""Sweeps: expansion, determinism across executors, durable records, resume, bad input."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import dead_pid, small_scenario_dict, write_scenario_toml

import uavho.sweep.runner as runner
from uavho import store
from uavho.config import PAPER_ALTITUDES_M, PAPER_WEIGHTS, load_scenario
from uavho.errors import ConfigError, DataError
from uavho.files import _host
from uavho.report import write_report
from uavho.store import load_or_build
from uavho.sweep import RUN_COLUMNS, TIMING_COLUMNS, SweepConfig, SweepDir, load_sweep, run_sweep

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def tiny(tmp_path):
    return str(write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict()))


def tiny_config(scenario, **kw) -> SweepConfig:
    base = dict(scenario=scenario, altitudes_m=(40.0, 80.0), seeds=(0, 1), episodes=3000)
    base.update(kw)
    return SweepConfig(**base)


def _rows(path):
    with open(Path(path) / "runs.csv") as f:
        return list(csv.DictReader(f))


def _without_timings(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


# --------------------------------------------------------------------------- expansion


def test_default_sweep_is_the_papers_fig3_setup():
    cfg = SweepConfig()
    runs = cfg.expand()
    assert cfg.altitudes_m == PAPER_ALTITUDES_M and cfg.thresholds_dbm == (-65.0,)
    labels = {r.label for r in runs}
    assert labels == {"Sh. Path", "RSRP", "Prop. 1", "Prop. 2", "Optimal"}
    # per altitude and weight set: 3 deterministic runs + 5 seeds of Q-learning
    assert len(runs) == 4 * 2 * (3 + 5)
    q = [r for r in runs if r.algorithm == "qlearning"]
    assert {(r.w_en, r.w_sig, r.w_ho) for r in q} == {w.as_tuple() for w in PAPER_WEIGHTS.values()}
    assert all(r.preset == "default" for r in q)


def test_run_ids_are_stable_and_distinct():
    a, b = SweepConfig().expand(), SweepConfig().expand()
    assert [r.run_id for r in a] == [r.run_id for r in b]
    assert len({r.run_id for r in a}) == len(a)
    both = SweepConfig(presets=("default", "paper"), seeds=(0,)).expand()
    assert {r.label for r in both if r.algorithm == "qlearning"} == {
        "Prop. 1", "Prop. 2", "Prop. 1 (paper)", "Prop. 2 (paper)"}


def test_expansion_counts():
    cfg = SweepConfig(altitudes_m=(40.0,), thresholds_dbm=(-65.0, -70.0),
                      weights=((0.1, 0.8, 0.1),), algorithms=("shortest", "qlearning"),
                      seeds=(0, 1, 2))
    runs = cfg.expand()
    assert len(runs) == 2 * (1 + 3)
    assert {r.label for r in runs} == {"Sh. Path", "w=(0.1,0.8,0.1)"}


@pytest.mark.parametrize("kw,needle", [
    (dict(altitudes_m=(40.0, 40.0)), "twice"),
    (dict(altitudes_m=(0.5,)), "altitudes_m = 0.5 is out of range"),
    (dict(altitudes_m=()), "empty"),
    (dict(weights=((0.5, 0.5, 0.5),)), "sum"),
    (dict(weights=((0.025, 0.9, 0.075), (0.0, 0.5, 0.5))), "Q-learning needs w_en > 0"),
    (dict(weights=((0.3333333, 0.3333333, 0.3333334), (0.3333334, 0.3333333, 0.3333333))),
     "read alike to 6 significant digits \\(0.333333,0.333333,0.333333\\)"),
    # near a paper set, a custom one would pass for it (its label, w=(0.025,0.9,0.075))
    (dict(weights=((0.025, 0.9, 0.075), (0.0250000001, 0.8999999999, 0.075))),
     "read alike to 6 significant digits \\(0.025,0.9,0.075\\)"),
    (dict(thresholds_dbm=(-65.0, -65.0000001)), "would both show as -65 dBm"),
    (dict(algorithms=("dijkstra",)), "algorithms = 'dijkstra' is not allowed"),
    (dict(algorithms=("optimal", "qlearning"), associations=("strongest", "a3")),
     "apply to the baselines"),
    (dict(seeds=(-1,)), "seeds = -1 is out of range"),
    (dict(seeds=tuple(range(100_000))), "seeds lists 100000 seeds; at most 10000"),  # at once
    (dict(seeds=(1.0,)), "seeds = 1.0 is not allowed: it must be an integer"),
    (dict(presets=("fast",)), "presets = 'fast' is not allowed"),
    (dict(top_k=0), "top_k = 0 is out of range"),
    (dict(episodes=10**9), "episodes = 1000000000 is out of range: allowed is \\[1, 100000000\\]"),
])
def test_bad_sweep_configs(kw, needle):
    with pytest.raises(ConfigError, match=needle):
        SweepConfig(**kw)


def test_a_sweep_without_qlearning_takes_a_zero_energy_weight():
    cfg = SweepConfig(weights=((0.0, 0.5, 0.5),), algorithms=("shortest", "optimal"))
    assert cfg.weights == ((0.0, 0.5, 0.5),)


# --------------------------------------------------------------------------- running


def test_an_energy_weight_the_learner_cannot_hold_is_refused_before_any_run(tiny, tmp_path,
                                                                             cache):
    cfg = tiny_config(tiny, weights=((1e-9, 0.5, 0.5 - 1e-9),))
    with pytest.raises(ConfigError, match="float32 Q-table cannot hold a smaller energy term"):
        run_sweep(cfg, tmp_path / "s")
    assert not (tmp_path / "s" / "sweep.json").exists()
    # the planners take it
    res = run_sweep(tiny_config(tiny, weights=cfg.weights, algorithms=("shortest", "optimal")),
                    tmp_path / "p")
    assert res.ran == 2 * 2 and not res.interrupted


def test_a_step_limit_below_the_farthest_mission_is_refused_before_any_run(tiny, tmp_path,
                                                                           cache, cli):
    cfg = tiny_config(tiny, agent=(("max_steps", 5),))
    with pytest.raises(ConfigError, match="max_steps = 5 is too small: the drop-off is"):
        run_sweep(cfg, tmp_path / "s")
    assert not (tmp_path / "s" / "sweep.json").exists()
    code, _, err = cli("sweep", "--scenario", tiny, "--max-steps", "5", "--missions", "2",
                       "--min-separation", "200", "--out", tmp_path / "c")
    assert code == 1 and err.count("\n") == 1
    assert "--max-steps = 5 is too small: the farthest mission's drop-off is" in err
    assert not (tmp_path / "c").exists()
    res = run_sweep(tiny_config(tiny, agent=(("max_steps", 5),),
                                algorithms=("shortest", "optimal")), tmp_path / "p")
    assert res.ran == res.total > 0 and not res.interrupted  # the planners have no step limit


def test_serial_and_two_workers_give_identical_tables(tiny, tmp_path, cache):
    cfg = tiny_config(tiny)
    a = run_sweep(cfg, tmp_path / "serial", jobs=1, keep_workers=True)
    b = run_sweep(cfg, tmp_path / "parallel", jobs=2, keep_workers=True)
    assert a.workers is None  # no worker processes to keep
    try:  # the report drawn by the kept workers: the same files as drawn here
        assert b.workers is not None
        handed = []

        class Counted:  # the executor, counting what is handed to it
            def submit(self, fn, *args):
                handed.append(args[2])
                return b.workers.executor.submit(fn, *args)

        ra, rb = write_report(a.path), write_report(b.path, executor=Counted())
    finally:
        b.workers.close()
    assert list(ra.figures) == list(rb.figures) and len(ra.figures) >= 5
    assert sorted(handed) == sorted(rb.figures)  # every figure drawn by a worker
    for name, path in ra.figures.items():
        assert path.read_bytes() == rb.figures[name].read_bytes(), name
    text = ra.report.read_text().replace(str(a.path), str(b.path))
    assert text.replace("report: serial", "report: parallel") == rb.report.read_text()
    assert a.ran == b.ran == len(cfg.expand()) and not a.interrupted
    ra, rb = _rows(a.path), _rows(b.path)
    assert list(ra[0]) == RUN_COLUMNS
    assert _without_timings(ra) == _without_timings(rb)
    for name in ("summary.csv", "summary.md", "runs.h5"):
        assert (a.path / name).exists()
    assert (a.path / "summary.md").read_text().startswith("| algorithm")
    # every run reached the goal on this easy map, and Q-learning reports its gap
    assert all(r["reached"] == "True" for r in ra)
    assert all(r["optimality_gap_pct"] != "" for r in ra)


def test_a_worker_builds_each_mission_and_learner_start_once(tiny, tmp_path, cache,
                                                              monkeypatch):
    """The seeds and planners of one altitude share its mission (top-K tables) and the seeds
    their learner's tables and initial Q-table; the results are those of runs that build their
    own (the serial and two-worker tables agree, above; here against a sweep without caches)."""
    app_mod, rl_mod = runner.app, runner.rl_train
    calls = {"mission": 0, "tables": 0}

    def counting(name, fn):
        def wrapped(*a, **kw):
            calls[name] += 1
            return fn(*a, **kw)
        return wrapped

    cfg = tiny_config(tiny, seeds=(0, 1, 2))
    runner._mission_of.cache_clear()
    runner._learner_start.cache_clear()
    monkeypatch.setattr(app_mod, "make_mission", counting("mission", app_mod.make_mission))
    monkeypatch.setattr(rl_mod, "build_tables", counting("tables", rl_mod.build_tables))
    cached = run_sweep(cfg, tmp_path / "cached", jobs=1)
    rows = _rows(cached.path)
    problems = {(r["altitude_m"], r["w_en"], r["w_sig"]) for r in rows}
    missions = {(r["altitude_m"], r["w_en"], r["w_sig"], r["top_k"]) for r in rows}
    assert len(rows) > len(missions) > len(problems)  # runs share missions, at two K
    # before the runs: one check per altitude and one optimum per problem; then the runs (one
    # worker, in this process) build one mission per altitude, weight set and K, not one per run
    assert calls["mission"] == len(cfg.altitudes_m) + len(problems) + len(missions)
    assert calls["tables"] == len(problems)  # the learner's: once per problem, not per seed
    monkeypatch.setattr(runner, "_mission_of", runner._mission_of.__wrapped__)
    monkeypatch.setattr(runner, "_learner_start", runner._learner_start.__wrapped__)
    fresh = run_sweep(cfg, tmp_path / "fresh", jobs=1)
    assert _without_timings(_rows(cached.path)) == _without_timings(_rows(fresh.path))


@pytest.mark.parametrize("resume", [True, False])
def test_resume_runs_only_what_is_missing(tiny, tmp_path, cache, resume):
    """--resume, or the same sweep again (as a build tool), runs only what is missing."""
    cfg = tiny_config(tiny)
    full = run_sweep(cfg, tmp_path / "full", jobs=1)
    part = tmp_path / "part"
    first = run_sweep(cfg, part, jobs=1)
    victims = sorted((part / "records").glob("*.json"))[:3]
    for v in victims:
        v.unlink()  # as if these three had been in flight when the sweep was killed
    again = run_sweep(cfg, part, jobs=1, resume=resume)
    assert again.ran == 3 and again.done_before == first.ran - 3 and not again.interrupted
    assert _without_timings(_rows(part)) == _without_timings(_rows(full.path))
    complete = run_sweep(cfg, part, jobs=1, resume=resume)
    assert complete.ran == 0 and complete.done_before == first.ran
    assert _without_timings(_rows(part)) == _without_timings(_rows(full.path))


def test_ctrl_c_inside_training_does_not_record_a_half_trained_run(tiny, tmp_path, cache,
                                                                   monkeypatch):
    import importlib
    # the module (uavho.rl.train is also a function)
    rl_train = importlib.import_module("uavho.rl.train")
    real = rl_train.train

    def interrupted_train(mission, config, seed=0, progress=None, **kw):
        def ctrl_c(info):  # Ctrl-C (or SIGTERM, which the CLI turns into it) after one chunk
            raise KeyboardInterrupt
        return real(mission, config.replace(chunk_episodes=100), seed, progress=ctrl_c, **kw)

    cfg = tiny_config(tiny, altitudes_m=(40.0,), algorithms=("shortest", "qlearning"))
    monkeypatch.setattr(rl_train, "train", interrupted_train)
    res = run_sweep(cfg, tmp_path / "s", jobs=1)
    assert res.interrupted and res.ran == 1  # Prop. 1's Sh. Path ran; its first Q-learning did not
    assert {r["algorithm"] for r in _rows(res.path)} == {"shortest"}
    monkeypatch.setattr(rl_train, "train", real)
    again = run_sweep(cfg, tmp_path / "s", jobs=1, resume=True)
    rows = _rows(again.path)
    assert again.ran == 5 and len(rows) == 6
    assert all(int(r["episodes"]) == 3000 for r in rows if r["algorithm"] == "qlearning")


@pytest.mark.parametrize("kw,needle", [
    (dict(start_m=(5000.0, 10.0)), "start_m"),
    (dict(start_m=(30.0, 30.0), goal_m=(35.0, 35.0)), "same grid point"),
    (dict(top_k=9), "top_k = 9"),
])
def test_mission_mistakes_are_caught_before_anything_is_written(tiny, tmp_path, cache, kw, needle):
    out = tmp_path / "s"
    with pytest.raises(ConfigError, match=needle):
        run_sweep(tiny_config(tiny, **kw), out, jobs=1)
    assert not out.exists()


def test_resume_refuses_runs_recorded_on_another_map(tmp_path, cache):
    d = small_scenario_dict()
    toml = write_scenario_toml(tmp_path / "tiny.toml", d)
    cfg = tiny_config(str(toml), algorithms=("shortest", "optimal"))
    out = tmp_path / "s"
    run_sweep(cfg, out, jobs=1)
    sorted((out / "records").glob("*.json"))[0].unlink()
    d["radio"]["tx_power_dbm"] = 31.0  # the user edits the scenario between crash and resume
    write_scenario_toml(toml, d)
    with pytest.raises(ConfigError, match="not the one the recorded runs used"):
        run_sweep(cfg, out, jobs=1, resume=True)
    # nor another mission or UAV: in no map's key, they would pool two experiments in a table
    for part, change, needle in (
            ("scenario", {"warehouse_m": [150.0, 90.0]},
             r"the recorded runs flew from \(30, 30\) m to \(370, 350\) m, and the scenario's "
             r"warehouse and drop-off are now \(150, 90\)"),
            ("uav", {"rotor_radius_m": 0.5}, r"the scenario's UAV changed since the recorded "
                                             r"runs \(rotor_radius_m\)")):
        edited = small_scenario_dict()
        edited.setdefault(part, {}).update(change)
        write_scenario_toml(toml, edited)
        with pytest.raises(ConfigError, match=needle):
            run_sweep(cfg, out, jobs=1, resume=True)
    # a folder of an older uavho (no uav in sweep.json): its records' speed and budget are checked
    doc = json.loads((out / "sweep.json").read_text())
    del doc["uav"]
    (out / "sweep.json").write_text(json.dumps(doc))
    write_scenario_toml(toml, {**small_scenario_dict(), "uav": {"speed_mps": 20.0}})
    with pytest.raises(ConfigError, match=r"UAV changed since the recorded runs \(speed_mps\)"):
        run_sweep(cfg, out, jobs=1, resume=True)
    write_scenario_toml(toml, small_scenario_dict())  # undone: the resume finishes
    assert run_sweep(cfg, out, jobs=1, resume=True).ran == 1
    # what is no change: a UAV setting one uavho records and another does not; records of an
    # older uavho without the mission columns (nothing to compare: resumed as before)
    doc = json.loads((out / "sweep.json").read_text())
    doc["uav"]["a_later_setting"] = 1.0
    (out / "sweep.json").write_text(json.dumps(doc))
    victims = sorted((out / "records").glob("*.json"))
    victims[0].unlink()
    for path in victims[1:]:
        rec = json.loads(path.read_text())
        for k in ("start_x", "start_y", "goal_x", "goal_y"):
            del rec["row"][k]
        path.write_text(json.dumps(rec))
    assert run_sweep(cfg, out, jobs=1, resume=True).ran == 1
    # a killed writer's temporary record is cleaned by a resume that has nothing to write there
    stale = out / "records" / f".0123456789abcdef.json.{_host()}-{dead_pid()}.abcd1234.tmp"
    stale.write_text("{")
    assert run_sweep(cfg, out, jobs=1, resume=True).ran == 0 and not stale.exists()


def test_a_damaged_record_stops_the_resume_and_is_kept(tiny, tmp_path, cache):
    cfg = tiny_config(tiny, algorithms=("shortest", "optimal"))
    out = tmp_path / "s"
    run_sweep(cfg, out, jobs=1)
    victim = sorted((out / "records").glob("*.json"))[0]
    victim.write_text(victim.read_text()[:40])  # torn by a disk fault
    (out / "runs.csv").write_text("garbage")  # derived data damaged too
    with pytest.raises(DataError, match="damaged"):
        run_sweep(cfg, out, jobs=1, resume=True)
    assert len(victim.read_text()) == 40  # the record is reported, never silently overwritten
    victim.unlink()  # the user moves it away, as the message says
    again = run_sweep(cfg, out, jobs=1, resume=True)
    assert again.ran == 1 and len(_rows(out)) == len(cfg.expand())


def test_resume_checks_the_folder_as_the_report_does(tiny, tmp_path, cache):
    """A resume reads the folder with the report's checks (uavho.sweep.folder): a record that is
    valid JSON but damaged, a file of no run of the sweep, a foreign sweep.json; one line each."""
    cfg = tiny_config(tiny, algorithms=("shortest",), altitudes_m=(40.0,))
    out = tmp_path / "s"
    run_sweep(cfg, out, jobs=1)
    victim = sorted((out / "records").glob("*.json"))[0]
    good = json.loads(victim.read_text())
    for damaged, needle in [({k: v for k, v in good.items() if k != "row"}, "no 'row'"),
                            ({**good, "cells": good["cells"][:-1]}, "different lengths"),
                            ({**good, "run_id": "0" * 16}, "does not match its file name")]:
        victim.write_text(json.dumps(damaged))
        with pytest.raises(DataError, match=needle) as err:
            run_sweep(cfg, out, jobs=1, resume=True)
        assert victim.name in str(err.value) and "\n" not in str(err.value)
    victim.write_text(json.dumps(good))
    stray = out / "records" / "0123456789abcdef.json"
    stray.write_text("{}")
    with pytest.raises(DataError, match=r"no run of this sweep \(0123456789abcdef\.json\)"):
        run_sweep(cfg, out, jobs=1, resume=True)
    stray.unlink()
    assert run_sweep(cfg, out, jobs=1, resume=True).ran == 0
    (out / "sweep.json").write_text('{"format": "something.else"}')
    with pytest.raises(DataError, match="sweep.json is damaged.*'something.else'.*another --out"):
        run_sweep(cfg, out, jobs=1, resume=True)


def test_out_holding_another_sweep_is_refused(tiny, tmp_path, cache):
    out = tmp_path / "s"
    run_sweep(tiny_config(tiny, algorithms=("shortest",)), out, jobs=1)
    before = sorted(p.name for p in (out / "records").iterdir())
    other = tiny_config(tiny, algorithms=("shortest",), altitudes_m=(40.0,))
    for resume in (False, True):
        with pytest.raises(ConfigError, match="altitudes_m"):
            run_sweep(other, out, jobs=1, resume=resume)
    assert sorted(p.name for p in (out / "records").iterdir()) == before


def test_a_running_sweep_holds_the_folder(tiny, tmp_path, cache):
    sdir = SweepDir(tmp_path / "locked")
    with sdir.lock():
        with pytest.raises(ConfigError, match="another sweep"):
            with SweepDir(tmp_path / "locked").lock():
                pass
    # a sweep killed while holding the lock does not hold it forever
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; sys.path.insert(0, {!r})\n"
         "from uavho.sweep import SweepDir\n"
         "with SweepDir({!r}).lock():\n    print('locked', flush=True); time.sleep(60)"
         .format(str(ROOT), str(tmp_path / "locked"))], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(ConfigError, match=f"pid {holder.pid}"):
        with sdir.lock():
            pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with sdir.lock():
        pass


def test_sigkill_then_resume_gives_the_uninterrupted_tables(tiny, tmp_path, cache):
    """A sweep process killed with SIGKILL mid-way, then resumed: same tables, no run twice."""
    cfg_args = ["sweep", "--scenario", tiny, "--altitudes", "40,80", "--seeds", "3",
                "--episodes", "20000", "--jobs", "1"]
    ref = tmp_path / "ref"
    code = subprocess.run([sys.executable, "-m", "uavho", *cfg_args, "--out", str(ref)],
                          capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "UAVHO_CACHE_DIR": str(cache)})
    assert code.returncode == 0, code.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "uavho", *cfg_args, "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "UAVHO_CACHE_DIR": str(cache)})
    records = out / "records"
    deadline = time.time() + 120
    while time.time() < deadline and (not records.is_dir()
                                      or len(list(records.glob("*.json"))) < 4):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_killed = len(list(records.glob("*.json")))
    total = len(_rows(ref))
    assert 0 < n_killed < total, "the kill should land mid-way"
    res = subprocess.run([sys.executable, "-m", "uavho", *cfg_args, "--out", str(out), "--resume"],
                         capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "UAVHO_CACHE_DIR": str(cache)})
    assert res.returncode == 0, res.stderr
    rows = _rows(out)
    assert len(rows) == total and len({r["run_id"] for r in rows}) == total
    assert _without_timings(rows) == _without_timings(_rows(ref))


def test_dask_local_cluster_gives_the_same_table(tiny, tmp_path, cache):
    distributed = pytest.importorskip("distributed")
    cfg = tiny_config(tiny, seeds=(0,))
    local = run_sweep(cfg, tmp_path / "local", jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_sweep(cfg, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert _without_timings(_rows(remote.path)) == _without_timings(_rows(local.path))


# --------------------------------------------------------------------------- sweep state
# never mixed, lost or stuck: the folder and its lock, maps replaced mid-way, signals, kills


def planners_config(scenario, **kw) -> SweepConfig:
    """Planners only: 8 runs (4 with one altitude) in well under a second once the maps exist."""
    return tiny_config(scenario, algorithms=("shortest", "optimal"), **kw)


def _uavho(*args) -> list[str]:
    return [sys.executable, "-m", "uavho", *map(str, args)]


def _recorded(out) -> int:
    records = Path(out) / "records"
    return len(list(records.glob("*.json"))) if records.is_dir() else 0


def _wait_for_records(proc, out, n, timeout=120.0) -> None:
    deadline = time.time() + timeout
    while _recorded(out) < n and proc.poll() is None and time.time() < deadline:
        time.sleep(0.002)
    assert _recorded(out) >= n and proc.poll() is None, "the sweep should still be running"


@pytest.mark.parametrize("dangling", [False, True])
def test_a_symlinked_lock_file_is_refused_and_its_target_kept(cli, tiny, tmp_path, cache,
                                                              dangling):
    out, victim = tmp_path / "s", tmp_path / "precious.txt"
    out.mkdir()
    if not dangling:
        victim.write_text("precious\n")
    (out / ".lock").symlink_to(victim)
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
                       "shortest", "--jobs", "1", "--no-report", "--out", out)
    assert code == 1 and "symbolic link" in err and err.count("\n") == 1, err
    assert victim.read_text() == "precious\n" if not dangling else not victim.exists()
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


@pytest.mark.parametrize("other", ["finished", "writing"])
def test_two_sweeps_racing_for_one_new_folder_one_wins(tiny, tmp_path, cache, monkeypatch,
                                                       other):
    """Sweep B finds --out new, and while it builds its maps sweep A takes the folder (and
    finishes, or still writes): B is refused with one line and A's sweep stays whole."""
    out = tmp_path / "s"
    a, b = planners_config(tiny, altitudes_m=(40.0,)), planners_config(tiny)
    real, holding = runner._heatmaps, contextlib.ExitStack()

    def a_meanwhile(cfg, *args, **kw):
        if cfg == b and not (out / ".lock").exists():
            if other == "finished":
                run_sweep(a, out, jobs=1)
            else:
                holding.enter_context(SweepDir(out).lock())
        return real(cfg, *args, **kw)

    monkeypatch.setattr(runner, "_heatmaps", a_meanwhile)
    needle = "holds another sweep" if other == "finished" else f"another sweep \\(pid {os.getpid()}"
    with holding, pytest.raises(ConfigError, match=needle) as err:
        run_sweep(b, out, jobs=1)
    assert "\n" not in str(err.value)
    if other == "finished":
        won = load_sweep(out)
        assert won.config == a and won.complete and len(_rows(out)) == len(a.expand())
    else:
        assert sorted(p.name for p in out.iterdir()) == [".lock"]


@pytest.mark.parametrize("jobs, swap_after", [(1, 1), (2, 0)])
def test_a_map_replaced_while_the_sweep_runs_fails_the_run_and_mixes_nothing(tiny, tmp_path,
                                                                             cache, jobs,
                                                                             swap_after):
    """The 80 m cache file moved under the 40 m name mid-way (after one run, or before any on two
    workers): the next run refuses its map, the sweep stops with one line, every recorded row
    carries its own altitude's key, and a resume rebuilds the maps and finishes."""
    cfg = planners_config(tiny)
    sc = load_scenario(tiny)
    maps = {h: load_or_build(sc, h)[0] for h in cfg.altitudes_m}

    def swap(done, total, info):
        if done == swap_after and Path(maps[80.0].path).exists():
            os.replace(maps[80.0].path, maps[40.0].path)

    out = tmp_path / "s"
    with pytest.raises(DataError, match=r"failed: heatmap file .*(holds another configuration|"
                                        r"moved or deleted).*--resume") as err:
        run_sweep(cfg, out, jobs=jobs, progress=swap)
    assert "\n" not in str(err.value)
    rows = _rows(out)  # the tables of what was recorded
    assert len(rows) == swap_after == _recorded(out)
    warnings = []
    again = run_sweep(cfg, out, jobs=1, on_warning=warnings.append)
    assert again.ran == len(cfg.expand()) - swap_after
    assert any("holds another configuration" in w for w in warnings)  # checked, then rebuilt
    rows = _rows(out)
    assert len(rows) == len(cfg.expand())
    assert all(r["heatmap_key"] == maps[float(r["altitude_m"])].key for r in rows)


def test_tables_that_fail_part_way_name_only_the_ones_not_written(cli, tiny, tmp_path, cache,
                                                                   monkeypatch):
    import errno

    import uavho.sweep.stats as stats

    def full(path, records):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(stats, "write_runs_h5", full)
    out = tmp_path / "s"
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
                       "shortest,optimal", "--jobs", "1", "--no-report", "--out", out)
    assert code == 1 and err.count("\n") == 1, err
    assert ("recorded in " + str(out / "records") + " and their tables written except runs.h5 "
            "(No space left on device); with space again") in err
    assert (out / "runs.csv").is_file() and not (out / "runs.h5").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_optima_are_computed_acts_after_that_one(cli, tiny, tmp_path, cache,
                                                                    monkeypatch, sig):
    """A sweep of many missions computes thousands of optima before its first run: a signal
    acts after the one in progress, not after all of them."""
    from uavho import planners
    real, calls = planners.optimal_objective, []

    def signalled(mission):
        calls.append(mission)
        if len(calls) == 3:
            os.kill(os.getpid(), sig)
        return real(mission)

    monkeypatch.setattr(planners, "optimal_objective", signalled)
    out = tmp_path / "s"
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--missions", "12",
                       "--algorithms", "shortest,optimal", "--jobs", "1", "--out", out)
    assert code == (143 if sig == signal.SIGTERM else 130), err
    assert len(calls) == 3  # (of 24: 12 missions x 2 weight sets)
    assert "0 of 48 runs are recorded" in err and (out / "sweep.json").is_file()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_tables_are_written_does_not_lose_them(cli, tiny, tmp_path, cache,
                                                                  monkeypatch, sig):
    real = runner.write_tables

    def signalled(sdir, specs):  # Ctrl-C or SIGTERM right after the last run was recorded
        os.kill(os.getpid(), sig)
        return real(sdir, specs)

    monkeypatch.setattr(runner, "write_tables", signalled)
    out = tmp_path / "s s"  # a path the printed command must quote
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
                       "shortest,optimal", "--jobs", "1", "--out", out, "-q")
    assert code == (143 if sig == signal.SIGTERM else 130), err  # handed on after the tables
    assert len(_rows(out)) == 4 and (out / "runs.h5").is_file() and (out / "summary.md").is_file()
    assert (f"interrupted: all 4 runs are recorded and their tables written to {out}; the report "
            f"was not drawn: uavho report '{out}'") in err  # said even with --quiet


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_after_the_last_run_leaves_the_tables_and_says_so(tiny, tmp_path, cache, sig):
    """The real thing: the signal lands right after the last record appears (while the tables
    are written, or the report drawn)."""
    out = tmp_path / "s"
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40",
                                   "--algorithms", "shortest,optimal", "--jobs", "1", "--out",
                                   out), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    _wait_for_records(proc, out, 4)
    proc.send_signal(sig)
    for _ in range(10 if sig == signal.SIGTERM else 0):  # a batch system may send several
        time.sleep(0.02)
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == (128 + sig if sig != signal.SIGINT else 130), err  # SIGHUP: 129
    assert len(_rows(out)) == 4 and (out / "runs.h5").is_file()
    assert f"interrupted: all 4 runs are recorded and their tables written to {out}" in err


def test_ctrl_c_mid_way_then_the_printed_command_finishes_the_sweep(tiny, tmp_path, cache):
    out = tmp_path / "s"
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40",
                                   "--algorithms", "shortest,qlearning", "--seeds", "2",
                                   "--episodes", "10000", "--jobs", "2", "--out", out),
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    _wait_for_records(proc, out, 1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    n = _recorded(out)
    assert proc.returncode == 130 and 0 < n < 6, err
    assert len(_rows(out)) == n
    assert f"interrupted: {n} of 6 runs are recorded and their tables written to {out}" in err
    printed = re.search(r"finish with: uavho (.*)$", err, re.MULTILINE).group(1)
    assert printed == f"sweep --out {out} --resume"
    done = subprocess.run(_uavho(*printed.split(), "--no-report"), cwd=ROOT,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert f"{6 - n} runs this time, {n} already recorded, 6 in all" in done.stderr
    assert len(_rows(out)) == 6


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(stat.parent.name))
    return kids


def _running(pid: int) -> bool:  # a zombie nobody reaps has died
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_pool_whose_start_a_signal_stopped_closes_quietly(monkeypatch):
    """A SIGTERM inside the start of the pool's thread (it lands anywhere): the pool is closed
    with the sweep's other ends, and closing it raised 'cannot join thread before it is
    started' (a 69-line traceback, exit 1, instead of one line and 143)."""
    import threading
    pool = runner.LocalPool(1)

    def stopped(self):
        raise KeyboardInterrupt
    monkeypatch.setattr(threading.Thread, "start", stopped)
    with pytest.raises(KeyboardInterrupt):
        pool.executor.submit(int)
    monkeypatch.undo()
    procs = list(pool.executor._processes.values())
    assert len(procs) == 1  # the worker it had started
    pool.close(stop=True)
    procs[0].join(10)
    assert procs[0].exitcode is not None  # is ended


_BIG_RESULT = """
import os, signal, sys, time
import uavho.sweep.runner as r

def big(path):
    data = b"x" * (256 << 20)
    open(path, "w").close()
    return data

def stop(*_):  # as the command's handler: raises
    raise KeyboardInterrupt

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, stop)
    for i, delay in enumerate((0.35, 0.5, 0.65)):
        marker = f"{sys.argv[1]}.{i}"
        pool = r.LocalPool(1, fork=sys.argv[2] == "fork")
        if pool.executor is None:  # a forked pool starts here (a spawned one on the submit
            pool.warm_up(None)  # below: warm_up would start it without this script's big)
        pool.executor.submit(big, marker)
        while not os.path.exists(marker):
            time.sleep(0.001)
        time.sleep(delay)  # the worker pickles and writes its 256 MB result now
        pool.close(stop=True)
        print("closed", delay, flush=True)
"""


@pytest.mark.parametrize("start", ["spawn", "fork"])
def test_stopping_a_worker_while_it_sends_its_result_does_not_hang(tmp_path, start):
    """Ctrl-C stops the workers with SIGTERM; one that is writing its result to the pool's pipe
    finishes the write first (else the half-written message hangs the sweep's shutdown) — also
    a worker forked from the sweep, which took over its handler of SIGTERM."""
    script = tmp_path / "big.py"
    script.write_text(_BIG_RESULT)
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "marker"), start],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("closed") == 3
    assert "Traceback" not in done.stderr, done.stderr


_FORKED = """
import os, sys, time
from pathlib import Path
import uavho.sweep.runner as r
from uavho.config import load_scenario
from uavho.store import load_or_build
from uavho.sweep import SweepConfig, SweepDir, run_sweep

from probe import reads  # (a module of its own: spawned workers start without this script)

def sweep(scenario, out, h):
    cfg = SweepConfig(scenario=scenario, altitudes_m=(h,), seeds=(0, 1), episodes=400,
                      algorithms=("shortest", "qlearning"))
    res = run_sweep(cfg, out, jobs=2, keep_workers=True)
    try:  # the workers kept for the report: the sweep's lock is not theirs
        ex = res.workers.executor
        meet = out.with_name(out.name + "-meet")
        meet.mkdir()
        answers = [f.result() for f in [ex.submit(reads, str(meet)) for _ in range(2)]]
        assert len({pid for pid, _ in answers}) == 2, answers  # both workers
        read = sum(n for _, n in answers)
        print("fork" if res.workers.forked else "spawn", SweepDir(out).writer(), len(res.rows),
              "read" if read else "shared", flush=True)
    finally:
        res.workers.close()

if __name__ == "__main__":
    scenario, out, step = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
    if step == "cold":  # its map is built here
        sweep(scenario, out / "cold", 40.0)
    else:
        print(r._fork_safe(), flush=True)
        sweep(scenario, out / "warm", 40.0)  # read from the cache
        load_or_build(load_scenario(scenario), 80.0)  # built with Numba's threads
        print(r._fork_safe(), flush=True)
        sweep(scenario, out / "after", 80.0)
"""


def test_a_warm_sweep_forks_its_workers_and_a_process_with_numba_threads_spawns_them(
        tiny, tmp_path, cache):
    """Workers forked from a sweep that read its maps start with its library, kernels and maps
    (no import, no load, no read: about a second of two cores); a sweep that builds a map,
    whose parallel kernels start Numba's threads (which a fork would copy broken), spawns them.
    Either way the same tables, and the kept workers do not hold the sweep folder's lock."""
    script = tmp_path / "forked.py"
    script.write_text(_FORKED)
    (tmp_path / "probe.py").write_text(
        "import os, time\nimport uavho.sweep.runner as r\n\ndef reads(meet):\n"
        "    open(os.path.join(meet, str(os.getpid())), 'w').close()\n"
        "    end = time.monotonic() + 60  # each worker takes one: both wait for the other\n"
        "    while len(os.listdir(meet)) < 2 and time.monotonic() < end:\n"
        "        time.sleep(0.01)\n"
        "    return os.getpid(), r._read_map_file.cache_info().misses\n")

    def step(name):
        done = subprocess.run([sys.executable, str(script), tiny, str(tmp_path), name],
                              capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert done.returncode == 0, done.stderr
        return done.stdout.split()

    assert step("cold") == ["spawn", "None", "6", "read"]
    assert step("warm") == ["True", "fork", "None", "6", "shared",
                            "False", "spawn", "None", "6", "read"]
    assert _without_timings(_rows(tmp_path / "cold")) == _without_timings(_rows(tmp_path / "warm"))


_SIGNALLED_AT_BIRTH = """
import os, signal, sys
import uavho.sweep.runner as r

def stop(*_):  # as the command's handler: raises
    raise KeyboardInterrupt

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, stop)
    forked = 0
    for _ in range(int(sys.argv[1])):
        pool = r.LocalPool(2, fork=True)
        pool.warm_up(None)
        procs = list(pool.executor._processes.values())
        for p in procs:  # the moment they are born: before their initializer, or in it
            os.kill(p.pid, signal.SIGTERM)
        for p in procs:
            p.join(30)
        forked += pool.forked
        pool.close(stop=True)
    print(forked, flush=True)
"""


_UNGUARDED = """
import sys, threading, time
from uavho.sweep import SweepConfig, run_sweep

threading.Thread(target=time.sleep, args=(600,), daemon=True).start()  # (so: spawned)
cfg = SweepConfig(scenario=sys.argv[1], altitudes_m=(40.0,), seeds=(0, 1), episodes=300,
                  algorithms=("shortest", "qlearning"))
res = run_sweep(cfg, sys.argv[2], jobs=2)
print(res.ran, res.interrupted, flush=True)
"""


def test_a_script_without_a_main_guard_can_run_a_sweep_on_spawned_workers(tiny, tmp_path,
                                                                            cache):
    """The spawn start method imports the calling script in every worker: unguarded, its
    ``run_sweep`` ran once more in each, which died, and the sweep stopped saying its workers
    had been killed. The workers need only uavho: they start without the script."""
    _warm(tiny, 40.0)
    script = tmp_path / "unguarded.py"
    script.write_text(_UNGUARDED)
    done = subprocess.run([sys.executable, str(script), tiny, str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["6", "False"]
    assert "Traceback" not in done.stderr, done.stderr


def test_a_serial_sweep_lends_its_maps_to_its_runs_and_keeps_none_after_it(tiny, cache,
                                                                           tmp_path):
    """A serial sweep's runs take the maps it read (lent, not read again); once the sweep and its
    result are gone, nothing of this process holds them."""
    import gc
    import weakref
    hm, _ = load_or_build(load_scenario(tiny), 40.0)
    reads = runner._read_map_file.cache_info().misses
    res = run_sweep(tiny_config(tiny, altitudes_m=(40.0,)), tmp_path / "s", jobs=1)
    assert runner._read_map_file.cache_info().misses == reads  # the runs read no map
    assert res.heatmaps[40.0].key == hm.key and not store._SHARED
    ref = weakref.ref(res.heatmaps[40.0])
    del res
    gc.collect()
    assert ref() is None


def test_a_map_file_touched_after_the_sweep_read_it_is_read_again_not_shared(tiny, cache):
    """The maps a sweep shares with its runs (serial, or forked workers) are keyed by what their
    files were when read: a file changed since is read again (and its key checked)."""
    hm, _ = load_or_build(load_scenario(tiny), 40.0)
    path = Path(hm.path)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # (replaced, as it looks)
    st = os.stat(path)
    now = (str(path), hm.key, st.st_mtime_ns, st.st_size)
    with store.sharing([hm]):
        again = runner._read_map(*now)
    assert again is not hm and again.identity[2:] == now[2:]
    with store.sharing([again]):
        assert store.read_heatmap(path, hm.key) is again


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork")
def test_a_sigterm_to_workers_being_forked_ends_them_without_a_word(tmp_path):
    """A forked worker is born with the sweep's handler of SIGTERM (which raises): a SIGTERM
    before its initializer has reset it waits, blocked, and then ends it quietly. (Unblocked,
    about one worker in ten printed 'Process ForkProcess-2: Traceback ... Terminated'.)"""
    script = tmp_path / "born.py"
    script.write_text(_SIGNALLED_AT_BIRTH)
    done = subprocess.run([sys.executable, str(script), "20"], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["20"]  # every pool forked
    assert "Traceback" not in done.stderr and "Error" not in done.stderr, done.stderr


_KILLED_MID_RESULT = """
import concurrent.futures as cf, multiprocessing.connection as mpc, os, signal, sys, time
import uavho.sweep.runner as r

MARK = sys.argv[1] if len(sys.argv) > 1 else os.environ["MARK"]
os.environ["MARK"] = MARK  # (the spawned worker imports this file without the arguments)
_send = mpc.Connection.send_bytes


def send_bytes(self, buf, *a, **k):  # in the worker: say when the big result starts to go out
    if len(buf) > 1 << 20:
        open(MARK, "w").close()
    return _send(self, buf, *a, **k)


mpc.Connection.send_bytes = send_bytes


def big():
    return b"x" * (768 << 20)


if __name__ == "__main__":
    for delay in (0.02, 0.1):
        if os.path.exists(MARK):
            os.remove(MARK)
        pool = r.LocalPool(1)
        fut = pool.executor.submit(big)
        while not os.path.exists(MARK):
            time.sleep(0.001)
        time.sleep(delay)  # half-way through sending its result
        os.kill(next(iter(pool.executor._processes)), signal.SIGKILL)
        t0 = time.time()
        try:  # the pool notices, or the sweep's watch does
            while not fut.done():
                cf.wait([fut], timeout=1.0)
                pool.watch()
        except cf.process.BrokenProcessPool:
            pass
        pool.close(stop=True)
        print("stopped", delay, round(time.time() - t0, 1), flush=True)
"""


def test_a_worker_killed_while_it_sends_its_result_stops_the_sweep(tmp_path):
    """SIGKILL half-way through a result leaves the pool's reader waiting for the rest forever
    (the sweep hung): the watch notices the dead worker, and the close unblocks the reader."""
    script = tmp_path / "killed.py"
    script.write_text(_KILLED_MID_RESULT)
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "sending")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("stopped") == 2, done.stdout + done.stderr


def _warm(scenario, *altitudes) -> None:
    """Build the maps into the cache first: the sweep then forks its workers."""
    for h in altitudes:
        load_or_build(load_scenario(scenario), h)


def _spawned(worker: int) -> bool:
    """Whether a worker was spawned (a new interpreter) rather than forked from the sweep."""
    return b"spawn_main" in Path(f"/proc/{worker}/cmdline").read_bytes()


def _workers(pid: int) -> list[int]:
    """The sweep's worker processes (spawned or forked; not multiprocessing's resource tracker)."""
    return [k for k in _children(pid)
            if b"resource_tracker" not in Path(f"/proc/{k}/cmdline").read_bytes()]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("warm", [False, True])
def test_the_workers_die_with_a_killed_sweep(tiny, tmp_path, cache, warm):
    out = tmp_path / "s"
    if warm:
        _warm(tiny, 40.0)
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40",
                                   "--algorithms", "shortest,qlearning", "--seeds", "4",
                                   "--episodes", "30000", "--jobs", "2", "--out", out),
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    kids = []
    try:
        _wait_for_records(proc, out, 1)
        kids = _children(proc.pid)
        assert len(_workers(proc.pid)) == 2  # (and multiprocessing's resource tracker)
        assert [_spawned(k) for k in _workers(proc.pid)] == [not warm] * 2
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)  # nothing holds the sweep's stderr open any more
        deadline = time.time() + 10
        while any(map(_running, kids)) and time.time() < deadline:
            time.sleep(0.05)
        assert not [k for k in kids if _running(k)]
    finally:
        for k in kids:  # whatever the outcome, leave no process behind
            with contextlib.suppress(OSError):
                os.kill(k, signal.SIGKILL)
        proc.kill()
        proc.wait()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_sweep_on_a_terminal_forks_its_workers_and_draws_its_progress(tiny, tmp_path, cache):
    """On a terminal the progress bar is drawn at each update, not by Rich's refresh thread:
    the sweep process runs no other thread when it forks its workers (a fork copies the locks
    another thread holds, locked for ever)."""
    import pty
    import select
    _warm(tiny, 40.0)
    master, slave = pty.openpty()
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40",
                                   "--algorithms", "shortest,qlearning", "--seeds", "3",
                                   "--episodes", "30000", "--jobs", "2", "--no-report", "--out",
                                   tmp_path / "s"), cwd=ROOT, stdin=slave, stdout=slave,
                            stderr=slave, env={**os.environ, "COLUMNS": "120", "TERM": "xterm"})
    os.close(slave)
    seen, spawned = b"", None
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            if spawned is None and len(_workers(proc.pid)) == 2:
                spawned = [_spawned(k) for k in _workers(proc.pid)]
            if select.select([master], [], [], 0.01)[0]:
                try:
                    seen += os.read(master, 65536)
                except OSError:  # the sweep closed the terminal: it has ended
                    break
            elif proc.poll() is not None:
                break
        proc.wait(timeout=60)
    finally:
        proc.kill()
        os.close(master)
    assert proc.returncode == 0, seen.decode(errors="replace")
    assert spawned == [False, False]
    assert b"sweep" in seen and b"8/8" in seen  # the progress bar, drawn to its end


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("warm", [False, True])
def test_a_worker_killed_from_outside_is_said_and_the_resume_finishes(tiny, tmp_path, cache,
                                                                       warm):
    """The out-of-memory killer (here SIGKILL) takes one local worker: the sweep stops as after
    Ctrl-C, keeping what finished, but says what happened and exits 1, not 130."""
    out = tmp_path / "s"
    if warm:
        _warm(tiny, 40.0)
    args = ("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
            "shortest,qlearning", "--seeds", "4", "--episodes", "30000", "--jobs", "2",
            "--no-report", "--out", out)
    proc = subprocess.Popen(_uavho(*args), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_records(proc, out, 1)
        workers = _workers(proc.pid)
        assert workers and all(_spawned(k) != warm for k in workers)
        os.kill(workers[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 1, err
    assert "a worker process died (killed from outside, or by the out-of-memory killer" in err
    assert "interrupted" not in err and "Traceback" not in err, err
    done = subprocess.run(_uavho("sweep", "--out", out, "--resume", "--no-report"), cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len(_rows(out)) == 10  # 2 weight sets: Sh. Path twice, 4 seeds of Q-learning each


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("after_s, warm", [(0.0, False), (0.6, False), (0.0, True)])
def test_a_terminal_ctrl_c_while_the_workers_start_is_one_line(tiny, tmp_path, cache, after_s,
                                                              warm):
    """A terminal's Ctrl-C reaches the whole process group: the workers, still importing the
    library, and the sweep preparing its optima. One line, exit 130, no traceback anywhere, and
    the printed command (if the folder was made) finishes the sweep."""
    out = tmp_path / "s"
    if warm:
        _warm(tiny, 40.0)
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40",
                                   "--algorithms", "shortest,qlearning", "--seeds", "2",
                                   "--episodes", "3000", "--jobs", "2", "--no-report", "--out",
                                   out), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 60
        while len(_workers(proc.pid)) < 2 and proc.poll() is None and time.time() < deadline:
            time.sleep(0.005)
        time.sleep(after_s)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode in (130, 0), err  # 0: it had finished before the signal came
    assert "Traceback" not in err and "Error" not in err, err
    if proc.returncode == 130 and (out / "sweep.json").exists():
        assert "finish with: uavho sweep --out" in err, err
        done = subprocess.run(_uavho("sweep", "--out", out, "--resume", "--no-report"),
                              cwd=ROOT, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process groups")
@pytest.mark.parametrize("after_s, warm", [(0.05, False), (0.3, False), (0.3, True)])
def test_a_sigterm_to_the_process_group_while_the_workers_draw_the_report_ends_it(
        tiny, tmp_path, cache, after_s, warm):
    """timeout(1) and batch schedulers signal the whole group: the workers drawing the figures
    die with the sweep. It ends (it hung 4 times in 6 on Python 3.11's pool race), exits 143,
    keeps every record and its tables, and prints no traceback."""
    out = tmp_path / "s"
    if warm:
        _warm(tiny, 40.0, 80.0)
    proc = subprocess.Popen(_uavho("sweep", "--scenario", tiny, "--altitudes", "40,80",
                                   "--seeds", "2", "--weights", "0.025,0.9,0.075", "--jobs", "2",
                                   "--out", out), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        seen = ""
        while "tables in" not in seen and proc.poll() is None:
            seen += proc.stderr.readline()
        time.sleep(after_s)
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
    # the report takes seconds (the workers import matplotlib, then draw seven figures): the
    # signal comes while they draw
    assert proc.returncode == 143, seen + err
    assert "Traceback" not in seen + err and "Error" not in seen + err, seen + err
    assert len(_rows(out)) == 10


@pytest.mark.parametrize("with_tmp", [True, False])
@pytest.mark.parametrize("resume", [False, True])
def test_a_folder_holding_only_a_killed_sweeps_leftovers_is_recoverable(tiny, tmp_path, cache,
                                                                        with_tmp, resume):
    """Killed around the rename of its sweep.json, a sweep leaves .lock, an empty records/ and
    perhaps the temporary sweep.json: the sweep runs there again, with --resume or without."""
    out = tmp_path / "s"
    (out / "records").mkdir(parents=True)
    (out / ".lock").write_text("4242")
    stale = out / f".sweep.json.{_host()}-{dead_pid()}.abcd1234.tmp"
    if with_tmp:
        stale.write_text('{"format": "uavho.sweep", "conf')
    with pytest.raises(ConfigError, match="holds no sweep to resume; give the sweep's options"):
        run_sweep(None, out, resume=True)
    cfg = planners_config(tiny, altitudes_m=(40.0,))
    res = run_sweep(cfg, out, jobs=1, resume=resume)
    assert res.ran == 4 and len(_rows(out)) == 4 and not stale.exists()
    assert load_sweep(out).config == cfg


def test_a_folder_with_files_of_no_sweep_is_still_refused(tiny, tmp_path, cache):
    out = tmp_path / "s"
    (out / "records").mkdir(parents=True)
    (out / "records" / "notes.txt").write_text("mine")
    (out / "data.csv").write_text("mine")
    (out / ".lock").write_text("")
    for resume in (False, True):
        with pytest.raises(ConfigError, match=r"holds other files \(data\.csv, records\) and no "
                                              "sweep"):
            run_sweep(planners_config(tiny), out, jobs=1, resume=resume)
    assert (out / "records" / "notes.txt").read_text() == "mine"


def test_resume_alone_finishes_the_recorded_sweep_and_given_options_must_agree(cli, tiny,
                                                                               tmp_path, cache):
    out = tmp_path / "s"
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40,80", "--algorithms",
                       "shortest,optimal", "--weights", "0.025,0.9,0.075", "--jobs", "1",
                       "--no-report", "--out", out)
    assert code == 0, err
    for given in ([], ["--altitudes", "40,80"], ["--algorithms", "shortest,optimal", "--scenario",
                                                 tiny, "--seeds", "5", "--top-k", "3"],
                  ["--altitudes", "80,40", "--algorithms", "optimal,shortest"]):  # any order
        sorted((out / "records").glob("*.json"))[0].unlink()  # lost when the sweep was killed
        code, stdout, err = cli("sweep", "--out", out, "--resume", "--no-report", *given)
        assert code == 0, (given, err)
        assert "1 runs this time, 3 already recorded, 4 in all" in err and "Sh. Path" in stdout
    for given, needle in [(["--altitudes", "40"], "(--altitudes: [40.0, 80.0] vs [40.0]: "
                                                  "recorded vs given); leave out the options"),
                          (["--thresholds", "-70"], "--thresholds: [-65.0] vs [-70.0]"),
                          (["--weights", "0.04,0.8,0.16"], "weights: [[0.025, 0.9, 0.075]] vs "
                                                           "[[0.04, 0.8, 0.16]]"),
                          (["--replay", "none"], "agent: [] vs [['replay', 'none']]")]:
        code, _, err = cli("sweep", "--out", out, "--resume", *given)
        assert code == 1 and needle in err and err.count("\n") == 1, (given, err)
    assert len(_rows(out)) == 4


def test_the_same_sweep_again_runs_what_is_missing_and_prints_the_tables(cli, tiny, tmp_path,
                                                                         cache):
    """As a build tool: the quick-start command again exits 0, running only what is missing."""
    out = tmp_path / "s"
    args = ["sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms", "shortest,optimal",
            "--jobs", "1", "--no-report", "--out", out]
    assert cli(*args)[0] == 0
    code, stdout, err = cli(*args)
    assert code == 0 and "0 runs this time, 4 already recorded, 4 in all" in err, err
    assert "Sh. Path" in stdout and "Optimal" in stdout
    sorted((out / "records").glob("*.json"))[0].unlink()
    code, _, err = cli(*args)
    assert code == 0 and "1 runs this time, 3 already recorded, 4 in all" in err, err
    code, _, err = cli(*args[:-2], "--thresholds", "-70", "--out", out)  # another sweep
    assert code == 1 and "--thresholds: [-65.0] vs [-70.0]: recorded vs given" in err, err


@pytest.mark.parametrize("extra", [[], ["--resume"], ["--thresholds", "-70"]])
def test_a_second_sweep_is_told_that_another_one_writes_the_folder(cli, tiny, tmp_path, cache,
                                                                   extra):
    out = tmp_path / "s"
    args = ["sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms", "shortest",
            "--jobs", "1", "--no-report", "--out", out]
    assert cli(*args)[0] == 0
    with SweepDir(out).lock():  # a sweep (this process) is writing the folder
        code, _, err = cli(*args, *extra)
    assert code == 1 and err.count("\n") == 1, err
    assert f"another sweep (pid {os.getpid()}) is writing to {out}" in err


# --------------------------------------------------------------------------- the command line


@pytest.mark.parametrize("args,needle", [
    (["--altitudes", "40,,80"], "--altitudes"),
    (["--altitudes", "40,40"], "twice"),
    (["--thresholds", "-65,abc"], "not a number"),
    (["--weights", "0.5,0.5"], "weights"),
    (["--seeds", "0.5"], "--seeds"),
    (["--seeds", "1,1"], "twice"),
    (["--algorithms", "shortest,astar"], "--algorithms"),
    (["--preset", "fast"], "--preset"),
    (["--jobs", "0"], "--jobs"),
])
def test_cli_bad_input_writes_nothing(cli, tmp_path, tiny, args, needle, cache):
    out = tmp_path / "out"
    code, _, err = cli("sweep", "--scenario", tiny, "--out", out, *args)
    assert code != 0 and needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_cli_unreachable_scheduler(cli, tmp_path, tiny, cache):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    code, _, err = cli("sweep", "--scenario", tiny, "--out", out, "--algorithms", "shortest",
                       "--altitudes", "40", "--scheduler", "tcp://127.0.0.1:1",
                       "--connect-timeout", "2")
    assert code == 1 and "scheduler" in err and err.count("\n") == 1
    assert not out.exists()


def test_cli_small_sweep_prints_the_summary(cli, tmp_path, tiny, cache):
    out = tmp_path / "out"
    code, stdout, err = cli("sweep", "--scenario", tiny, "--out", out, "--altitudes", "40",
                            "--seeds", "2", "--episodes", "2000", "--jobs", "1")
    assert code == 0, err
    for label in ("Sh. Path", "RSRP", "Prop. 1", "Prop. 2", "Optimal", "h = 40 m"):
        assert label in stdout
    assert (out / "runs.csv").exists() and "tables in" in err


def test_summary_averages_path_metrics_over_the_runs_that_reached_only():
    from uavho.sweep import summarize
    base = dict(algorithm="qlearning", label="Prop. 1", altitude_m=40.0, threshold_dbm=-65.0,
                w_en=0.025, w_sig=0.9, w_ho=0.075, top_k=3)
    rows = [dict(base, reached=True, objective=3.0, battery_pct=1.7, handoffs=4,
                 disconnectivity_pct=0.0, outage_waypoints_pct=0.0, path_length_m=3500.0,
                 energy_kj=42.0, optimality_gap_pct=0.0, episodes=400, total_steps=1000,
                 first_final_episode=350),
            dict(base, reached=True, objective=5.0, battery_pct=1.9, handoffs=6,
                 disconnectivity_pct=1.0, outage_waypoints_pct=1.0, path_length_m=3700.0,
                 energy_kj=45.0, optimality_gap_pct=10.0, episodes=600, total_steps=2000,
                 first_final_episode=None),
            dict(base, reached=False, objective=0.1, battery_pct=0.1, handoffs=0,
                 disconnectivity_pct=0.0, outage_waypoints_pct=0.0, path_length_m=60.0,
                 energy_kj=3.0, optimality_gap_pct=None, episodes=800, total_steps=6000,
                 first_final_episode=None)]
    (s,) = summarize(rows)
    assert s["runs"] == 3 and s["reached_runs"] == 2
    # what training cost is averaged over every run, a failed one included
    assert s["episodes_mean"] == pytest.approx(600) and s["total_steps_mean"] == pytest.approx(3000)
    assert s["first_final_episode_mean"] == pytest.approx(350)
    assert s["reached_mean"] == pytest.approx(2 / 3)
    assert s["objective_mean"] == pytest.approx(4.0) and s["battery_pct_mean"] == pytest.approx(1.8)
    (none,) = summarize([rows[2]])
    assert none["reached_mean"] == 0.0 and math.isnan(none["objective_mean"])


@pytest.mark.parametrize("n, t", [(2, 12.7062047361747), (5, 2.7764451051977987),
                                  (31, 2.0422724563012373), (101, 1.9839715184496334)])
def test_intervals_use_the_exact_student_t_quantile(n, t):
    # values 0, 1, ..., n - 1: sample standard deviation sqrt(n (n + 1) / 12)
    from uavho.sweep import mean_ci95
    vals = [float(v) for v in range(n)]
    mean, half = mean_ci95(vals)
    sd = math.sqrt(n * (n + 1) / 12.0)
    assert mean == pytest.approx((n - 1) / 2)
    assert half == pytest.approx(t * sd / math.sqrt(n), rel=1e-9)


def test_episodes_auto_is_the_default_preset_s_own_setting_when_a_sweep_is_compared(
        tiny, cache, tmp_path, cli):
    """`--episodes auto` is what the default preset does (train until settled, at most 30 000
    episodes): a sweep recorded without it is finished with it, and the reverse; auto:30000
    (no scaling of the cap) and a fixed count are other learners, and so is auto for the paper's
    preset (which trains a fixed count)."""
    base = dict(altitudes_m=(40.0,), algorithms=("qlearning",), seeds=(0,))
    plain, auto = SweepConfig(**base), SweepConfig(**base, episodes="auto")
    assert plain.differences(auto) == [] and auto.differences(plain) == []
    for other in ("auto:30000", 30000):
        assert plain.differences(SweepConfig(**base, episodes=other)) == [
            f"episodes: None vs {other}"]
    both = dict(base, presets=("default", "paper"))
    assert SweepConfig(**both).differences(SweepConfig(**both, episodes="auto")) == [
        "episodes: None vs auto"]
    args = ["sweep", "--scenario", tiny, "--h", "40", "--algorithms", "shortest,qlearning",
            "--seeds", "1", "--jobs", "1", "--no-report", "--out", tmp_path / "s"]
    code, _, err = cli(*args)
    assert code == 0, err
    code, _, err = cli("sweep", "--out", tmp_path / "s", "--resume", "--episodes", "auto",
                       "--no-report")
    assert code == 0 and "0 runs this time, 4 already recorded" in err, err


def test_agent_settings_are_labelled_variants_with_their_own_runs():
    base = SweepConfig(altitudes_m=(40.0,), algorithms=("qlearning",), seeds=(0,),
                       weights=((0.025, 0.9, 0.075),))
    changed = SweepConfig(altitudes_m=(40.0,), algorithms=("qlearning",), seeds=(0,),
                          weights=((0.025, 0.9, 0.075),), presets=("default", "paper"),
                          agent=(("replay", "backward"), ("state", "position")))
    (plain,) = base.expand()
    runs = changed.expand()
    assert plain.label == "Prop. 1" and plain.agent == ()
    assert [r.label for r in runs] == ["Prop. 1 (replay=backward, state=position)",
                                       "Prop. 1 (paper, replay=backward, state=position)"]
    assert len({plain.run_id} | {r.run_id for r in runs}) == 3
    # the config survives its JSON round trip (what --resume compares)
    assert SweepConfig.from_dict(changed.to_dict()) == changed
    assert not SweepConfig.from_dict(changed.to_dict()).differences(changed)
    # an impossible agent is refused before anything runs
    with pytest.raises(ConfigError, match="replay = backward"):
        SweepConfig(agent=(("state", "position"),))
    with pytest.raises(ConfigError, match="episodes"):
        SweepConfig(agent=(("episodes", 10),))


def test_sweep_trains_with_the_given_agent_settings(tmp_path, tiny):
    cfg = SweepConfig(scenario=tiny, altitudes_m=(40.0,), algorithms=("qlearning",),
                      seeds=(0,), weights=((0.025, 0.9, 0.075),), episodes=50,
                      agent=(("alpha", 0.5), ("replay", "none")))
    run_sweep(cfg, tmp_path / "s", jobs=1, cache_dir=tmp_path / "cache")
    (rec,) = [json.loads(p.read_text()) for p in (tmp_path / "s" / "records").glob("*.json")]
    agent = rec["config"]["agent"]
    assert agent["alpha"] == 0.5 and agent["replay"] == "none" and agent["episodes"] == 50
    assert rec["row"]["label"] == "Prop. 1 (alpha=0.5, replay=none)"


def test_associations_are_labelled_variants_of_the_baselines(tmp_path, tiny):
    cfg = SweepConfig(scenario=tiny, altitudes_m=(80.0,), algorithms=("shortest", "rsrp",
                                                                      "optimal"),
                      weights=((0.025, 0.9, 0.075),), associations=("strongest", "a3"))
    specs = cfg.expand()
    assert [s.label for s in specs] == ["Sh. Path", "Sh. Path (A3)", "RSRP", "RSRP (A3)",
                                        "Optimal"]
    assert [s.association for s in specs] == [None, "a3", None, "a3", None]
    assert SweepConfig.from_dict(cfg.to_dict()) == cfg
    run_sweep(cfg, tmp_path / "s", jobs=1, cache_dir=tmp_path / "cache")
    rows = {r["label"]: r for r in _rows(tmp_path / "s")}
    for base in ("Sh. Path", "RSRP"):  # same path, other serving cells
        assert rows[base]["path_length_m"] == rows[f"{base} (A3)"]["path_length_m"]
        assert int(rows[f"{base} (A3)"]["handoffs"]) <= int(rows[base]["handoffs"])
        assert "ping_pongs" in rows[base]
    with pytest.raises(ConfigError, match="associations"):
        SweepConfig(associations=("nearest",))


def test_resume_refuses_a_folder_without_a_sweep(cli, tmp_path, monkeypatch):
    """--resume finishes a recorded sweep: with no sweep in --out (given, or the default one)
    it is one line, and nothing runs (it used to start the whole default sweep)."""
    monkeypatch.chdir(tmp_path)
    for args in (["--resume"], ["--resume", "--out", "fresh", "--h", "40"]):
        code, out, err = cli("sweep", *args)
        assert code == 1 and err.count("\n") == 1, err
        assert "holds no sweep to resume" in err and "leave out --resume" in err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("where", ["is", "is inside", "holds"])
def test_a_sweep_folder_apart_from_the_heatmap_cache(cli, tiny, tmp_path, where):
    """--out in the cache was accepted (the cache's maps are every command's inputs), and --out
    of the cache folder itself built the maps there, then refused it for holding them."""
    cache = tmp_path / "c" / "maps"
    out = {"is": cache, "is inside": cache / "sweep", "holds": tmp_path / "c"}[where]
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
                       "shortest", "--out", out, "--cache-dir", cache)
    assert code == 1 and err.count("\n") == 1, err
    assert f"--out '{out}' {where} the heatmap cache '{cache}'" in err, err
    assert not (tmp_path / "c").exists()  # checked before any map is built


def test_a_sweep_folder_removed_mid_sweep_is_said_so(tiny, tmp_path, cache):
    """The advice was to free space and resume a folder that was no longer there."""
    import shutil

    out = tmp_path / "s"
    cfg = SweepConfig(scenario=tiny, altitudes_m=(40.0, 80.0), algorithms=("shortest", "rsrp"),
                      weights=((0.025, 0.9, 0.075),), seeds=(0,))

    def progress(done, total, info):
        if done == 1:
            shutil.rmtree(out)
    with pytest.raises(DataError, match=r"the sweep folder .* was removed while the sweep ran "
                                        r"\(cannot write record .*\); no record of it is left to "
                                        r"resume: run the sweep again") as err:
        run_sweep(cfg, out, jobs=1, progress=progress)
    assert "\n" not in str(err.value)
