"""``uavho layout`` and ``uavho calibrate`` as a user runs them; the library under them is quiet."""

from __future__ import annotations

import runpy
import sys

import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho.config import load_scenario, scenario_from_dict


@pytest.fixture
def tiny_toml(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


@pytest.mark.parametrize("args,needle", [
    (["--sites", "0"], "--sites"),
    (["--isd", "50"], "--isd"),
    (["--isd", "nan"], "--isd"),
    (["--step", "3"], "--step"),
    (["--area", "3010"], "--area"),
    (["--area", "1000"], "--area 1000 is too small"),
    (["--sites", "60", "--area", "3000"], "--area 3000 is too small"),
    (["--two-sector", "23"], "--two-sector"),
    (["--tilt", "91"], "--tilt"),
    (["--tx-power", "81"], "--tx-power"),
    (["--layout-seed", "-1"], "--layout-seed"),
    (["--name", 'a"b'], "--name"),
    (["--out", "city.txt"], ".toml"),
    # a layout that is valid as a layout but that no command could load: refused unwritten
    (["--sites", "1400", "--isd", "200"], "cells and"),
    # a grid too fine for the area the options make: named by those options, not scenario keys
    (["--sites", "3", "--isd", "100000"], "the area of 100100 m that 3 site(s) at --isd 100000 "
                                          "need is 5005 grid points of --step 20 per side"),
    (["--area", "100000"], "--area 100000 is 5000 grid points of --step 20 per side"),
])
def test_layout_bad_input_is_one_line_and_writes_nothing(cli, tmp_path, monkeypatch, args,
                                                         needle):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("layout", *args, *([] if "--out" in args else ["--out", "city.toml"]))
    assert code == 1 and out == ""
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args,needle", [
    (["--tilts", "91"], "--tilts"),
    (["--tilts", "8,8"], "twice"),
    (["--powers", "30:24:1"], "--powers"),
    (["--powers", "24:30:0"], "--powers"),
    (["--powers", "24:1e9:0.001"], "at most"),
    (["--powers", "81"], "--powers"),
    (["--threshold", "inf"], "--threshold"),
    (["--scenario", "atlantis"], "unknown scenario"),
])
def test_calibrate_bad_input_is_one_line(cli, tiny_toml, args, needle):
    if "--scenario" not in args:
        args = args + ["--scenario", str(tiny_toml)]
    code, out, err = cli("calibrate", *args)
    assert code == 1 and out == ""
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_default_layout_reproduces_the_leuven_preset(cli, tmp_path):
    path = tmp_path / "city.toml"
    code, out, err = cli("layout", "--out", path)
    assert code == 0, err
    assert "22 sites / 64 cells" in out
    made, preset = load_scenario(path), load_scenario("leuven")
    assert made.sites == preset.sites
    assert made.to_dict() == preset.to_dict()
    code, printed, _ = cli("layout")  # no --out: the same text on stdout
    assert code == 0 and printed == path.read_text(encoding="utf-8")


def test_seven_sites_at_400m_load_and_build_a_map(cli, cache, tmp_path):
    path = tmp_path / "seven.toml"
    code, _, err = cli("layout", "--sites", "7", "--isd", "400", "--step", "100", "--out", path)
    assert code == 0, err
    sc = load_scenario(path)
    assert len(sc.sites) == 7 and sc.n_cells == 19 and sc.grid_size == 30
    assert sc.sites != load_scenario("leuven").sites[:7]
    code, out, err = cli("build-heatmap", "--scenario", path, "--h", "40")
    assert code == 0 and "built" in out, err


def test_layout_grows_the_area_until_every_site_fits(cli):
    code, text, err = cli("layout", "--sites", "60", "--step", "100")
    assert code == 0, err
    import tomllib
    sc = scenario_from_dict(tomllib.loads(text))
    assert len(sc.sites) == 60 and sc.area_m > 3000 and sc.area_m % 100 == 0
    xy = [(s.x_m, s.y_m) for s in sc.sites]
    assert len(set(xy)) == 60


def test_calibrate_renders_the_scan(cli, tiny_toml):
    from uavho.radio.calibrate import scan
    code, out, err = cli("calibrate", "--scenario", tiny_toml, "--tilts", "6,8",
                         "--powers", "26:27:1")
    assert code == 0, err
    rows = scan(load_scenario(tiny_toml), [6.0, 8.0], [26.0, 27.0])
    lines = [ln for ln in out.splitlines() if ln.count("%") == 4]
    assert len(lines) == 4
    for line, r in zip(lines, rows):
        assert f"{100 * r.coverage[40.0]:.1f}%" in line
        assert line.rstrip("│ ").endswith("yes" if r.ok else "no")


def test_calibrate_says_which_sites_lose_their_own_tilt_or_power(cli, tmp_path):
    d = small_scenario_dict()
    d["sites"][0]["tilt_deg"] = 4.0
    toml = write_scenario_toml(tmp_path / "own.toml", d)
    code, _, err = cli("calibrate", "--scenario", toml, "--tilts", "8", "--powers", "27")
    assert code == 0, err
    assert "1 of the 2 sites gives its own tilt_deg or tx_power_dbm (A)" in " ".join(err.split())


@pytest.mark.filterwarnings("ignore:.*found in sys.modules:RuntimeWarning")
def test_the_library_never_prints(capsys, monkeypatch, small_scenario):
    from uavho.radio.calibrate import scan
    from uavho.radio.layout import city_toml
    assert city_toml().startswith("# uavho default scenario 'leuven'")
    assert len(scan(small_scenario, [8.0], [27.0], progress=lambda d, n: None)) == 1
    monkeypatch.setattr(sys, "argv", ["x", "--tilts", "8"])
    for module in ("uavho.radio.layout", "uavho.radio.calibrate"):  # no script behind them
        runpy.run_module(module, run_name="__main__")
    assert capsys.readouterr() == ("", "")


def test_layout_of_one_site_takes_its_default_two_sector_count(cli, tmp_path):
    """--two-sector defaults to 2, or to N when there are fewer sites (it was refused for N = 1
    although never given)."""
    code, out, err = cli("layout", "--sites", "1")
    assert code == 0, err
    assert "--two-sector 1" in out and out.count("[[sites]]") == 1
    assert cli("layout", "--sites", "1", "--two-sector", "2")[0] == 1
    code, _, err = cli("layout", "--sites", "1", "--out", tmp_path / "one.toml")
    assert code == 0 and "2 cells are fewer than the default K = 3 serving ranks: give --top-k 2" \
        in err, err
