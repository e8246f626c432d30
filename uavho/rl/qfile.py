"""Saved Q-tables: HDF5 with the agent and mission configuration, written atomically.

Layout: dataset ``q`` (S, A) float32; root attributes ``format`` = "uavho.qtable",
``format_version``, ``config_json`` (canonical JSON: agent settings, seed, mission settings,
scenario, LoS mode), ``heatmap_key``, ``uavho_version``, ``created``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from .. import app
from .._version import __version__
from ..config import Weights
from ..errors import DataError
from ..files import atomic_path
from ..mission import grid_centre_m, heatmap_origin
from .train import AgentConfig

FORMAT = "uavho.qtable"
FORMAT_VERSION = 1


def save_q(path: str | os.PathLike, q: np.ndarray, config: dict) -> Path:
    """Write ``q`` and ``config`` (a JSON-able dict with an ``agent`` entry) to ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("q", data=np.ascontiguousarray(q, dtype=np.float32),
                             compression="lzf", chunks=True)
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["config_json"] = json.dumps(config, sort_keys=True)
            f.attrs["heatmap_key"] = str(config.get("heatmap_key", ""))
            f.attrs["uavho_version"] = __version__
            f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
    return path


def load_q(path: str | os.PathLike) -> tuple[np.ndarray, AgentConfig, dict]:
    """Read a file written by :func:`save_q`: (Q-table, agent settings, the whole config dict)."""
    where = f"Q-table file {str(path)!r}"
    if not Path(path).is_file():
        raise DataError(f"{where} does not exist")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise DataError(f"{where} is not a uavho Q-table (format "
                                f"{f.attrs.get('format')!r}); write one with uavho train --save-q")
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                raise DataError(f"{where} has format version {f.attrs.get('format_version')}; "
                                f"this uavho reads version {FORMAT_VERSION}")
            q = np.asarray(f["q"][...])
            config = json.loads(f.attrs["config_json"])
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"{where} cannot be read: {exc}") from None
    names = {fl.name for fl in dataclasses.fields(AgentConfig)}
    agent = AgentConfig(**{k: v for k, v in config.get("agent", {}).items() if k in names})
    if q.dtype != np.float32 or q.ndim != 2 or q.shape[1] != 8 * agent.top_k:
        raise DataError(f"{where} holds a Q-table of shape {q.shape} {q.dtype}, which does not "
                        f"match its top_k = {agent.top_k}")
    return q, agent, config


#: The settings a Q-table's config must hold to replay it on its mission.
REQUIRED = ("scenario", "los_mode", "altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho",
            "top_k", "start", "goal", "step_m", "heatmap_key")


def problem_of(config: dict, path: str | os.PathLike, cache_dir=None,
               heatmap_file: str | os.PathLike | None = None) -> app.Problem:
    """The problem a Q-table was trained on, rebuilt from its config (the same map: the key must
    match, else the scenario or the heatmap file changed since training). ``heatmap_file``
    replaces the recorded file of a table trained on one (e.g. after the file moved)."""
    where = f"Q-table file {str(path)!r}"
    missing = [k for k in REQUIRED if k not in config]
    if missing:
        raise DataError(f"{where} lacks the setting {missing[0]!r}; train it again with "
                        "uavho train --save-q")
    sc = app.scenario_of(config.get("scenario_file") or config["scenario"])
    file = str(heatmap_file) if heatmap_file is not None else config.get("heatmap_file")
    if heatmap_file is not None and not config.get("heatmap_file"):
        raise DataError(f"{where} was trained on the scenario's own map, not on a heatmap file; "
                        "leave heatmap_file out")
    hm, _ = app.open_map(sc, None if file else config["altitude_m"], los_mode=config["los_mode"],
                         heatmap_file=file, cache_dir=cache_dir)
    if hm.key != config["heatmap_key"]:
        raise DataError(f"the radio map of {where} is no longer the one it was trained on (the "
                        "scenario or heatmap file changed); train it again")
    origin, step = heatmap_origin(hm), float(config["step_m"])
    start_m, goal_m = (grid_centre_m(config[key], step, origin) for key in ("start", "goal"))
    mission = app.make_mission(hm, sc, top_k=config["top_k"],
                               threshold_dbm=config["threshold_dbm"],
                               weights=Weights(config["w_en"], config["w_sig"], config["w_ho"]),
                               start_m=start_m, goal_m=goal_m)
    return app.Problem(scenario=sc, heatmap=hm, mission=mission, built=False, heatmap_file=file)
