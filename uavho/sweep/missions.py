"""Many missions: warehouse/drop-off pairs for a sweep, drawn at random or read from a CSV file
(docs/sweeps.md#missions)."""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataError
from ..inputs import brief, path_text, read_text
from ..numbers import read_float
from ..settings import Range

#: Number of missions of a sweep.
MISSIONS = Range(1, 100_000, integer=True)
#: Default minimum distance between a mission's warehouse and drop-off, as a share of the area's
#: side (1 500 m on the default 3 km map).
MIN_SEPARATION_SHARE = 0.5
CSV_COLUMNS = ("start_x", "start_y", "goal_x", "goal_y")
#: The largest missions file read (100 000 missions of four coordinates is about 4 MB).
MAX_MISSIONS_BYTES = 16 << 20

Mission4 = tuple[float, float, float, float]


def draw_missions(n: int, area_m: float, step_m: float, *, min_separation_m: float | None =
                  None, seed: int = 0,
                  origin_m: tuple[float, float] = (0.0, 0.0)) -> tuple[Mission4, ...]:
    """``n`` (start_x, start_y, goal_x, goal_y) pairs of grid-point centres in the square of side
    ``area_m`` from ``origin_m``, each pair at least ``min_separation_m`` apart (default: half
    the side, :data:`MIN_SEPARATION_SHARE`), seeded (the same arguments give the same
    missions)."""
    MISSIONS.check_typed("missions", n)
    grid = int(round(area_m / step_m))
    if min_separation_m is None:
        min_separation_m = MIN_SEPARATION_SHARE * area_m
    if not (isinstance(min_separation_m, (int, float)) and 0 <= min_separation_m
            and math.isfinite(min_separation_m)):
        raise ConfigError(f"min_separation_m = {min_separation_m!r} is not allowed: give a "
                          "distance >= 0 in m")
    if min_separation_m >= (grid - 1) * step_m * math.sqrt(2.0):
        raise ConfigError(f"min_separation_m = {min_separation_m:g} is not allowed: no two grid "
                          f"points of the {area_m:g} m area are that far apart")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6D697373]))
    out: list[Mission4] = []
    seen: set[Mission4] = set()
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 1000 + 100 * n:  # the area holds fewer distinct missions than asked
            raise ConfigError(f"only {len(out)} distinct missions at least {min_separation_m:g} "
                              f"m apart were found in the {area_m:g} m area ({n} asked): ask "
                              "for fewer, or lower --min-separation")
        ij = rng.integers(0, grid, size=4)
        xy = (ij + 0.5) * step_m + np.tile(np.asarray(origin_m, dtype=float), 2)
        m = tuple(float(v) for v in xy)
        # a pair drawn again is drawn anew (a mission flown twice would count twice)
        if math.hypot(xy[2] - xy[0], xy[3] - xy[1]) >= max(min_separation_m, step_m) \
                and m not in seen:
            seen.add(m)
            out.append(m)
    return tuple(out)


def read_missions(path: str | os.PathLike) -> tuple[Mission4, ...]:
    """The missions of a CSV file with the columns start_x, start_y, goal_x, goal_y (m)."""
    p = Path(path)
    text = read_text(p, f"missions file {path_text(p)}", MAX_MISSIONS_BYTES)
    try:
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise DataError(f"missions file {path_text(p)} is not a valid CSV "
                        f"({brief(exc, 80)})") from None
    if not rows:
        raise DataError(f"missions file {path_text(p)} has no missions: give a header "
                        f"{','.join(CSV_COLUMNS)} and one row per mission")
    missing = [c for c in CSV_COLUMNS if c not in rows[0]]
    if missing:
        raise DataError(f"missions file {path_text(p)} lacks the column(s) {', '.join(missing)}; "
                        f"it needs {','.join(CSV_COLUMNS)} (m)")
    out = []
    for n, row in enumerate(rows, start=2):
        if None in row:  # more fields than the header names (csv keys the rest under None)
            raise DataError(f"missions file {path_text(p)}, line {n}: more fields than the "
                            f"header's {len(row) - 1}; give {','.join(CSV_COLUMNS)} (m) only")
        try:
            vals = tuple(read_float(row[c]) for c in CSV_COLUMNS)
        except (TypeError, ValueError, AttributeError):
            raise DataError(f"missions file {path_text(p)}, line {n}: the four coordinates must be "
                            "numbers (m)") from None
        if not all(math.isfinite(v) for v in vals):
            raise DataError(f"missions file {path_text(p)}, line {n}: the coordinates must be "
                            "finite")
        if vals in out:
            raise DataError(f"missions file {path_text(p)}, line {n}: the same mission as line "
                            f"{out.index(vals) + 2}; give each mission once")
        out.append(vals)
    return tuple(out)
