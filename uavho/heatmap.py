"""The radio map of one altitude, its file format and its key: the types that the builder
(:mod:`uavho.radio.builder`), the cache (:mod:`uavho.store`) and the importer
(:mod:`uavho.interop`) share. A leaf module: it imports nothing else of uavho.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

FORMAT = "uavho.heatmap"
#: The file layout written: 2 = gzip-compressed tensors with x, y and cell as HDF5 dimension
#: scales and units on every dataset (1 = LZF, no scales; still read).
FORMAT_VERSION = 2
#: The layouts this uavho reads.
READABLE_VERSIONS = (1, 2)
#: The version of what a key identifies — the tensor's inputs and their meaning. A new file layout
#: keeps it (the same inputs give the same tensor, so caches and sweep records stay valid); a
#: change of the models' meaning bumps it.
KEY_VERSION = 1
#: Highest plausible RSRP [dBm]: no cell delivers more than its transmit power (< 50 dBm).
MAX_PLAUSIBLE_DBM = 50.0
#: Lowest plausible RSRP [dBm] (a receiver hears nothing below about -140 dBm; computed maps stay
#: far above this bound, which only catches values that are not dBm at all).
MIN_PLAUSIBLE_DBM = -500.0
#: (units, description) of the optional datasets.
OPTIONAL_INFO = {
    "buildings": ("m", "height above ground of the scene's topmost surface at each grid point, "
                       "[x, y] (ray-traced maps)"),
}
#: The per-cell datasets of the ``cells/`` group, in file order.
CELL_FIELDS = ("x", "y", "height_m", "azimuth_deg", "tilt_deg", "site", "tx_power_dbm")
#: (units, description) of every dataset a heatmap file holds.
DATASET_INFO = {
    "rsrp": ("dBm", "RSRP of every cell at every grid point, [x, y, cell]; NaN = no signal"),
    "los": ("1", "LoS state per point and cell (see the attribute encoding)"),
    "shadow_db": ("dB", "shadow fading per point and cell (rsrp = P_T + G - PL - SF)"),
    "x": ("m", "x of the grid-point centres (dimension 0)"),
    "y": ("m", "y of the grid-point centres (dimension 1)"),
    "cell": ("1", "cell index c (dimension 2; cells/* hold each cell's metadata)"),
    "cells/x": ("m", "x of the cell's site"),
    "cells/y": ("m", "y of the cell's site"),
    "cells/height_m": ("m", "antenna height above ground"),
    "cells/azimuth_deg": ("degree", "sector boresight azimuth, counter-clockwise from east (+x) "
                                    "as atan2(dy, dx)"),
    "cells/tilt_deg": ("degree", "electrical downtilt"),
    "cells/site": ("1", "index of the cell's site (-1 = unknown)"),
    "cells/tx_power_dbm": ("dBm", "transmit power P_T"),
}


def heatmap_key(config_json: str) -> str:
    """sha256 of the canonical config JSON and the key version (hex)."""
    return hashlib.sha256(f"{FORMAT}/{KEY_VERSION}\n{config_json}".encode()).hexdigest()


def heatmap_filename(scenario: str, altitude_m: float, los_mode: str, key: str) -> str:
    """The cache file name: scenario, altitude, LoS mode and the key's first 16 hex digits."""
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scenario)
    return f"{safe}_h{altitude_m:g}m_{los_mode}_{key[:16]}.h5"


@dataclass(frozen=True, eq=False)
class Heatmap:
    """One altitude's radio map of a scenario (the HDF5 file of docs/formats.md, in memory).

    Attributes
    ----------
    rsrp : ndarray(float32, (J, J, M)), dBm.
    los : ndarray(uint8, (J, J, M)), 1 = LoS (``expected`` mode: round(255 P_LoS)).
    shadow_db : ndarray(float32, (J, J, M)), dB (zeros when shadowing is off).
    x, y : ndarray(float64, (J,)), grid-point coordinates, m.
    cells : dict of ndarray(M,): x, y, height_m, azimuth_deg, tilt_deg, site, tx_power_dbm.
    attrs : the root attributes (format, altitude_m, step_m, fc_hz, scenario, los_mode, key, ...).
    buildings : ndarray(float32, (J, J)), m above ground, or None: the optional ``buildings``
        dataset (a ray-traced map's scene, for the coverage figure).
    identity : (device, inode, mtime_ns, size) of the file at ``path`` as it was before it was
        read (None for a map not read from a file): a file that differs from it now may hold
        another map.
    """

    rsrp: np.ndarray
    los: np.ndarray
    shadow_db: np.ndarray
    x: np.ndarray
    y: np.ndarray
    cells: dict
    attrs: dict
    path: str | None = None
    buildings: np.ndarray | None = None  # (J, J) float32 building height [m], ray-traced maps
    identity: tuple[int, int, int, int] | None = None

    @property
    def key(self) -> str:
        return self.attrs["key"]

    @property
    def altitude_m(self) -> float:
        return float(self.attrs["altitude_m"])

    @property
    def step_m(self) -> float:
        return float(self.attrs["step_m"])

    @property
    def n_cells(self) -> int:
        return self.rsrp.shape[2]

    def best_rsrp(self) -> np.ndarray:
        """ndarray(float32, (J, J)): the strongest cell's RSRP at every grid point, dBm.

        NaN (no signal from a cell, imported maps only) is skipped; a point where every cell is
        NaN stays NaN (never covered)."""
        return np.fmax.reduce(self.rsrp, axis=2)

    def coverage(self, threshold_dbm: float) -> float:
        """Share of grid points whose best RSRP >= threshold (0..1)."""
        return float((self.best_rsrp() >= threshold_dbm).mean())
