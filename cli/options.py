"""The options that several commands share, defined once (Typer ``Annotated`` aliases).

Same meaning, same option name, type, default and help text in every command. Choices are Enums
built from :mod:`uavho.settings`, so ``--help`` lists their values. The library names a setting
as Python does (``top_k``); :data:`OPTION_OF` maps those names to the options shown here.
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from uavho import settings
from uavho.config import DEFAULT_THRESHOLD_DBM, PAPER_WEIGHTS


def _choices(name: str, values: tuple[str, ...]) -> type[enum.Enum]:
    return enum.Enum(name, {v.replace("-", "_"): v for v in values}, type=str)


LosMode = _choices("LosMode", settings.LOS_MODES)
Planner = _choices("Planner", settings.PLANNERS)
Preset = _choices("Preset", settings.PRESETS)
SweepPreset = _choices("SweepPreset", (*settings.PRESETS, "both"))
State = _choices("State", settings.STATES)
QInit = _choices("QInit", settings.Q_INITS)
Replay = _choices("Replay", settings.REPLAYS)
Association = _choices("Association", settings.ASSOCIATIONS)
FigureFormat = _choices("FigureFormat", settings.FIGURE_FORMATS)

#: The library's setting names and the options that set them (for error messages).
OPTION_OF = {
    "altitude_m": "--h", "altitudes_m": "--altitudes", "threshold_dbm": "--threshold",
    "thresholds_dbm": "--thresholds", "top_k": "--top-k", "los_mode": "--los",
    "start_m": "--start", "goal_m": "--goal", "epsilon_min": "--epsilon-min",
    "epsilon_decay": "--epsilon-decay", "max_steps": "--max-steps", "q_init": "--q-init",
    "algorithm": "--algorithm", "algorithms": "--algorithms", "preset": "--preset",
    "presets": "--presets", "episodes": "--episodes", "seed": "--seed", "seeds": "--seeds",
    "alpha": "--alpha", "replay": "--replay", "discount": "--discount", "epsilon": "--epsilon",
    "state": "--state", "association": "--association", "associations": "--associations",
    "weights": "--weights", "jobs": "--jobs", "heatmap_file": "--heatmap",
    "fc_hz": "--fc-hz", "step_m": "--step", "origin_m": "--origin", "dataset": "--dataset",
    "cells": "--cells", "cache_dir": "--cache-dir", "layers_m": "--layers",
    "start_h": "--start-h", "goal_h": "--goal-h",
}

_DEFAULT_H = f"{settings.DEFAULT_ALTITUDE_M:g}"

Scenario = Annotated[str, typer.Option(
    "--scenario", help="Scenario: a preset name (leuven) or a .toml file.")]
Los = Annotated[LosMode, typer.Option(
    "--los", help="LoS/NLoS decision of the radio map: geometric (segment vs. buildings), "
                  "expected (P_LoS-weighted pathloss) or sampled.")]
CacheDir = Annotated[Optional[Path], typer.Option(
    "--cache-dir", show_default=False,
    help="Heatmap cache folder [default: $UAVHO_CACHE_DIR, else the user cache folder].")]
HeatmapFile = Annotated[Optional[Path], typer.Option(
    "--heatmap", show_default=False,
    help="Use this heatmap file (built, or made by uavho import-heatmap) instead of the "
         "scenario's map; the altitude is the file's. The scenario still gives the UAV and the "
         "default --start/--goal.")]
Altitude = Annotated[Optional[float], typer.Option(
    "--h", "--altitude", show_default=False,
    help=f"UAV altitude in m, 1.5 < h <= 300 [default: {_DEFAULT_H}; with --heatmap: the "
         "file's].")]
Altitudes = Annotated[Optional[str], typer.Option(
    "--altitudes", "--h", show_default=False,
    help="One or several UAV altitudes in m, comma-separated, e.g. 20,40,80,120 "
         "(1.5 < h <= 300).")]
Layers = Annotated[Optional[str], typer.Option(
    "--layers", show_default=False,
    help="Altitude as a decision: the layer altitudes in m, comma-separated, e.g. 20,40,80,120; "
         "the UAV may climb and descend between neighbouring layers. Not with --h or "
         "--heatmap.")]
StartH = Annotated[Optional[str], typer.Option(
    "--start-h", show_default=False,
    help="With --layers: the take-off altitude in m (one of the layers), or any [default: the "
         "lowest layer].")]
GoalH = Annotated[Optional[str], typer.Option(
    "--goal-h", show_default=False,
    help="With --layers: the landing altitude in m (one of the layers), or any [default: the "
         "lowest layer].")]
Threshold = Annotated[float, typer.Option(
    "--threshold", help="RSRP threshold T_th in dBm (below it a waypoint is disconnected).")]
Thresholds = Annotated[str, typer.Option(
    "--thresholds", "--threshold",
    help="One or several RSRP thresholds T_th in dBm, comma-separated, e.g. -60,-65,-70.")]
Weights = Annotated[str, typer.Option(
    "--weights", help="Reward weights w_en,w_sig,w_ho: non-negative, summing to 1 (within 1e-4), "
                      "e.g. 0.025,0.9,0.075 (the paper's Prop. 1) or 0.04,0.8,0.16 (Prop. 2).")]
TopK = Annotated[int, typer.Option(
    "--top-k", help="K, the candidate serving cells per point (1 <= K <= the map's cells).")]
Start = Annotated[Optional[str], typer.Option(
    "--start", show_default=False,
    help="Warehouse q_w as x,y in m [default: the scenario's].")]
Goal = Annotated[Optional[str], typer.Option(
    "--goal", show_default=False, help="Drop-off q_d as x,y in m [default: the scenario's].")]
Seed = Annotated[int, typer.Option(
    "--seed", help="Master seed (same seed, same result, bit for bit).")]
Episodes = Annotated[Optional[str], typer.Option(
    "--episodes", show_default=False,
    help="Training episodes: a number (exactly that many), or auto (until the greedy rollout "
         "settles, checked every 100 episodes, at most the preset's number; needs --discount 1 "
         "and --state position-cell to stop early) [default preset: auto, at most 30000; paper: "
         "10000].")]
Out = Annotated[Optional[Path], typer.Option(
    "--out", show_default=False, help="Write the run record (JSON) to this file; - for stdout.")]
Json = Annotated[bool, typer.Option(
    "--json", help="Print a machine-readable summary (JSON) on stdout instead of the table.")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress bars or notes on stderr (errors are still shown).")]

DEFAULTS = {"scenario": settings.DEFAULT_SCENARIO, "los": LosMode(settings.DEFAULT_LOS_MODE),
            "threshold": DEFAULT_THRESHOLD_DBM, "weights": PAPER_WEIGHTS["Prop. 1"].text,
            "top_k": settings.DEFAULT_TOP_K, "seed": 0}


def _agent(flag: str, help: str):
    return typer.Option(flag, help=help, show_default=False)


# Q-learning hyperparameters on top of the preset (train, sweep)
Alpha = Annotated[Optional[float], _agent("--alpha", "Learning rate in (0, 1] [preset].")]
Discount = Annotated[Optional[float], _agent("--discount", "Discount beta in [0, 1] [preset].")]
Epsilon = Annotated[Optional[float], _agent("--epsilon", "Initial exploration rate in [0, 1] "
                                            "[preset: 0.02 default, 0.99 paper].")]
EpsilonMin = Annotated[Optional[float], _agent("--epsilon-min", "Floor of epsilon [preset: "
                                               "0 default, 0.01 paper].")]
EpsilonDecay = Annotated[Optional[float], _agent("--epsilon-decay", "Subtracted from epsilon "
                                                 "after every action [preset].")]
MaxSteps = Annotated[Optional[int], _agent("--max-steps", "Step limit per episode [preset: "
                                           "2000].")]
StateOpt = Annotated[Optional[State], _agent("--state", "Agent state: position-cell (i, j, "
                                             "serving rank; Markov) or position (the paper's "
                                             "table) [preset: position-cell].")]
QInitOpt = Annotated[Optional[QInit], _agent(
    "--q-init", "Initial Q-table: zero (the paper's), octile (the octile distance) or relaxed "
                "(the mission without handoffs); both heuristics are admissible [preset: "
                "relaxed].")]
ReplayOpt = Annotated[Optional[Replay], _agent(
    "--replay", "After an episode: none (the paper's), backward (replay a reaching episode's "
                "transitions last to first) or sweep (propagate the changed values over every "
                "transition tried so far; needs --state position-cell) [preset: sweep].")]


def agent_changes(alpha=None, discount=None, epsilon=None, epsilon_min=None, epsilon_decay=None,
                  max_steps=None, state=None, q_init=None, replay=None) -> dict:
    """The agent settings given on the command line (``None``: the preset's)."""
    given = {"alpha": alpha, "discount": discount, "epsilon": epsilon,
             "epsilon_min": epsilon_min, "epsilon_decay": epsilon_decay, "max_steps": max_steps,
             "state": state, "q_init": q_init, "replay": replay}
    return {k: getattr(v, "value", v) for k, v in given.items() if v is not None}
