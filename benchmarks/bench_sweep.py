"""asv benchmark of the main job: the default sweep (`uavho sweep`) end to end with warm caches.

Targets (issue 5, 2-core machine): <= 2 minutes; 2 workers at least 1.7x faster than 1.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from uavho.config import PAPER_ALTITUDES_M, load_scenario
from uavho.store import load_or_build
from uavho.sweep import SweepConfig, run_sweep


class DefaultSweep:
    params = [1, 2]
    param_names = ["jobs"]
    timeout = 600
    number = 1
    repeat = 1

    def setup_cache(self):
        """The four maps, built once in a process of their own: the sweeps below run, as `uavho
        sweep` over a warm cache does, in a process that never started Numba's threads, and so
        fork their workers (a process that built a map spawns them)."""
        cache = str(Path("heatmaps").resolve())
        sc = load_scenario("leuven")
        for h in PAPER_ALTITUDES_M:
            load_or_build(sc, h, cache_dir=cache)
        return cache

    def setup(self, cache, jobs):
        warm = tempfile.mkdtemp(prefix="uavho-asv-warm-")
        run_sweep(SweepConfig(altitudes_m=(40.0,), seeds=(0,)), Path(warm) / "s",
                  cache_dir=cache)  # warm the planner and Q-learning JIT caches
        shutil.rmtree(warm, ignore_errors=True)
        self.out = tempfile.mkdtemp(prefix="uavho-asv-sweep-")

    def teardown(self, cache, jobs):
        shutil.rmtree(self.out, ignore_errors=True)

    def time_default_sweep(self, cache, jobs):
        run_sweep(SweepConfig(), Path(self.out) / f"run-{jobs}", jobs=jobs, cache_dir=cache)
