"""Synthetic network layouts: the jittered hexagonal site plan behind ``data/scenarios/leuven.toml``.

The paper's Leuven data (Colpaert et al. 2018) is not public. SPEC §3 fixes a stand-in: 22 sites in
the 3 × 3 km area, 20 three-sector and 2 two-sector, about 650 m apart. Re-create the committed file
with::

    python -m uavho.radio.layout > data/scenarios/leuven.toml

Azimuths are measured from east (+x) counter-clockwise, in degrees, like ``atan2(dy, dx)``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def hex_layout(n_sites: int, area_m: float, isd_m: float, jitter: float, seed: int):
    """``n_sites`` positions on a hexagonal lattice of spacing ``isd_m``, nearest the area's centre,
    each moved uniformly by up to ``jitter·isd_m`` in x and y, kept inside the area.

    Returns ndarray(float64, (n_sites, 2)), m, sorted by (y, x) of the lattice point.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 650]))
    dy = isd_m * math.sqrt(3) / 2
    c = area_m / 2
    pts = []
    rows = int(area_m / dy) + 3
    cols = int(area_m / isd_m) + 3
    for r in range(-rows, rows + 1):
        for q in range(-cols, cols + 1):
            pts.append((c + q * isd_m + (r % 2) * isd_m / 2, c + r * dy))
    pts = np.array(pts)
    order = np.argsort(np.hypot(pts[:, 0] - c, pts[:, 1] - c), kind="stable")
    chosen = pts[order[:n_sites]]
    chosen = chosen[np.lexsort((chosen[:, 0], chosen[:, 1]))]
    moved = chosen + rng.uniform(-jitter, jitter, size=chosen.shape) * isd_m
    return np.clip(moved, 50.0, area_m - 50.0), rng


def leuven_toml(tx_power_dbm: float, tilt_deg: float, seed: int = 2023) -> str:
    """The full text of ``leuven.toml`` (sites from :func:`hex_layout`, calibrated radio)."""
    pos, rng = hex_layout(22, 3000.0, 650.0, 0.15, seed)
    two_sector = set(rng.choice(22, size=2, replace=False).tolist())
    lines = [
        "# uavho default scenario 'leuven': a synthetic stand-in for the paper's Leuven data (SPEC §3).",
        "# Sites: `python -m uavho.radio.layout` (jittered hexagonal layout, ISD 650 m, seed "
        f"{seed}).",
        "# Radio: P_T and tilt calibrated with `python -m uavho.radio.calibrate` (see README).",
        "",
        "[scenario]",
        'name = "leuven"',
        'description = "Synthetic 3 x 3 km city (ITU-R P.1410 urban), 22 sites / 64 cells, 1.8 GHz"',
        "area_m = 3000.0",
        "step_m = 20.0",
        "warehouse_m = [300.0, 500.0]",
        "dropoff_m = [2700.0, 2500.0]",
        "",
        "[radio]",
        "fc_hz = 1.8e9",
        f"tx_power_dbm = {tx_power_dbm:g}",
        "ue_gain_dbi = 0.0",
        "los_corr_m = 50.0",
        "",
        "[radio.antenna]",
        "n_elements = 8",
        "spacing_wavelengths = 0.5",
        f"tilt_deg = {tilt_deg:g}",
        "g_max_dbi = 8.0",
        "theta_3db_deg = 65.0",
        "phi_3db_deg = 65.0",
        "sla_v_db = 30.0",
        "a_max_db = 30.0",
        "",
        "[radio.shadowing]",
        "enabled = true",
        "corr_m = 50.0",
        "seed = 11",
        "",
        "[city]",
        'environment = "urban"',
        "seed = 1410",
        "resolution_m = 5.0",
        "",
        "[uav]",
        "speed_mps = 30.0",
        "energy_budget_kj = 2500.0",
        "",
    ]
    for s, (x, y) in enumerate(pos):
        rot = float(rng.uniform(0.0, 120.0))
        if s in two_sector:
            az = [rot, rot + 180.0]
        else:
            az = [rot, rot + 120.0, rot + 240.0]
        lines += ["[[sites]]", f'name = "S{s + 1:02d}"', f"x_m = {x:.1f}", f"y_m = {y:.1f}",
                  "height_m = 25.0",
                  "azimuths_deg = [" + ", ".join(f"{a:.1f}" for a in az) + "]", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m uavho.radio.layout",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--tx-power", type=float, default=27.0, help="P_T per cell, dBm")
    ap.add_argument("--tilt", type=float, default=8.0, help="electrical downtilt, degrees")
    ap.add_argument("--seed", type=int, default=2023)
    args = ap.parse_args()
    if not (-90 <= args.tilt <= 90 and -50 <= args.tx_power <= 80 and args.seed >= 0):
        ap.error("--tilt must be in [-90, 90] degrees, --tx-power in [-50, 80] dBm, --seed >= 0")
    print(leuven_toml(args.tx_power, args.tilt, args.seed), end="")


if __name__ == "__main__":
    main()
