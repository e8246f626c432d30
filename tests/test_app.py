"""The application layer (map + mission, run records) and the CLI conventions built on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho import app, settings, store
from uavho.cli.app import main, user_message
from uavho.errors import ConfigError

#: The top-level keys of every run record (plan, train, rollout, sweep runs).
RUN_KEYS = ("format", "format_version", "algorithm", "config", "status", "metrics", "trajectory",
            "ranks", "cells", "rsrp_dbm", "training", "learning_curve", "extra")


@pytest.fixture
def tiny(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


@pytest.fixture
def no_build(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("a map was loaded or built before the settings were checked")
    monkeypatch.setattr(store, "load_or_build", refuse)


def test_a_k_above_the_cells_says_that_3_is_the_default():
    with pytest.raises(ConfigError, match=r"top_k = 3 is not allowed: the radio map has only 2 "
                                          r"cells \(give 1 to 2; 3 is the default K\)"):
        app.check_top_k(3, 2)
    with pytest.raises(ConfigError, match=r"top_k = 2 is not allowed: the radio map has only 1 "
                                          r"cell \(give 1\)"):
        app.check_top_k(2, 1)


@pytest.mark.parametrize("kw, words", [
    ({"top_k": 6}, "top_k = 6 is not allowed: the radio map has only 5 cells"),
    ({"top_k": 0}, "top_k = 0 is out of range"),
    ({"threshold_dbm": float("nan")}, "threshold_dbm"),
    ({"weights": (0.5, 0.5, 0.5)}, "sum to"),
    ({"los_mode": "magic"}, "los_mode = 'magic'"),
    ({"start_m": (30.0, 30.0), "goal_m": (31.0, 31.0)}, "same grid point"),
    ({"start_m": (-5.0, 30.0)}, "start_m = -5,30 is outside the area"),
    ({"altitude_m": 500.0}, "altitude_m = 500.0 is out of range"),
])
def test_prepare_checks_every_setting_before_any_map(tiny, no_build, kw, words):
    kw = {"altitude_m": 40.0, **kw}
    with pytest.raises(ConfigError) as e:
        app.prepare(tiny, cache_dir="unused", **kw)
    assert words in str(e.value)


def test_prepare_and_open_map_agree_on_a_built_and_a_given_file(tiny, cache):
    built = app.prepare(tiny, 40.0, top_k=2)
    assert built.built and built.heatmap_file is None and built.mission.top_k == 2
    again = app.prepare(tiny, 40.0, top_k=2)
    assert not again.built and again.heatmap.key == built.heatmap.key
    given = app.prepare(tiny, heatmap_file=built.heatmap.path, top_k=2)
    assert (given.heatmap_file == built.heatmap.path
            and given.mission.heatmap_key == built.heatmap.key)
    assert (given.mission.top_ids == built.mission.top_ids).all()
    with pytest.raises(ConfigError, match="differs from the altitude of heatmap file"):
        app.open_map(built.scenario, 80.0, heatmap_file=built.heatmap.path)
    with pytest.raises(ConfigError, match="only 5 cells"):
        app.prepare(tiny, heatmap_file=built.heatmap.path, top_k=7)
    with pytest.raises(ConfigError, match="differs from the LoS mode of heatmap file"):
        app.prepare(tiny, heatmap_file=built.heatmap.path, los_mode="sampled")


def test_a_map_file_of_another_scenario_flown_with_this_one_s_endpoints_is_said(tiny, cache,
                                                                                tmp_path):
    """The warehouse and drop-off of one scenario over a map built for another (plan --heatmap
    MAP --scenario OTHER) is said, once, unless --start and --goal are given; the map's own
    scenario says nothing."""
    built = app.prepare(tiny, 40.0)
    d = small_scenario_dict()
    d["scenario"]["name"] = "other"
    d["city"]["seed"] = 6  # another city: another map
    other = write_scenario_toml(tmp_path / "other.toml", d)
    said = []
    app.prepare(other, heatmap_file=built.heatmap.path, on_warning=said.append)
    assert len(said) == 1 and ("built for scenario 'tiny'; the warehouse and drop-off are taken "
                               "from scenario 'other'") in said[0], said
    assert "--start and --goal" in said[0]
    said.clear()
    app.prepare(other, heatmap_file=built.heatmap.path, start_m=(30.0, 30.0),
                on_warning=said.append)
    assert len(said) == 1 and "the drop-off is taken from scenario 'other'" in said[0], said
    said.clear()
    app.prepare(tiny, heatmap_file=built.heatmap.path, on_warning=said.append)
    d = small_scenario_dict()  # the same city by another name, another drop-off: its own map
    d["scenario"].update(name="again", dropoff_m=[350.0, 370.0])
    app.prepare(write_scenario_toml(tmp_path / "same.toml", d),
                heatmap_file=built.heatmap.path, on_warning=said.append)
    app.prepare(other, heatmap_file=built.heatmap.path, start_m=(30.0, 30.0),
                goal_m=tuple(built.scenario.dropoff_m), on_warning=said.append)
    assert said == []


def test_records_of_plan_train_and_rollout_share_one_schema(cli, tiny, cache, tmp_path):
    plan, run, replay, q = (tmp_path / n for n in ("plan.json", "train.json", "replay.json",
                                                   "q.h5"))
    assert cli("plan", "--algorithm", "optimal", "--scenario", tiny, "--out", plan)[0] == 0
    assert cli("train", "--scenario", tiny, "--episodes", "200", "--max-steps", "200",
               "--out", run, "--save-q", q)[0] == 0
    assert cli("rollout", q, "--out", replay)[0] == 0
    docs = [json.loads(p.read_text()) for p in (plan, run, replay)]
    for d in docs:
        assert tuple(d) == RUN_KEYS and d["format"] == app.RUN_FORMAT
        assert d["config"]["scenario"] == "tiny" and d["config"]["scenario_file"] == str(tiny)
    assert set(docs[0]["config"]) == set(docs[1]["config"]) == set(docs[2]["config"])
    assert docs[0]["config"]["altitude_m"] == settings.DEFAULT_ALTITUDE_M  # one default
    assert docs[0]["training"] is None and docs[1]["training"]["episodes"] == 200
    assert docs[0]["metrics"]["optimality_gap_pct"] in (0.0, None)


def test_out_dash_json_and_quiet(cli, tiny, cache):
    code, out, err = cli("plan", "--algorithm", "shortest", "--scenario", tiny, "--out", "-")
    assert code == 0 and "objective J" in err and "wrote" not in err  # the table: stderr
    doc = json.loads(out)
    assert tuple(doc) == RUN_KEYS
    code, out, err = cli("plan", "--algorithm", "rsrp", "--scenario", tiny, "--json")
    summary = json.loads(out)
    assert code == 0 and summary["algorithm"] == "rsrp" and "trajectory" not in summary
    assert "objective J" not in err  # the JSON replaces the table


def test_library_setting_names_become_option_names():
    assert user_message(ConfigError("top_k = 9 is not allowed")) == "--top-k = 9 is not allowed"
    assert user_message(ConfigError("seed = -1 is out of range")) == "--seed = -1 is out of range"
    # plain words are only replaced as the subject: prose keeps them
    msg = "weights 0.5,0.5,0.5 sum to 1.5; weights must sum to 1"
    assert user_message(ConfigError(msg)) == ("--weights 0.5,0.5,0.5 sum to 1.5; "
                                              "weights must sum to 1")


@pytest.mark.parametrize("argv, near", [
    (["sweep", "--thresold", "-60"], "--thresholds"),
    (["plan", "--heatmp", "x.h5"], "--heatmap"),
    (["train", "--episode", "5"], "--episodes"),
])
def test_unknown_options_suggest_the_near_option_of_that_command(capsys, argv, near):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and near in err and "--help?" not in err
    assert f"uavho {argv[0]} --help" in err


def test_top_level_help_loads_no_kernels():
    """``uavho --help`` lists the commands without importing Numba, NumPy, h5py or the installed
    metadata (about 200 ms of a 300 ms start); ``--version`` without the first three."""
    for argv, heavy in ((["--help"], ["numba", "numpy", "h5py", "importlib.metadata", "rich"]),
                        (["--version"], ["numba", "numpy", "h5py"])):
        code = ("import atexit, sys; from uavho.cli.app import main; "
                f"atexit.register(lambda: print([m for m in {heavy!r} if m in sys.modules])); "
                f"sys.exit(main({argv!r}))")
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip().endswith("[]"), done.stdout
        assert ("calibrate" if argv == ["--help"] else "0.") in done.stdout


def test_version_and_completion(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == app.__version__
    done = subprocess.run([sys.executable, "-m", "uavho", "--show-completion", "bash"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "_UAVHO_COMPLETE" in done.stdout, done.stderr


#: Options whose name is shared but whose object differs, on purpose: the sweep writes a folder
#: and import-heatmap a heatmap file (not a run record); report's --threshold picks one of a
#: sweep's thresholds for its figures; a sweep's --seed replaces its --seeds (so no default).
#: layout's grid step is a new scenario's (with a default), import-heatmap's the data's; a sweep's
#: --layers adds 3-D runs to the fixed-altitude ones.
_DIFFERENT_ON_PURPOSE = {("sweep", "--out"), ("import-heatmap", "--out"), ("sweep", "--seed"),
                         ("layout", "--out"), ("layout", "--step"), ("layout", "--name"),
                         ("report", "--h"),  # the figures' altitude: 80 m, the paper's Figs. 4-5
                         ("rollout", "--heatmap"),  # where the table's map file is now
                         ("report", "--heatmap"),  # where a sweep's given map file is now
                         ("report", "--threshold"), ("import-heatmap", "--h"),
                         ("sweep", "--layers"),  # adds a 3-D series beside each altitude
                         # layout writes a new scenario of N sites; the others read a sites file
                         ("layout", "--sites"), ("layout", "--isd"), ("layout", "--area")}


def test_shared_options_agree_across_commands():
    import typer

    from uavho.cli.app import app as cli_app
    group = typer.main.get_command(cli_app)
    ctx = typer.Context(group)
    seen: dict[tuple, tuple] = {}
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        for p in command.params:
            opts = tuple(getattr(p, "opts", ()))
            if not opts or (name, opts[0]) in _DIFFERENT_ON_PURPOSE or opts[0] == "--help":
                continue
            fact = (p.help, p.default if not callable(p.default) else None,
                    str(getattr(p, "type", None)))
            if opts in seen:
                assert seen[opts][1] == fact, (opts, name, seen[opts][0])
            else:
                seen[opts] = (name, fact)
    # the altitude, scenario and weights options are shared by several commands
    assert {("--h", "--altitude"), ("--scenario",), ("--weights",), ("--top-k",)} <= set(seen)


@pytest.mark.parametrize("text, seeds", [("3", (0, 1, 2)), ("5,", (5,)), ("0,3,7", (0, 3, 7))])
def test_seeds_take_a_count_or_a_list(text, seeds):
    from uavho.cli._common import parse_seeds
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["0", "-1", "1.5", "3,3", "a", ","])
def test_bad_seeds_are_refused(text):
    from uavho.cli._common import parse_seeds
    with pytest.raises(ConfigError, match="--seeds"):
        parse_seeds(text)


def test_sweep_takes_one_seed(cli, tiny, cache, tmp_path):
    code, out, err = cli("sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms",
                         "qlearning", "--seed", "5", "--episodes", "50", "--jobs", "1",
                         "--weights", "0.025,0.9,0.075", "--no-report", "--out", tmp_path / "s",
                         "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["runs"] == 1 and [s["runs"] for s in doc["summary"]] == [1]


@pytest.mark.parametrize("argv", [
    ["import-heatmap", "x.npy", "--h", "40", "--step", "20", "--out", "-"],
    ["train", "--episodes", "5", "--save-q", "-"],
])
def test_binary_outputs_refuse_stdout(cli, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(*argv)
    assert code == 1 and err.count("\n") == 1 and "- is not allowed" in err and out == ""
    assert list(tmp_path.iterdir()) == []  # no file named '-' (nor anything else)


@pytest.mark.parametrize("argv, named", [
    (["report", ""], "DIR"),
    (["report", "--", " "], "DIR"),
    (["rollout", ""], "QTABLE"),
    (["sweep", "--out", ""], "--out"),
    (["sweep", "--out= "], "--out"),
    (["train", "--episodes", "5", "--save-q", ""], "--save-q"),
    (["plan", "--heatmap", ""], "--heatmap"),
    (["import-heatmap", "", "--out", "x.h5"], "INPUT"),
])
def test_an_empty_path_is_refused_not_read_as_the_current_folder(capsys, argv, named,
                                                                  tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{named} is an empty path" in err
    assert f"uavho {argv[0]} --help" in err
    assert list(tmp_path.iterdir()) == []


def test_scenario_errors_name_the_toml_keys_not_options(cli, tmp_path):
    d = small_scenario_dict()
    d["radio"]["tx_powr_dbm"] = 27.0
    bad = write_scenario_toml(tmp_path / "typo.toml", d)
    code, _, err = cli("plan", "--algorithm", "shortest", "--scenario", bad)
    assert code == 1 and "tx_powr_dbm" in err and "fc_hz" in err and "--fc-hz" not in err
    d = small_scenario_dict()
    d["scenario"]["step_m"] = 0.1
    code, _, err = cli("plan", "--algorithm", "shortest",
                       "--scenario", write_scenario_toml(tmp_path / "s.toml", d))
    assert code == 1 and "scenario.step_m" in err and "--step" not in err


def test_json_replaces_the_table_and_out_dash_keeps_stdout_clean(cli, tiny, cache):
    code, out, err = cli("plan", "--algorithm", "shortest", "--scenario", tiny, "--json", "-q")
    assert code == 0 and json.loads(out)["algorithm"] == "shortest" and err == ""
    code, out, err = cli("plan", "--algorithm", "shortest", "--scenario", tiny, "--out", "-",
                         "-q")
    assert code == 0 and tuple(json.loads(out)) == RUN_KEYS and err == ""
    code, out, err = cli("plan", "--algorithm", "shortest", "--scenario", tiny, "--out", "-",
                         "--json")
    assert code == 1 and out == "" and "both write to stdout" in err and err.count("\n") == 1


@pytest.mark.parametrize("kind", ["fifo", "symlink", "directory", "unwritable-folder"])
def test_outputs_never_replace_what_is_not_a_regular_file(cli, tiny, cache, tmp_path, kind):
    import os
    target = tmp_path / "target.json"
    target.write_text("keep me")
    out = tmp_path / "out.json"
    if kind == "fifo":
        os.mkfifo(out)
    elif kind == "symlink":
        out.symlink_to(target)
    elif kind == "directory":
        out.mkdir()
    else:
        out = "/proc/out.json"  # /proc takes no new files, even from root
    code, _, err = cli("plan", "--algorithm", "shortest", "--scenario", tiny, "--out", out)
    assert code == 1 and err.count("\n") == 1 and "--out" in err
    assert target.read_text() == "keep me"
    if kind == "fifo":
        import stat
        assert stat.S_ISFIFO(os.stat(out).st_mode)


@pytest.mark.parametrize("argv, existing, words", [
    (["plan", "--algorithm", "shortest", "--out"], b"\x89HDF\r\n\x1a\n...", "is an HDF5 file"),
    (["train", "--episodes", "5", "--save-q"], b'{"run": 1}', "is a file that is not HDF5"),
    (["import-heatmap", "m.npy", "--h", "80", "--step", "20", "--out"], b"x_m,y_m\n",
     "is a file that is not HDF5"),
])
def test_an_output_never_replaces_a_file_of_another_kind(cli, tiny, cache, tmp_path, argv,
                                                        existing, words):
    import numpy as np
    np.save(tmp_path / "m.npy", np.full((4, 4, 2), -70.0, np.float32))
    target = tmp_path / "target"
    target.write_bytes(existing)
    code, _, err = cli(*[str(tmp_path / a) if a == "m.npy" else a for a in argv], target,
                       *(["--scenario", tiny] if argv[0] != "import-heatmap" else []))
    assert code == 1 and err.count("\n") == 1 and words in err and "destroy" in err, err
    assert target.read_bytes() == existing


def test_an_hdf5_output_replaces_only_a_file_of_its_own_format(cli, tiny, cache, tmp_path):
    """A Q-table never replaces a heatmap (an imported one may be all a user has of a measurement
    campaign), a heatmap never a Q-table, neither another program's HDF5 data; each replaces a
    file of its own format."""
    import h5py
    import numpy as np
    np.save(tmp_path / "m.npy", np.full((4, 4, 2), -70.0, np.float32))
    heatmap, qtable, other = tmp_path / "map.h5", tmp_path / "q.h5", tmp_path / "data.h5"
    imported = ["import-heatmap", tmp_path / "m.npy", "--h", "80", "--step", "20", "--out"]
    trained = ["train", "--episodes", "5", "--scenario", tiny, "--save-q"]
    assert cli(*imported, heatmap)[0] == 0 and cli(*trained, qtable)[0] == 0
    with h5py.File(other, "w") as f:
        f["x"] = [1, 2]
    arrays = []  # another program's 'format' attributes: not text, or not one text
    for n, value in enumerate((["uavho.heatmap", "x"], ["uavho.heatmap"], np.arange(3),
                               np.zeros(4000))):
        arrays.append(tmp_path / f"array{n}.h5")
        with h5py.File(arrays[-1], "w") as f:
            f.attrs["format"] = value
    kept = {p: p.read_bytes() for p in (heatmap, qtable, other, *arrays)}
    for argv, target, words in [
            (trained, heatmap, "is a uavho heatmap, and this output is a uavho Q-table"),
            (imported, qtable, "is a uavho Q-table, and this output is a uavho heatmap"),
            (trained, other, "is an HDF5 file of another program"),
            (imported, other, "is an HDF5 file of another program"),
            *[(imported, a, "is an HDF5 file of another program") for a in arrays]]:
        code, _, err = cli(*argv, target)
        assert code == 1 and err.count("\n") == 1 and words in err and "destroy" in err, err
        assert target.read_bytes() == kept[target]
    assert cli(*imported, heatmap)[0] == 0 and cli(*trained, qtable)[0] == 0  # their own kind
    from uavho.cli._common import HDF5_FORMATS
    from uavho.rl import qfile
    from uavho.sweep.stats import RUNS_H5_FORMAT
    assert set(HDF5_FORMATS) == {store.FORMAT, qfile.FORMAT, RUNS_H5_FORMAT}


def test_sweep_out_is_a_folder_and_resume_needs_only_the_folder(cli, tiny, cache, tmp_path):
    assert cli("sweep", "--out", "-")[0] == 1
    (tmp_path / "f").write_text("")
    code, _, err = cli("sweep", "--out", tmp_path / "f" / "sw")
    assert code == 1 and "is a file, not a folder" in err
    folder = tmp_path / "sw"
    args = ["sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms", "shortest,optimal",
            "--weight-sets", "0.025,0.9,0.075", "--jobs", "1", "--no-report", "--out", folder]
    assert cli(*args)[0] == 0
    records = sorted((folder / "records").glob("*.json"))
    records[0].unlink()
    code, _, err = cli("sweep", "--out", folder, "--resume", "--no-report")
    assert code == 0, err
    assert "1 runs this time, 1 already recorded" in err and records[0].exists()
    code, _, err = cli("sweep", "--out", tmp_path / "empty", "--resume")
    assert code == 1 and "holds no sweep to resume" in err


def test_a_sweep_of_a_scenario_file_resumes_from_any_folder_and_has_its_own_default_out(
        cli, tiny, cache, tmp_path, monkeypatch):
    from uavho.cli.sweep import default_folder
    from uavho.sweep import SweepConfig
    assert default_folder(SweepConfig()) == Path("results/paper")
    assert default_folder(SweepConfig(scenario=str(tiny))) == Path("results/paper-tiny")
    assert default_folder(SweepConfig(scenario=str(tiny), seeds=(0,))).name.startswith("sweep-")
    monkeypatch.chdir(tmp_path)
    args = ["--altitudes", "40", "--algorithms", "shortest,optimal", "--weight-sets",
            "0.025,0.9,0.075", "--jobs", "1", "--no-report", "--out", tmp_path / "sw"]
    assert cli("sweep", "--scenario", "tiny.toml", *args)[0] == 0  # typed relative
    doc = json.loads((tmp_path / "sw" / "sweep.json").read_text())["config"]
    assert doc["scenario"] == str(tiny.resolve())
    code, _, err = cli("sweep", "--scenario", "./tiny.toml", *args)  # the same file
    assert code == 0 and "0 runs this time" in err, err
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    next((tmp_path / "sw" / "records").glob("*.json")).unlink()
    code, _, err = cli("sweep", "--out", tmp_path / "sw", "--resume", "--no-report")
    assert code == 0 and "1 runs this time" in err, err


def test_an_interrupted_training_reports_then_exits_130(cli, tiny, cache, monkeypatch):
    import dataclasses

    from uavho.cli import train as cli_train
    real = cli_train.run_training
    monkeypatch.setattr(cli_train, "run_training", lambda *a, **k: dataclasses.replace(
        real(*a, **k), interrupted=True))
    code, out, err = cli("train", "--scenario", tiny, "--episodes", "50")
    assert code == 130 and "interrupted after" in err and "greedy rollout" in out


def test_sigterm_stops_training_as_ctrl_c_does_and_exits_143(cli, tiny, cache, monkeypatch,
                                                             tmp_path):
    import os
    import signal

    from uavho.cli import train as cli_train
    real = cli_train.run_training

    def terminated_mid_way(*a, progress=None, **k):
        def signalled(p):  # SIGTERM from outside, after the first chunk of episodes
            os.kill(os.getpid(), signal.SIGTERM)
            progress(p)
        return real(*a, progress=signalled, **k)

    monkeypatch.setattr(cli_train, "run_training", terminated_mid_way)
    out, q = tmp_path / "run.json", tmp_path / "q.h5"
    code, _, err = cli("train", "--scenario", tiny, "--episodes", "5000", "--out", out,
                       "--save-q", q)
    assert code == 143 and "interrupted after" in err, err
    assert out.is_file() and q.is_file()


def test_a_signal_while_the_outputs_are_written_waits_for_both(cli, tiny, cache, monkeypatch,
                                                              tmp_path):
    import os
    import signal

    from uavho.cli import train as cli_train
    real = cli_train.qfile.save_q

    def signalled(*a, **k):  # the record is written, the Q-table not yet
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*a, **k)

    monkeypatch.setattr(cli_train.qfile, "save_q", signalled)
    out, q = tmp_path / "run.json", tmp_path / "q.h5"
    code, _, err = cli("train", "--scenario", tiny, "--episodes", "50", "--out", out,
                       "--save-q", q)
    assert code == 143 and "interrupted" in err, err
    assert out.is_file() and q.is_file()  # both written before the signal took effect


def test_a_city_too_large_for_memory_is_refused_before_any_allocation(cli, tmp_path):
    d = small_scenario_dict()
    d["scenario"].update(area_m=1_000_000.0, step_m=1000.0)
    d["sites"] = [{"name": "A", "x_m": 500.0, "y_m": 500.0, "azimuths_deg": [0.0]}]
    d["scenario"].update(warehouse_m=[100.0, 100.0], dropoff_m=[900.0, 900.0])
    code, _, err = cli("build-heatmap", "--scenario",
                       write_scenario_toml(tmp_path / "huge.toml", d), "--h", "40")
    assert code == 1 and "building raster of 200000x200000 pixels of 5 m" in err and "GiB" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("argv, words", [
    (["sweep", "--seeds", "2", "--seed", "3"], "--seed and --seeds"),
    (["report", "nowhere", "--h", "-1"], "--h = -1.0 is out of range"),
    (["plan", "--algorithm", "shortest", "--weights", "0.5,0.5,0.1"], "sum to"),
])
def test_conflicting_or_invalid_options_are_one_line(cli, argv, words):
    code, out, err = cli(*argv)
    assert code == 1 and words in err and err.count("\n") == 1


def test_weights_sum_to_one_within_a_tolerance():
    from uavho.config import Weights
    assert Weights.parse("0.333333,0.333333,0.333333").w_en == 0.333333
    with pytest.raises(ConfigError, match="sum to"):
        Weights.parse("0.3,0.3,0.3")


def test_a_ctrl_c_while_the_command_line_loads_is_one_line(monkeypatch, capsys):
    """The console script guards the import of Typer and the commands (the first tenth of a
    second): a Ctrl-C there is exit code 130 and one line, not a traceback."""
    import importlib

    from uavho.cli import entry

    def interrupted(name):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib, "import_module", interrupted)
    with pytest.raises(SystemExit) as exc:
        entry.run()
    assert exc.value.code == 130 and capsys.readouterr().err == "uavho: interrupted\n"
