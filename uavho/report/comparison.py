"""Grouped bars per altitude: Fig. 3 (handoffs, disconnectivity, battery) and the optimality gap."""

from __future__ import annotations

import math

import numpy as np

from ..config import Weights
from ..sweep import Sweep, mean_ci95, reached_only, samples, weights_label
from .common import (
    _figure,
    _Groups,
    _groups,
    _legend_below,
    _nonnegative_axis,
    _pick_threshold,
    _rc,
    _wkey,
    series_colors,
    series_name,
    series_order,
)

COMPARISON_METRICS = (("handoffs", "handoffs"), ("disconnectivity_pct", "disconnectivity [%]"),
                      ("battery_pct", "battery [%]"))


def _bars(ax, g: _Groups, series: list[str], metric: str, colors: dict, *,
          label_below: float | None = None):
    """Grouped bars: x groups = altitudes, one bar per series, 95 % interval whiskers; bars lower
    than ``label_below`` get their value written above them (they would be invisible)."""
    n = max(1, len(series))
    width = 0.8 / n
    x = np.arange(len(g.altitudes))
    for k, s in enumerate(series):
        means, cis, counts = [], [], []
        for h in g.altitudes:
            every = g.rows.get((s, h), [])
            rows = reached_only(every)  # a run that went nowhere has no bar
            m, ci = mean_ci95(samples(rows, metric))  # over missions, as the summary's
            means.append(m)
            cis.append(ci)  # (a run that reached over the budget has no gap: not counted)
            counts.append((sum(r.get(metric) is not None for r in rows), len(every)))
        pos = x - 0.4 + width * (k + 0.5)
        cont = ax.bar(pos, np.nan_to_num(means, nan=0.0), width, color=colors[s], label=s,
                      linewidth=0, gid=f"bars:{s}")
        cont.set_label(s)
        for rect, m, (got, runs) in zip(cont.patches, means, counts):
            rect.set_gid(f"bar:{s}")
            xc = rect.get_x() + rect.get_width() / 2
            # the labels stand 1.5 pt clear of the bar's top (or the axis, where there is none):
            # "not run" (a partial sweep), "n/r" (none reached), "k/n" (only k of n reached: the
            # bar is their mean), a low bar's value
            mark, kind = (("not run", "norun") if runs == 0 else ("n/r", "nr") if math.isnan(m)
                          else (f"{got}/{runs}", "part") if got < runs
                          else (f"{m if abs(m) >= 0.05 else 0.0:.1f}", "value")  # (no "-0.0")
                          if label_below is not None and abs(m) < label_below else (None, None))
            if mark is not None:  # (k/n at the bar's foot: clear of its whisker and the top)
                foot = math.isnan(m) or kind == "part"
                ax.annotate(mark, (xc, 0.0 if foot else max(m, 0.0)), xytext=(0, 1.5),
                            textcoords="offset points", rotation=90, ha="center",
                            va="bottom", fontsize=5, gid=f"{kind}:{s}", zorder=4,
                            bbox=dict(boxstyle="square,pad=0.15", facecolor="white",
                                      edgecolor="none") if kind == "part" else None)
        ci = np.nan_to_num(cis, nan=0.0)
        if np.any(ci > 0):
            ax.errorbar(pos, np.nan_to_num(means, nan=0.0), yerr=ci, fmt="none", ecolor="black",
                        elinewidth=0.6, capsize=1.2, capthick=0.6, gid=f"ci:{s}")
    ax.set_xticks(x, [f"{h:g}" for h in g.altitudes])
    ax.tick_params(length=2)
    ax.grid(True, axis="y", linewidth=0.3, alpha=0.5)
    ax.set_axisbelow(True)


def comparison_figure(sweep: Sweep, threshold_dbm: float | None = None):
    """Handoffs, disconnectivity % and battery % per altitude for every algorithm (the paper's
    Fig. 3): grouped bars, mean over seeds with 95 % Student-t intervals (uavho.sweep.mean_ci95;
    of many missions: over the missions, each its mean over the seeds, as the summary's).
    """
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    series = [s for s in g.series if any((s, h) in g.rows for h in g.altitudes)]
    colors = series_colors(g.series)
    with _rc():
        fig = _figure(height_in=4.6)
        axes = fig.subplots(len(COMPARISON_METRICS), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (metric, ylabel) in zip(axes, COMPARISON_METRICS):
            _bars(ax, g, series, metric, colors)
            _nonnegative_axis(ax, unit=1.0, bars=True)
            ax.set_ylabel(ylabel)
        axes[-1].set_xlabel("altitude h [m]")
        _legend_below(fig, axes[:1])
    return fig


# =========================================================================== optimality gap


def gap_figure(sweep: Sweep, threshold_dbm: float | None = None):
    """Optimality gap 100 (J − J_opt) / J_opt per altitude for every non-optimal algorithm, one
    panel per weight set (the baselines' objective depends on the weights too). Symmetric-log y
    (linear within ±1 %), so that gaps of a few per cent and of hundreds are both readable; runs
    that did not reach the drop-off have no gap and are marked "n/r"."""
    th = _pick_threshold(sweep, threshold_dbm)
    cfg = sweep.config
    nw = len(cfg.weights)
    allseries = series_order(sweep)
    colors = series_colors(allseries)
    with _rc():
        fig = _figure(height_in=0.8 + 1.35 * nw)
        axes = fig.subplots(nw, 1, sharex=True, squeeze=False)[:, 0]
        for ax, w in zip(axes, cfg.weights):
            w = tuple(float(x) for x in w)
            g = _Groups(series=allseries, altitudes=sorted(float(h) for h in cfg.altitudes_m))
            for r in sweep.rows:
                if (float(r["threshold_dbm"]) == th and _wkey(r) == w
                        and r["algorithm"] != "optimal"):
                    g.rows.setdefault((series_name(r, nw), float(r["altitude_m"])), []).append(r)
            series = [s for s in allseries if any((s, h) in g.rows for h in g.altitudes)]
            _bars(ax, g, series, "optimality_gap_pct", colors, label_below=1.0)
            ax.set_yscale("symlog", linthresh=1.0)
            gaps = [float(r["optimality_gap_pct"]) for rs in g.rows.values() for r in rs
                    if r["optimality_gap_pct"] is not None]
            # a negative gap (an A3 baseline may serve a cell outside the optimum's top K) is
            # drawn below 0, not cut off
            ax.set_ylim(min(gaps + [0.0]) * 2.5, max(gaps + [1.0]) * 2.5)
            # (a short label: the long one of each of several short panels overlapped)
            ax.set_ylabel("gap to optimum [%]" if nw == 1 else "gap [%]")
            name = weights_label(Weights(*w))
            ax.set_title(("" if name.startswith("w=") else f"{name}: ")
                         + f"w = ({w[0]:g}, {w[1]:g}, {w[2]:g})", pad=2)
        axes[-1].set_xlabel("altitude h [m]")
        _legend_below(fig, axes)
    return fig
