"""Propulsion power and mission energy of a rotary-wing UAV (docs/energy.md#mission,
docs/energy.md#power).

The power model is Zeng, Xu, Zhang, "Energy Minimization for Wireless Communication with Rotary-Wing
UAV", IEEE TWC 18(4), 2019, eq. (12), with the parameters of its Table I (``UavConfig``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import UavConfig


def propulsion_power_w(v_mps: float, uav: UavConfig = UavConfig()) -> float:
    """Level-flight propulsion power P(V) [W] (Zeng 2019 eq. (12)).

    P(V) = P0 (1 + 3V²/U_tip²) + P_i (sqrt(1 + V⁴/(4 v0⁴)) - V²/(2 v0²))^½ + ½ d0 ρ s A V³,
    with P0 = δ/8 ρ s A Ω³ R³, P_i = (1 + k) W^{3/2} / sqrt(2 ρ A), v0 = sqrt(W / (2 ρ A)).
    """
    p0, pi, v0 = _hover_terms(uav)
    v2 = v_mps * v_mps
    blade = p0 * (1.0 + 3.0 * v2 / uav.tip_speed_mps**2)
    induced = pi * math.sqrt(math.sqrt(1.0 + v2 * v2 / (4.0 * v0**4)) - v2 / (2.0 * v0 * v0))
    parasite = 0.5 * uav.fuselage_drag_ratio * uav.air_density * uav.rotor_solidity \
        * uav.rotor_area_m2 * v_mps**3
    return blade + induced + parasite


def _hover_terms(uav: UavConfig) -> tuple[float, float, float]:
    """(P0 [W], P_i [W], v0 [m/s]): blade-profile and induced power in hover, mean induced
    velocity."""
    rho, a = uav.air_density, uav.rotor_area_m2
    p0 = uav.profile_drag_coefficient / 8.0 * rho * uav.rotor_solidity * a \
        * uav.blade_angular_velocity**3 * uav.rotor_radius_m**3
    pi = (1.0 + uav.induced_power_correction) * uav.weight_n**1.5 / math.sqrt(2.0 * rho * a)
    v0 = math.sqrt(uav.weight_n / (2.0 * rho * a))
    return p0, pi, v0


def leg_energy_j(v_mps: float, d_m: float, uav: UavConfig = UavConfig()) -> float:
    """E(v, d) = P(v) d / v [J] for a horizontal leg of length ``d_m`` (the paper's eq. (2))."""
    return propulsion_power_w(v_mps, uav) * d_m / v_mps


def vertical_energy_j(h_m: float, uav: UavConfig = UavConfig()) -> float:
    """Energy [J] of one take-off (or one landing) to/from altitude ``h_m``.

    ``climb_model = 'level'`` (default, docs/energy.md#mission): E(v, h) = P(v) h / v at the cruise
    speed. ``climb_model = 'momentum'``: axial momentum theory at ``climb_speed_mps``
    (docs/energy.md#climb), the mean of the climb and the descent energy, so take-off + landing
    stays 2 E.
    """
    if uav.climb_model == "level":
        return leg_energy_j(uav.speed_mps, h_m, uav)
    p_climb, p_desc = axial_power_w(uav.climb_speed_mps, uav)
    return 0.5 * (p_climb + p_desc) * h_m / uav.climb_speed_mps


def axial_power_w(v_mps: float, uav: UavConfig = UavConfig()) -> tuple[float, float]:
    """(P_climb, P_desc) [W]: the power of a vertical climb and of a vertical descent at speed
    ``v_mps``, by axial momentum theory (docs/energy.md#climb, docs/energy.md#layers).

    P_climb(V) = P0 + P_i [V/(2 v0) + sqrt((V/(2 v0))² + 1)],
    P_desc(V)  = P0 + P_i [-V/(2 v0) + sqrt((V/(2 v0))² + 1)],
    with P0, P_i, v0 of :func:`propulsion_power_w` (at V = 0 both are the hover power P(0)).
    """
    p0, pi, v0 = _hover_terms(uav)
    r = v_mps / (2.0 * v0)
    root = math.sqrt(r * r + 1.0)
    return p0 + pi * (r + root), p0 + pi * (-r + root)


def layer_change_energy_j(h_from_m: float, h_to_m: float, uav: UavConfig = UavConfig()) -> float:
    """Energy [J] of a vertical leg from ``h_from_m`` to ``h_to_m`` (docs/energy.md#layers).

    Axial momentum theory at ``climb_speed_mps`` V_c, whatever ``climb_model`` says (that setting
    is about take-off and landing): the power of :func:`axial_power_w` times the time |Δh| / V_c,
    P_climb(V_c) |Δh| / V_c up and P_desc(V_c) |Δh| / V_c down.
    """
    p_climb, p_desc = axial_power_w(uav.climb_speed_mps, uav)
    dh = float(h_to_m) - float(h_from_m)
    return (p_climb if dh > 0 else p_desc) * abs(dh) / uav.climb_speed_mps


@dataclass(frozen=True)
class EnergyModel:
    """The energy bookkeeping of one mission at altitude ``altitude_m`` (docs/energy.md#mission).

    Attributes are in J unless the name says otherwise.
    """

    uav: UavConfig
    altitude_m: float

    @property
    def power_w(self) -> float:
        return propulsion_power_w(self.uav.speed_mps, self.uav)

    @property
    def j_per_m(self) -> float:
        """Horizontal flight energy per metre at the cruise speed [J/m]."""
        return self.power_w / self.uav.speed_mps

    @property
    def vertical_j(self) -> float:
        """E(v, h) of one take-off or one landing [J]."""
        return vertical_energy_j(self.altitude_m, self.uav)

    @property
    def budget_j(self) -> float:
        """E_C - E_S [J]."""
        return self.uav.energy_budget_kj * 1e3

    @property
    def available_j(self) -> float:
        """E_A = (E_C - E_S) - 2 E(v, h) [J]: the energy left for horizontal flight (eq. (3))."""
        return self.budget_j - 2.0 * self.vertical_j

    @property
    def max_path_m(self) -> float:
        """The longest horizontal path the budget allows [m] (constraint P1.a as a length bound)."""
        return max(self.available_j, 0.0) / self.j_per_m

    def mission_energy_j(self, path_length_m: float) -> float:
        """Take-off + horizontal flight + landing energy [J]."""
        return 2.0 * self.vertical_j + self.j_per_m * path_length_m

    def battery_pct(self, path_length_m: float) -> float:
        """Battery consumption, 100 (take-off + flight + landing) / (E_C - E_S) [%]."""
        return 100.0 * self.mission_energy_j(path_length_m) / self.budget_j

    def feasible(self, path_length_m: float) -> bool:
        """Constraint P1.a: horizontal flight energy <= E_A."""
        return self.j_per_m * path_length_m <= self.available_j
