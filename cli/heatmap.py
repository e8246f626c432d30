"""``uavho build-heatmap``: build (or load from the cache) the radio maps of a scenario."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import typer
from rich.table import Table

from uavho import app, settings, store
from uavho.cli import options as o
from uavho.cli._common import (
    exit_interrupted,
    out,
    parse_floats,
    print_json,
    progress_bar,
    say,
    set_quiet,
    sigterm_as_ctrl_c,
    table_console,
    warn,
)
from uavho.config import check_altitude, check_threshold, with_raytracing
from uavho.errors import ConfigError, UavhoError
from uavho.radio import city_raster
from uavho.radio.builder import check_fits


def build_heatmap(
    h: o.Altitudes = None, scenario: o.Scenario = o.DEFAULTS["scenario"],
    los: o.Los = o.DEFAULTS["los"],
    threshold: o.Thresholds = f"{o.DEFAULTS['threshold']:g}",
    force: bool = typer.Option(False, "--force", help="Rebuild even if the cache has the map."),
    cache_dir: o.CacheDir = None, json_out: o.Json = False, quiet: o.Quiet = False,
    source: o.Source = None, scene: o.SceneOpt = None, sites: o.Sites = None,
    lattice: o.Lattice = None, isd: o.Isd = None, rooftops: o.Rooftops = None,
    area: o.Area = None,
    samples: o.Samples = None, max_depth: o.MaxDepth = None, reflection: o.Reflection = None,
    diffraction: o.Diffraction = None, scattering: o.Scattering = None,
    refraction: o.Refraction = None,
) -> None:
    """Build the per-altitude RSRP tensor H[i, j, c] (dBm) and cache it as HDF5.

    --h takes one altitude or several (--altitudes is the same option) [default: 40].
    --source sionna --scene NAME ray-traces a Sionna RT scene instead, with the sites of
    --sites FILE or of the layout --lattice/--isd/--rooftops, over the scene or --area
    (docs/raytracing.md)."""
    set_quiet(quiet)
    text = h if h is not None else f"{settings.DEFAULT_ALTITUDE_M:g}"
    altitudes = [check_altitude(v, "--h") for v in parse_floats(text, "--h")]
    thresholds = [check_threshold(t, "--threshold") for t in parse_floats(threshold, "--threshold")]
    ref, scene_set = o.scene_settings(scenario, source, scene, sites, lattice, isd, rooftops,
                                      area)
    sc = app.scenario_of(ref, scene_set)
    if source is not None and source.value == "model" and sc.city.source != "model":
        raise ConfigError(f"--source model: scenario {sc.name!r} is a ray-traced city "
                          f"(city.source = {sc.city.source!r}); leave --source out")
    sc = with_raytracing(sc, **o.raytracing_changes(samples, max_depth, reflection, diffraction,
                                                    scattering, refraction))
    check_fits(sc, los_mode=los.value)  # before the city raster, which is as large as the area
    rows, started = [], {}
    with sigterm_as_ctrl_c() as exit_code:
        try:
            # built once for every altitude (the LoS of geometric maps, the masts' roofs in
            # every mode); a signal while it is drawn is an interrupt like any other
            raster = city_raster(sc.area_m, sc.city) if sc.city.source == "model" else None
            for alt in altitudes:
                started[alt] = time.time()
                t0 = time.perf_counter()
                with progress_bar(f"h = {alt:g} m") as update:
                    hm, built = app.open_map(sc, alt, los_mode=los.value, cache_dir=cache_dir,
                                             force=force, progress=lambda d, n: update(d, n),
                                             on_warning=warn, raster=raster)
                rows.append(_row(hm, built, thresholds, time.perf_counter() - t0))
        except KeyboardInterrupt:  # the maps done are cached whole; the one in progress is not
            done_alts = [r["altitude_m"] for r in rows]
            last = list(started)[-1] if started else None
            if last is not None and last not in done_alts:  # cached as the signal came
                with contextlib.suppress(OSError, UavhoError):  # (written whole, or not at all)
                    path = store.cache_path(sc, last, los.value, cache_dir)
                    if path.is_file() and (not force or
                                           path.stat().st_mtime >= started[last] - 1.0):
                        done_alts.append(last)
            done = ", ".join(f"{a:g}" for a in done_alts)
            rows = done_alts
            rest = "" if force or len(rows) == len(altitudes) else \
                "; the same command builds the rest"
            say(f"interrupted: {len(rows)} of the {len(altitudes)} maps done and cached (h = "
                f"{done} m){rest}" if rows else
                (f"interrupted before the first of the {len(altitudes)} maps was done{rest}"
                 if len(altitudes) > 1 else "interrupted before the map was done"
                 + ("" if force else "; the same command builds it")))
            exit_interrupted(exit_code())
    table_console(json_out=json_out).print(_table(sc, los.value, thresholds, rows))
    if json_out:
        print_json({"scenario": sc.name, "los_mode": los.value, "maps": rows})
    else:
        for r in rows:
            out.print(f"h = {r['altitude_m']:g} m: {r['file']}", soft_wrap=True, markup=False)


def _row(hm, built: bool, thresholds: list[float], seconds: float) -> dict:
    best = hm.best_rsrp()
    return {"altitude_m": hm.altitude_m, "cells": hm.n_cells,
            "coverage": {f"{t:g}": hm.coverage(t) for t in thresholds},
            "best_rsrp_dbm": {"min": float(np.nanmin(best)), "median": float(np.nanmedian(best)),
                              "max": float(np.nanmax(best))},
            "status": "built" if built else "cached", "seconds": seconds, "key": hm.key,
            "file": hm.path}


def _table(sc, los: str, thresholds: list[float], rows: list[dict]) -> Table:
    table = Table(title=f"{sc.name}: {sc.grid_size}x{sc.grid_size} grid, {sc.n_cells} cells, "
                        f"LoS {los}",
                  caption="cov@T: share of grid points whose best RSRP >= T dBm; best: "
                          "best-server RSRP (dBm)")
    for name in ("h (m)", "cells", *[f"cov@{t:g}" for t in thresholds], "best min",
                 "best median", "best max", "status", "s"):
        table.add_column(name, justify="left" if name == "status" else "right")
    for r in rows:
        b = r["best_rsrp_dbm"]
        table.add_row(f"{r['altitude_m']:g}", str(r["cells"]),
                      *[f"{100 * v:.1f}%" for v in r["coverage"].values()],
                      *[f"{b[k]:.1f}" for k in ("min", "median", "max")], r["status"],
                      f"{r['seconds']:.2f}")
    return table
