"""Fig. 5: the CDF of the serving RSRP along each trajectory."""

from __future__ import annotations

import numpy as np

from ..sweep import Sweep
from .common import (
    FIGURE_ALTITUDE_M,
    _figure,
    _groups,
    _legend_below,
    _pick_altitude,
    _pick_threshold,
    _rc,
    _style,
    series_colors,
)


def ecdf(samples) -> tuple[np.ndarray, np.ndarray]:
    """Sorted samples and their empirical CDF values (k / n, k = 1..n)."""
    v = np.sort(np.asarray(samples, dtype=np.float64))
    return v, np.arange(1, v.size + 1) / max(1, v.size)


def cdf_figure(sweep: Sweep, altitude_m: float = FIGURE_ALTITUDE_M,
               threshold_dbm: float | None = None):
    """CDF of the serving RSRP along each trajectory (the paper's Fig. 5), one line per series
    (Q-learning: samples of all seeds pooled), with T_th as a vertical line (gid "threshold")."""
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, altitude_m)
    g = _groups(sweep, th, one_mission=True)
    colors = series_colors(g.series)
    recs = {r["run_id"]: r for r in sweep.records}
    with _rc():
        fig = _figure(height_in=2.7)
        ax = fig.subplots()
        for s in g.series:
            rows = g.rows.get((s, h), [])
            samples = [-np.inf if v is None else v  # null: no signal from the serving cell
                       for r in rows for v in recs[r["run_id"]]["rsrp_dbm"]]
            if not samples:
                continue
            x, y = ecdf(samples)
            x = np.concatenate([[x[0]], x])
            y = np.concatenate([[0.0], y])
            st = _style(s)
            ax.step(x, y, where="post", color=colors[s], label=s, gid=f"cdf:{s}", **st)
        ax.axvline(th, color="0.35", linewidth=0.8, linestyle=":", gid="threshold", zorder=1)
        ax.annotate(f"$T_\\mathrm{{th}}$ = {th:g} dBm", (th, 0.98), xytext=(3, 0),
                    textcoords="offset points", va="top", fontsize=6.5, zorder=5,
                    bbox={"boxstyle": "square,pad=0.1", "facecolor": "white", "edgecolor": "none",
                          "alpha": 0.85})  # readable over the curves it crosses
        ax.set_xlabel(f"serving RSRP [dBm] (h = {h:g} m)")
        ax.set_ylabel("CDF")
        ax.set_ylim(0, 1.0)
        ax.tick_params(length=2)
        ax.grid(True, linewidth=0.3, alpha=0.5)
        _legend_below(fig, [ax])
    return fig
