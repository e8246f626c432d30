"""A sweep folder read as untrusted input (issue 15, parts 3 and 4): records and sweep.json are
regular files of bounded size, strict JSON, every field the sweep, its tables and the report use is
checked for type and range, and anything else is one line naming the file and the field — never a
hang, a traceback or a read of gigabytes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_scenario_dict, write_scenario_toml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavho.errors import DataError
from uavho.report import (
    comparison_figure,
    gap_figure,
    learning_figure,
    load_heatmaps,
    pareto_figure,
    trajectories_figure,
)
from uavho.sweep import (
    RUN_COLUMNS,
    SweepConfig,
    SweepDir,
    load_sweep,
    run_sweep,
    summarize,
    write_tables,
)
from uavho.sweep.folder import MAX_RECORD_BYTES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A finished sweep (two planners and Q-learning at one altitude) and its heatmap cache."""
    base = tmp_path_factory.mktemp("folder")
    toml = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    cfg = SweepConfig(scenario=str(toml), altitudes_m=(40.0,), seeds=(0,), episodes=300,
                      algorithms=("shortest", "qlearning", "optimal"),
                      weights=((0.025, 0.9, 0.075),))
    run_sweep(cfg, base / "sweep", jobs=1, cache_dir=base / "cache")
    records = {json.loads(p.read_text())["row"]["algorithm"]: p
               for p in sorted((base / "sweep" / "records").glob("*.json"))}
    return {"base": base, "sweep": base / "sweep", "cache": base / "cache", "records": records,
            "config": cfg}


@pytest.fixture
def folder(made, tmp_path):
    """A copy of the finished sweep, to damage; and the path of each record in it by algorithm."""
    out = tmp_path / "s"
    shutil.copytree(made["sweep"], out)
    return out, {a: out / "records" / p.name for a, p in made["records"].items()}


def _one_line(code, err, *needles):
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, (code, err)
    for n in needles:
        assert n in err, (n, err)


def _uavho(*args, timeout=60):
    """The CLI in a subprocess, for what could block: a hang fails the test, not the suite."""
    return subprocess.run([sys.executable, "-m", "uavho", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


# --------------------------------------------------------------------------- not regular files


@pytest.mark.parametrize("which", ["record", "sweep.json"])
def test_a_fifo_in_the_folder_blocks_neither_report_nor_resume(folder, made, which):
    out, recs = folder
    victim = recs["shortest"] if which == "record" else out / "sweep.json"
    victim.unlink()
    os.mkfifo(victim)
    for args in (["report", out, "--cache-dir", made["cache"]],
                 ["sweep", "--out", out, "--resume", "--no-report", "--cache-dir", made["cache"]]):
        r = _uavho(*args)
        _one_line(r.returncode, r.stderr, str(victim), "is a FIFO; uavho reads only regular files")


def test_a_record_linked_to_a_device_or_a_folder_is_refused_before_reading(cli, folder):
    out, recs = folder
    victim = recs["optimal"]
    for target, kind in (("/dev/zero", "a device"), (str(out / "records"), "a folder")):
        victim.unlink()
        victim.symlink_to(target)
        _one_line(*cli("report", out)[::2], str(victim), f"is {kind}", "--resume re-runs")


def test_a_record_above_the_size_bound_is_refused_unread(cli, folder):
    out, recs = folder
    with open(recs["optimal"], "r+b") as f:
        f.truncate(MAX_RECORD_BYTES + 1)  # sparse: nothing of it is ever read
    _one_line(*cli("report", out)[::2], recs["optimal"].name, "at most 256.00 MiB")


# --------------------------------------------------------------------------- wrong fields


def _edit(path: Path, change) -> None:
    rec = json.loads(path.read_text())
    change(rec)
    path.write_text(json.dumps(rec))


def _set(*keys, value):
    def change(rec):
        d = rec
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return change


def _pop(*keys):
    def change(rec):
        d = rec
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]
    return change


@pytest.mark.parametrize("algorithm, change, field", [
    ("optimal", _pop("row", "run_id"), "row.run_id is null, not "),
    ("optimal", _pop("row", "heatmap_key"), "row.heatmap_key is null; it must be 64 hexadecimal "
                                            "digits"),
    ("shortest", _set("row", "altitude_m", value="40"), "row.altitude_m is a text '40', not this "
                                                        "run's 40.0"),
    ("shortest", _set("row", "handoffs", value="3"), "row.handoffs is a text '3'; it must be an "
                                                     "integer in [0, 2^53]"),
    ("shortest", _set("row", "handoffs", value=-2), "row.handoffs is -2"),
    ("shortest", _set("row", "reached", value="True"), "row.reached is a text 'True'; it must be "
                                                       "true or false"),
    ("optimal", _set("row", "w_en", value="0.025"), "row.w_en is a text '0.025', not this run's "
                                                    "0.025"),
    ("optimal", _set("row", "disconnectivity_pct", value=250.0), "row.disconnectivity_pct is "
                                                                 "250.0; it must be a number in "
                                                                 "[0, 100]"),
    ("optimal", _set("row", "heatmap_key", value=["x"]), "row.heatmap_key is a list"),
    ("qlearning", _set("learning_curve", "episode_return", value=["-3.5", "-2"]),
     "learning_curve.episode_return is not a list of numbers"),
    ("qlearning", _set("learning_curve", value=None), "a Q-learning record without "
                                                      "learning_curve"),
    ("qlearning", _set("trajectory", 0, value=[0, 10**30]), "trajectory holds points that are not "
                                                            "grid indices"),
    ("qlearning", _set("rsrp_dbm", 1, value=1e300), "rsrp_dbm is not a list of numbers"),
    ("qlearning", _set("spec", "mission", value=[1, 2, 3, 4]), "spec.mission is a list, not this "
                                                               "run's null"),
    ("qlearning", _set("config", "start", value="a"), "config.start is a text 'a'"),
])
def test_a_record_with_a_field_of_the_wrong_type_or_range_is_one_line(cli, folder, algorithm,
                                                                      change, field):
    out, recs = folder
    _edit(recs[algorithm], change)
    code, _, err = cli("report", out)
    _one_line(code, err, f"record {recs[algorithm]} is damaged ({field}", "--resume re-runs")


@pytest.fixture(scope="module")
def made3d(made):
    """A finished 3-D sweep: the optimum over the layers 20 and 40 m, from 40 m."""
    cfg = SweepConfig(scenario=made["config"].scenario, altitudes_m=(40.0,),
                      layers_m=(20.0, 40.0), algorithms=("optimal",), seeds=(0,),
                      weights=((0.025, 0.9, 0.075),))
    out = made["base"] / "sweep3d"
    run_sweep(cfg, out, jobs=1, cache_dir=made["cache"])
    (rec,) = [p for p in sorted((out / "records").glob("*.json"))
              if json.loads(p.read_text())["row"]["layers"]]
    return out, rec


def _shorten(key):
    def change(rec):
        rec[key] = rec[key][:-1]
    return change


@pytest.mark.parametrize("change, field", [
    (lambda rec: rec.update(altitudes_m=[55.0] * len(rec["altitudes_m"])),
     "altitudes_m is not the altitude of each point's layer (20, 40 m)"),
    (_set("layers", 0, value=9), "layers is not a list of "),
    (_shorten("layers"), "layers is not a list of "),
    (_set("config", "layers_m", value=[20.0, 80.0]), "config.layers_m is a list, not this "
                                                     "run's [20.0, 40.0]"),
    (_set("extra", "layer_changes", value=99), "extra.layer_changes is 99, not the "),
])
def test_a_3d_record_with_damaged_layers_is_one_line(cli, made3d, tmp_path, change, field):
    """The layers flown were read unchecked: the report drew a path at 55 m, no layer."""
    src, rec = made3d
    out = tmp_path / "s"
    shutil.copytree(src, out)
    victim = out / "records" / rec.name
    _edit(victim, change)
    code, _, err = cli("report", out)
    _one_line(code, err, f"record {victim} is damaged ({field}", "--resume re-runs")


@pytest.mark.parametrize("column", RUN_COLUMNS)
def test_every_column_of_a_row_is_checked(folder, column):
    """Each column declared in spec.COLUMNS is checked when a record is read back: its type
    and range, or for a setting of the run that it is the run's own."""
    out, recs = folder
    _edit(recs["qlearning"], _set("row", column, value=["x"]))
    with pytest.raises(DataError, match=rf"\(row\.{column} is a list[;,] ") as err:
        load_sweep(out)
    assert str(recs["qlearning"]) in str(err.value)


def test_a_trajectory_off_its_map_is_refused_by_the_report(cli, folder, made):
    out, recs = folder
    _edit(recs["shortest"], _set("trajectory", 3, value=[25, 3]))  # the map is 20 x 20
    code, _, err = cli("report", out, "--cache-dir", made["cache"])
    _one_line(code, err, f"record {recs['shortest']} is damaged (its trajectory leaves the 20 x "
                         "20 grid of its map)")


@pytest.mark.parametrize("text, why", [
    ("[" * 100_000 + "]" * 100_000, "nested deeper than a JSON reader takes"),
    ('{"format": "uavho.run", "run_id": NaN}', "NaN is not a JSON number"),
    ('{"format": "uavho.run", "x": -Infinity}', "-Infinity is not a JSON number"),
    ('{"format": 1' + "0" * 5000 + "}", "not readable JSON"),
])
def test_deep_or_non_strict_json_is_one_line(cli, folder, text, why):
    out, recs = folder
    recs["optimal"].write_text(text)
    _one_line(*cli("report", out)[::2], f"record {recs['optimal']} is damaged ({why}")
    (out / "sweep.json").write_text(text)
    _one_line(*cli("report", out)[::2], f"{out / 'sweep.json'} is damaged or not a uavho sweep "
                                        f"({why}")


def test_the_resume_refuses_what_the_report_refuses(folder, made):
    out, recs = folder
    _edit(recs["optimal"], _set("row", "objective", value="1.2"))
    with pytest.raises(DataError, match=r"row\.objective is a text '1\.2'") as err:
        run_sweep(None, out, resume=True, cache_dir=made["cache"])
    assert "\n" not in str(err.value)
    assert json.loads(recs["optimal"].read_text())["row"]["objective"] == "1.2"  # kept as it is


# --------------------------------------------------------------------------- fuzzed


FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
_DEEP = "@deep@"
_HOSTILE = st.one_of(
    st.none(), st.booleans(), st.text(max_size=8), st.integers(-2**70, 2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([10**400, -1e308, 2**53 + 1]),
    st.lists(st.one_of(st.text(max_size=3), st.integers(-5, 5), st.none()), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.sampled_from([_DEEP]))
_PATHS = [("row", c) for c in ("altitude_m", "w_en", "top_k", "seed", "reached", "feasible",
                               "handoffs", "waypoints", "disconnectivity_pct", "battery_pct",
                               "objective", "optimality_gap_pct", "episodes", "total_steps",
                               "best_objective", "best_handoffs", "first_final_episode",
                               "stable_episode", "heatmap_key", "label", "algorithm", "preset",
                               "start_x", "run_id", "status")] + [
    ("row",), ("trajectory",), ("trajectory", 0), ("trajectory", 0, 1), ("cells",), ("cells", 2),
    ("rsrp_dbm",), ("rsrp_dbm", 0), ("learning_curve",), ("learning_curve", "episode_return"),
    ("learning_curve", "episode_return", 0), ("learning_curve", "episode_steps", 1),
    ("learning_curve", "episode_reached"), ("spec",), ("spec", "mission"), ("spec", "agent"),
    ("config",), ("config", "step_m"), ("config", "start"), ("config", "start_m"), ("run_id",),
    ("format",)]


def _mutate(doc, path, value, delete):
    d = doc
    for k in path[:-1]:
        if isinstance(d, dict) and k in d:
            d = d[k]
        elif isinstance(d, list) and isinstance(k, int) and k < len(d):
            d = d[k]
        else:
            return
    k = path[-1]
    if isinstance(d, dict) or (isinstance(d, list) and isinstance(k, int) and k < len(d)):
        if delete and isinstance(d, dict):
            d.pop(k, None)
        else:
            d[k] = value


def _text(doc) -> str:
    text = json.dumps(doc, allow_nan=True)  # NaN and Infinity literals, as a hostile file has
    return text.replace(json.dumps(_DEEP), "[" * 50_000 + "]" * 50_000)


@FUZZ
@given(data=st.data())
def test_fuzzed_records_never_give_a_traceback(made, tmp_path_factory, data):
    out = tmp_path_factory.mktemp("fuzz") / "s"
    shutil.copytree(made["sweep"], out)
    algorithm = data.draw(st.sampled_from(sorted(made["records"])))
    victim = out / "records" / made["records"][algorithm].name
    doc = json.loads(victim.read_text())
    for _ in range(data.draw(st.integers(1, 3))):
        _mutate(doc, data.draw(st.sampled_from(_PATHS)), data.draw(_HOSTILE),
                data.draw(st.booleans()))
    victim.write_text(_text(doc))
    try:
        sweep = load_sweep(out)
    except DataError as exc:
        assert "\n" not in str(exc) and str(victim) in str(exc) and len(str(exc)) < 700, exc
        return
    # what is accepted, the tables and the figures take
    write_tables(SweepDir(out), sweep.config.expand())
    summarize(sweep.rows)
    for figure in (learning_figure, comparison_figure, gap_figure, pareto_figure):
        figure(sweep)
    try:
        heatmaps = load_heatmaps(sweep, cache_dir=made["cache"])
    except DataError as exc:
        assert str(victim) in str(exc) and "\n" not in str(exc)
        return
    trajectories_figure(sweep, heatmaps[40.0], 40.0)


@pytest.mark.parametrize("key, value", [("missions", [[30, "a", 370, 350]]),
                                        ("missions", [[30, 10**400, 370, 350]]),
                                        ("start_m", [float("nan"), 1]), ("scenario", 5),
                                        ("agent", [["alpha"]]), ("altitudes_m", 40)])
def test_a_sweep_json_with_a_bad_field_is_one_line(cli, folder, key, value):
    out, _ = folder
    doc = json.loads((out / "sweep.json").read_text())
    doc["config"][key] = value
    (out / "sweep.json").write_text(json.dumps(doc))
    _one_line(*cli("report", out)[::2], f"{out / 'sweep.json'} is damaged or not a uavho sweep")


_CONFIG_KEYS = ["scenario", "los_mode", "altitudes_m", "thresholds_dbm", "weights", "algorithms",
                "seeds", "presets", "top_k", "episodes", "agent", "associations", "missions",
                "start_m", "goal_m", "heatmap_file", "heatmap_key"]


@FUZZ
@given(data=st.data())
def test_fuzzed_sweep_json_never_gives_a_traceback(made, tmp_path_factory, data):
    out = tmp_path_factory.mktemp("fuzz") / "s"
    shutil.copytree(made["sweep"], out)
    doc = json.loads((out / "sweep.json").read_text())
    doc["config"]["agent"] = [["alpha", 0.5]]  # valid, so that their items can be damaged
    if data.draw(st.booleans()):
        doc["config"]["missions"] = [[30.0, 30.0, 370.0, 350.0], [50.0, 50.0, 300.0, 300.0]]
    else:
        doc["config"].update(start_m=[30.0, 30.0], goal_m=[370.0, 350.0])
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from(_CONFIG_KEYS + ["@top"]))
        path = ("config",) if key == "@top" else ("config", key)
        for _ in range(data.draw(st.integers(0, 2))):
            path = (*path, data.draw(st.integers(0, 1)))  # an item, when there is one
        _mutate(doc, path, data.draw(_HOSTILE), data.draw(st.booleans()))
    (out / "sweep.json").write_text(_text(doc))
    try:
        cfg = SweepDir(out).read_config()
    except DataError as exc:
        assert "\n" not in str(exc) and "sweep.json" in str(exc), exc
        return
    # what is accepted is a valid sweep: it expands, compares and round-trips
    specs = cfg.expand()
    assert SweepConfig.from_dict(cfg.to_dict()) == cfg
    cfg.differences(made["config"])
    assert all(isinstance(s.run_id, str) for s in specs)
    for m in cfg.missions:
        assert len(m) == 4 and all(isinstance(v, float) for v in m)
