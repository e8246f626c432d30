"""The channel model and the heatmap builder against the standards' spot values and
tests/naive.py."""

from __future__ import annotations

import dataclasses
import math

import naive
import numpy as np
import pytest
from conftest import small_scenario_dict

from uavho.config import ENVIRONMENTS, CityConfig, scenario_from_dict
from uavho.errors import DataError
from uavho.radio import _kernels as K
from uavho.radio import build_heatmap, cell_table, gaussian_field, p1410_city

# --------------------------------------------------------------------------- spot values


def test_pathloss_spot_values_tr36777():
    # ns-3 toolkit spot checks (docs/radio.md#pathloss)
    assert K.pathloss_nlos_db(200.0, 200.0, 50.0, 25.0, 2.0) == pytest.approx(99.45, abs=0.01)
    assert K.pathloss_los_db(500.0, 500.0, 100.0, 25.0, 2.0) == pytest.approx(93.40, abs=0.01)


def test_los_probability_spot_value():
    assert K.los_probability(200.0, 50.0) == pytest.approx(0.9672, abs=1e-4)
    assert K.los_probability(5000.0, 120.0) == 1.0  # above 100 m everything is LoS
    assert K.los_probability(10.0, 20.0) == 1.0


def test_element_pattern_peak_and_floor():
    assert K.element_gain_db(90.0, 0.0, 8.0, 65.0, 65.0, 30.0, 30.0) == pytest.approx(8.0)
    # off boresight it drops, never below G_max - A_max
    assert K.element_gain_db(90.0, 40.0, 8.0, 65.0, 65.0, 30.0, 30.0) < 8.0
    assert K.element_gain_db(0.0, 180.0, 8.0, 65.0, 65.0, 30.0, 30.0) == pytest.approx(-22.0)


@pytest.mark.parametrize("n,tilt", [(8, 8.0), (10, 12.0), (4, 0.0)])
def test_array_peaks_on_tilted_boresight(n, tilt):
    # the array factor alone peaks at 10 log10 N where the beam points (elevation -tilt)
    assert K.array_factor_db(math.radians(-tilt), math.radians(tilt), n, 0.5) == pytest.approx(
        10 * math.log10(n), abs=1e-9)
    # the composite gain there is the element gain at that zenith plus 10 log10 N
    dx, dz = 1000.0, -1000.0 * math.tan(math.radians(tilt))
    g = K.bs_gain_db(dx, 0.0, dz, 0.0, tilt, n, 0.5, 8.0, 65.0, 65.0, 30.0, 30.0)
    el = K.element_gain_db(90.0 + tilt, 0.0, 8.0, 65.0, 65.0, 30.0, 30.0)
    assert g == pytest.approx(el + 10 * math.log10(n), abs=1e-6)
    if tilt == 0.0:
        assert g == pytest.approx(8.0 + 10 * math.log10(n), abs=1e-6)


# --------------------------------------------------------------------------- kernels vs naive


def test_gain_matches_naive_double_sum():
    rng = np.random.default_rng(1)
    for _ in range(300):
        dx, dy = rng.uniform(-2000, 2000, 2)
        dz = rng.uniform(-30, 300)
        az, tilt = rng.uniform(-180, 180), rng.uniform(0, 15)
        n = int(rng.integers(1, 12))
        got = K.bs_gain_db(dx, dy, dz, az, tilt, n, 0.5, 8.0, 65.0, 65.0, 30.0, 30.0)
        assert got == pytest.approx(naive.bs_gain(dx, dy, dz, az, tilt, n, 0.5), abs=1e-6)


def test_pathloss_and_plos_match_naive():
    rng = np.random.default_rng(2)
    for _ in range(500):
        h = float(rng.uniform(1.6, 300))
        d2 = float(rng.uniform(1, 4000))
        d3 = math.hypot(d2, h - 25)
        assert K.los_probability(d2, h) == pytest.approx(naive.p_los(d2, h), rel=1e-12)
        assert K.pathloss_los_db(d2, d3, h, 25.0, 1.8) == pytest.approx(
            naive.pathloss(d2, d3, h, 25.0, 1.8, True), abs=1e-9)
        assert K.pathloss_nlos_db(d2, d3, h, 25.0, 1.8) == pytest.approx(
            naive.pathloss(d2, d3, h, 25.0, 1.8, False), abs=1e-9)


def test_segment_blocked_matches_naive():
    rng = np.random.default_rng(3)
    raster = np.where(rng.random((40, 40)) < 0.3, rng.rayleigh(15, (40, 40)), 0).astype(np.float32)
    top = float(raster.max())
    for _ in range(400):
        p0 = (*rng.uniform(0, 200, 2), 25.0)
        p1 = (*rng.uniform(0, 200, 2), float(rng.uniform(2, 120)))
        assert K.segment_blocked(*p0, *p1, raster, 5.0, top) == naive.blocked(p0, p1, raster, 5.0)


@pytest.mark.parametrize("mode", ["geometric", "expected", "sampled"])
def test_parallel_and_serial_builders_agree(small_scenario, mode):
    a = build_heatmap(small_scenario, 40.0, mode, parallel=True)
    b = build_heatmap(small_scenario, 40.0, mode, parallel=False)
    np.testing.assert_array_equal(a.rsrp, b.rsrp)
    np.testing.assert_array_equal(a.los, b.los)


@pytest.mark.parametrize("mode", ["geometric", "expected", "sampled"])
@pytest.mark.parametrize("h", [20.0, 80.0])
def test_rsrp_identity_from_the_map_alone(small_scenario, mode, h):
    """docs/formats.md: rsrp == tx_power + gain - pathloss(los) - shadow, re-derived with
    tests/naive.py."""
    hm = build_heatmap(small_scenario, h, mode)
    cells = hm.cells
    ant = small_scenario.radio.antenna
    fc = hm.attrs["fc_hz"] / 1e9
    rng = np.random.default_rng(4)
    for _ in range(200):
        i, j = rng.integers(0, len(hm.x), 2)
        c = int(rng.integers(0, hm.n_cells))
        dx, dy = hm.x[i] - cells["x"][c], hm.y[j] - cells["y"][c]
        dz = h - cells["height_m"][c]
        d2 = max(math.hypot(dx, dy), 1.0)
        d3 = math.hypot(d2, dz)
        gain = naive.bs_gain(dx, dy, dz, cells["azimuth_deg"][c], cells["tilt_deg"][c],
                             ant.n_elements, ant.spacing_wavelengths)
        if mode == "expected":
            p = hm.los[i, j, c] / 255.0
            pl = (p * naive.pathloss(d2, d3, h, cells["height_m"][c], fc, True)
                  + (1 - p) * naive.pathloss(d2, d3, h, cells["height_m"][c], fc, False))
        else:
            pl = naive.pathloss(d2, d3, h, cells["height_m"][c], fc, bool(hm.los[i, j, c]))
        expect = cells["tx_power_dbm"][c] + gain - pl - hm.shadow_db[i, j, c]
        assert hm.rsrp[i, j, c] == pytest.approx(expect, abs=2e-3)


def test_expected_mode_stores_plos(small_scenario):
    hm = build_heatmap(small_scenario, 40.0, "expected")
    c, i, j = 0, 3, 17
    d2 = max(math.hypot(hm.x[i] - hm.cells["x"][c], hm.y[j] - hm.cells["y"][c]), 1.0)
    assert hm.los[i, j, c] == round(255 * naive.p_los(d2, 40.0))
    assert "P_LoS" in hm.attrs["los_encoding"]


def test_geometric_los_blocks_behind_buildings(small_scenario):
    """Low flights see fewer sites than high ones: the LoS share grows with altitude."""
    shares = [build_heatmap(small_scenario, h).los.mean() for h in (20.0, 40.0, 120.0)]
    assert shares[0] < shares[1] < shares[2]
    assert shares[0] < 0.5 < shares[2]


def test_shadowing_off_gives_zero_shadow_and_on_has_sigma():
    off = scenario_from_dict(small_scenario_dict(shadowing={"enabled": False}))
    hm = build_heatmap(off, 40.0)
    assert not hm.shadow_db.any()
    on = scenario_from_dict(small_scenario_dict())
    sd = build_heatmap(on, 40.0, "expected").shadow_db
    assert 1.0 < float(sd.std()) < 8.0


def test_gaussian_field_statistics():
    rng = np.random.default_rng(0)
    fields = np.stack([gaussian_field(64, 20.0, 50.0, rng) for _ in range(40)])
    assert abs(fields.mean()) < 0.1
    assert fields.var() == pytest.approx(1.0, abs=0.1)
    # neighbour correlation ≈ exp(-20/50) = 0.67
    corr = np.mean(fields[:, :-1, :] * fields[:, 1:, :]) / fields.var()
    assert corr == pytest.approx(math.exp(-20 / 50), abs=0.06)


def test_los_probability_is_a_probability_where_38901_exceeds_one():
    # 13 < h <= 22.5 m just beyond 18 m: the product reaches 1.004 (stored as round(256) = 0)
    assert K.los_probability(18.111, 22.0) == 1.0 == naive.p_los(18.111, 22.0)
    d = np.linspace(18.0, 60.0, 400)
    assert max(K.los_probability(float(x), h) for x in d for h in (14.0, 18.0, 22.0)) <= 1.0


def test_expected_map_next_to_a_mast_stores_los_one():
    d = small_scenario_dict(shadowing={"enabled": False})
    d["sites"] = [{"name": "A", "x_m": 100.0, "y_m": 94.9, "height_m": 25.0,
                   "azimuths_deg": [0.0]}]
    hm = build_heatmap(scenario_from_dict(d), 22.0, "expected")
    # point (5, 5) at (110, 110) m lies 18.11 m away, where P_LoS uncapped is 1.004
    assert naive.p_los(18.11, 22.0) == 1.0
    assert hm.los[5, 5, 0] == 255


@pytest.mark.parametrize("mode", ["geometric", "expected", "sampled"])
def test_masts_stand_on_roofs_in_every_los_mode(mode, tmp_path):
    raster = np.zeros((80, 80), np.float32)
    raster[22, 26] = 40.0  # site A at (110, 130) sits on a 40 m roof, B on the ground
    np.save(tmp_path / "roofs.npy", raster)
    d = small_scenario_dict()
    d["city"] = {"raster": str(tmp_path / "roofs.npy"), "resolution_m": 5.0}
    hm = build_heatmap(scenario_from_dict(d), 40.0, mode)
    np.testing.assert_allclose(hm.cells["height_m"], [43.0] * 3 + [25.0] * 2)


def test_mast_below_a_roof_is_raised(small_scenario):
    raster = np.zeros((80, 80), np.float32)
    raster[22, 26] = 40.0  # site A at (110, 130) sits on a 40 m roof
    cells = cell_table(small_scenario, raster)
    assert cells["height_m"][0] == pytest.approx(43.0)
    assert cells["height_m"][3] == pytest.approx(25.0)


# --------------------------------------------------------------------------- city


@pytest.mark.parametrize("env", list(ENVIRONMENTS))
def test_city_statistics_match_p1410(env):
    alpha, beta, gamma = ENVIRONMENTS[env]
    r = p1410_city(3000.0, CityConfig(environment=env, seed=9, resolution_m=5.0))
    assert r.shape == (600, 600) and r.dtype == np.float32
    built = r > 0
    assert built.mean() == pytest.approx(alpha, abs=0.03)
    # one height per building: the mean over built pixels estimates the Rayleigh mean γ√(π/2)
    assert r[built].mean() == pytest.approx(gamma * math.sqrt(math.pi / 2), rel=0.06)


def test_city_is_seeded():
    a = p1410_city(600.0, CityConfig(seed=1))
    b = p1410_city(600.0, CityConfig(seed=1))
    c = p1410_city(600.0, CityConfig(seed=2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_user_raster_is_used(tmp_path):
    raster = np.zeros((80, 80), np.float32)
    raster[30:50, :] = 200.0  # a wall across the map
    path = tmp_path / "city.npy"
    np.save(path, raster)
    d = small_scenario_dict()
    d["city"] = {"raster": str(path), "resolution_m": 5.0}
    sc = scenario_from_dict(d)
    hm = build_heatmap(sc, 40.0)
    # site B (x = 300 m) is east of the wall (x 150..250 m): points west of the wall cannot see it
    west = hm.los[:6, :, 3:].astype(bool)
    assert not west.any()
    assert dataclasses.replace(sc.city).raster == str(path.resolve())
    # heights in centimetres would raise the masts to kilometres: refused, with the likely cause
    np.save(path, raster * 100)
    with pytest.raises(DataError, match=r"holds a building of 20000 m; heights are in metres, "
                                        r"at most 1000 m \(is it in centimetres\?\)"):
        build_heatmap(scenario_from_dict(d), 40.0)


def test_a_map_too_big_for_memory_is_refused_before_allocation(small_scenario):
    from uavho.errors import ConfigError
    from uavho.radio.builder import check_fits, map_bytes
    assert map_bytes(small_scenario.grid_size, small_scenario.n_cells, 2) == 20 * 20 * (5 * 9 + 2)
    # shadowing on: one field's circulant embedding; an 80 x 80 raster of 5 m pixels
    need = map_bytes(small_scenario.grid_size, small_scenario.n_cells, 2, fields=True,
                     raster_pixels=80 * 80)
    assert need == 20 * 20 * (5 * 9 + 2 + 384) + 4 * 6400
    assert map_bytes(20, 5, 2, "sampled") == 20 * 20 * (5 * 9 + 2 + 8 + 384)
    enough = int(need / 0.8) + 1  # a build may take 80 % of the free memory
    check_fits(small_scenario, available=enough)
    with pytest.raises(ConfigError, match="would need .* GiB"):
        check_fits(small_scenario, available=enough - 2)
    with pytest.raises(ConfigError, match="would need .* GiB"):  # + the sites' uniform fields
        check_fits(small_scenario, available=enough, los_mode="sampled")
    huge = dataclasses.replace(small_scenario, area_m=400_000.0, step_m=1.0)  # J = 400 000
    with pytest.raises(ConfigError, match="coarser step_m"):
        build_heatmap(huge, 40.0)
