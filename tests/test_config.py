"""Scenario files and settings: every wrong field is one clear ConfigError."""

from __future__ import annotations

import copy

import pytest
from conftest import small_scenario_dict

from uavho.config import PAPER_WEIGHTS, Weights, check_altitude, load_scenario, scenario_from_dict
from uavho.errors import ConfigError


def test_default_scenario_matches_spec():
    sc = load_scenario("leuven")
    assert sc.grid_size == 150 and sc.step_m == 20.0 and sc.area_m == 3000.0
    assert len(sc.sites) == 22 and sc.n_cells == 64
    sectors = sorted(len(s.azimuths_deg) for s in sc.sites)
    assert sectors.count(2) == 2 and sectors.count(3) == 20
    assert all(s.height_m == 25.0 for s in sc.sites)
    assert sc.warehouse_m == (300.0, 500.0) and sc.dropoff_m == (2700.0, 2500.0)
    assert sc.radio.fc_hz == 1.8e9


@pytest.mark.parametrize("edit,needle", [
    (lambda d: d["radio"].update(fc_hz="high"), "radio.fc_hz"),
    (lambda d: d["radio"].update(tx_power_dbm=float("nan")), "radio.tx_power_dbm"),
    (lambda d: d["radio"]["antenna"].update(n_elements=0), "radio.antenna.n_elements"),
    (lambda d: d["radio"]["antenna"].update(n_elements=2.5), "radio.antenna.n_elements"),
    (lambda d: d["radio"].update(colour="blue"), "unknown key 'colour' in [radio]"),
    (lambda d: d["city"].update(environment="lunar"), "city.environment"),
    (lambda d: d["city"].update(raster="/no/such/file.npy"), "city.raster"),
    (lambda d: d["sites"][0].update(x_m=5000.0), "sites[0].x_m"),
    (lambda d: d["sites"][1].pop("azimuths_deg"), "azimuths_deg"),
    (lambda d: d["sites"][0].update(azimuths_deg=[0.0, 120.0, 360.0]),
     "sites[0].azimuths_deg = [0.0, 120.0, 360.0] points two sectors the same way (0 and 360 "
     "degrees: two identical cells)"),
    (lambda d: d["sites"][1].update(azimuths_deg=[-90.0, 270.0]), "(-90 and 270 degrees"),
    (lambda d: d["scenario"].update(step_m=30.0), "whole number"),
    (lambda d: d["scenario"].update(step_m=400.0), "at least 2 are needed"),
    (lambda d: d["city"].update(resolution_m=25.0), "city.resolution_m"),
    (lambda d: d["scenario"].update(warehouse_m=[-5.0, 10.0]), "warehouse_m"),
    (lambda d: d["radio"]["shadowing"].update(enabled="yes"), "radio.shadowing.enabled"),
    (lambda d: d.update(sites=[]), "[[sites]]"),
    (lambda d: d["uav"].update(speed_mps=0) if "uav" in d else d.update(uav={"speed_mps": 0}),
     "uav.speed_mps"),
])
def test_bad_scenario_fields_name_the_field(edit, needle):
    d = copy.deepcopy(small_scenario_dict())
    edit(d)
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(d)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_the_building_raster_is_never_coarser_than_the_grid(tmp_path):
    d = copy.deepcopy(small_scenario_dict())
    d["scenario"].update(area_m=40.0, step_m=2.0, warehouse_m=[3.0, 3.0], dropoff_m=[37.0, 37.0])
    d["sites"] = [{"x_m": 20.0, "y_m": 20.0, "azimuths_deg": [0.0]}]
    d["city"].pop("resolution_m")
    assert scenario_from_dict(d).city.resolution_m == 2.0  # not the 5 m default
    d["scenario"].update(step_m=4.0)
    assert scenario_from_dict(d).city.resolution_m == 4.0
    d["scenario"].update(step_m=10.0)
    assert scenario_from_dict(d).city.resolution_m == 5.0
    # a raster file of one's own keeps the documented 5 m default (its shape says so)
    import numpy as np
    np.save(tmp_path / "roofs.npy", np.zeros((8, 8), np.float32))
    d["scenario"].update(step_m=2.0)
    d["city"] = {"raster": str(tmp_path / "roofs.npy")}
    assert scenario_from_dict(d).city.resolution_m == 5.0
    # a pixel coarser than the grid: the bound is the step, and the message says so
    d["city"]["resolution_m"] = 3.0
    with pytest.raises(ConfigError, match=r"allowed is \[0.5, 2.0\] \(a pixel is at most the grid "
                                          r"step, scenario.step_m = 2 m"):
        scenario_from_dict(d)


def test_malformed_toml_and_unknown_preset(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario\nname = 'x'")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(str(bad))
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("atlantis")
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(str(tmp_path / "missing.toml"))


@pytest.mark.parametrize("h", [0, 1.5, 300.01, 500, float("nan"), float("inf")])
def test_altitude_outside_the_3gpp_range(h):
    with pytest.raises(ConfigError, match="altitude_m"):
        check_altitude(h)


def test_weights():
    assert Weights.parse("0.025,0.9,0.075") == PAPER_WEIGHTS["Prop. 1"]
    for text in ("0.5,0.5", "a,b,c", "0.5,0.6,0.1", "-0.1,1,0.1", "nan,0.5,0.5"):
        with pytest.raises(ConfigError, match="weights"):
            Weights.parse(text)
