"""asv benchmarks of the main job: the default sweep (`uavho sweep`) end to end with warm caches,
without its report and with it.

Targets (2-core machine): <= 2 minutes; 2 workers at least 1.85x faster than 1; the sweep with
its report <= 8 s.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from uavho.config import PAPER_ALTITUDES_M, load_scenario
from uavho.report import write_report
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


class DefaultSweepAndReport:
    """`uavho sweep --jobs 2` as the command runs it, its start-up aside: the runs on two
    workers kept for the report, which draw its figures, the report taking the sweep's maps."""

    timeout = 600
    number = 1
    repeat = 1

    setup_cache = DefaultSweep.setup_cache

    def setup(self, cache):
        DefaultSweep.setup(self, cache, 2)

    def teardown(self, cache):
        DefaultSweep.teardown(self, cache, 2)

    def time_sweep_and_report(self, cache):
        res = run_sweep(SweepConfig(), Path(self.out) / "run", jobs=2, cache_dir=cache,
                        keep_workers=True)
        try:
            write_report(res.path, cache_dir=cache, executor=res.workers.executor,
                         maps=res.heatmaps)
        finally:
            res.workers.close()
