"""Beyond the paper: handoffs against disconnectivity, and the non-dominated points."""

from __future__ import annotations

from ..sweep import Sweep, mean_ci95, reached_only, samples
from .common import (
    _figure,
    _grid,
    _groups,
    _legend_below,
    _mpl,
    _nonnegative_axis,
    _pick_threshold,
    _rc,
    _x_labels,
    is_learned,
    series_colors,
)


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points not dominated in (x, y), both minimised, sorted by x."""
    idx = []
    for i, (x, y) in enumerate(points):
        if any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for x2, y2 in points):
            continue
        idx.append(i)
    return sorted(idx, key=lambda i: points[i])


def pareto_figure(sweep: Sweep, threshold_dbm: float | None = None):
    """Handoffs against disconnectivity % (mean over seeds) per altitude: one marker per series
    (filled: trajectories of an algorithm; open: the optimum of a weight set, drawn under the
    points and nested by size where several coincide), 95 % whiskers, and the non-dominated
    points joined by a grey staircase (gid "front"). Axes never show negative counts or
    percentages."""
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    nr, nc = _grid(len(g.altitudes))
    markers = {}
    for s in g.series:
        markers[s] = "D" if s.startswith("Optimal") else ("o" if is_learned(s) else "s")
    optima = [s for s in g.series if s.startswith("Optimal")]
    learned = [s for s in g.series if is_learned(s)]
    with _rc():
        fig = _figure(height_in=0.9 + 1.4 * nr if nc > 1 else 2.6)
        axes = fig.subplots(nr, nc, squeeze=False)
        for ax, h in zip(axes.flat, g.altitudes):
            pts, names = [], []
            for s in g.series:
                rows = reached_only(g.rows.get((s, h), []))  # only runs that delivered
                if not rows:
                    continue
                mx, cx = mean_ci95(samples(rows, "handoffs"))  # (as the summary's)
                my, cy = mean_ci95(samples(rows, "disconnectivity_pct"))
                pts.append((mx, my))
                names.append(s)
                opt = s.startswith("Optimal")
                # the optimum as an open marker *under* the points (a trajectory that is optimal
                # sits inside it), one size larger per weight set so that coinciding optima nest;
                # learned series one size smaller each (Prop. 1 and Prop. 2 often coincide)
                size = (5.2 + 1.6 * optima.index(s) if opt else
                        max(2.4, 4.4 - 1.0 * learned.index(s)) if s in learned else 3.6)
                # whiskers end at 0 (counts and shares), as Fig. 3's bars do
                ax.errorbar([mx], [my], xerr=[[min(cx, mx)], [cx]] if cx > 0 else None,
                            yerr=[[min(cy, my)], [cy]] if cy > 0 else None,
                            linestyle="none", marker=markers[s],
                            markersize=size, color=colors[s],
                            markerfacecolor="none" if opt else colors[s],
                            markeredgecolor=colors[s] if opt else "white",
                            markeredgewidth=0.9 if opt else 0.3, elinewidth=0.6, label=s,
                            zorder=2 if opt else 3, gid=f"point:{s}")
            front = pareto_front(pts)
            if len(front) >= 1:
                fx = [pts[i][0] for i in front]
                fy = [pts[i][1] for i in front]
                ax.step(fx, fy, where="post", color="0.6", linewidth=0.7, zorder=1, gid="front")
            ax.set_title(f"h = {h:g} m", pad=2)
            ax.tick_params(length=2)
            ax.grid(True, linewidth=0.3, alpha=0.5)
            ax.margins(0.12)
            _nonnegative_axis(ax, "x", unit=1.0)
            _nonnegative_axis(ax, "y", unit=1.0)
            # counts: whole ticks, at most 4 (narrow panels), one even when the points span
            # less than a handoff (its default of two fell back to fractions)
            ax.xaxis.set_major_locator(_mpl()[0].ticker.MaxNLocator(nbins=4, integer=True,
                                                                    min_n_ticks=1))
        _x_labels(axes, len(g.altitudes), "handoffs")
        for ax in axes[:, 0]:
            ax.set_ylabel("disconnectivity [%]")
        # a series none of whose runs reached has no point: named, not left out without a word
        # (and one with no run yet, in a partial sweep, as such)
        unreached = [(f"{s}: " + ("not run yet" if not any(g.rows.get((s, h))
                                                            for h in g.altitudes)
                                  else "n/r (no run reached)"),
                      {"color": colors[s], "marker": "x", "linestyle": "none", "markersize": 3})
                     for s in g.series if not any(reached_only(g.rows.get((s, h), []))
                                                  for h in g.altitudes)]
        _legend_below(fig, axes, extra=[("non-dominated", {"color": "0.6", "linewidth": 0.7}),
                                        *unreached])
    return fig
