"""Synthetic network layouts: a jittered hexagonal plan of sites in a square city, as scenario TOML.

The paper's Leuven data (Colpaert et al. 2018) is not public. docs/radio.md fixes a stand-in: 22
sites in the 3 × 3 km area, 20 three-sector and 2 two-sector, about 650 m apart. :func:`city_toml`
with its defaults is the text of ``data/scenarios/leuven.toml``; any other number of sites,
inter-site distance, seed or area gives another city. Re-create the committed file with::

    uavho layout --out data/scenarios/leuven.toml

Azimuths are measured from east (+x) counter-clockwise, in degrees, like ``atan2(dy, dx)``.
"""

from __future__ import annotations

import math
import shlex

import numpy as np

from .. import settings
from ..config import _number
from ..errors import ConfigError

#: The defaults: the plan of the ``leuven`` preset.
DEFAULTS = {"sites": 22, "isd_m": 650.0, "seed": 2023, "area_m": 3000.0, "step_m": 20.0,
            "two_sector": 2, "tx_power_dbm": 27.0, "tilt_deg": 8.0}
FLAGS = {"sites": "--sites", "isd_m": "--isd", "seed": "--layout-seed", "area_m": "--area",
         "step_m": "--step", "two_sector": "--two-sector", "tx_power_dbm": "--tx-power",
         "tilt_deg": "--tilt"}
JITTER = 0.15  # each site moves by up to ±15 % of the ISD in x and y
EDGE_M = 50.0  # sites are kept this far inside the area
MAX_SITES = int(settings.N_SITES.hi)
MAX_AREA_M = 1e6  # what a scenario file allows (scenario.area_m)


def hex_lattice(n_sites: int, area_m: float, isd_m: float) -> np.ndarray:
    """The ``n_sites`` points of a hexagonal lattice of spacing ``isd_m`` nearest the area's centre
    (rows ``isd_m·√3/2`` apart, odd rows shifted by half a spacing), sorted by (y, x).

    Returns ndarray(float64, (n_sites, 2)), m; points may lie outside the area.
    """
    dy = isd_m * math.sqrt(3) / 2
    c = area_m / 2
    grow = math.ceil(math.sqrt(n_sites)) + 3  # enough candidate rows for n_sites points
    rows = max(int(area_m / dy) + 3, grow)
    cols = max(int(area_m / isd_m) + 3, grow)
    r, q = np.meshgrid(np.arange(-rows, rows + 1), np.arange(-cols, cols + 1), indexing="ij")
    r, q = r.ravel(), q.ravel()
    pts = np.stack([c + q * isd_m + (r % 2) * isd_m / 2, c + r * dy], axis=1)
    order = np.argsort(np.hypot(pts[:, 0] - c, pts[:, 1] - c), kind="stable")
    chosen = pts[order[:n_sites]]
    return chosen[np.lexsort((chosen[:, 0], chosen[:, 1]))]


def hex_layout(n_sites: int, area_m: float, isd_m: float, jitter: float, seed: int):
    """The points of :func:`hex_lattice`, each moved uniformly by up to ``jitter·isd_m`` in x and y
    and kept :data:`EDGE_M` inside the area.

    Returns (ndarray(float64, (n_sites, 2)) m, the generator, to draw the sectors with).
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 650]))
    chosen = hex_lattice(n_sites, area_m, isd_m)
    moved = chosen + rng.uniform(-jitter, jitter, size=chosen.shape) * isd_m
    return np.clip(moved, EDGE_M, area_m - EDGE_M), rng


def fit_margin(isd_m: float) -> float:
    """How far outside the area a lattice point may lie: ``isd_m / 2 - EDGE_M``. Such a point is
    pulled to :data:`EDGE_M` inside the edge by :func:`hex_layout`, so before the jitter every site
    stays at least ``isd_m / 2`` from the others."""
    return isd_m / 2 - EDGE_M


def lattice_fits(n_sites: int, area_m: float, isd_m: float) -> bool:
    """True if every point of :func:`hex_lattice` lies at most :func:`fit_margin` outside the
    area."""
    lattice = hex_lattice(n_sites, area_m, isd_m)
    margin = fit_margin(isd_m) + 1e-6
    return bool(np.all(lattice >= -margin)) and bool(np.all(lattice <= area_m + margin))


def fit_area(n_sites: int, isd_m: float, step_m: float, area_m: float | None = None) -> float:
    """The side of the area in m. With ``area_m`` given: ``area_m`` if all sites fit in it
    (:func:`lattice_fits`), else a ConfigError naming ``--area`` and an area that fits. With
    ``area_m=None``: 3000 m (rounded up to whole grid steps) if all sites fit in it, else the
    area, in whole grid steps, from which on every area fits: 2·(R_N − margin), R_N the distance
    of the farthest site from the centre."""
    a = area_m if area_m is not None else math.ceil(DEFAULTS["area_m"] / step_m - 1e-9) * step_m
    if lattice_fits(n_sites, a, isd_m):
        return a
    offsets = hex_lattice(n_sites, a, isd_m) - a / 2
    r_n = float(np.max(np.hypot(offsets[:, 0], offsets[:, 1])))
    need = max(a + step_m, math.ceil(2 * (r_n - fit_margin(isd_m)) / step_m - 1e-9) * step_m)
    if need > MAX_AREA_M:
        raise ConfigError(f"--sites {n_sites} at --isd {isd_m:g} m need an area of {need:g} m, "
                          f"more than the {MAX_AREA_M:g} m allowed; give fewer sites or a "
                          "smaller --isd")
    if area_m is not None:
        raise ConfigError(f"--area {area_m:g} is too small for --sites {n_sites} at --isd "
                          f"{isd_m:g} m: allowed is an area they all fit in, e.g. --area "
                          f"{need:g} or more, or leave --area out to grow it")
    return need


def check_plan(sites: int, isd_m: float, seed: int, area_m: float | None, step_m: float,
               two_sector: int, tx_power_dbm: float, tilt_deg: float) -> float:
    """Validate the options of :func:`city_toml` (one ConfigError naming the option, the value and
    what is allowed) and return the side of the area in m."""
    _number("", "--sites", sites, 1, MAX_SITES, integer=True)
    _number("", "--isd", isd_m, 200.0, 1e5)
    _number("", "--layout-seed", seed, 0, 2**63 - 1, integer=True)
    _number("", "--step", step_m, 5.0, 1000.0)
    _number("", "--two-sector", two_sector, 0, sites, integer=True)
    _number("", "--tx-power", tx_power_dbm, -50.0, 80.0)
    _number("", "--tilt", tilt_deg, -90.0, 90.0)
    if area_m is not None:
        _number("", "--area", area_m, 2 * EDGE_M, MAX_AREA_M, lo_open=True)
        ratio = area_m / step_m
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(f"--area {area_m:g} / --step {step_m:g} = {ratio:g} is not "
                              "allowed: the area must be a whole number of grid steps")
    area = fit_area(sites, isd_m, step_m, area_m)
    points = round(area / step_m)
    if points > settings.GRID_SIZE.hi:  # (said here, in the options the user gave)
        side = (f"--area {area_m:g}" if area_m is not None else
                f"the area of {area:g} m that {sites} site(s) at --isd {isd_m:g} need")
        fix = "a smaller --area" if area_m is not None else "a smaller --isd"
        raise ConfigError(f"{side} is {points} grid points of --step {step_m:g} per side; at "
                          f"most {int(settings.GRID_SIZE.hi)} are allowed: give a larger "
                          f"--step or {fix}")
    return area


def _num(v: float) -> str:
    """A number as short as it reads back exactly (``650.0`` -> ``650``)."""
    if isinstance(v, int):
        return str(v)
    return f"{v:g}" if float(f"{v:g}") == v else repr(float(v))


def _header(name: str, plan: dict) -> list[str]:
    """The comment lines on top of the file, with the command that re-creates it."""
    if plan == DEFAULTS and name == "leuven":
        first = ("# uavho default scenario 'leuven': a synthetic stand-in for the paper's Leuven "
                 "data (docs/radio.md).")
        radio = ("# Radio: P_T and tilt calibrated with `uavho calibrate` (see "
                 "docs/radio.md#calibration).")
    else:
        first = (f"# uavho scenario {name!r}: a synthetic {_num(plan['area_m'])} m square city "
                 "(docs/radio.md).")
        radio = ("# Radio: P_T and tilt as given; scan them with `uavho calibrate --scenario "
                 "FILE.toml` (see docs/radio.md#calibration).")
    opts = "".join(f" {FLAGS[k]} {_num(v)}" for k, v in plan.items() if v != DEFAULTS[k])
    if name != default_name(plan):
        opts += f" --name {shlex.quote(name)}"
    sites = (f"# Sites: `uavho layout{opts}` (jittered hexagonal layout, ISD "
             f"{_num(plan['isd_m'])} m, seed {plan['seed']}).")
    return [first, sites, radio, ""]


def default_name(plan: dict) -> str:
    """``leuven`` for the default plan, else ``hex<sites>-isd<isd>``."""
    return "leuven" if plan == DEFAULTS else f"hex{plan['sites']}-isd{_num(plan['isd_m'])}"


def city_toml(sites: int = 22, isd_m: float = 650.0, seed: int = 2023,
              area_m: float | None = None, step_m: float = 20.0, two_sector: int = 2,
              tx_power_dbm: float = 27.0, tilt_deg: float = 8.0, name: str | None = None) -> str:
    """The text of a scenario TOML: ``sites`` sites on a jittered hexagonal plan of inter-site
    distance ``isd_m`` centred in a square area, ``two_sector`` of them (drawn at random) with two
    sectors and the others with three, 25 m masts, the ``leuven`` radio and city settings.
    ``area_m=None`` takes 3000 m, grown to fit every site (:func:`fit_area`); ``name=None`` takes
    :func:`default_name`. The defaults give ``data/scenarios/leuven.toml`` exactly.

    Raises ConfigError (naming the option, the value and what is allowed) for a bad value.
    """
    area = check_plan(sites, isd_m, seed, area_m, step_m, two_sector, tx_power_dbm, tilt_deg)
    plan = {"sites": sites, "isd_m": float(isd_m), "seed": seed, "area_m": float(area),
            "step_m": float(step_m), "two_sector": two_sector,
            "tx_power_dbm": float(tx_power_dbm), "tilt_deg": float(tilt_deg)}
    name = default_name(plan) if name is None else name
    if not name.strip() or any(ch in name for ch in "\"\\\n\r\t"):
        raise ConfigError(f"--name {name!r} is not allowed: give a non-empty name without "
                          "quotes, backslashes or line breaks")
    pos, rng = hex_layout(sites, area, isd_m, JITTER, seed)
    two = set(rng.choice(sites, size=two_sector, replace=False).tolist())
    lines = _header(name, plan) + _settings(name, plan, 3 * sites - len(two))
    for s, (x, y) in enumerate(pos):
        rot = float(rng.uniform(0.0, 120.0))
        az = [rot, rot + 180.0] if s in two else [rot, rot + 120.0, rot + 240.0]
        lines += ["[[sites]]", f'name = "S{s + 1:02d}"', f"x_m = {x:.1f}", f"y_m = {y:.1f}",
                  "height_m = 25.0",
                  "azimuths_deg = [" + ", ".join(f"{a:.1f}" for a in az) + "]", ""]
    return "\n".join(lines)


#: The sections every generated city shares with ``leuven``: shadowing, city model, UAV.
_FIXED = ["", "[radio.shadowing]", "enabled = true", "corr_m = 50.0", "seed = 11", "",
          "[city]", 'environment = "urban"', "seed = 1410", "resolution_m = 5.0", "",
          "[uav]", "speed_mps = 30.0", "energy_budget_kj = 2500.0", ""]


def _settings(name: str, plan: dict, n_cells: int) -> list[str]:
    """The sections before ``[[sites]]``; the warehouse and the drop-off scale with the area."""
    area, step = plan["area_m"], plan["step_m"]
    km = _num(area / 1000)
    description = (f"Synthetic {km} x {km} km city (ITU-R P.1410 urban), {plan['sites']} sites / "
                   f"{n_cells} cells, 1.8 GHz")

    def metres(v: float) -> str:  # 3000.0 stays 3000.0; 7.25 stays exact
        return f"{v:.1f}" if float(v).is_integer() else repr(float(v))

    return [
        "[scenario]",
        f'name = "{name}"',
        f'description = "{description}"',
        f"area_m = {metres(area)}",
        f"step_m = {metres(step)}",
        f"warehouse_m = [{area / 10:.1f}, {area / 6:.1f}]",
        f"dropoff_m = [{area * 0.9:.1f}, {area * 5 / 6:.1f}]",
        "",
        "[radio]",
        "fc_hz = 1.8e9",
        f"tx_power_dbm = {_num(plan['tx_power_dbm'])}",
        "ue_gain_dbi = 0.0",
        "los_corr_m = 50.0",
        "",
        "[radio.antenna]",
        "n_elements = 8",
        "spacing_wavelengths = 0.5",
        f"tilt_deg = {_num(plan['tilt_deg'])}",
        "g_max_dbi = 8.0",
        "theta_3db_deg = 65.0",
        "phi_3db_deg = 65.0",
        "sla_v_db = 30.0",
        "a_max_db = 30.0",
    ] + _FIXED
