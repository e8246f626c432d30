"""Beyond the paper, for a sweep of many missions: the distribution of each metric across missions,
and how often each algorithm beats the shortest path."""

from __future__ import annotations

import numpy as np

from ..config import Weights
from ..sweep import Sweep, reached_only, weights_label
from .common import (
    _figure,
    _groups,
    _legend_below,
    _mpl,
    _nonnegative_axis,
    _pick_threshold,
    _rc,
    series_colors,
)
from .comparison import COMPARISON_METRICS


def _per_mission(sweep: Sweep, rows: list[dict], metric: str) -> list[float]:
    """One value per mission: the mean over its seeds (runs that reached the drop-off only)."""
    mission_of = {r["run_id"]: tuple(r.get("spec", {}).get("mission") or ()) for r in
                  sweep.records}
    by: dict[tuple, list[float]] = {}
    for r in reached_only(rows):
        if r.get(metric) is not None:
            by.setdefault(mission_of.get(r["run_id"], ()), []).append(float(r[metric]))
    return [float(np.mean(v)) for v in by.values()]


def missions_figure(sweep: Sweep, threshold_dbm: float | None = None):
    """Box plots across missions (one value per mission, its mean over seeds) of handoffs,
    disconnectivity and battery use, per altitude and algorithm: the distributions behind the
    means of Fig. 3. Boxes: quartiles; whiskers: 1.5 IQR; the mean as a white dot."""
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    series = [s for s in g.series if any(g.rows.get((s, h)) for h in g.altitudes)]
    n = max(1, len(series))
    width = 0.8 / n
    with _rc():
        fig = _figure(height_in=4.6)
        axes = fig.subplots(len(COMPARISON_METRICS), 1, sharex=True, squeeze=False)[:, 0]
        for ax, (metric, ylabel) in zip(axes, COMPARISON_METRICS):
            for k, s in enumerate(series):
                for xi, h in enumerate(g.altitudes):
                    vals = _per_mission(sweep, g.rows.get((s, h), []), metric)
                    if not vals:
                        continue
                    pos = xi - 0.4 + width * (k + 0.5)
                    bp = ax.boxplot([vals], positions=[pos], widths=width * 0.85,
                                    patch_artist=True, showfliers=True, showmeans=True,
                                    meanprops={"marker": "o", "markersize": 2,
                                               "markerfacecolor": "white",
                                               "markeredgecolor": "black",
                                               "markeredgewidth": 0.3},
                                    flierprops={"markersize": 1.5, "markeredgewidth": 0.3},
                                    medianprops={"color": "black", "linewidth": 0.6},
                                    boxprops={"linewidth": 0.4}, whiskerprops={"linewidth": 0.4},
                                    capprops={"linewidth": 0.4})
                    for patch in bp["boxes"]:
                        patch.set_facecolor(colors[s])
                        patch.set_gid(f"box:{s}:{h:g}:{metric}")
                    if _dark(colors[s]):  # a black median line on a dark box is not seen
                        for line in bp["medians"]:
                            line.set_color("white")
                    if xi == 0:
                        bp["boxes"][0].set_label(s)
            _nonnegative_axis(ax, unit=1.0)
            ax.set_ylabel(ylabel)
            ax.tick_params(length=2)
            ax.grid(True, axis="y", linewidth=0.3, alpha=0.5)
        axes[-1].set_xticks(range(len(g.altitudes)), [f"{h:g}" for h in g.altitudes])
        axes[-1].set_xlabel("altitude h [m]")
        _legend_below(fig, axes)
    return fig


def beats_shortest(sweep: Sweep, threshold_dbm: float | None = None) -> dict:
    """{(series, altitude): share} of :func:`beats_shortest_counted`."""
    return {k: share for k, (share, _) in beats_shortest_counted(sweep, threshold_dbm).items()}


def beats_shortest_counted(sweep: Sweep, threshold_dbm: float | None = None) -> dict:
    """{(series, altitude): (share of missions on which its objective J (mean over seeds) is
    lower than Sh. Path's on the same mission and weights, the missions it is over)}; shares
    over the missions both reached. A series run with several weight sets (the baselines: their
    paths do not depend on the weights, their J does) is one entry per weight set,
    ``"RSRP · Prop. 1"``, so that every share is over the missions."""
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th, dedupe=False)
    mission_of = {r["run_id"]: tuple(r.get("spec", {}).get("mission") or ()) for r in
                  sweep.records}

    def per_mission(rows):
        by: dict[tuple, list[float]] = {}
        for r in reached_only(rows):
            key = (mission_of.get(r["run_id"], ()), float(r["w_en"]), float(r["w_sig"]),
                   float(r["w_ho"]))
            by.setdefault(key, []).append(float(r["objective"]))
        return {k: float(np.mean(v)) for k, v in by.items()}

    out = {}
    for h in g.altitudes:
        base = per_mission(g.rows.get(("Sh. Path", h), []))
        for s in g.series:
            if s == "Sh. Path":
                continue
            mine = per_mission(g.rows.get((s, h), []))
            both = [k for k in mine if k in base]
            sets = sorted({k[1:] for k in both})
            for w in sets:
                on = [k for k in both if k[1:] == w]
                name = s if len(sets) == 1 else f"{s} · {weights_label(Weights(*w))}"
                out[(name, h)] = (sum(mine[k] < base[k] for k in on) / len(on), len(on))
    return out


def _dark(color) -> bool:
    """A fill dark enough that black lines on it are lost (relative luminance below 0.3)."""
    matplotlib, _ = _mpl()
    r, g, b = matplotlib.colors.to_rgb(color)
    return 0.2126 * r + 0.7152 * g + 0.0722 * b < 0.3
