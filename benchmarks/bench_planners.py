"""asv benchmarks of the planners on a seeded synthetic 150 x 150 x 64 map (the default grid).

Target (issue 3, 2-core machine): ``optimal`` <= 50 ms per instance after warm-up (J² K = 67 500
states, 24 actions each); ``rsrp`` and ``shortest`` less. The map is synthetic so that the suite
does not depend on the radio stage: 64 cells at seeded positions, log-distance pathloss with a
smooth shadowing field, scaled so that about 75 % of the grid has a best server above -65 dBm.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uavho.config import PAPER_WEIGHTS, UavConfig
from uavho.mission import build_mission
from uavho.planners import optimal_path, plan

GRID = 150
STEP_M = 20.0
CELLS = 64


def synthetic_map(seed: int = 0, grid: int = GRID, cells: int = CELLS) -> np.ndarray:
    """ndarray(float32, (grid, grid, cells)), dBm: a smooth, seeded stand-in for a radio map."""
    rng = np.random.default_rng(seed)
    xy = (np.arange(grid) + 0.5) * STEP_M
    bs = rng.uniform(0.0, grid * STEP_M, size=(cells, 2))
    d = np.hypot(xy[:, None, None] - bs[None, None, :, 0], xy[None, :, None] - bs[None, None, :, 1])
    coarse = rng.normal(0.0, 6.0, size=(grid // 10 + 2, grid // 10 + 2, cells))
    fine = np.repeat(np.repeat(coarse, 10, axis=0), 10, axis=1)[:grid, :grid]
    kernel = np.ones(5) / 5.0  # smooth the blocks a little along both axes
    for axis in (0, 1):
        fine = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), axis, fine)
    rsrp = -35.0 * np.log10(np.maximum(d, 10.0)) - fine
    best = rsrp.max(axis=2)
    return (rsrp + (-65.0 - np.quantile(best, 0.25))).astype(np.float32)  # 75 % covered


def default_mission(k: int = 3, weights=PAPER_WEIGHTS["Prop. 1"], uav=UavConfig()):
    return build_mission(synthetic_map(), step_m=STEP_M, altitude_m=80.0, top_k_cells=k,
                         weights=weights, uav=uav)


class Planners:
    """The three planners from q_w = (300, 500) m to q_d = (2700, 2500) m, JIT warmed in setup."""

    params = [[1, 3, 5], list(PAPER_WEIGHTS)]
    param_names = ["top_k", "weights"]
    timeout = 120

    def setup(self, top_k, weights):
        self.mission = default_mission(top_k, PAPER_WEIGHTS[weights])
        for algorithm in ("shortest", "rsrp", "optimal"):
            plan(self.mission, algorithm)  # warm the JIT (and its on-disk cache)

    def time_optimal(self, top_k, weights):
        plan(self.mission, "optimal")

    def time_rsrp(self, top_k, weights):
        plan(self.mission, "rsrp")

    def time_shortest(self, top_k, weights):
        plan(self.mission, "shortest")


class OptimalBudgetBinding:
    """``optimal`` when the energy budget binds: the exact length-constrained search (rare: the
    default 2500 kJ never binds on a 3 km map). The budget lies halfway between the octile length
    and the unconstrained optimum's length."""

    timeout = 300

    def setup(self):
        free = default_mission()
        path, _, _ = optimal_path(free)
        steps = np.abs(np.diff(path, axis=0)).sum(axis=1)
        unconstrained_m = STEP_M * float(np.where(steps == 2, np.sqrt(2.0), steps).sum())
        octile_m = STEP_M * (20 + 100 * np.sqrt(2.0))  # (15, 25) -> (135, 125)
        limit_m = 0.5 * (unconstrained_m + octile_m)
        em = free.energy
        budget_kj = (2 * em.vertical_j + em.j_per_m * limit_m) / 1e3
        self.mission = default_mission(uav=dataclasses.replace(UavConfig(),
                                                               energy_budget_kj=budget_kj))
        ev = plan(self.mission, "optimal")  # warm the JIT
        assert ev.extra["budget"] == "binding"

    def time_optimal_budget_binding(self):
        plan(self.mission, "optimal")


class PlannerCompile:
    """Import and first call in a fresh interpreter (from Numba's on-disk cache once built)."""

    timeout = 300

    def timeraw_import_and_plan(self):
        # self-contained: asv runs this in a fresh interpreter where benchmarks/ is not importable
        return """
import numpy as np
from uavho.mission import build_mission
from uavho.planners import plan
rsrp = (-66.0 + 8.0 * np.random.default_rng(0).standard_normal((150, 150, 8))).astype(np.float32)
m = build_mission(rsrp, step_m=20.0, altitude_m=80.0)
plan(m, "optimal"); plan(m, "rsrp"); plan(m, "shortest")
"""
