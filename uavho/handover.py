"""Serving-cell association along a given trajectory, and ping-pong handoffs (docs/metrics.md).

- ``strongest`` (the paper's baselines): the strongest cell of the map at every waypoint.
- ``a3``: the LTE event A3 (3GPP TS 36.331 §5.5.4.4). The UAV starts on the strongest cell; at
  each later waypoint a neighbour n *enters* the condition when
  ``RSRP_n + O_n − Hys > RSRP_s + O_s + Off`` (s the serving cell, the cell-specific offsets O
  are 0); once some neighbour has met it continuously for the time-to-trigger — flight time,
  from the step lengths and the UAV speed — the UAV hands over to the strongest neighbour that
  meets it. Every cell of the map is a candidate, not only the top K. Measurements are taken at
  the waypoints only, so a TTT shorter than one step triggers at the next waypoint.

A **ping-pong** is a handoff back to the previous serving cell less than the minimum time of stay
after the handoff before it (3GPP TR 36.839 uses 1 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .settings import A3_HYSTERESIS_DB, A3_OFFSET_DB, A3_TTT_S, ASSOCIATIONS, check_choice


@dataclass(frozen=True)
class A3:
    """The A3 event's settings: ``offset_db`` (Off), ``hysteresis_db`` (Hys), ``ttt_s``."""

    offset_db: float = A3_OFFSET_DB
    hysteresis_db: float = A3_HYSTERESIS_DB
    ttt_s: float = A3_TTT_S

    def __post_init__(self):
        for name in ("offset_db", "hysteresis_db", "ttt_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                raise ConfigError(f"{name} = {v!r} is not allowed: give a finite number")
        if self.ttt_s < 0 or self.hysteresis_db < 0:
            raise ConfigError("hysteresis_db and ttt_s must not be negative")


def check_association(name: str) -> str:
    return check_choice("association", name, ASSOCIATIONS)


def heard(rsrp: np.ndarray) -> np.ndarray:
    """``rsrp`` (its float type kept) with NaN — a cell not heard there, in imported and
    ray-traced maps — as −inf, so that comparisons and argmax never pick it over one heard."""
    x = np.asarray(rsrp)
    return np.where(np.isnan(x), x.dtype.type(-np.inf), x)


def strongest_cells(rsrp: np.ndarray, path: np.ndarray) -> np.ndarray:
    """ndarray(int64, (T,)): the strongest cell of ``rsrp`` (J, J, M) at every waypoint (the
    lowest id on ties; a cell not heard, NaN, is never the strongest of one that is)."""
    return np.argmax(heard(rsrp[path[:, 0], path[:, 1], :]), axis=1).astype(np.int64)


def a3_cells(rsrp: np.ndarray, path: np.ndarray, step_s: np.ndarray, a3: A3 = A3()) -> np.ndarray:
    """ndarray(int64, (T,)): the serving cell at every waypoint under the A3 event.

    Parameters
    ----------
    rsrp : ndarray((J, J, M)) every cell's RSRP in dBm.
    path : ndarray(int, (T, 2)) the waypoints.
    step_s : ndarray(float, (T - 1,)) the flight time of each step.
    a3 : the event's settings.
    """
    samples = heard(rsrp[path[:, 0], path[:, 1], :]).astype(np.float64)  # (T, M); unheard -inf
    cells = np.empty(len(path), dtype=np.int64)
    serving = int(np.argmax(samples[0]))
    cells[0] = serving
    held = -1.0  # how long the entering condition has held (< 0: it does not)
    for t in range(1, len(path)):
        row = samples[t]
        meets = row - a3.hysteresis_db > row[serving] + a3.offset_db
        meets[serving] = False
        if meets.any():
            held = 0.0 if held < 0 else held + float(step_s[t - 1])
            if held >= a3.ttt_s:
                serving = int(np.flatnonzero(meets)[np.argmax(row[meets])])
                held = -1.0
        else:
            held = -1.0
        cells[t] = serving
    return cells


def ping_pongs(cells: np.ndarray, times_s: np.ndarray, min_stay_s: float) -> int:
    """The handoffs back to the cell served before the previous handoff, less than
    ``min_stay_s`` after it; ``times_s`` (T,) is the flight time at each waypoint."""
    cells = np.asarray(cells)
    hand = np.flatnonzero(cells[1:] != cells[:-1]) + 1  # waypoints where a new cell serves
    count = 0
    for a, b in zip(hand[:-1], hand[1:]):
        if cells[b] == cells[a - 1] and times_s[b] - times_s[a] < min_stay_s:
            count += 1
    return count
