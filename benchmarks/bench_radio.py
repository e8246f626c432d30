"""asv benchmarks of the precompute stage on the default 'leuven' scenario (150 x 150 x 64).

Targets (issue 2, 2-core machine): one altitude <= 1.5 s after warm-up, the four paper altitudes
<= 6 s, a cache hit <= 0.2 s, peak memory of a build <= 3x the tensor's size above the baseline.
"""

from __future__ import annotations

import os
import shutil
import tempfile

from uavho.config import PAPER_ALTITUDES_M, load_scenario
from uavho.radio import build_heatmap, city_raster
from uavho.store import load_or_build


class BuildHeatmap:
    """Building one altitude (geometric LoS, shadowing on), with the JIT warmed in setup."""

    params = [[20.0, 40.0, 80.0, 120.0], ["geometric", "expected"]]
    param_names = ["altitude_m", "los_mode"]
    timeout = 120

    def setup(self, altitude_m, los_mode):
        self.scenario = load_scenario("leuven")
        self.raster = city_raster(self.scenario.area_m, self.scenario.city)
        build_heatmap(self.scenario, altitude_m, los_mode, raster=self.raster)  # warm the JIT

    def time_build(self, altitude_m, los_mode):
        build_heatmap(self.scenario, altitude_m, los_mode, raster=self.raster)


class BuildPaperAltitudes:
    """The four paper altitudes, city raster included, as `uavho build-heatmap --h 20,40,80,120`."""

    timeout = 120

    def setup(self):
        self.scenario = load_scenario("leuven")
        build_heatmap(self.scenario, 40.0)

    def time_four_altitudes(self):
        raster = city_raster(self.scenario.area_m, self.scenario.city)
        for h in PAPER_ALTITUDES_M:
            build_heatmap(self.scenario, h, raster=raster)


class CacheHit:
    """Loading a cached map (read + validation, checksum included)."""

    def setup(self):
        self.folder = tempfile.mkdtemp(prefix="uavho-asv-")
        self.scenario = load_scenario("leuven")
        load_or_build(self.scenario, 40.0, cache_dir=self.folder)

    def teardown(self):
        shutil.rmtree(self.folder, ignore_errors=True)

    def time_cache_hit(self):
        load_or_build(self.scenario, 40.0, cache_dir=self.folder)


_MEMORY_SCRIPT = """
from uavho.config import load_scenario, scenario_from_dict
from uavho.radio import build_heatmap
tiny = {"scenario": {"name": "t", "area_m": 200.0, "step_m": 20.0, "warehouse_m": [10.0, 10.0],
                     "dropoff_m": [190.0, 190.0]},
        "sites": [{"x_m": 100.0, "y_m": 100.0, "azimuths_deg": [0.0]}]}
build_heatmap(scenario_from_dict(tiny), 40.0)  # JIT warm, baseline taken after it
sc = load_scenario("leuven")
from uavho.resources import peak_rss_bytes
base = peak_rss_bytes()
hm = build_heatmap(sc, 40.0)
print((peak_rss_bytes() - base) / hm.rsrp.nbytes)
"""


class BuildMemory:
    """Peak memory of one build (the tensor itself is 150*150*64*4 B = 5.5 MiB)."""

    timeout = 300

    def setup(self):
        self.scenario = load_scenario("leuven")
        build_heatmap(self.scenario, 40.0)

    def peakmem_build(self):
        build_heatmap(self.scenario, 40.0)

    def track_peak_over_tensor(self):
        """Growth of a fresh process's peak RSS during one build, in tensor sizes (target <= 3)."""
        import subprocess
        import sys
        out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT], capture_output=True,
                             text=True, check=True).stdout
        return float(out.strip().splitlines()[-1])

    track_peak_over_tensor.unit = "x tensor"


class Import:
    def timeraw_import_uavho(self):
        return "import uavho, uavho.store, uavho.radio"


if os.environ.get("UAVHO_BENCH_QUICK"):
    BuildHeatmap.params = [[40.0], ["geometric"]]
