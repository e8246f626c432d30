"""``uavho build-heatmap``: build (or load from the cache) the radio maps of a scenario."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from uavho.cli._common import err, out, parse_floats, progress_bar
from uavho.config import check_altitude, check_threshold, load_scenario
from uavho.radio import check_los_mode, city_raster
from uavho.store import ensure_writable, load_or_build, resolve_cache_dir


def build_heatmap(
    h: str = typer.Option("40", "--h", help="UAV altitude(s) in m, comma-separated "
                          "(1.5 < h <= 300), e.g. 20,40,80,120."),
    scenario: str = typer.Option("leuven", "--scenario", help="Scenario preset name or a .toml "
                                 "file."),
    los: str = typer.Option("geometric", "--los", help="LoS/NLoS decision: geometric (segment "
                            "vs. buildings), expected (P_LoS-weighted pathloss) or sampled."),
    threshold: str = typer.Option("-65", "--threshold", help="RSRP threshold(s) T_th in dBm for "
                                  "the coverage column, comma-separated."),
    force: bool = typer.Option(False, "--force", help="Rebuild even if the cache has the map."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Cache folder (default: "
                                   "$UAVHO_CACHE_DIR, else the user cache folder)."),
) -> None:
    """Build the per-altitude RSRP tensor H[i, j, c] (dBm) and cache it as HDF5."""
    altitudes = [check_altitude(v) for v in parse_floats(h, "--h")]
    thresholds = [check_threshold(t) for t in parse_floats(threshold, "--threshold")]
    check_los_mode(los)
    sc = load_scenario(scenario)
    folder = ensure_writable(resolve_cache_dir(cache_dir))

    table = Table(title=f"{sc.name}: {sc.grid_size}x{sc.grid_size} grid, {sc.n_cells} cells, "
                        f"LoS {los}",
                  caption="cov@T: share of grid points whose best RSRP >= T dBm; best: "
                          "best-server RSRP (dBm)")
    table.add_column("h (m)", justify="right")
    table.add_column("cells", justify="right")
    for t in thresholds:
        table.add_column(f"cov@{t:g}", justify="right")
    for name in ("min", "median", "max"):
        table.add_column(f"best {name}", justify="right")
    table.add_column("status")
    table.add_column("s", justify="right")
    files = []

    raster = city_raster(sc.area_m, sc.city) if los == "geometric" else None
    for alt in altitudes:
        t0 = time.perf_counter()
        with progress_bar(f"h = {alt:g} m") as update:
            hm, built = load_or_build(sc, alt, los, cache_dir=folder, force=force,
                                      progress=lambda d, n: update(d, n),
                                      on_warning=lambda m: err.print(f"warning: {m}"),
                                      raster=raster)
        dt = time.perf_counter() - t0
        best = hm.best_rsrp()
        row = [f"{alt:g}", str(hm.n_cells)]
        row += [f"{100 * hm.coverage(t):.1f}%" for t in thresholds]
        row += [f"{v:.1f}" for v in (best.min(), float(np.median(best)), best.max())]
        row += ["built" if built else "cached", f"{dt:.2f}"]
        table.add_row(*row)
        files.append(f"h = {alt:g} m: {hm.path}")
    out.print(table)
    for line in files:
        out.print(line, soft_wrap=True)
