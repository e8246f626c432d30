"""Energy model (docs/energy.md#mission, docs/energy.md#power): spot values and a hand-computed
mission."""

import copy
import dataclasses
import itertools
import math

import pytest
from conftest import small_scenario_dict

from uavho.config import UavConfig, scenario_from_dict
from uavho.energy import EnergyModel, leg_energy_j, propulsion_power_w, vertical_energy_j
from uavho.errors import ScenarioError


def test_hover_power_is_p0_plus_pi():
    # docs/energy.md#power: P(0) = P_0 + P_i = 79.86 + 88.63 = 168.49 W
    assert propulsion_power_w(0.0) == pytest.approx(168.49, abs=0.01)


def test_power_at_30_mps():
    assert propulsion_power_w(30.0) == pytest.approx(356.28, abs=0.02)


def test_energy_per_metre_at_30_mps():
    em = EnergyModel(UavConfig(), 80.0)
    assert em.j_per_m == pytest.approx(11.88, abs=0.005)
    assert leg_energy_j(30.0, 20.0) == pytest.approx(237.5, abs=0.1)  # one grid step


@pytest.mark.parametrize("v, p", [(10.0, 126.0), (20.0, 178.3), (25.0, 249.0)])
def test_power_at_other_speeds(v, p):
    assert propulsion_power_w(v) == pytest.approx(p, abs=0.1)


def test_maximum_range_speed_is_about_18_3_mps():
    speeds = [15.0 + 0.1 * i for i in range(70)]
    best = min(speeds, key=lambda v: propulsion_power_w(v) / v)
    assert best == pytest.approx(18.3, abs=0.15)
    assert propulsion_power_w(best) / best == pytest.approx(8.83, abs=0.01)


def test_hand_computed_mission_at_80_m():
    # By hand with P(30) = 356.28 W: take-off = landing = 356.28 * 80 / 30 = 950.08 J;
    # a 3000 m path costs 356.28 / 30 * 3000 = 35 628 J; total 37 528.2 J of 2 500 kJ = 1.5011 %.
    em = EnergyModel(UavConfig(), 80.0)
    assert em.vertical_j == pytest.approx(950.08, abs=0.05)
    assert em.available_j == pytest.approx(2_500_000 - 2 * 950.08, abs=0.1)
    assert em.mission_energy_j(3000.0) == pytest.approx(37_528.2, abs=0.5)
    assert em.battery_pct(3000.0) == pytest.approx(1.5011, abs=1e-4)
    assert em.max_path_m == pytest.approx((2_500_000 - 2 * 950.08) / 11.87599, rel=1e-5)
    assert em.feasible(3000.0)


def test_budget_binds_with_a_small_battery():
    # E_C - E_S = 40 kJ at 120 m: E_A = 40 000 - 2 * 1425.1 = 37 149.8 J -> 3128.2 m of flight.
    em = EnergyModel(dataclasses.replace(UavConfig(), energy_budget_kj=40.0), 120.0)
    assert em.available_j == pytest.approx(37_149.8, abs=0.5)
    assert em.max_path_m == pytest.approx(3128.2, abs=0.1)
    assert em.feasible(3128.0) and not em.feasible(3129.0)
    assert em.battery_pct(em.max_path_m) == pytest.approx(100.0)


def test_momentum_climb_model():
    # docs/energy.md#climb: P_climb(5) = 239 W, P_desc(5) = 129 W; 120 m at 5 m/s, mean of both.
    uav = dataclasses.replace(UavConfig(), climb_model="momentum", climb_speed_mps=5.0)
    assert vertical_energy_j(120.0, uav) == pytest.approx(0.5 * (239 + 129) * 120 / 5, rel=0.01)


def test_every_corner_of_the_uav_bounds_gives_finite_energies():
    """The scenario's UAV bounds are physical (0.1 kg to 10 t, air of 0.1 to 2 kg/m³, rotors of
    1 cm to 20 m): at every corner of them the rotary-wing model stays finite and non-negative
    (beyond them, e.g. weight_n = 1e-300, it divided by zero); a value outside is one line."""
    bounds = {"weight_n": (1.0, 1e5), "air_density": (0.1, 2.0), "rotor_radius_m": (0.01, 20.0),
              "rotor_area_m2": (1e-3, 1300.0), "blade_angular_velocity": (1.0, 1e4),
              "tip_speed_mps": (1.0, 1000.0), "rotor_solidity": (1e-3, 1.0),
              "speed_mps": (1e-3, 200.0), "climb_speed_mps": (1e-3, 100.0)}
    base = small_scenario_dict()
    for corner in itertools.product(*[[(k, v) for v in b] for k, b in bounds.items()]):
        for climb in ("level", "momentum"):
            d = copy.deepcopy(base)
            d["uav"] = {**dict(corner), "climb_model": climb}
            m = EnergyModel(scenario_from_dict(d).uav, 300.0)
            for v in (m.power_w, m.j_per_m, m.vertical_j, m.budget_j):
                assert math.isfinite(v) and v >= 0, (corner, climb)
    for key, value in (("weight_n", 1e-300), ("rotor_area_m2", 1e4), ("air_density", 10.0)):
        d = copy.deepcopy(base)
        d["uav"] = {key: value}
        with pytest.raises(ScenarioError, match=f"uav.{key}"):
            scenario_from_dict(d)
