"""What a sweep runs: its configuration (:class:`SweepConfig`) expanded into runs
(:class:`RunSpec`), and the columns of the records and tables those runs fill."""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from .. import settings as S
from ..config import (
    DEFAULT_THRESHOLD_DBM,
    PAPER_ALTITUDES_M,
    PAPER_WEIGHTS,
    RT_OPTIONS,
    SCENE_OPTIONS,
    SCENE_PREFIX,
    Weights,
    check_altitude,
    check_layers,
    check_raytracing,
    check_threshold,
    load_scenario,
    with_raytracing,
)
from ..errors import ConfigError
from ..rl.train import check_learnable
from ..rl.train import preset as agent_preset
from ..settings import ALGORITHMS, ASSOCIATIONS, PAPER_ALGORITHMS, WEIGHT_FREE, check_choice

BASELINE_LABELS = {"shortest": "Sh. Path", "rsrp": "RSRP", "rsrp-distance": "RSRP (D)",
                   "optimal": "Optimal"}

#: Every column of a run's row — its record, runs.csv, runs.h5's run table — in table order:
#: (name, group, type, check, unit), the one place a column is declared.
#:
#: - group: "config" (the run's settings), "layers", "mission", "metric" (every record has them)
#:   or "tail" (a record of an older uavho may lack some).
#: - type, how the tables store it: "str"; "float" (None = NaN); "int" (never None); "int?" (None
#:   = -1 in runs.h5, empty in runs.csv; seed: "none"); "bool" (1/0 in runs.h5); "bool?" (None =
#:   -1).
#: - check, what a record's value must be when a sweep reads it back (``folder._KINDS``: "bool",
#:   "count" an integer >= 0, "pct" in [0, 100], "nonneg", "finite", "text", "key"; a trailing "?"
#:   also allows null), or "=": the run's own setting.
#: - unit: "1" for counts and text.
COLUMNS = (
    ("algorithm", "config", "str", "=", "1"),
    ("label", "config", "str", "=", "1"),
    ("altitude_m", "config", "float", "=", "m"),
    ("threshold_dbm", "config", "float", "=", "dBm"),
    ("w_en", "config", "float", "=", "1"),
    ("w_sig", "config", "float", "=", "1"),
    ("w_ho", "config", "float", "=", "1"),
    ("top_k", "config", "int", "=", "1"),
    ("seed", "config", "int?", "=", "1"),
    # the layer altitudes of a 3-D run ('20,40,80,120'; '' for one altitude; absent from the
    # records of sweeps made before it, read as '')
    ("layers", "layers", "str", "=", "1"),
    # the centres of the run's warehouse and drop-off grid points
    ("start_x", "mission", "float", "finite", "m"),
    ("start_y", "mission", "float", "finite", "m"),
    ("goal_x", "mission", "float", "finite", "m"),
    ("goal_y", "mission", "float", "finite", "m"),
    ("reached", "metric", "bool", "bool", "1"),
    ("feasible", "metric", "bool", "bool", "1"),
    ("waypoints", "metric", "int", "count", "1"),
    ("handoffs", "metric", "int", "count", "1"),
    ("ping_pongs", "metric", "int", "count", "1"),
    ("disconnectivity_pct", "metric", "float", "pct", "%"),
    ("outage_waypoints_pct", "metric", "float", "pct", "%"),
    ("path_length_m", "metric", "float", "nonneg", "m"),
    ("flight_time_s", "metric", "float", "nonneg", "s"),
    ("energy_kj", "metric", "float", "nonneg", "kJ"),
    ("battery_pct", "metric", "float", "nonneg", "%"),
    ("objective", "metric", "float", "finite", "1"),
    ("optimality_gap_pct", "metric", "float", "finite?", "%"),
    ("status", "tail", "str", "text", "1"),
    ("episodes", "tail", "int", "count", "1"),
    ("total_steps", "tail", "int", "count", "1"),
    ("settled", "tail", "bool?", "bool?", "1"),
    ("first_final_episode", "tail", "int?", "count?", "1"),
    ("steps_to_first_final", "tail", "int?", "count?", "1"),
    ("stable_episode", "tail", "int?", "count?", "1"),
    ("best_episode", "tail", "int?", "count?", "1"),
    ("best_objective", "tail", "float", "finite?", "1"),
    ("best_handoffs", "tail", "int?", "count?", "1"),
    ("best_disconnectivity_pct", "tail", "float", "pct?", "%"),
    ("best_battery_pct", "tail", "float", "nonneg?", "%"),
    ("train_seconds", "tail", "float", "nonneg", "s"),
    ("heatmap_key", "tail", "str", "key", "1"),
    ("uavho_version", "tail", "str", "text", "1"),
    ("preset", "tail", "str", "=", "1"),
    ("run_id", "tail", "str", "=", "1"),
)


def _group(name: str) -> list[str]:
    return [c[0] for c in COLUMNS if c[1] == name]


CONFIG_COLUMNS = _group("config")
LAYERS_COLUMN = "layers"
MISSION_COLUMNS = _group("mission")
METRIC_COLUMNS = _group("metric")
TAIL_COLUMNS = _group("tail")
RUN_COLUMNS = [c[0] for c in COLUMNS]
COLUMN_TYPES = {c[0]: c[2] for c in COLUMNS}
#: what a record's value of each column that is not a setting of the run must be
COLUMN_CHECKS = {c[0]: c[3] for c in COLUMNS if c[3] != "="}
#: units of the run table's columns ("1": counts or text)
COLUMN_UNITS = {c[0]: c[4] for c in COLUMNS}
#: the Q-learning columns of runs.csv that planners leave empty
LEARNING_COLUMNS = ("settled", "first_final_episode", "steps_to_first_final", "stable_episode",
                    "best_episode", "best_objective", "best_handoffs",
                    "best_disconnectivity_pct", "best_battery_pct")
#: the label suffix of a run over the layer stack (its altitude_m is its take-off and landing)
STACK_TAG = "3-D"
#: columns that hold wall-clock measurements (the only ones allowed to differ between executors)
TIMING_COLUMNS = ("train_seconds",)


def weights_label(w: Weights) -> str:
    """'Prop. 1' / 'Prop. 2' for the paper's weight sets, else 'w=(w_en,w_sig,w_ho)'."""
    for name, pw in PAPER_WEIGHTS.items():
        if pw.as_tuple() == w.as_tuple():
            return name
    return f"w=({w.text})"


def display_label(algorithm: str, label: str) -> str:
    """The name a run is shown under in tables and figures: its label, with the algorithm in front
    when the label alone would not say it (a custom weight set's Q-learning run is labelled
    'w=(…)'; shown as 'Q-learning w=(…)'). Run ids keep the label itself."""
    if algorithm == "qlearning" and label.startswith("w="):
        return f"Q-learning {label}"
    return label


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything that determines its result."""

    algorithm: str
    label: str
    altitude_m: float
    threshold_dbm: float
    w_en: float
    w_sig: float
    w_ho: float
    top_k: int
    seed: int | None = None
    preset: str | None = None
    episodes: int | str | None = None  # a number, "auto", "auto:N" or None (the preset's)
    #: Q-learning settings changed on top of the preset, ((name, value), ...) sorted by name
    agent: tuple[tuple[str, object], ...] = ()
    #: a baseline's serving-cell policy when not the paper's strongest cell (uavho.handover)
    association: str | None = None
    #: (start_x, start_y, goal_x, goal_y) in m when the sweep runs many missions
    mission: tuple[float, float, float, float] | None = None
    #: the layer altitudes (m) of a run over the layer stack, taking off and landing at
    #: ``altitude_m`` (docs/planners.md#stack); None for a run at the one altitude
    layers: tuple[float, ...] | None = None

    @property
    def weights(self) -> Weights:
        return Weights(self.w_en, self.w_sig, self.w_ho)

    @functools.cached_property  # (a sweep of a million runs asked for each id several times)
    def run_id(self) -> str:
        d = asdict(self)
        for key, unset in (("agent", ()), ("association", None), ("mission", None),
                           ("layers", None)):
            if d[key] == unset:  # runs without them keep the ids they had before the fields
                del d[key]
        text = json.dumps(d, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def problem(self) -> tuple:
        """The planning problem (altitude, threshold, weights, mission): its optimum is computed
        once."""
        return (self.altitude_m, self.threshold_dbm, self.w_en, self.w_sig, self.w_ho,
                self.mission, self.layers)

    @property
    def layers_text(self) -> str:
        """The ``layers`` column of runs.csv: '20,40,80,120' for a 3-D run, '' otherwise."""
        return "" if self.layers is None else ",".join(f"{h:g}" for h in self.layers)


def _tagged(label: str, layers) -> str:
    """A run's label, with " (3-D)" for a run over the layer stack."""
    return label if layers is None else f"{label} ({STACK_TAG})"


def _point(values, n: int, what: str) -> tuple[float, ...]:
    """``values`` as a tuple of ``n`` floats within ±1e12 m, else ConfigError saying ``what``."""
    if not (isinstance(values, (tuple, list)) and len(values) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and -1e12 <= v <= 1e12
            for v in values)):
        raise ConfigError(f"{what}: {n} numbers within ±1e12 m")
    return tuple(float(v) for v in values)


def _episodes_agent(preset: str, episodes):
    """The learner a preset is with an ``episodes`` setting (None: when the setting is not one)."""
    try:
        return agent_preset(preset).replace(**S.episodes_changes(episodes))
    except (ConfigError, ValueError, TypeError):
        return None


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: the cross product altitudes × thresholds × weight sets × algorithms (× seeds and
    presets for Q-learning; the deterministic algorithms run once per configuration)."""

    scenario: str = "leuven"
    los_mode: str = "geometric"
    altitudes_m: tuple[float, ...] = PAPER_ALTITUDES_M
    thresholds_dbm: tuple[float, ...] = (DEFAULT_THRESHOLD_DBM,)
    weights: tuple[tuple[float, float, float], ...] = tuple(
        w.as_tuple() for w in PAPER_WEIGHTS.values())
    algorithms: tuple[str, ...] = PAPER_ALGORITHMS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    presets: tuple[str, ...] = ("default",)
    top_k: int = 3
    episodes: int | str | None = None  # a number, "auto", "auto:N" or None (the preset's)
    #: Q-learning settings changed on top of every preset (as ``uavho train`` takes them), e.g.
    #: (("replay", "backward"), ("state", "position")); the runs are labelled with them
    agent: tuple[tuple[str, object], ...] = ()
    #: the serving-cell policies of the baselines (shortest, rsrp, rsrp-distance): strongest (the
    #: paper's) and/or a3; each one other than strongest is a labelled variant, e.g. "RSRP (A3)"
    associations: tuple[str, ...] = ("strongest",)
    #: many missions: (start_x, start_y, goal_x, goal_y) in m each (uavho.sweep.missions); empty
    #: for the one mission of start_m / goal_m (or the scenario's)
    missions: tuple[tuple[float, float, float, float], ...] = ()
    start_m: tuple[float, float] | None = None
    goal_m: tuple[float, float] | None = None
    #: a heatmap file (built or imported) used instead of building the scenario's maps; its key is
    #: what a resumed sweep compares (the file may move), its altitude the only one of the sweep.
    heatmap_file: str | None = None
    heatmap_key: str | None = None
    #: altitude as a decision: with two or more layer altitudes (m), the optimum and Q-learning
    #: also run over the stack of these layers, taking off and landing at each of altitudes_m
    #: (which must be layers); labelled "… (3-D)"
    layers_m: tuple[float, ...] = ()
    #: with a bare ray-traced scene (scenario "sionna:<scene>"): its settings as (name, value)
    #: pairs, sorted — the sites file, the layout, the area (uavho.config.SCENE_OPTIONS)
    scene: tuple[tuple[str, object], ...] = ()
    #: with a ray-traced city (a bare scene, or a scenario whose city.source is "sionna"): the
    #: Sionna RT settings changed on top of the scenario's [city.raytracing], as (name, value)
    #: pairs, sorted (uavho.config.RT_OPTIONS: samples_per_tx, max_depth, reflection, ...)
    raytracing: tuple[tuple[str, object], ...] = ()

    def __post_init__(self):
        def distinct(name, values):
            if len(values) == 0:
                raise ConfigError(f"{name} is empty: give at least one value")
            floats = sorted(v for v in values if isinstance(v, float) and math.isfinite(v))
            if len(set(values)) != len(values) or any(  # close values are neighbours sorted
                    math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
                    for a, b in zip(floats, floats[1:])):
                numbers = all(isinstance(v, (int, float)) for v in values)
                why = " (values within 1e-9 of each other are one)" if numbers else ""
                shown = ", ".join(map(str, values[:8])) + (", …" if len(values) > 8 else "")
                raise ConfigError(f"{name} lists a value twice{why}: {shown}; give each value "
                                  "once")

        distinct("altitudes_m", self.altitudes_m)
        if (self.heatmap_file is None) != (self.heatmap_key is None):
            raise ConfigError("heatmap_file and heatmap_key go together: give both or neither")
        if self.heatmap_file is not None and len(self.altitudes_m) != 1:
            raise ConfigError("a sweep over a heatmap_file has one altitude, the file's; leave "
                              "altitudes_m out")
        for h in self.altitudes_m:
            check_altitude(h, "altitudes_m")
        distinct("thresholds_dbm", self.thresholds_dbm)
        shown_as: dict[str, float] = {}
        for t in self.thresholds_dbm:
            check_threshold(t, "thresholds_dbm")
            text = f"{float(t):g}"  # as tables, figures and report file names show it
            if shown_as.setdefault(text, t) != t:
                raise ConfigError(f"thresholds_dbm {shown_as[text]!r} and {t!r} would both show "
                                  f"as {text} dBm (6 significant digits) in the tables, figures "
                                  "and report names: give thresholds that differ within 6 digits")
        distinct("weights", self.weights)
        labels = {}
        for w in self.weights:
            label = f"w=({Weights(*w).text})"  # a paper set's too: near it, one would pass for it
            if label in labels:  # a series per label: two sets shown alike would pool their runs
                raise ConfigError(
                    f"weights {','.join(map(repr, labels[label]))} and "
                    f"{','.join(map(repr, w))} are two "
                    f"sets that read alike to 6 significant digits ({label[3:-1]}): tables and "
                    "figures would not tell them apart; give weight sets that differ within 6 "
                    "digits")
            labels[label] = w
        distinct("algorithms", self.algorithms)
        for a in self.algorithms:
            check_choice("algorithms", a, ALGORITHMS)
        if "qlearning" in self.algorithms:
            for w in self.weights:
                check_learnable(Weights(*w))
        if len(self.seeds) > S.SEED_COUNT.hi:  # (before the check of each, which is per seed)
            raise ConfigError(f"seeds lists {len(self.seeds)} seeds; at most "
                              f"{int(S.SEED_COUNT.hi)} are allowed")
        distinct("seeds", self.seeds)
        for seed in self.seeds:
            S.SEED.check_typed("seeds", seed)
        distinct("presets", self.presets)
        for p in self.presets:
            check_choice("presets", p, S.PRESETS)
        S.TOP_K.check_typed("top_k", self.top_k)
        if self.episodes is not None:  # one spelling of each: "auto:N", not " AUTO: N"
            object.__setattr__(self, "episodes", S.episodes_of(self.episodes))
        distinct("associations", self.associations)
        for name in ("scenario", "los_mode", "heatmap_file", "heatmap_key"):
            v = getattr(self, name)
            if not (isinstance(v, str) or (v is None and name.startswith("heatmap"))):
                raise ConfigError(f"{name} must be a text, not {type(v).__name__}")
        if self.missions and (self.start_m is not None or self.goal_m is not None):
            raise ConfigError("missions and start_m / goal_m both choose the missions; give one")
        object.__setattr__(self, "missions", tuple(
            _point(m, 4, "each of missions is (start_x, start_y, goal_x, goal_y) in m")
            for m in self.missions))
        for name in ("start_m", "goal_m"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _point(getattr(self, name), 2,
                                                      f"{name} is (x, y) in m"))
        for a in self.associations:
            check_choice("associations", a, ASSOCIATIONS)
        if set(self.associations) != {"strongest"} and not set(self.algorithms) & set(WEIGHT_FREE):
            raise ConfigError(f"associations = {','.join(self.associations)} apply to the "
                              "baselines (shortest, rsrp, rsrp-distance), and algorithms has "
                              "none: add one, or leave associations out")
        if self.layers_m:
            distinct("layers_m", self.layers_m)
            object.__setattr__(self, "layers_m", check_layers(self.layers_m))
            if len(self.layers_m) < 2:
                raise ConfigError("layers_m needs two or more altitudes (a stack of one layer is "
                                  "the fixed altitude)")
            if self.heatmap_file is not None:
                raise ConfigError("layers_m stacks the scenario's maps; it does not go with a "
                                  "heatmap_file")
            off = [h for h in self.altitudes_m
                   if not any(math.isclose(h, x, abs_tol=1e-9) for x in self.layers_m)]
            if off:
                shown = ", ".join(f"{h:g}" for h in self.layers_m)
                raise ConfigError(f"altitudes_m {', '.join(f'{h:g}' for h in off)} m is not one "
                                  "of layers_m: the 3-D runs take off and land at each sweep "
                                  f"altitude; give altitudes among {shown}")
            if not {"optimal", "qlearning"} & set(self.algorithms):
                raise ConfigError("layers_m adds 3-D runs of optimal and qlearning; the sweep's "
                                  "algorithms have neither")
        if self.scene:
            if not self.scenario.startswith(SCENE_PREFIX):
                raise ConfigError("scene settings go with a bare scene (scenario "
                                  f"'{SCENE_PREFIX}<scene>'), not with {self.scenario!r}")
            if not all(isinstance(e, tuple) and len(e) == 2 and e[0] in SCENE_OPTIONS
                       for e in self.scene):
                raise ConfigError("scene is a list of (setting, value) pairs, settings among "
                                  f"{', '.join(SCENE_OPTIONS)}")
            distinct("scene", [k for k, _ in self.scene])
            object.__setattr__(self, "scene", tuple(sorted(self.scene)))
        if self.raytracing:
            if not all(isinstance(e, tuple) and len(e) == 2 and e[0] in RT_OPTIONS
                       for e in self.raytracing):
                raise ConfigError("raytracing is a list of (setting, value) pairs, settings "
                                  f"among {', '.join(RT_OPTIONS)}")
            distinct("raytracing", [k for k, _ in self.raytracing])
            check_raytracing(dict(self.raytracing))
            if self.heatmap_file is not None:
                raise ConfigError("raytracing settings trace the scenario's maps; they do not go "
                                  "with a heatmap_file")
            object.__setattr__(self, "raytracing", tuple(sorted(self.raytracing)))
        if self.agent:
            if not all(isinstance(e, tuple) and len(e) == 2 and isinstance(e[0], str)
                       for e in self.agent):
                raise ConfigError("agent is a list of (setting name, value) pairs")
            names = [k for k, _ in self.agent]
            distinct("agent", names)
            if {"top_k", "episodes", "stop", "scale_cap"} & set(names):
                raise ConfigError("agent sets the Q-learning hyperparameters; give top_k and "
                                  "episodes as the sweep's own settings")
            for p in self.presets:  # every variant must be a valid agent
                agent_preset(p).replace(top_k=self.top_k, **S.episodes_changes(self.episodes),
                                        **dict(self.agent))

    def expand(self) -> list[RunSpec]:
        """Every run of the sweep, in a stable order (missions innermost)."""
        runs = [replace(r, mission=m) for r in self._expand_one()
                for m in (self.missions or (None,))]
        return runs

    def _expand_one(self) -> list[RunSpec]:
        runs = []
        for h in self.altitudes_m:
            for t in self.thresholds_dbm:
                for w in self.weights:
                    wl = weights_label(Weights(*w))
                    for algo in self.algorithms:
                        base = {"algorithm": algo, "altitude_m": float(h),
                                "threshold_dbm": float(t), "w_en": w[0], "w_sig": w[1],
                                "w_ho": w[2], "top_k": self.top_k}
                        if algo in WEIGHT_FREE:
                            for assoc in self.associations:
                                plain = assoc == "strongest"
                                label = BASELINE_LABELS[algo] + ("" if plain
                                                                 else f" ({assoc.upper()})")
                                runs.append(RunSpec(label=label, association=None if plain
                                                    else assoc, **{**base, "top_k": 1}))
                            continue
                        stacks = [None] + ([self.layers_m] if self.layers_m else [])
                        if algo == "optimal":
                            for lay in stacks:
                                runs.append(RunSpec(label=_tagged(BASELINE_LABELS[algo], lay),
                                                    layers=lay, **base))
                            continue
                        for preset in self.presets:
                            tags = [] if len(self.presets) == 1 or preset == "default" \
                                else ["paper"]
                            tags += [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                     for k, v in self.agent]
                            label = f"{wl} ({', '.join(tags)})" if tags else wl
                            for lay in stacks:
                                for seed in self.seeds:
                                    runs.append(RunSpec(label=_tagged(label, lay), seed=seed,
                                                        preset=preset, episodes=self.episodes,
                                                        agent=self.agent, layers=lay, **base))
        return runs

    def load_scenario(self):
        """The sweep's :class:`~uavho.config.Scenario` (its scene and ray-tracing settings
        applied; ray-tracing settings on a model city are a ConfigError)."""
        return with_raytracing(load_scenario(self.scenario, self.scene), **dict(self.raytracing))

    def to_dict(self) -> dict:
        d = asdict(self)
        return json.loads(json.dumps(d))  # tuples -> lists, canonical JSON types

    @classmethod
    def from_dict(cls, d: dict) -> SweepConfig:
        def tup(v):
            return tuple(tuple(x) if isinstance(x, list) else x for x in v)
        kw = dict(d)
        for key in ("altitudes_m", "thresholds_dbm", "weights", "algorithms", "seeds", "presets"):
            kw[key] = tup(kw[key])
        kw["agent"] = tup(kw.get("agent", ()))
        kw["associations"] = tup(kw.get("associations", ("strongest",)))
        kw["missions"] = tup(kw.get("missions", ()))
        kw["layers_m"] = tup(kw.get("layers_m", ()))
        kw["scene"] = tuple((k, tuple(v) if isinstance(v, list) else v)
                            for k, v in kw.get("scene", ()))
        kw["raytracing"] = tup(kw.get("raytracing", ()))
        for key in ("start_m", "goal_m"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    #: fields that do not change a result (where the heatmap file is does not; its key does)
    _NOT_COMPARED = ("heatmap_file",)
    #: fields whose order changes no run (a folder resumed keeps its recorded order); missions
    #: are ordered (the first is the figures' mission)
    _UNORDERED = ("altitudes_m", "thresholds_dbm", "weights", "algorithms", "seeds", "presets",
                  "associations")

    def differences(self, other: SweepConfig, fields=None) -> list[str]:
        """What differs from ``other``, one 'field: this vs other' each (where a heatmap file lies
        never counts; its key does). With ``fields``, only those fields are compared, and of
        ``agent`` and ``raytracing`` only the settings that ``other`` sets: what a resume given
        some options checks.
        """
        a, b = self.to_dict(), other.to_dict()
        for d in (a, b):  # a sweep made before the fields existed had the defaults
            d.setdefault("agent", [])
            d.setdefault("associations", ["strongest"])
            d.setdefault("missions", [])
            d.setdefault("layers_m", [])
            d.setdefault("scene", [])
            d.setdefault("raytracing", [])
        for d in (a, b):  # a scenario file recorded as typed (before uavho made it absolute)
            if str(d.get("scenario", "")).endswith(".toml"):
                d["scenario"] = str(Path(d["scenario"]).resolve())
        if fields is not None:
            for name in ("agent", "raytracing"):  # only the settings given
                given = {k for k, _ in b[name]}
                a[name] = [entry for entry in a[name] if entry[0] in given]
        if a.get("episodes") != b.get("episodes"):  # 'auto' is the default preset's own
            agents = [(_episodes_agent(p, a.get("episodes")), _episodes_agent(p, b.get("episodes")))
                      for p in a.get("presets") or ("default",)]
            if all(x is not None and x == y for x, y in agents):
                b["episodes"] = a["episodes"]
        for d in (a, b):  # the same values in another order are the same runs
            for k in self._UNORDERED:
                if isinstance(d.get(k), list):
                    d[k] = sorted(d[k])
        return [f"{k}: {a.get(k)} vs {b.get(k)}" for k in a
                if k not in self._NOT_COMPARED and (fields is None or k in fields)
                and a.get(k) != b.get(k)]
