"""Calibrate a scenario's transmit power and tilt against the paper's Fig. 1 (docs/radio.md).

RSRP is linear in P_T, so one build per (tilt, altitude) at the scenario's P_T gives the coverage
at every other P_T: the best-server RSRP shifts by ΔP_T. For each candidate (tilt, P_T) the scan
reports the covered share per altitude at the threshold and whether the calibration targets of
docs/radio.md#calibration hold:

- coverage highest at 40 m, lower at 20 m, lowest at 120 m;
- every altitude between 50 % and 95 % covered;
- the default shortest path crosses at least one coverage hole at every altitude.

Run it as ``uavho calibrate --tilts 6,8,10 --powers 24:31:0.5`` (a table; the chosen pair goes
into the scenario file).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import DEFAULT_THRESHOLD_DBM, PAPER_ALTITUDES_M, Scenario
from ..mission import snap_to_grid
from ..planners import shortest_path
from .builder import build_heatmap
from .city import city_raster


@dataclass(frozen=True)
class CalibrationRow:
    tilt_deg: float
    tx_power_dbm: float
    coverage: dict  # altitude -> covered share (0..1)
    holes_on_shortest: dict  # altitude -> waypoints of the shortest path below T_th
    ok: bool


#: The paper's Fig. 1 ordering of coverage: (higher, lower) altitude pairs, m.
ORDER = ((40.0, 20.0), (20.0, 120.0), (40.0, 80.0), (80.0, 120.0), (40.0, 120.0))


def criteria_hold(coverage: dict, holes: dict) -> bool:
    """docs/radio.md: highest at 40 m, lower at 20 m, lowest at 120 m (each order of the paper's
    altitudes that the scan holds both of), all in [0.5, 0.95], holes on the shortest path at
    every altitude."""
    c = {float(h): v for h, v in coverage.items()}
    return (all(c[a] > c[b] for a, b in ORDER if a in c and b in c)
            and all(0.5 <= v <= 0.95 for v in c.values()) and all(n > 0 for n in holes.values()))


def overridden_sites(scenario: Scenario) -> list[str]:
    """The names of the sites that give their own tilt or transmit power (a scan sets them
    aside)."""
    return [s.name for s in scenario.sites if s.tilt_deg is not None or s.tx_power_dbm is not None]


def scan(scenario: Scenario, tilts, powers, threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
         altitudes=PAPER_ALTITUDES_M,
         progress: Callable[[int, int], None] | None = None) -> list[CalibrationRow]:
    """Coverage and criteria for every (tilt, P_T) pair (see the module docstring), in the order
    tilts × powers. ``progress(done, total)`` is called after each of the tilts × altitudes
    builds. Every cell takes the pair: a site's own ``tilt_deg`` / ``tx_power_dbm``
    (:func:`overridden_sites`) is set aside, so each row is the scenario with those removed."""
    raster = city_raster(scenario.area_m, scenario.city)
    scenario = dataclasses.replace(scenario, sites=tuple(
        dataclasses.replace(s, tilt_deg=None, tx_power_dbm=None) for s in scenario.sites))
    start = snap_to_grid(scenario.warehouse_m, scenario.step_m, scenario.grid_size, "warehouse")
    goal = snap_to_grid(scenario.dropoff_m, scenario.step_m, scenario.grid_size, "dropoff")
    path = shortest_path(start, goal)
    rows = []
    for i, tilt in enumerate(tilts):
        sc = dataclasses.replace(scenario, radio=dataclasses.replace(
            scenario.radio, antenna=dataclasses.replace(scenario.radio.antenna,
                                                        tilt_deg=float(tilt))))
        best = {}
        for h in altitudes:
            hm = build_heatmap(sc, h, raster=raster)
            best[float(h)] = hm.best_rsrp() - np.float32(sc.radio.tx_power_dbm)  # at P_T = 0
            if progress is not None:
                progress(i * len(altitudes) + len(best), len(tilts) * len(altitudes))
        for p in powers:
            cov = {h: float((b + np.float32(p) >= threshold_dbm).mean()) for h, b in best.items()}
            holes = {h: int((b[path[:, 0], path[:, 1]] + np.float32(p) < threshold_dbm).sum())
                     for h, b in best.items()}
            rows.append(CalibrationRow(float(tilt), float(p), cov, holes,
                                       criteria_hold(cov, holes)))
    return rows
