"""Malformed input, one clear line each: numbers as only ASCII writes them, exact seeds, values
bounded by what they mean, scenarios whose size is refused before any work."""

from __future__ import annotations

import copy
import json
import time

import numpy as np
import pytest
import typer
from conftest import small_scenario_dict, write_scenario_toml

from uavho import interop
from uavho.cli import options as o
from uavho.cli._common import parse_seeds
from uavho.config import load_scenario, scenario_from_dict
from uavho.errors import ConfigError, DataError, ScenarioError
from uavho.sweep import SweepConfig


@pytest.mark.parametrize("args", [
    ("report", "x", "--altitude", "٤٠"),        # Arabic-Indic digits
    ("report", "x", "--altitude", "４０"),       # full-width digits
    ("report", "x", "--altitude", "4_0"),       # an underscore between digits
    ("plan", "--algorithm", "shortest", "--h=4_0"),
    ("sweep", "--altitudes", "40,٨٠"),
    ("train", "--seed", "٣"),
])
def test_numbers_are_ascii_numbers(cli, args):
    code, _, err = cli(*args)
    assert code == 2 and err.count("\n") == 1 and "ASCII digits" in err, err
    option = [a for a in args if a.startswith("--")][-1].split("=")[0]
    assert err.startswith(f"uavho: error: {option} '"), err  # the option is named


@pytest.mark.parametrize("args, needle", [
    (("sweep", "--threshold", "-70", "--threshold", "-75"), "e.g. --threshold -70,-75"),
    (("sweep", "--thresholds", "-70", "--threshold=-75"), "--thresholds / --threshold is given 2"),
    (("sweep", "--h", "40", "--altitudes", "80", "--h", "120"),
     "--h / --altitudes is given 3 times ('40', '80', '120'); it is read once: give its values as "
     "one comma-separated list, e.g. --h 40,80,120"),
    (("build-heatmap", "--h", "40", "--h", "80"), "e.g. --h 40,80"),
    (("calibrate", "--tilts", "6", "--tilts", "8"), "e.g. --tilts 6,8"),
    (("sweep", "--presets", "default", "--presets", "paper"), "--presets is given 2 times ("
     "'default', 'paper'); give it once"),  # (not a list: one, or both)
    (("sweep", "--seeds", "5", "--seeds", "3"), "give it once"),  # (5 is a count, 5,3 two seeds)
    (("plan", "--h", "40", "--h", "80"), "--h is given 2 times ('40', '80'); give it once"),
    (("train", "--weights", "0.1,0.8,0.1", "--weights", "0.2,0.7,0.1"), "give it once"),
    (("train", "--seed", "1", "--seed", "2"), "--seed is given 2 times"),
])
def test_an_option_of_one_value_given_twice_is_refused_not_read_as_its_last(cli, args, needle):
    """Click keeps the last of repeated values without a word: a sweep asked for -70 and -75 dBm
    would sweep -75 alone."""
    code, out, err = cli(*args)
    assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert out == ""


@pytest.mark.parametrize("args", [
    ("report", "{d}/2024_12"),                                  # a positional folder
    ("report", "{d}/٣"),
    ("sweep", "--out", "{d}/2024_12", "--altitudes", "-1"),       # path options take any name
    ("plan", "--algorithm", "shortest", "--out={d}/4_0", "--h", "-1"),
    ("plan", "--scenario", "{d}/2024_12", "--algorithm", "shortest"),
])
def test_names_that_read_as_numbers_are_names(cli, tmp_path, args):
    """Folder and file names may look like numbers to Python (2024_12): only the values of the
    numeric options are checked; each command then says what it finds wrong about the rest."""
    code, _, err = cli(*[a.format(d=tmp_path) for a in args])
    assert "ASCII" not in err and code != 0 and err.count("\n") == 1, err


@pytest.mark.parametrize("args, shown", [
    (("sweep", "--jobs", "2.5"), "--jobs '2.5' is not a whole number"),
    (("train", "--seed=abc"), "--seed 'abc' is not a whole number"),
    (("train", "--seed", "1e3"), "--seed '1e3' is not a whole number: write it in digits"),
    (("train", "--max-steps", "2.5"), "--max-steps '2.5' is not a whole number"),
    (("train", "--max-steps", "inf"), "--max-steps 'inf' is not a whole number"),
    (("plan", "--top-k", "nan"), "--top-k 'nan' is not a whole number"),
    (("layout", "--layout-seed", "2.0"), "--layout-seed '2.0' is not a whole number"),
    (("plan", "--h", "forty"), "--h 'forty' is not a number"),
])
def test_a_value_of_the_wrong_form_is_named_with_what_is_allowed(cli, args, shown):
    code, _, err = cli(*args)
    assert code == 2 and err.count("\n") == 1 and shown in err and "e.g." in err, err
    assert "Input should be" not in err  # pydantic's words, not uavho's


def test_ordinary_numbers_are_still_numbers(cli, tmp_path):
    code, _, err = cli("report", tmp_path / "none", "--altitude", "4e1")
    assert "ASCII" not in err and "does not exist" in err


def test_a_count_is_any_exact_spelling_of_a_whole_number_a_seed_only_digits():
    """Counts as --episodes takes them (1e5 steps is a count a researcher writes); seeds exact."""
    assert [o.count(t) for t in ("3", " 300000 ", "3e5", "3.0", "2.5e3", "100e-2", "0e9999",
                                 "+7")] == [3, 300000, 300000, 3, 2500, 1, 0, 7]
    assert o.count("1e400") == 10**400  # (the setting's range check refuses it, naming it)
    for bad in ("2.5", "1e-3", "inf", "-Infinity", "nan", "", "abc", "0x10", "4_0", "٣", "1e5000"):
        with pytest.raises(typer.BadParameter):
            o.count(bad)
    assert o.seed("9007199254740993") == 9007199254740993 and o.seed("-1") == -1  # (range: later)
    for bad in ("1e3", "3.0", "", "٣", "0x10"):
        with pytest.raises(typer.BadParameter):
            o.seed(bad)


@pytest.mark.parametrize("args, sweep_hint", [
    (("plan", "--algorithm", "optimal", "--threshold", "-70,-75"), True),
    (("train", "--seed", "1,2"), True),
    (("sweep", "--top-k", "1,2"), False),
])
def test_a_list_given_to_a_one_value_option_is_named_as_a_list(cli, args, sweep_hint):
    code, _, err = cli(*args)
    assert code == 2 and err.count("\n") == 1, err
    assert f"{args[-2]} {args[-1]!r} is a list: {args[-2]} takes one value" in err, err
    assert ("run uavho sweep" in err) == sweep_hint, err


@pytest.mark.parametrize("args", [
    ("sweep", "--jobs", "1e999999999"),  # (as an integer: 400 MB)
    ("sweep", "--jobs", "1e9999999999999999999"),  # (beyond what Decimal holds)
    ("plan", "--top-k", "0e9999999999999999999"),
    ("train", "--seed", "9" * 4301),  # (beyond what Python reads as an int)
])
def test_a_number_too_large_to_make_is_one_line_at_once(cli, args):
    code, _, err = cli(*args)
    assert code == 2 and err.count("\n") == 1 and "is not a number this command can" in err, err
    assert "Traceback" not in err


def test_a_count_with_thousands_separators_is_told_to_drop_them(cli):
    code, _, err = cli("train", "--max-steps", "1,000")
    assert code == 2 and err.count("\n") == 1, err
    assert "write it without separators, e.g. 1000" in err and "is a list" not in err, err


def test_a_count_in_exponent_form_is_the_count(cli, tmp_path):
    out = tmp_path / "a.json"
    code, _, err = cli("train", "--h", "40", "--max-steps", "1.2e3", "--top-k", "2.0",
                       "--episodes", "3", "--out", out, "-q")
    assert code == 0, err
    config = json.loads(out.read_text())["config"]
    assert (config["agent"]["max_steps"], config["top_k"]) == (1200, 2)


def test_seeds_are_exact_integers():
    assert parse_seeds("0,9007199254740993") == (0, 9007199254740993)  # not ...992
    assert parse_seeds("3") == (0, 1, 2) and parse_seeds("5,") == (5,)
    for bad in ("1.0", "-1", "1e3", "1,1", "", "٣"):
        with pytest.raises(ConfigError):
            parse_seeds(bad)


def test_altitudes_closer_than_a_nanometre_are_one_value(cli):
    with pytest.raises(ConfigError, match="twice"):
        SweepConfig(scenario="leuven", altitudes_m=(40.0, 40.0000000000001))
    code, _, err = cli("sweep", "--altitudes", "40,40.0000000000001", "--no-report")
    assert code == 1 and "twice" in err


@pytest.mark.parametrize("kw, needle", [
    ({"step_m": 1e308}, "step_m"),
    ({"step_m": 20.0, "origin_m": (1e308, 1e308)}, "origin_m"),
    ({"step_m": 20.0, "origin_m": (2e7, 0.0)}, "origin_m"),
])
def test_import_options_are_bounded_by_what_they_mean(tmp_path, kw, needle):
    np.save(tmp_path / "m.npy", np.full((4, 4, 1), -70.0, np.float32))
    with pytest.raises(ConfigError, match=needle):
        interop.import_heatmap(tmp_path / "m.npy", altitude_m=80.0, **kw)


def test_implausible_dbm_values_are_refused(tmp_path):
    a = np.full((4, 4, 1), -70, np.int64)
    a[0, 0, 0] = -4_600_000_000_000_000_000
    np.save(tmp_path / "m.npy", a)
    with pytest.raises(DataError, match="not a plausible RSRP"):
        interop.import_heatmap(tmp_path / "m.npy", altitude_m=80.0, step_m=20.0)
    (tmp_path / "far.csv").write_text("x_m,y_m,cell,rsrp_dbm\n1e300,5,0,-70\n")
    with pytest.raises(DataError, match="within"):
        interop.import_heatmap(tmp_path / "far.csv", altitude_m=80.0)


def test_a_csv_field_over_the_csv_modules_limit_is_one_line(tmp_path, monkeypatch):
    (tmp_path / "m.csv").write_text("x_m,y_m,cell,rsrp_dbm\n5,5,\"" + "a" * 200_000 + "\",-70\n")
    with pytest.raises(DataError) as fast:  # pandas' parser takes the field; the map is refused
        interop.import_heatmap(tmp_path / "m.csv", altitude_m=80.0)
    assert "aaaa" not in str(fast.value)
    monkeypatch.setattr(interop, "_parse_csv_fast", lambda *a: None)  # the csv module's path
    with pytest.raises(DataError, match="not a valid CSV"):
        interop.import_heatmap(tmp_path / "m.csv", altitude_m=80.0)


def _changed(change):
    d = copy.deepcopy(small_scenario_dict())
    change(d)
    return d


@pytest.mark.parametrize("change, needle", [
    (lambda d: d["scenario"].update(name="a\x00b"), "printable"),
    (lambda d: d["scenario"].update(name="x" * 5000), "at most 100"),
    (lambda d: d["scenario"].update(name={"a": 1}), "name"),
    (lambda d: d["scenario"].update(area_m=1e6, step_m=10.0), "at most 4096"),
    (lambda d: d.__setitem__("sites", d["sites"] * 20_000), "at most 5000"),
    (lambda d: (d["scenario"].update(area_m=40_000.0, step_m=10.0),
                d.__setitem__("sites", d["sites"] * 20)), "values"),
])
def test_scenarios_too_large_or_oddly_named_are_refused_at_once(change, needle):
    t = time.perf_counter()
    with pytest.raises(ScenarioError, match=needle):
        scenario_from_dict(_changed(change))
    assert time.perf_counter() - t < 5.0  # refused from the numbers, not after building


def test_a_deeply_nested_scenario_file_is_one_line(tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ScenarioError, match="deep|not valid TOML"):
        load_scenario(str(p))
    p.write_text("x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n")
    with pytest.raises(ScenarioError, match="deep|not valid TOML"):
        load_scenario(str(p))


def test_the_cli_says_it_in_one_line(cli, tmp_path):
    toml = write_scenario_toml(tmp_path / "big.toml", _changed(
        lambda d: d["scenario"].update(area_m=1e6, step_m=10.0)))
    code, _, err = cli("build-heatmap", "--scenario", toml, "--h", "40",
                       "--cache-dir", tmp_path / "c")
    assert code == 1 and err.count("\n") == 1 and "at most 4096" in err
    assert not (tmp_path / "c").exists()
