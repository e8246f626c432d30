"""Reading a sweep folder for the report: its configuration and records, checked, and the heatmaps
its runs used."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import load_scenario
from ..errors import ConfigError, DataError
from ..store import find_heatmap, load_or_build, read_heatmap, resolve_cache_dir
from ..sweep import CONFIG_COLUMNS, METRIC_COLUMNS, SWEEP_FORMAT, SweepConfig


@dataclass
class Sweep:
    """A sweep directory, read and checked: its configuration and its run records."""

    path: Path
    config: SweepConfig
    records: list[dict]
    expected: int  #: number of runs the sweep's configuration expands to

    @property
    def complete(self) -> bool:
        return len(self.records) == self.expected

    @property
    def rows(self) -> list[dict]:
        return [r["row"] for r in self.records]


def _damaged(path: Path, why: str) -> DataError:
    return DataError(f"record {path} is damaged ({why}); move it away and finish the sweep with "
                     "uavho sweep --out DIR --resume")


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and check the sweep directory ``path``.

    Raises
    ------
    DataError
        one line saying what is missing, foreign or damaged: the folder, ``sweep.json``, a record
        (unreadable JSON, a file that belongs to no run of this sweep, missing fields, trajectory,
        cells and RSRP samples of different lengths), or no finished run at all.
    """
    root = Path(path)
    if not root.exists():
        raise DataError(f"{root} does not exist; give a folder made by uavho sweep --out")
    if not root.is_dir():
        raise DataError(f"{root} is a file, not a sweep folder; give a folder made by uavho sweep")
    cfg_file = root / "sweep.json"
    if not cfg_file.is_file():
        raise DataError(f"{root} has no sweep.json, so it is not a uavho sweep folder; give a "
                        "folder made by uavho sweep --out")
    try:
        doc = json.loads(cfg_file.read_text(encoding="utf-8"))
        if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
            raise ValueError(f"format is {doc.get('format') if isinstance(doc, dict) else None!r}, "
                             f"not {SWEEP_FORMAT!r}")
        cfg = SweepConfig.from_dict(doc["config"])
    except (ValueError, KeyError, TypeError, OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{cfg_file} is damaged or not a uavho sweep ({exc})") from None
    specs = cfg.expand()
    by_id = {s.run_id: s for s in specs}
    rec_dir = root / "records"
    files = sorted(rec_dir.glob("*.json")) if rec_dir.is_dir() else []
    foreign = [p.name for p in files if p.stem not in by_id]
    if foreign:
        raise DataError(f"{rec_dir} holds {len(foreign)} file(s) of no run of this sweep "
                        f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); move them "
                        "away")
    found = {p.stem: p for p in files}
    records = []
    for spec in specs:  # in the sweep's own order
        p = found.get(spec.run_id)
        if p is None:
            continue
        records.append(_check_record(p, spec.run_id))
    if not records:
        raise DataError(f"{root} holds no finished run yet; run or resume the sweep first "
                        f"(uavho sweep --out {root} --resume)")
    return Sweep(path=root, config=cfg, records=records, expected=len(specs))


def _check_record(p: Path, run_id: str) -> dict:
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise _damaged(p, f"not readable JSON: {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != "uavho.run":
        raise _damaged(p, "not a uavho run record")
    if rec.get("run_id") != run_id:
        raise _damaged(p, f"its run_id {rec.get('run_id')!r} does not match its file name")
    row = rec.get("row")
    if not isinstance(row, dict):
        raise _damaged(p, "no 'row'")
    missing = [c for c in CONFIG_COLUMNS + METRIC_COLUMNS if c not in row]
    if missing:
        raise _damaged(p, f"'row' lacks {', '.join(missing)}")
    lengths = set()
    for key in ("trajectory", "cells", "rsrp_dbm"):
        v = rec.get(key)
        if not isinstance(v, list):
            raise _damaged(p, f"no '{key}' list")
        lengths.add(len(v))
    if len(lengths) != 1:
        raise _damaged(p, "trajectory, cells and rsrp_dbm have different lengths")
    try:
        traj = np.asarray(rec["trajectory"], dtype=np.int64)
        np.asarray(rec["rsrp_dbm"], dtype=np.float64)
        np.asarray(rec["cells"], dtype=np.int64)
    except (ValueError, TypeError) as exc:
        raise _damaged(p, f"non-numeric samples: {exc}") from None
    if traj.size and (traj.ndim != 2 or traj.shape[1] != 2):
        raise _damaged(p, "trajectory is not a list of [i, j] grid points")
    if row.get("algorithm") == "qlearning":
        lc = rec.get("learning_curve")
        if not isinstance(lc, dict) or not isinstance(lc.get("episode_return"), list):
            raise _damaged(p, "a Q-learning record without learning_curve.episode_return")
    return rec


def load_heatmaps(sweep: Sweep, cache_dir=None, on_warning: Callable[[str], None] | None = None,
                  progress: Callable[[int, int], None] | None = None) -> dict[float, object]:
    """The heatmap of every altitude of the sweep, the very ones its runs used.

    A sweep over a given heatmap file (``uavho sweep --heatmap FILE``) reads that file (or, if it
    moved, the cache's copy with the same key). Otherwise looks first in the cache for the file
    whose key the records carry; when it is not there, rebuilds it from the sweep's scenario (the
    key must then match, else the scenario changed since the sweep and the maps would not be the
    ones the runs saw: DataError).
    """
    cfg = sweep.config
    keys: dict[float, str] = {}
    for r in sweep.rows:
        keys.setdefault(float(r["altitude_m"]), r.get("heatmap_key"))
    folder = resolve_cache_dir(cache_dir)
    out: dict[float, object] = {}
    file = getattr(cfg, "heatmap_file", None)
    if file is not None:  # a sweep over one given (built or imported) heatmap file
        key = cfg.heatmap_key
        try:
            return {float(cfg.altitudes_m[0]): read_heatmap(file, expect_key=key)}
        except DataError as exc:
            copy = find_heatmap(folder, key)
            if copy is not None:
                return {float(cfg.altitudes_m[0]): copy}
            raise DataError(f"the sweep ran over the heatmap file {file!r}, which cannot be used "
                            f"now ({exc}); put it back, or give with --cache-dir a cache that "
                            f"holds the map of key {key[:16]}") from None
    scenario = None
    for h in sorted(float(x) for x in cfg.altitudes_m):
        key = keys.get(h)
        hit = find_heatmap(folder, key, on_warning) if key else None
        if hit is None:
            if scenario is None:
                try:
                    scenario = load_scenario(cfg.scenario)
                except ConfigError as exc:
                    raise DataError(f"the heatmap of h = {h:g} m is not in the cache "
                                    f"{folder} and cannot be rebuilt: {exc}") from None
            hit, _ = load_or_build(scenario, h, cfg.los_mode, cache_dir=cache_dir,
                                   on_warning=on_warning, progress=progress)
            if key and hit.key != key:
                raise DataError(f"the heatmap of h = {h:g} m rebuilt from {cfg.scenario} has key "
                                f"{hit.key[:16]}, but the sweep's runs used {key[:16]}: the "
                                "scenario changed since the sweep; give the cache that holds the "
                                "original maps with --cache-dir")
        out[h] = hit
    return out
