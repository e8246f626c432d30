"""Cell sites given in a file (TOML ``[[sites]]`` or CSV) and the layouts uavho places itself on a
ray-traced scene: a hexagonal or square lattice at a given inter-site distance, optionally moved
onto the scene's rooftops (docs/raytracing.md#sites).

The readers return the raw site tables (plain dicts, numbers parsed); :mod:`uavho.config`
validates them as it validates a scenario's ``[[sites]]``. A sites file is untrusted input: a
regular file of bounded size, and no error message quotes a line of it.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from .errors import DataError, ScenarioError
from .inputs import brief, parse_toml, path_text, read_text
from .numbers import read_float

#: The largest sites file read (5000 sites of a few columns is about 300 KB).
MAX_SITES_BYTES = 4 << 20
#: The columns of a sites CSV; x_m, y_m and azimuths_deg are required.
CSV_COLUMNS = ("name", "x_m", "y_m", "height_m", "azimuths_deg", "tilt_deg", "tx_power_dbm")
CSV_REQUIRED = ("x_m", "y_m", "azimuths_deg")
#: The lattices of a placed layout.
LATTICES = ("hex", "square")
#: The default layout: three-sector sites on a 400 m hexagonal lattice, 25 m masts.
DEFAULT_ISD_M = 400.0
DEFAULT_LATTICE = "hex"
DEFAULT_AZIMUTHS = (30.0, 150.0, 270.0)
DEFAULT_HEIGHT_M = 25.0
#: A grid point is on a roof when the scene's surface there is this high above the ground.
ROOF_MIN_M = 6.0
#: A mast on a roof stands this high above it (as a mast lower than the roof is raised).
ROOF_MAST_M = 3.0


def read_sites(path: str | os.PathLike) -> list[tuple[str, dict]]:
    """The sites of a ``.toml`` file of ``[[sites]]`` tables or a ``.csv`` file with the columns
    :data:`CSV_COLUMNS`: (where, raw table) each, ``where`` naming the entry for messages."""
    p = Path(path)
    where = f"sites file {path_text(p)}"
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".csv"):
        raise ScenarioError(f"{where}: give a .toml file of [[sites]] tables or a .csv file with "
                            f"the columns {','.join(CSV_COLUMNS)}")
    try:
        text = read_text(p, where, MAX_SITES_BYTES)
    except DataError as exc:
        raise ScenarioError(str(exc)) from None
    if suffix == ".toml":
        doc = parse_toml(text, where, ScenarioError)
        unknown = sorted(set(doc) - {"sites"})
        if unknown:
            raise ScenarioError(f"{where} holds a key other than [[sites]]; it may hold only "
                                "[[sites]] tables")
        sites = doc.get("sites", [])
        if not isinstance(sites, list) or not sites:
            raise ScenarioError(f"{where} has no [[sites]] tables")
        return [(f"{where}, sites[{i}]", s) for i, s in enumerate(sites)]
    return _read_csv(text, where)


def _read_csv(text: str, where: str) -> list[tuple[str, dict]]:
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise ScenarioError(f"{where} is not a valid CSV ({brief(exc, 80)})") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ScenarioError(f"{where} has no sites: give a header such as "
                            f"{','.join(CSV_COLUMNS)} and one row per site")
    header = [c.strip() for c in rows[0]]
    if len(set(header)) != len(header) or not set(header) <= set(CSV_COLUMNS):
        raise ScenarioError(f"{where}: its header must name distinct columns among "
                            f"{', '.join(CSV_COLUMNS)}")
    missing = [c for c in CSV_REQUIRED if c not in header]
    if missing:
        raise ScenarioError(f"{where} lacks the column(s) {', '.join(missing)}; it needs "
                            f"{', '.join(CSV_REQUIRED)} (and may have {', '.join(CSV_COLUMNS)})")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        at = f"{where}, line {n}"
        if len(row) != len(header):
            raise ScenarioError(f"{at} has {len(row)} fields; the header has {len(header)}")
        raw: dict = {}
        for col, cell in zip(header, row):
            cell = cell.strip()
            if col == "name":
                if cell:
                    if len(cell) > 64 or not cell.isprintable():
                        raise ScenarioError(f"{at}: a name has at most 64 printable characters")
                    raw["name"] = cell
                continue
            if col == "azimuths_deg":
                parts = cell.replace(";", " ").split()
                raw[col] = [_float(p, at, col) for p in parts]
                continue
            if cell:
                raw[col] = _float(cell, at, col)
        out.append((at, raw))
    return out


def _float(text: str, at: str, col: str) -> float:
    try:
        v = read_float(text)
    except ValueError:
        raise ScenarioError(f"{at}: {col} must be a number (azimuths: numbers separated by ';' "
                            "or spaces)") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{at}: {col} must be finite")
    return v


def lattice_sites(area_m: float, isd_m: float = DEFAULT_ISD_M,
                  lattice: str = DEFAULT_LATTICE) -> list[dict]:
    """[[sites]] tables of three-sector sites on a hexagonal or square lattice of spacing
    ``isd_m`` inside the square [0, area_m]², a quarter spacing in from its edges (one site at
    the centre when none fits); sectors at 30, 150 and 270 degrees, 25 m masts."""
    dy = isd_m * math.sqrt(3) / 2 if lattice == "hex" else isd_m
    margin = isd_m / 4
    sites, row, y = [], 0, margin
    while y <= area_m - margin + 1e-9:
        x = margin + ((row % 2) * isd_m / 2 if lattice == "hex" else 0.0)
        while x <= area_m - margin + 1e-9:
            sites.append(_table(len(sites), x, y, DEFAULT_HEIGHT_M))
            x += isd_m
        row, y = row + 1, y + dy
    return sites or [_table(0, area_m / 2, area_m / 2, DEFAULT_HEIGHT_M)]


def _table(k: int, x: float, y: float, height: float) -> dict:
    return {"name": f"T{k + 1:02d}", "x_m": round(x, 1), "y_m": round(y, 1),
            "height_m": round(height, 1), "azimuths_deg": list(DEFAULT_AZIMUTHS)}


def onto_rooftops(sites: list[dict], buildings: np.ndarray, step_m: float,
                  radius_m: float) -> list[dict]:
    """``sites`` each moved to the nearest grid point (centre) on a roof — a building at least
    :data:`ROOF_MIN_M` above the ground in ``buildings`` (J × J, m above ground, [i (x), j (y)])
    — within ``radius_m``, the mast :data:`ROOF_MAST_M` above that roof; a site with no roof near
    stays where it is. Two sites never share a roof point (the later one takes the next
    nearest)."""
    n = buildings.shape[0]
    c = (np.arange(n) + 0.5) * step_m
    gx, gy = np.meshgrid(c, c, indexing="ij")
    roof = buildings >= ROOF_MIN_M
    taken = np.zeros_like(roof)
    out = []
    for s in sites:
        d = np.hypot(gx - s["x_m"], gy - s["y_m"])
        ok = roof & ~taken & (d <= radius_m)
        if not ok.any():
            out.append(dict(s))
            continue
        i, j = np.unravel_index(int(np.argmin(np.where(ok, d, np.inf))), d.shape)
        taken[i, j] = True
        out.append({**s, "x_m": float(c[i]), "y_m": float(c[j]),
                    "height_m": round(float(buildings[i, j]) + ROOF_MAST_M, 1)})
    return out
