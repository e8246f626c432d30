"""Saved Q-tables: HDF5 with the agent and mission configuration, written atomically.

Layout: dataset ``q`` (S, A) float32; root attributes ``format`` = "uavho.qtable",
``format_version``, ``config_json`` (canonical JSON: agent settings, seed, mission settings,
scenario, LoS mode), ``heatmap_key``, ``uavho_version``, ``created``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from .. import app
from .._version import __version__
from ..config import Weights, check_altitude, check_los_mode
from ..errors import ConfigError, DataError, ScenarioError
from ..files import write_hdf5
from ..inputs import brief, open_hdf5, path_text, read_dataset, shown
from ..mission import grid_centre_m, heatmap_origin
from ..radio.builder import heatmap_identity
from .train import AgentConfig

FORMAT = "uavho.qtable"
#: 2: gzip (readable by any HDF5 build); 1: LZF (still read).
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)


def save_q(path: str | os.PathLike, q: np.ndarray, config: dict) -> Path:
    """Write ``q`` and ``config`` (a JSON-able dict with an ``agent`` entry) to ``path``."""
    def fill(f):
        f.create_dataset("q", data=np.ascontiguousarray(q, dtype=np.float32),
                         compression="gzip", compression_opts=4, chunks=True)
        f["q"].attrs["description"] = ("Q(s, a): state s = (i·J + j)·K + k (or i·J + j for the "
                                       "paper's state), action a = move·K + rank")
        f["q"].attrs["units"] = "1"
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["config_json"] = json.dumps(config, sort_keys=True)
        f.attrs["heatmap_key"] = str(config.get("heatmap_key", ""))
        f.attrs["uavho_version"] = __version__
        f.attrs["created"] = datetime.now(UTC).isoformat(timespec="seconds")
    return write_hdf5(Path(path), fill)


#: The largest ``config_json`` read from a Q-table.
MAX_CONFIG_BYTES = 1 << 20


def read_q_config(path: str | os.PathLike) -> tuple[AgentConfig, dict, tuple[int, int]]:
    """A Q-table file's agent settings, whole config and the table's shape, without reading the
    table (the file is untrusted: :func:`uavho.inputs.open_hdf5`)."""
    where = f"Q-table file {path_text(path)}"
    with open_hdf5(path, where) as f:
        if f.attrs.get("format") != FORMAT:
            raise DataError(f"{where} is not a uavho Q-table (format "
                            f"{shown(f.attrs.get('format'))}); write one with uavho train "
                            "--save-q")
        version = f.attrs.get("format_version", -1)
        if not isinstance(version, (int, np.integer)) or int(version) not in READABLE_VERSIONS:
            raise DataError(f"{where} has format version {shown(version)}; this uavho reads "
                            f"versions {', '.join(map(str, READABLE_VERSIONS))}")
        text = f.attrs.get("config_json")
        if not isinstance(text, str) or len(text) > MAX_CONFIG_BYTES:
            raise DataError(f"{where}: its config_json is missing, not a text or over "
                            f"{MAX_CONFIG_BYTES >> 20} MiB")
        if "q" not in f or not isinstance(f["q"], h5py.Dataset):
            raise DataError(f"{where} lacks the dataset 'q'")
        shape, dtype = f["q"].shape, f["q"].dtype
        root_key = f.attrs.get("heatmap_key")
    try:
        config = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise DataError(f"{where}: its config_json is not valid JSON ({brief(exc, 80)})") \
            from None
    if not isinstance(config, dict) or not isinstance(config.get("agent", {}), dict):
        raise DataError(f"{where}: its config_json is not a table of settings with an 'agent' "
                        "table")
    if root_key is not None and root_key != str(config.get("heatmap_key", "")):
        raise DataError(f"{where} is damaged: its heatmap_key attribute differs from the key in "
                        "its config_json; train it again with uavho train --save-q")
    names = {fl.name for fl in dataclasses.fields(AgentConfig)}
    try:
        agent = AgentConfig(**{k: v for k, v in config.get("agent", {}).items() if k in names})
    except ConfigError as exc:
        raise DataError(f"{where}: its agent settings are not valid: {exc}") from None
    moves = 8 if config.get("layers_m") is None else 10  # a layer stack: climb, descend too
    if dtype != np.float32 or len(shape) != 2 or shape[1] != moves * agent.top_k:
        raise DataError(f"{where} holds a Q-table of shape {shape} {dtype}, which does not "
                        f"match its top_k = {agent.top_k} ({moves} moves)")
    return agent, config, (int(shape[0]), int(shape[1]))


def table_rows(mission, agent: AgentConfig) -> int:
    """The rows a Q-table of ``agent`` has on ``mission`` (or a layer stack of L layers):
    L J² K in the state (l, i, j, k), L J² in the paper's (l, i, j)."""
    n_layers = getattr(mission, "n_layers", 1)
    base = getattr(mission, "base", mission)
    n = base.grid_size ** 2 * n_layers
    return n * base.top_k if agent.state == "position-cell" else n


def load_q(path: str | os.PathLike, expect_rows: int | None = None
           ) -> tuple[np.ndarray, AgentConfig, dict]:
    """Read a file written by :func:`save_q`: (Q-table, agent settings, the whole config dict).
    With ``expect_rows`` (:func:`table_rows` of the mission) a table of another size is refused
    before it is read; its size is checked against free memory in any case."""
    where = f"Q-table file {path_text(path)}"
    agent, config, shape = read_q_config(path)
    if expect_rows is not None and shape[0] != expect_rows:
        raise DataError(f"{where} holds {shape[0]} states; its mission has {expect_rows} (J² · K "
                        "for the state (i, j, k)): it was not trained on this map")
    with open_hdf5(path, where) as f:
        q = np.asarray(read_dataset(f["q"], f"{where}: q", kinds="f", shape=shape))
    if not np.isfinite(q).all():  # every reward and initial value uavho uses is finite
        bad = np.argwhere(~np.isfinite(q))[0]
        raise DataError(f"{where} holds a non-finite value ({q[tuple(bad)]} at state {bad[0]}, "
                        f"action {bad[1]}); uavho's Q-tables are finite everywhere: this one was "
                        "altered or damaged, train it again")
    return q, agent, config


#: The settings a Q-table's config must hold to replay it on its mission.
REQUIRED = ("scenario", "los_mode", "altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho",
            "top_k", "start", "goal", "step_m", "heatmap_key")


def problem_of(config: dict, path: str | os.PathLike, cache_dir=None,
               heatmap_file: str | os.PathLike | None = None) -> app.Problem:
    """The problem a Q-table was trained on, rebuilt from its config (the same map: the key must
    match, else the scenario or the heatmap file changed since training). ``heatmap_file``
    replaces the recorded file of a table trained on one (e.g. after the file moved)."""
    where = f"Q-table file {path_text(path)}"
    try:
        return _problem_of(config, where, cache_dir, heatmap_file)
    except (TypeError, AttributeError, KeyError, IndexError) as exc:
        raise DataError(f"{where}: its stored settings are malformed ({brief(exc, 80)}); train "
                        "it again with uavho train --save-q") from None
    except ScenarioError:  # the scenario named in the table: said as the scenario's
        raise
    except ConfigError as exc:  # a stored value the mission refuses: the file's, not an option
        raise DataError(f"{where}: its stored settings are refused ({_stored(exc, config)}); "
                        "train it again with uavho train --save-q") from None


def _check_step(config: dict, hm, where: str) -> None:
    """The stored step is the map's: the warehouse and drop-off are stored as grid points."""
    if not math.isclose(float(config["step_m"]), hm.step_m, rel_tol=1e-9):
        raise DataError(f"{where}: its stored config.step_m = {config['step_m']:g} is not the "
                        f"{hm.step_m:g} m step of its map; train it again with uavho train "
                        "--save-q")


def _stored(exc: Exception, config: dict) -> str:
    """The message of ``exc`` with the setting names it uses as the table's (``config.top_k``),
    which the CLI does not mistake for its own options."""
    text = str(exc)
    for key in sorted(config, key=len, reverse=True):
        if "_" in key:
            text = re.sub(rf"(?<![\w.-]){re.escape(key)}(?![\w-])", f"config.{key}", text)
    return re.sub(r"^weights ", "config weights ", text)


def _check_types(config: dict, where: str) -> None:
    """The stored settings have the types the user-facing validators take (a string "20" for
    step_m is as wrong in a file as on the command line)."""
    def bad(key, what):
        raise DataError(f"{where}: its stored {key} = {brief(repr(config[key]), 40)} is not "
                        f"{what}; train it again with uavho train --save-q")

    for key in ("altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho", "step_m"):
        v = config[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            bad(key, "a finite number")
    if isinstance(config["top_k"], bool) or not isinstance(config["top_k"], int):
        bad("top_k", "an integer")
    for key in ("start", "goal"):
        v = config[key]
        if not (isinstance(v, list) and len(v) == 2
                and all(isinstance(c, int) and not isinstance(c, bool) for c in v)):
            bad(key, "a pair of grid indices")
    for key in ("scenario", "los_mode", "heatmap_key"):
        if not isinstance(config[key], str):
            bad(key, "a text")


def _problem_of(config: dict, where: str, cache_dir, heatmap_file
                ) -> app.Problem | app.StackProblem:
    if config.get("layers_m") is not None:
        return _stack_of(config, where, cache_dir, heatmap_file)
    missing = [k for k in REQUIRED if k not in config]
    if missing:
        raise DataError(f"{where} lacks the setting {missing[0]!r}; train it again with "
                        "uavho train --save-q")
    _check_types(config, where)
    sc = app.scenario_of(config.get("scenario_file") or config["scenario"])
    file = str(heatmap_file) if heatmap_file is not None else config.get("heatmap_file")
    if heatmap_file is not None and not config.get("heatmap_file"):
        raise DataError(f"{where} was trained on the scenario's own map, not on a heatmap file; "
                        "leave heatmap_file out")
    if file and heatmap_file is None and not os.path.lexists(file):
        raise DataError(f"{where} was trained on the heatmap file {path_text(file)}, which is no "
                        "longer there: give it with --heatmap FILE where it is now")
    if not file:  # the key of the map it names, known before that map is read or built
        _check_key(sc, [config["altitude_m"]], config["los_mode"], [config["heatmap_key"]], where)
    hm, built = app.open_map(sc, None if file else config["altitude_m"],
                             los_mode=config["los_mode"], heatmap_file=file, cache_dir=cache_dir)
    if hm.key != config["heatmap_key"]:
        if heatmap_file is not None:
            raise DataError(f"--heatmap {path_text(heatmap_file)} is not the map {where} was "
                            "trained on (its key differs): give that map's file, or leave "
                            "--heatmap out to use the one recorded")
        raise DataError(f"the radio map of {where} is no longer the one it was trained on (the "
                        "scenario or heatmap file changed); train it again")
    n = hm.rsrp.shape[0]
    for key, what in (("start", "warehouse"), ("goal", "drop-off")):
        if not all(0 <= c < n for c in config[key]):
            raise DataError(f"{where}: its stored {what} {config[key]} is not a grid point of "
                            f"its {n} x {n} map; train it again with uavho train --save-q")
    _check_step(config, hm, where)
    origin, step = heatmap_origin(hm), float(config["step_m"])
    start_m, goal_m = (grid_centre_m(config[key], step, origin) for key in ("start", "goal"))
    mission = app.make_mission(hm, sc, top_k=config["top_k"],
                               threshold_dbm=config["threshold_dbm"],
                               weights=Weights(config["w_en"], config["w_sig"], config["w_ho"]),
                               start_m=start_m, goal_m=goal_m)
    return app.Problem(scenario=sc, heatmap=hm, mission=mission, built=built, heatmap_file=file)


def _check_key(scenario, altitudes, los_mode, keys, where: str) -> None:
    """The maps a table names are the ones it was trained on, decided from the scenario before
    any is read or built: a changed scenario or a tampered altitude builds no map to refuse."""
    check_los_mode(los_mode)
    if [heatmap_identity(scenario, check_altitude(h), los_mode)[1] for h in altitudes] != keys:
        maps = "maps" if len(keys) > 1 else "map"
        raise DataError(f"the radio {maps} of {where} {'are' if len(keys) > 1 else 'is'} no "
                        f"longer the one{'s' if len(keys) > 1 else ''} it was trained on (the "
                        "scenario changed, or the table's settings did); train it again")


#: The settings a Q-table of a layer stack stores instead of ``altitude_m`` / ``heatmap_key``.
STACK_REQUIRED = ("scenario", "los_mode", "layers_m", "start_h", "goal_h", "heatmap_keys",
                  "threshold_dbm", "w_en", "w_sig", "w_ho", "top_k", "start", "goal", "step_m")


def _stack_of(config: dict, where: str, cache_dir, heatmap_file) -> app.StackProblem:
    """The layer stack a 3-D Q-table was trained on (each layer's map key must match)."""
    missing = [k for k in STACK_REQUIRED if k not in config]
    if missing:
        raise DataError(f"{where} lacks the setting {missing[0]!r}; train it again with "
                        "uavho train --layers ... --save-q")
    if heatmap_file is not None:
        raise DataError(f"{where} was trained on a layer stack of the scenario's maps, not on a "
                        "heatmap file; leave --heatmap out")
    layers, keys = config["layers_m"], config["heatmap_keys"]
    if not (isinstance(layers, list) and isinstance(keys, list) and 0 < len(layers) == len(keys)
            <= 64 and all(isinstance(k, str) for k in keys)):
        raise DataError(f"{where}: its stored layers_m / heatmap_keys are malformed; train it "
                        "again with uavho train --layers ... --save-q")
    _check_types({**config, "altitude_m": 0.0, "heatmap_key": ""}, where)
    for key in ("start_h", "goal_h"):
        v = config[key]
        if not (v == "any" or (isinstance(v, (int, float)) and not isinstance(v, bool))):
            raise DataError(f"{where}: its stored {key} = {brief(repr(v), 40)} is not an "
                            "altitude or 'any'; train it again with uavho train --save-q")
    sc = app.scenario_of(config.get("scenario_file") or config["scenario"])
    _check_key(sc, app.check_layers(layers), config["los_mode"], keys, where)
    first, built0 = app.open_map(sc, app.check_layers(layers)[0], los_mode=config["los_mode"],
                                 cache_dir=cache_dir)
    _check_step(config, first, where)
    origin, step = heatmap_origin(first), float(config["step_m"])
    start_m, goal_m = (grid_centre_m(config[key], step, origin) for key in ("start", "goal"))
    problem = app.prepare_stack(sc, layers, start_h=config["start_h"], goal_h=config["goal_h"],
                                los_mode=config["los_mode"], cache_dir=cache_dir,
                                top_k=config["top_k"], threshold_dbm=config["threshold_dbm"],
                                weights=Weights(config["w_en"], config["w_sig"],
                                                config["w_ho"]),
                                start_m=start_m, goal_m=goal_m)
    if [hm.key for hm in problem.heatmaps] != keys:
        raise DataError(f"the radio maps of {where} are no longer the ones it was trained on (the "
                        "scenario changed); train it again")
    return dataclasses.replace(problem, built=(built0 or problem.built[0], *problem.built[1:]))
