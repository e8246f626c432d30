"""Shared test helpers: small synthetic missions (no radio stage needed)."""

from __future__ import annotations

import numpy as np
import pytest

from uavho.config import UavConfig, Weights
from uavho.mission import build_mission

STEP_M = 20.0


def synthetic_rsrp(n: int, m: int, seed: int, mean_dbm: float = -66.0,
                   spread_db: float = 8.0) -> np.ndarray:
    """A seeded random RSRP tensor (n, n, m), float32 dBm, about half the points below -65 dBm."""
    rng = np.random.default_rng(seed)
    return (mean_dbm + spread_db * rng.standard_normal((n, n, m))).astype(np.float32)


def centre_m(p: tuple[int, int]) -> tuple[float, float]:
    """Centre (x, y) in metres of grid point p."""
    return ((p[0] + 0.5) * STEP_M, (p[1] + 0.5) * STEP_M)


def make_mission(rsrp: np.ndarray, start=(0, 0), goal=None, *, k: int = 2,
                 weights=Weights(0.025, 0.9, 0.075), threshold_dbm: float = -65.0,
                 altitude_m: float = 80.0, uav: UavConfig = UavConfig()):
    n = rsrp.shape[0]
    goal = (n - 1, n - 1) if goal is None else goal
    return build_mission(rsrp, step_m=STEP_M, altitude_m=altitude_m, top_k_cells=k,
                         threshold_dbm=threshold_dbm, weights=weights, start_m=centre_m(start),
                         goal_m=centre_m(goal), uav=uav)


@pytest.fixture
def mission_factory():
    return make_mission
