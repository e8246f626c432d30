"""Small synthetic missions for the Q-learning tests (seeded, cheap)."""

from __future__ import annotations

import numpy as np

from uavho.config import Weights
from uavho.mission import build_mission

STEP_M = 20.0


def at(i: int, j: int) -> tuple[float, float]:
    """The centre of grid point (i, j) in metres."""
    return ((i + 0.5) * STEP_M, (j + 0.5) * STEP_M)


def random_mission(grid=8, cells=5, seed=0, k=3, weights=(0.025, 0.9, 0.075), start=(0, 1),
                   goal=None, threshold_dbm=-65.0):
    """A J × J map of random RSRP around the threshold (about half the points covered)."""
    rng = np.random.default_rng(seed)
    rsrp = (-70.0 + 8.0 * rng.standard_normal((grid, grid, cells))).astype(np.float32)
    goal = goal if goal is not None else (grid - 1, grid - 2)
    return build_mission(rsrp, step_m=STEP_M, altitude_m=80.0, top_k_cells=k,
                         threshold_dbm=threshold_dbm, weights=Weights(*weights),
                         start_m=at(*start), goal_m=at(*goal))


def smooth_mission(grid=24, cells=9, seed=0, k=3, weights=(0.025, 0.9, 0.075)):
    """A map with spatially smooth cells (log-distance from random sites) and coverage holes."""
    rng = np.random.default_rng(seed)
    sites = rng.uniform(0, grid * STEP_M, size=(cells, 2))
    g = (np.arange(grid) + 0.5) * STEP_M
    x, y = np.meshgrid(g, g, indexing="ij")
    d = np.hypot(x[..., None] - sites[:, 0], y[..., None] - sites[:, 1]) + 10.0
    rsrp = -30.0 - 20.0 * np.log10(d) + 4.0 * rng.standard_normal((grid, grid, cells))
    return build_mission(rsrp.astype(np.float32), step_m=STEP_M, altitude_m=80.0, top_k_cells=k,
                         threshold_dbm=-72.0, weights=Weights(*weights), start_m=at(1, 2),
                         goal_m=at(grid - 2, grid - 3))
