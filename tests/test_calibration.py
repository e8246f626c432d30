"""The default scenario's calibration (docs/radio.md): the paper's Fig. 1 ordering at
T_th = -65 dBm."""

from __future__ import annotations

import pytest

from uavho.config import PAPER_ALTITUDES_M, load_scenario
from uavho.store import load_or_build


@pytest.fixture(scope="module")
def coverage(shared_cache):
    sc = load_scenario("leuven")
    return {h: load_or_build(sc, h, cache_dir=shared_cache)[0].coverage(-65.0)
            for h in PAPER_ALTITUDES_M}


def test_coverage_is_highest_at_40m_and_lowest_at_120m(coverage):
    c20, c40, c80, c120 = (coverage[h] for h in PAPER_ALTITUDES_M)
    assert c40 > c20 > c120
    assert c40 > c80 > c120
    assert all(0.50 <= c <= 0.95 for c in coverage.values()), coverage


def test_calibration_scan_agrees_with_the_built_maps_and_holds(coverage):
    """The scan's shifted coverage at the scenario's own P_T equals the built maps', the committed
    P_T lies inside the window that meets every criterion of docs/radio.md, and the default shortest
    path crosses holes at every paper altitude."""
    from uavho.radio.calibrate import scan
    sc = load_scenario("leuven")
    rows = scan(sc, [sc.radio.antenna.tilt_deg],
                [sc.radio.tx_power_dbm - 1, sc.radio.tx_power_dbm, sc.radio.tx_power_dbm + 1])
    own = rows[1]
    for h in PAPER_ALTITUDES_M:
        assert own.coverage[h] == pytest.approx(coverage[h], abs=1e-12)
        assert own.holes_on_shortest[h] > 0
    assert all(r.ok for r in rows)


def test_the_criteria_compare_only_the_paper_altitudes_a_scan_holds():
    from uavho.radio.calibrate import criteria_hold
    holes = {30.0: 2, 60.0: 1}
    assert criteria_hold({30.0: 0.7, 60.0: 0.8}, holes)  # no paper pair: ranges and holes only
    assert not criteria_hold({30.0: 0.7, 60.0: 0.99}, holes)  # 99 % covered: out of range
    assert not criteria_hold({30.0: 0.7, 60.0: 0.8}, {30.0: 2, 60.0: 0})  # no hole at 60 m
    both = {20.0: 0.8, 40.0: 0.7}  # 40 m must beat 20 m
    assert not criteria_hold(both, {20.0: 1, 40.0: 1})
    assert criteria_hold({20.0: 0.7, 40.0: 0.8, 55.0: 0.6}, {20.0: 1, 40.0: 1, 55.0: 3})
    assert not criteria_hold({40.0: 0.6, 120.0: 0.9}, {40.0: 1, 120.0: 1})  # 120 m lowest


def test_a_scan_gives_every_cell_the_pair_sites_with_their_own_values_too():
    """A site's own tilt and P_T are set aside: each row is the network with every cell at the
    scanned pair (before, such a site kept its tilt and had its own power shifted)."""
    import dataclasses

    from conftest import small_scenario_dict

    from uavho.config import scenario_from_dict
    from uavho.radio import build_heatmap
    from uavho.radio.calibrate import overridden_sites, scan

    d = small_scenario_dict(shadowing={"enabled": False})
    d["sites"][1].update(tilt_deg=2.0, tx_power_dbm=20.0)
    sc = scenario_from_dict(d)
    assert overridden_sites(sc) == ["B"]
    row, = scan(sc, [12.0], [33.0], threshold_dbm=-60.0, altitudes=(40.0,))
    uniform = dataclasses.replace(
        sc, sites=tuple(dataclasses.replace(s, tilt_deg=12.0, tx_power_dbm=33.0)
                        for s in sc.sites))
    want = build_heatmap(uniform, 40.0).coverage(-60.0)
    assert row.coverage[40.0] == pytest.approx(want, abs=1e-12)
    assert row.coverage[40.0] != pytest.approx(
        build_heatmap(dataclasses.replace(sc, radio=dataclasses.replace(
            sc.radio, tx_power_dbm=33.0, antenna=dataclasses.replace(sc.radio.antenna,
                                                                     tilt_deg=12.0))),
                      40.0).coverage(-60.0), abs=1e-3)  # the pair with B's overrides kept
