"""The heatmaps a sweep's runs used, for the report (the sweep folder itself is read and checked
by :func:`uavho.sweep.load_sweep`)."""

from __future__ import annotations

from collections.abc import Callable

from .. import app
from ..errors import ConfigError, DataError
from ..store import find_heatmap, resolve_cache_dir
from ..sweep import Sweep, SweepDir
from ..sweep.folder import damaged_record


def load_heatmaps(sweep: Sweep, cache_dir=None, on_warning: Callable[[str], None] | None = None,
                  progress: Callable[[int, int], None] | None = None,
                  heatmap_file=None) -> dict[float, object]:
    """The heatmap of every altitude of the sweep, the very ones its runs used.

    A sweep over a given heatmap file (``uavho sweep --heatmap FILE``) reads that file (or, if it
    moved, ``heatmap_file``, its new place, or the cache's copy with the same key). Otherwise
    looks first in the cache for the file whose key the records carry; when it is not there,
    rebuilds it from the sweep's scenario (the key must then match, else the scenario changed
    since the sweep and the maps would not be the ones the runs saw: DataError). Every record's
    trajectory must lie on the map of its altitude (:func:`check_on_maps`).
    """
    cfg = sweep.config
    keys: dict[float, str] = {}
    for r in sweep.rows:
        if r.get("layers"):  # a 3-D run's key is its layers' digest, not one map's
            continue
        h = float(r["altitude_m"])
        key = keys.setdefault(h, r.get("heatmap_key"))
        if r.get("heatmap_key") != key:  # figures of two maps in one panel
            raise DataError(f"the records of {sweep.path} at h = {h:g} m name two radio maps "
                            f"(keys {str(key)[:16]} and {str(r.get('heatmap_key'))[:16]}): a "
                            "record was altered, or copied from another sweep; move it away")
    folder = resolve_cache_dir(cache_dir)
    out: dict[float, object] = {}
    file = getattr(cfg, "heatmap_file", None)
    if heatmap_file is not None and file is None:
        raise ConfigError("--heatmap names the map of a sweep over one given map (uavho sweep "
                          "--heatmap FILE); this sweep's maps are its scenario's: leave it out")
    if file is not None:  # a sweep over one given (built or imported) heatmap file
        key = cfg.heatmap_key
        if heatmap_file is not None:  # its new place: the very map, or nothing
            hm, _ = app.open_map(None, heatmap_file=str(heatmap_file), expect_key=key)
            return check_on_maps(sweep, {hm.altitude_m: hm})
        try:
            hm, _ = app.open_map(None, heatmap_file=file, expect_key=key)
            return check_on_maps(sweep, {hm.altitude_m: hm})
        except DataError as exc:
            copy = find_heatmap(folder, key)
            if copy is not None:
                return check_on_maps(sweep, {float(cfg.altitudes_m[0]): copy})
            raise DataError(f"the sweep ran over the heatmap file {file!r}, which cannot be used "
                            f"now ({exc}); put it back, or give its new place with --heatmap "
                            f"FILE (its key {key[:16]} is checked)") from None
    scenario = None
    for h in sorted(float(x) for x in cfg.altitudes_m):
        key = keys.get(h)
        hit = find_heatmap(folder, key, on_warning) if key else None
        if hit is None:
            if scenario is None:
                try:
                    scenario = cfg.load_scenario()
                except ConfigError as exc:
                    raise DataError(f"the heatmap of h = {h:g} m is not in the cache "
                                    f"{folder} and cannot be rebuilt: {exc}") from None
            hit, _ = app.open_map(scenario, h, los_mode=cfg.los_mode, cache_dir=cache_dir,
                                  on_warning=on_warning, progress=progress)
            if key and hit.key != key:
                raise DataError(f"the heatmap of h = {h:g} m rebuilt from {cfg.scenario} has key "
                                f"{hit.key[:16]}, but the sweep's runs used {key[:16]}: the "
                                "scenario changed since the sweep (or this uavho models its maps "
                                "otherwise); give the cache that holds the original maps with "
                                "--cache-dir")
        out[h] = hit
    return check_on_maps(sweep, out)


def check_on_maps(sweep: Sweep, heatmaps: dict[float, object]) -> dict[float, object]:
    """``heatmaps``, once every record's trajectory is checked to lie on the map of its altitude
    (:func:`uavho.sweep.check_record` bounds grid indices by the largest grid only).

    Raises DataError naming the record."""
    sdir = SweepDir(sweep.path)
    for rec in sweep.records:
        hm = heatmaps.get(float(rec["row"]["altitude_m"]))
        if hm is None or not rec["trajectory"]:
            continue
        n_i, n_j = hm.rsrp.shape[:2]
        if (max(p[0] for p in rec["trajectory"]) >= n_i
                or max(p[1] for p in rec["trajectory"]) >= n_j):
            path = sdir.record_path(rec["run_id"])
            raise damaged_record(path, f"its trajectory leaves the {n_i} x {n_j} grid of its map")
    return heatmaps
