"""Building-height rasters: ITU-R P.1410 statistical cities, or a user's own raster
(docs/radio.md#city).

A raster is ``ndarray(float32, (N, N))`` of roof heights in metres (0 = street or open ground),
indexed ``[i, j]`` = ``[x, y]`` like every uavho grid, pixel (i, j) covering
[i·res, (i+1)·res) × [j·res, (j+1)·res).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import interrupts
from ..config import CityConfig
from ..errors import ConfigError, DataError
from ..inputs import check_size, open_hdf5, path_text, read_npy
from ..resources import check_memory

#: Salt of the city generator's seed (the number of the ITU-R recommendation, P.1410).
CITY_SALT = 1410


def p1410_city(area_m: float, cfg: CityConfig) -> np.ndarray:
    """A Manhattan-like city with ITU-R P.1410 statistics (docs/radio.md#city).

    The area is tiled with lots of pitch P = 1000/√β m; each lot holds one square building of width
    W = 1000·√(α/β) m (so the built-up fraction is α), shifted at random inside its lot, with a
    Rayleigh(γ) height. Pixels whose centre lies inside a footprint take its height.

    Returns
    -------
    ndarray(float32, (N, N)), m, with N = round(area_m / cfg.resolution_m).
    """
    alpha, beta, gamma = cfg.params
    res = cfg.resolution_m
    n = int(round(area_m / res))
    pitch = 1000.0 / math.sqrt(beta)
    width = 1000.0 * math.sqrt(alpha / beta)
    lots = int(math.ceil(area_m / pitch))
    check_memory(4 * n * n + 40 * lots * lots, f"the city raster ({n}x{n} pixels of "
                 f"{res:g} m)", "use a coarser city.resolution_m or a smaller area")
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, CITY_SALT]))
    heights = rng.rayleigh(gamma, size=(lots, lots))
    slack = pitch - width
    off_x = rng.uniform(0.0, slack, size=(lots, lots))
    off_y = rng.uniform(0.0, slack, size=(lots, lots))

    raster = np.zeros((n, n), dtype=np.float32)
    # pixel a is inside [start, start + W) if its centre (a + ½)·res is: a in [ceil(start/res - ½),
    # ceil((start + W)/res - ½)); footprints stay inside their lots, so they never overlap
    x0 = np.arange(lots)[:, None] * pitch + off_x
    y0 = np.arange(lots)[None, :] * pitch + off_y
    a_lo = np.ceil(x0 / res - 0.5).astype(np.int64)
    a_hi = np.ceil((x0 + width) / res - 0.5).astype(np.int64)
    b_lo = np.ceil(y0 / res - 0.5).astype(np.int64)
    b_hi = np.ceil((y0 + width) / res - 0.5).astype(np.int64)
    for p in range(lots):
        if interrupts.pending():  # a signal held by the build around us: stop here
            raise KeyboardInterrupt
        for q in range(lots):
            raster[max(a_lo[p, q], 0):a_hi[p, q], max(b_lo[p, q], 0):b_hi[p, q]] = heights[p, q]
    return raster


def load_raster(path: str | Path, area_m: float, resolution_m: float) -> np.ndarray:
    """Read a user's building raster (``.npy``, or HDF5 with dataset ``buildings``), metres.

    The raster must be square and cover the area at ``resolution_m``; arrays are read with pickling
    disabled.
    """
    path = Path(path)
    where = f"building raster {path_text(path)}"
    n = int(round(area_m / resolution_m))

    def check(shape, dtype):
        if dtype.kind not in "fiu" or dtype == np.bool_:
            raise DataError(f"{where} holds {dtype} values; give heights in metres")
        if tuple(shape) != (n, n):
            raise DataError(f"{where} has shape {tuple(shape)}; the area needs ({n}, {n}) pixels "
                            f"of {resolution_m:g} m")
        check_size(shape, dtype.itemsize, where)

    if path.suffix == ".npy":
        arr = read_npy(path, where, check)
    elif path.suffix in (".h5", ".hdf5"):
        with open_hdf5(path, where) as f:
            if "buildings" not in f or not hasattr(f["buildings"], "dtype"):
                raise DataError(f"{where} has no dataset 'buildings'")
            check(f["buildings"].shape, f["buildings"].dtype)
            arr = f["buildings"][()]
    else:
        raise ConfigError(f"{where}: use a .npy or .h5 file")
    arr = np.asarray(arr, dtype=np.float32)
    if not np.all(np.isfinite(arr)) or arr.min() < 0:
        raise DataError(f"{where} must hold finite heights >= 0 m")
    if arr.max() > MAX_BUILDING_M:  # centimetres, or feet times ten: no building is that tall
        raise DataError(f"{where} holds a building of {float(arr.max()):.6g} m; heights are in "
                        f"metres, at most {MAX_BUILDING_M:g} m (is it in centimetres?)")
    return np.ascontiguousarray(arr)


#: The tallest building a raster may hold, m (the tallest one standing is 828 m).
MAX_BUILDING_M = 1000.0


def city_raster(area_m: float, cfg: CityConfig) -> np.ndarray:
    """The scenario's building raster: the user's file if given, else a P.1410 city."""
    if cfg.raster:
        return load_raster(cfg.raster, area_m, cfg.resolution_m)
    return p1410_city(area_m, cfg)
