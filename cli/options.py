"""The options that several commands share, defined once (Typer ``Annotated`` aliases).

Same meaning, same option name, type, default and help text in every command. Choices are Enums
built from :mod:`uavho.settings`, so ``--help`` lists their values. The library names a setting
as Python does (``top_k``); :data:`uavho.cli.names.OPTION_OF` maps those names to the options
shown here.
"""

from __future__ import annotations

import enum
import re
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Annotated, Optional

import typer

from uavho import raytrace, settings
from uavho.cli.names import FAR_TOO_LARGE, NOT_A_COUNT, NOT_A_SEED
from uavho.config import (
    CITY_SOURCES,
    DEFAULT_THRESHOLD_DBM,
    PAPER_WEIGHTS,
    SCENE_PREFIX,
    RayTracingConfig,
)
from uavho.errors import ConfigError
from uavho.numbers import FLOAT_TEXT
from uavho.sites import DEFAULT_ISD_M, LATTICES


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
SourceChoice = _choices("SourceChoice", CITY_SOURCES)
LatticeChoice = _choices("LatticeChoice", LATTICES)


_DEFAULT_H = f"{settings.DEFAULT_ALTITUDE_M:g}"

Scenario = Annotated[str, typer.Option(
    "--scenario", help="Scenario: a preset name (leuven), a .toml file, or sionna:<scene> (a "
                       "ray-traced scene with the defaults of --source sionna --scene).")]
Source = Annotated[Optional[SourceChoice], typer.Option(
    "--source", show_default=False,
    help="Where the maps come from: model (uavho's radio models over the scenario's city) or "
         "sionna (Sionna RT over --scene) [default: the scenario's].")]
SceneOpt = Annotated[Optional[str], typer.Option(
    "--scene", show_default=False,
    help="A Sionna RT scene (munich, etoile, florence, san_francisco, simple_street_canyon, "
         "...) or a Mitsuba .xml file, ray-traced (--source sionna is implied).")]
Sites = Annotated[Optional[Path], typer.Option(
    "--sites", show_default=False,
    help="With --scene: the cell sites, a .toml file of [[sites]] or a .csv file (columns name, "
         "x_m, y_m, height_m, azimuths_deg, tilt_deg, tx_power_dbm), in the grid's frame "
         "[default: a 400 m hexagonal lattice over the grid].")]
Lattice = Annotated[Optional[LatticeChoice], typer.Option(
    "--lattice", show_default=False,
    help="With --scene: place three-sector sites on a hex or square lattice [default: hex].")]
Isd = Annotated[Optional[float], typer.Option(
    "--isd", metavar="METRES", show_default=False,
    help=f"With --scene: the lattice's inter-site distance in m [default: {DEFAULT_ISD_M:g}].")]
Rooftops = Annotated[Optional[bool], typer.Option(
    "--rooftops/--no-rooftops", show_default=False,
    help="With --scene: move each lattice site onto the nearest roof within half the inter-site "
         "distance, the mast 3 m above the roof [default: off].")]
Area = Annotated[Optional[str], typer.Option(
    "--area", metavar="X0,Y0,X1,Y1", show_default=False,
    help="With --scene: the grid over this rectangle of the scene (its coordinates, m; the "
         "square of its longer side, centred) [default: the scene's extent].")]

_RT = RayTracingConfig()


def count(text) -> int:
    """A count as typed (steps, cells, workers, rays): digits, or any exact ASCII spelling of a
    whole number, as ``--episodes`` takes it (``3.0``, ``1e5``, ``2.5e3``). The range is the
    setting's check."""
    if isinstance(text, int):
        return text
    t = str(text).strip()
    if len(t) <= 100 and FLOAT_TEXT.fullmatch(t):
        try:
            d = Decimal(t)
        except InvalidOperation:  # an exponent beyond what Decimal holds: 1e9999999999999999999
            raise typer.BadParameter(FAR_TOO_LARGE) from None
        if d.is_finite() and d == d.to_integral_value():
            if d.is_zero() or d.adjusted() <= 4000:  # (the setting's check says its range)
                return int(d)
            raise typer.BadParameter(FAR_TOO_LARGE)  # (not made: 1e999999999 is 400 MB)
    raise typer.BadParameter(NOT_A_COUNT)


def seed(text) -> int:
    """A seed as typed: digits only (a seed names a stream; ``1e3`` or ``3.0`` would be a
    number read through a float, and 9007199254740993 another seed)."""
    if isinstance(text, int):
        return text
    t = str(text).strip()
    if re.fullmatch(r"[+-]?\d+", t, flags=re.ASCII):
        if len(t.lstrip("+-")) > 4000:  # (Python reads at most 4300 digits; the range is 19)
            raise typer.BadParameter(FAR_TOO_LARGE)
        return int(t)
    raise typer.BadParameter(NOT_A_SEED)


def _rt(flag: str, what: str, default, parser=None):
    shown = default if not isinstance(default, bool) else ("on" if default else "off")
    return typer.Option(flag, show_default=False, parser=parser,
                        help=f"Ray tracing (with --source sionna or a ray-traced scenario): {what} "
                             f"[default: the scenario's, {shown}].")


# Sionna RT settings on top of the scenario's [city.raytracing] (build-heatmap, sweep)
Samples = Annotated[Optional[int], _rt("--samples", "rays per transmitter", _RT.samples_per_tx,
                                        count)]
MaxDepth = Annotated[Optional[int], _rt("--max-depth", "interactions per path", _RT.max_depth,
                                        count)]
Reflection = Annotated[Optional[bool], _rt("--reflection/--no-reflection", "specular reflection",
                                           _RT.reflection)]
Diffraction = Annotated[Optional[bool], _rt("--diffraction/--no-diffraction", "diffraction",
                                            _RT.diffraction)]
Scattering = Annotated[Optional[bool], _rt("--scattering/--no-scattering", "diffuse scattering",
                                           _RT.scattering)]
Refraction = Annotated[Optional[bool], _rt("--refraction/--no-refraction",
                                           "refraction through walls", _RT.refraction)]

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
    "--top-k", parser=count,
    help="K, the candidate serving cells per point (1 <= K <= the map's cells).")]
Start = Annotated[Optional[str], typer.Option(
    "--start", show_default=False,
    help="Warehouse q_w as x,y in m [default: the scenario's].")]
Goal = Annotated[Optional[str], typer.Option(
    "--goal", show_default=False, help="Drop-off q_d as x,y in m [default: the scenario's].")]
Seed = Annotated[int, typer.Option(
    "--seed", parser=seed, help="Master seed (same seed, same result, bit for bit).")]
Episodes = Annotated[Optional[str], typer.Option(
    "--episodes", show_default=False,
    help="Training episodes: a number (exactly that many), auto (until the greedy rollout "
         "settles, checked every 100 episodes, at most the preset's number per 67 500 states — "
         "150 x 150 points x K = 3 — and never fewer), or auto:N (until it settles, at most N); "
         "stopping early needs --discount 1 and --state position-cell [default preset: auto, "
         "at most 30000 on a problem of that size; paper: 10000].")]
Out = Annotated[Optional[Path], typer.Option(
    "--out", show_default=False, help="Write the run record (JSON) to this file; - for stdout.")]
Json = Annotated[bool, typer.Option(
    "--json", help="Print a machine-readable summary (JSON) on stdout instead of the table.")]
Quiet = Annotated[bool, typer.Option(
    "--quiet", "-q", help="No progress bars or notes on stderr (errors, and what an interrupted "
                          "command kept, are still shown).")]

DEFAULTS = {"scenario": settings.DEFAULT_SCENARIO, "los": LosMode(settings.DEFAULT_LOS_MODE),
            "threshold": DEFAULT_THRESHOLD_DBM, "weights": PAPER_WEIGHTS["Prop. 1"].text,
            "top_k": settings.DEFAULT_TOP_K, "seed": 0}


def _agent(flag: str, help: str, parser=None):
    return typer.Option(flag, help=help, show_default=False, parser=parser)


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
                                           "2000].", count)]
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


def raytracing_changes(samples=None, max_depth=None, reflection=None, diffraction=None,
                       scattering=None, refraction=None) -> dict:
    """The ray-tracing settings given on the command line, by their
    :class:`~uavho.config.RayTracingConfig` names (``None``: the scenario's)."""
    given = {"samples_per_tx": samples, "max_depth": max_depth, "reflection": reflection,
             "diffraction": diffraction, "scattering": scattering, "refraction": refraction}
    return {k: v for k, v in given.items() if v is not None}


def scene_settings(scenario: str, source=None, scene: str | None = None, sites=None,
                   lattice=None, isd: float | None = None, rooftops: bool | None = None,
                   area: str | None = None) -> tuple[str, tuple]:
    """(scenario reference, scene settings) of the scenario options: ``--source sionna --scene S``
    is ``sionna:S`` (a path made absolute), and --sites/--lattice/--isd/--rooftops/--area are
    its (name, value) settings for :func:`uavho.config.load_scenario` — one reading for every
    command, so that ``--scenario sionna:S`` and ``--source sionna --scene S`` are the same."""
    src = None if source is None else source.value
    if src is None and scene is not None:  # a scene is ray-traced: --source sionna is implied
        src = "sionna"
    given = {"sites": None if sites is None else str(Path(sites).resolve()),
             "lattice": None if lattice is None else lattice.value,
             "isd_m": None if isd is None else float(settings.Range(
                 1.0, 1e5).check("--isd", isd)),
             "rooftops": rooftops, "area": None if area is None else _area(area)}
    extra = tuple(sorted((k, v) for k, v in given.items() if v is not None))
    if src == "sionna":
        if scene is None:
            raise ConfigError("--source sionna needs --scene: a Sionna scene name (munich, "
                              "simple_street_canyon, ...) or a Mitsuba .xml file")
        if scenario != DEFAULTS["scenario"]:
            raise ConfigError("--scenario and --scene exclude each other: a scenario file names "
                              "its scene with [city] source = 'sionna', scene = ...")
        ref = scene if scene in raytrace.BUILTIN_SCENES else str(raytrace.scene_path(scene))
        return SCENE_PREFIX + ref, extra
    if scene is not None:
        raise ConfigError(f"--scene is a ray-traced scene, not --source {src}: give --source "
                          "sionna, or leave --source out")
    if scenario.startswith(SCENE_PREFIX):  # --scenario sionna:FILE.xml: a path made absolute,
        ref = scenario[len(SCENE_PREFIX):]  # so that a resume from another folder finds it
        if ref not in raytrace.BUILTIN_SCENES:
            scenario = SCENE_PREFIX + str(raytrace.scene_path(ref))
    if extra and not scenario.startswith(SCENE_PREFIX):
        name = {"isd_m": "isd"}.get(extra[0][0], extra[0][0])
        raise ConfigError(f"--{name} needs a bare scene: --source sionna --scene ...")
    if src == "model" and scenario.startswith(SCENE_PREFIX):
        raise ConfigError(f"--source model: {scenario} is a ray-traced scene; leave --source out")
    return scenario, extra


def _area(text: str) -> tuple[float, ...]:
    parts = str(text).split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise ConfigError("--area is x0,y0,x1,y1: four numbers in the scene's coordinates (m), "
                          "e.g. -400,-300,400,300")
    return vals
