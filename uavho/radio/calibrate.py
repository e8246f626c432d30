"""Calibrate a scenario's transmit power and tilt against the paper's Fig. 1 (SPEC §3).

RSRP is linear in P_T, so one build per (tilt, altitude) at the scenario's P_T gives the coverage
at every other P_T: the best-server RSRP shifts by ΔP_T. For each candidate (tilt, P_T) the scan
reports the covered share per altitude at the threshold and whether SPEC §3's criteria hold:

- coverage highest at 40 m, lower at 20 m, lowest at 120 m;
- every altitude between 50 % and 95 % covered;
- the default shortest path crosses at least one coverage hole at every altitude.

Run (prints a table; the chosen pair goes into the scenario file)::

    python -m uavho.radio.calibrate --tilts 6,8,10 --powers 24:31:0.5
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np

from ..config import PAPER_ALTITUDES_M, Scenario, load_scenario
from ..errors import UavhoError
from ..mission import snap_to_grid
from .builder import build_heatmap
from .city import city_raster


@dataclass(frozen=True)
class CalibrationRow:
    tilt_deg: float
    tx_power_dbm: float
    coverage: dict  # altitude -> covered share (0..1)
    holes_on_shortest: dict  # altitude -> waypoints of the shortest path below T_th
    ok: bool


def criteria_hold(coverage: dict, holes: dict) -> bool:
    """SPEC §3: highest at 40 m, lower at 20 m, lowest at 120 m, all in [0.5, 0.95], holes on the
    shortest path at every altitude."""
    c = coverage
    return (c[40.0] > c[20.0] > c[120.0] and c[40.0] > c[80.0] > c[120.0]
            and all(0.5 <= v <= 0.95 for v in c.values()) and all(n > 0 for n in holes.values()))


def scan(scenario: Scenario, tilts, powers, threshold_dbm: float = -65.0,
         altitudes=PAPER_ALTITUDES_M) -> list[CalibrationRow]:
    """Coverage and criteria for every (tilt, P_T) pair (see the module docstring)."""
    from ..planners import shortest_path

    raster = city_raster(scenario.area_m, scenario.city)
    start = snap_to_grid(scenario.warehouse_m, scenario.step_m, scenario.grid_size, "warehouse")
    goal = snap_to_grid(scenario.dropoff_m, scenario.step_m, scenario.grid_size, "dropoff")
    path = shortest_path(start, goal)
    rows = []
    for tilt in tilts:
        sc = dataclasses.replace(scenario, radio=dataclasses.replace(
            scenario.radio, antenna=dataclasses.replace(scenario.radio.antenna,
                                                        tilt_deg=float(tilt))))
        best = {}
        for h in altitudes:
            hm = build_heatmap(sc, h, raster=raster)
            best[float(h)] = hm.best_rsrp() - np.float32(sc.radio.tx_power_dbm)  # at P_T = 0
        for p in powers:
            cov = {h: float((b + np.float32(p) >= threshold_dbm).mean()) for h, b in best.items()}
            holes = {h: int((b[path[:, 0], path[:, 1]] + np.float32(p) < threshold_dbm).sum())
                     for h, b in best.items()}
            rows.append(CalibrationRow(float(tilt), float(p), cov, holes,
                                       criteria_hold(cov, holes)))
    return rows


def _range(text: str) -> list[float]:
    if ":" in text:
        lo, hi, step = (float(v) for v in text.split(":"))
        if not step > 0:
            raise ValueError(text)
        return list(np.round(np.arange(lo, hi + step / 2, step), 6))
    return [float(v) for v in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m uavho.radio.calibrate",
                                 description="Scan P_T and tilt against SPEC §3's criteria.")
    ap.add_argument("--scenario", default="leuven", help="preset name or .toml file")
    ap.add_argument("--tilts", default="8", help="comma-separated tilts in degrees, in [-90, 90]")
    ap.add_argument("--powers", default="24:30:0.5", help="lo:hi:step or a list, dBm")
    ap.add_argument("--threshold", type=float, default=-65.0, help="T_th in dBm")
    args = ap.parse_args()
    try:
        tilts, powers = _range(args.tilts), _range(args.powers)
    except ValueError:
        ap.error("--tilts and --powers take a comma-separated list or lo:hi:step of numbers")
    if not tilts or not powers or any(not -90 <= t <= 90 for t in tilts):
        ap.error("give at least one tilt in [-90, 90] degrees and one power (lo <= hi)")
    try:
        sc = load_scenario(args.scenario)
    except UavhoError as exc:
        ap.error(str(exc))
    rows = scan(sc, tilts, powers, args.threshold)
    alts = list(rows[0].coverage)
    print("tilt  P_T   " + "  ".join(f"{h:>5g}m" for h in alts) + "   holes on Sh. Path   ok")
    for r in rows:
        cov = "  ".join(f"{100 * r.coverage[h]:5.1f}%" for h in alts)
        holes = ",".join(str(r.holes_on_shortest[h]) for h in alts)
        print(f"{r.tilt_deg:4g}  {r.tx_power_dbm:4g}  {cov}   {holes:>17}   "
              f"{'yes' if r.ok else 'no'}")


if __name__ == "__main__":
    main()
