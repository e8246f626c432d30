"""The bounds and choices of every user setting, in one place.

The library (``AgentConfig``, ``SweepConfig``, the application layer) and the CLI's options take
their ranges and choices from here, so that a value is allowed or refused the same way everywhere.
Errors name the setting as the library calls it (``top_k``); the CLI shows its option instead
(``--top-k``). A leaf module: it imports only :mod:`uavho.errors`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from .errors import ConfigError
from .numbers import FLOAT_TEXT


def shown_value(value) -> str:
    """A value in a message: its repr, or the size of an integer too long to print."""
    if isinstance(value, numbers.Integral) and abs(int(value)) > 10**30:
        return f"an integer of {int(value).bit_length()} bits"
    return repr(value)


@dataclass(frozen=True)
class Range:
    """An allowed interval [lo, hi] (or (lo, hi] when ``lo_open``), of integers if ``integer``."""

    lo: float
    hi: float
    lo_open: bool = False
    integer: bool = False

    def text(self) -> str:
        fmt = (lambda v: f"{int(v)}") if self.integer else (lambda v: f"{v:g}")
        return f"{'(' if self.lo_open else '['}{fmt(self.lo)}, {fmt(self.hi)}]"

    def check(self, name: str, value) -> float | int:
        """``value`` as an int or float if it is allowed, else :class:`ConfigError`."""
        kind = "an integer" if self.integer else "a number"
        if isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r} is not allowed: it must be {kind}")
        if self.integer and isinstance(value, numbers.Integral):  # exact, never via a float
            n = int(value)
            if (n <= self.lo if self.lo_open else n < self.lo) or n > self.hi:
                raise ConfigError(f"{name} = {shown_value(value)} is out of range: allowed is "
                                  f"{self.text()}")
            return n
        try:
            v = float(value)
        except OverflowError:  # an integer beyond any float
            raise ConfigError(f"{name} = {shown_value(value)} is out of range: allowed is "
                              f"{self.text()}") from None
        except (TypeError, ValueError):
            raise ConfigError(f"{name} = {value!r} is not allowed: it must be {kind}") from None
        if self.integer and not (math.isfinite(v) and v.is_integer()):
            raise ConfigError(f"{name} = {value!r} is not allowed: it must be an integer")
        if not math.isfinite(v):
            raise ConfigError(f"{name} = {value!r} is not allowed: it must be finite")
        if (v <= self.lo if self.lo_open else v < self.lo) or v > self.hi:
            raise ConfigError(f"{name} = {value!r} is out of range: allowed is {self.text()}")
        return int(v) if self.integer else v

    def check_typed(self, name: str, value) -> float | int:
        """As :meth:`check`, for values from Python code rather than text: an integer setting must
        be given as an integer (3, not 3.0), a number as a number (not a string)."""
        number = isinstance(value, numbers.Real)  # numpy's scalars are registered too
        whole = isinstance(value, numbers.Integral)
        if isinstance(value, bool) or not (whole if self.integer else number):
            kind = "an integer" if self.integer else "a number"
            raise ConfigError(f"{name} = {value!r} is not allowed: it must be {kind}")
        return self.check(name, value)


#: UAV altitude (m): the range of the 3GPP aerial models, 1.5 m < h <= 300 m.
ALTITUDE_M = Range(1.5, 300.0, lo_open=True)
#: RSRP threshold T_th (dBm).
THRESHOLD_DBM = Range(-200.0, 50.0)
#: Candidate serving cells per point, K (= M').
TOP_K = Range(1, 64, integer=True)
#: Master seed of a run.
SEED = Range(0, 2**63 - 1, integer=True)
#: Number of seeds given as a count.
SEED_COUNT = Range(1, 10_000, integer=True)
#: Q-learning training episodes.
EPISODES = Range(1, 10**8, integer=True)
#: Step limit per episode.
MAX_STEPS = Range(1, 10**7, integer=True)
#: Episodes per jitted call (progress granularity only).
CHUNK_EPISODES = Range(1, 10**8, integer=True)
ALPHA = Range(0.0, 1.0, lo_open=True)
DISCOUNT = Range(0.0, 1.0)
EPSILON = Range(0.0, 1.0)
EPSILON_DECAY = Range(0.0, 1.0)
#: Local worker processes of a sweep.
JOBS = Range(1, 256, integer=True)
#: Seconds a sweep waits for a Dask scheduler to answer, or for a Dask worker (a day at most).
TIMEOUT_S = Range(0.0, 86_400.0, lo_open=True)
#: Grid points per side J of a map: the planners and the learner work on J²·K states, the map
#: holds J²·M values; 4096² is 16.8 M points (a 41 km square at 10 m).
GRID_SIZE = Range(2, 4096, integer=True)
#: Cells M of a map (each one a J × J slice of the tensor).
N_CELLS = Range(1, 4096, integer=True)
#: Cell sites of a scenario.
N_SITES = Range(1, 5000, integer=True)
#: the layers of a stack (altitude as a decision): each is one J x J x M map in memory
MAX_LAYERS = 16
#: Grid step of a map (m).
STEP_M = Range(0.0, 10_000.0, lo_open=True)

#: The planners of :mod:`uavho.planners`.
PLANNERS = ("shortest", "rsrp", "rsrp-distance", "optimal")
#: Every algorithm a sweep can compare (the planners and Q-learning), in table order.
ALGORITHMS = ("shortest", "rsrp", "rsrp-distance", "qlearning", "optimal")
#: The algorithms of the paper's comparison, a sweep's default.
PAPER_ALGORITHMS = ("shortest", "rsrp", "qlearning", "optimal")
#: The planners that ignore the weights (and the serving ranks): one run per map, whatever the
#: weight set.
WEIGHT_FREE = ("shortest", "rsrp", "rsrp-distance")
#: Q-learning hyperparameter presets.
PRESETS = ("default", "paper")
#: LoS/NLoS decision of a radio map.
LOS_MODES = ("geometric", "expected", "sampled")
#: Agent state: (i, j, serving rank) or the paper's (i, j).
STATES = ("position-cell", "position")
#: Initial Q-table.
Q_INITS = ("zero", "octile", "relaxed")
#: What the agent does after an episode: nothing (the paper), replay a reaching episode's
#: transitions backwards (episodic backward update), or sweep every transition tried so far
#: (Dyna-style planning over the learned deterministic model).
REPLAYS = ("none", "backward", "sweep")
#: When training stops: once the greedy rollout has settled (checked every 100 episodes, at most
#: ``episodes``), or after exactly ``episodes`` episodes.
STOPS = ("converged", "episodes")

#: Serving-cell association of the baselines along their trajectory (uavho.handover).
ASSOCIATIONS = ("strongest", "a3")
#: The A3 event's defaults: the entering margin Off + Hys = 3 dB and a 160 ms time-to-trigger,
#: within the handover parameter ranges of the 3GPP mobility studies (TR 36.839: A3 offsets of
#: −1 to 5 dB, TTT 40 to 480 ms); chosen, not one of its sets.
A3_OFFSET_DB = 3.0
A3_HYSTERESIS_DB = 0.0
A3_TTT_S = 0.16
#: Minimum time of stay in a cell below which a handoff back is a ping-pong (TR 36.839: 1 s).
MIN_STAY_S = 1.0

#: File formats of the report's figures.
FIGURE_FORMATS = ("png", "pdf", "svg")

#: Defaults shared by every command and the Python API.
DEFAULT_ALTITUDE_M = 40.0
DEFAULT_TOP_K = 3
DEFAULT_SCENARIO = "leuven"
DEFAULT_LOS_MODE = "geometric"


def check_choice(name: str, value, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else :class:`ConfigError` listing them."""
    if value not in choices:
        raise ConfigError(f"{name} = {value!r} is not allowed: choose one of {', '.join(choices)}")
    return value


def episodes_of(value) -> int | str | None:
    """An ``episodes`` setting as given by a user: ``None`` (the preset's), ``"auto"`` (until the
    greedy rollout settles, at most the preset's number per 67 500 states), ``"auto:N"`` (until it
    settles, at most N episodes on any problem) or a whole number of episodes."""
    if not isinstance(value, str):
        return None if value is None else EPISODES.check_typed("episodes", value)
    text = value.strip().lower()
    if text == "auto":
        return "auto"
    head, colon, cap = text.partition(":")
    capped = bool(colon) and head.strip() == "auto"
    count = cap if capped else text
    if not FLOAT_TEXT.fullmatch(count.strip()):
        raise ConfigError(f"episodes = {value!r} is not allowed: give a whole number of episodes "
                          f"in {EPISODES.text()}, auto, or auto:N (at most N)")
    try:
        n = EPISODES.check("episodes", count.strip())
    except ConfigError as exc:  # (its words name the number; the user typed auto:N)
        if not capped:
            raise
        raise ConfigError(f"episodes = {value!r} is not allowed: in auto:N, N must be a whole "
                          f"number of episodes in {EPISODES.text()}") from exc
    return f"auto:{n}" if capped else n


def episodes_changes(value) -> dict:
    """The agent settings an ``episodes`` setting (:func:`episodes_of`) stands for."""
    value = episodes_of(value)
    if value is None:
        return {}
    if value == "auto":
        return {"stop": "converged"}
    if isinstance(value, str):  # auto:N
        return {"episodes": int(value.partition(":")[2]), "stop": "converged", "scale_cap": False}
    return {"episodes": value, "stop": "episodes"}
