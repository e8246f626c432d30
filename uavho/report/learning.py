"""Fig. 2: the learning curves of Q-learning."""

from __future__ import annotations

import numpy as np

from ..rl.train import LearningCurve, moving_mean, smoothing_window
from ..sweep import Sweep
from .common import (
    _figure,
    _grid,
    _groups,
    _legend_below,
    _optimum,
    _pick_threshold,
    _rc,
    _wkey,
    _x_labels,
    series_colors,
)


def stable_episode(curve: np.ndarray) -> int:
    """:meth:`uavho.rl.train.LearningCurve.stable_episode` of a return curve."""
    n = curve.size
    return LearningCurve(curve, np.zeros(n, np.int64), np.ones(n, np.bool_)).stable_episode()


def learning_figure(sweep: Sweep, threshold_dbm: float | None = None, max_points: int = 400):
    """Episode return against episode (the paper's Fig. 2): one panel per altitude, one line per
    Q-learning label (the mean over seeds of the moving mean), the band from the lowest to the
    highest seed, and the optimum's return −J_opt as a dashed line in the same colour; a triangle
    on the top edge marks the median episode from which the moving mean stays within 1 % of its
    final value.

    A sweep of many missions draws each run's return plus its own mission's J_opt instead
    (0: the optimum, one dashed line), so that missions of different optima average into one
    curve; a run without an optimum (no path within the energy budget) is left out.

    The y axis is symmetric-log (linear within ±10) so that both the early random walks (returns
    of −10³) and the approach to −J_opt (a few units) are visible.
    """
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    q_series = _q_series(g)
    relative = len(sweep.config.missions) > 1
    curves_of = _curves(sweep, g)
    nr, nc = _grid(len(g.altitudes))
    with _rc():
        fig = _figure(height_in=0.9 + 1.35 * nr if nc > 1 else 2.4)
        axes = fig.subplots(nr, nc, squeeze=False, sharex=True, sharey=True)
        ymin, ymax = -10.0, 2.0
        for ax, h in zip(axes.flat, g.altitudes):
            drawn = set()  # one optimum per weight set, in the colour of its first series
            for s in q_series:
                rows, runs = curves_of(s, h)
                curves = [c for c, _ in runs]
                if not curves:
                    continue
                # runs that stop when settled end at different episodes: each episode is
                # averaged over the runs still training then, up to the longest run
                n = max(c.size for c in curves)
                w = smoothing_window(n)
                sm = np.full((len(curves), n), np.nan)
                for i, (c, off) in enumerate(runs):
                    sm[i, :c.size] = moving_mean(c, w) + off
                idx = np.unique(np.linspace(0, n - 1, min(n, max_points)).round().astype(int))
                ep = idx + 1
                mean = np.nanmean(sm, axis=0)[idx]
                ax.fill_between(ep, np.nanmin(sm, axis=0)[idx], np.nanmax(sm, axis=0)[idx],
                                color=colors[s], alpha=0.25, linewidth=0, gid=f"band:{s}")
                ax.plot(ep, mean, color=colors[s], linewidth=1.1, label=s, gid=f"return:{s}")
                # convergence: the median over seeds of the episode from which the moving mean
                # stays within 1 % of its final value (the paper: "from episode 3 500")
                stable = [stable_episode(c) for c in curves]
                ax.plot([float(np.median(stable)) + 1], [1.0], marker="v", markersize=3.5,
                        color=colors[s], linestyle="none", transform=ax.get_xaxis_transform(),
                        clip_on=False, gid=f"stable:{s}")
                ymin = min(ymin, float(np.nanmin(sm)))
                ymax = max(ymax, 1.3 * float(np.nanmax(sm)))  # relative: a loop cut short
                layers = rows[0].get("layers") or ""  # a 3-D series: the 3-D optimum
                opt = 0.0 if relative else _optimum(sweep, h, th, _wkey(rows[0]), layers)
                if relative and drawn:
                    continue  # one line at 0 for every series
                if opt is not None and (_wkey(rows[0]), layers) not in drawn:
                    drawn.add((_wkey(rows[0]), layers))
                    ax.axhline(-opt, color="0.3" if relative else colors[s],
                               linestyle=(0, (3, 1.5)), linewidth=0.8, gid=f"optimum:{s}")
            ax.set_yscale("symlog", linthresh=10)
            ax.set_title(f"h = {h:g} m", pad=5)  # above the convergence marks on the edge
            ax.tick_params(length=2)
            ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
        _x_labels(axes, len(g.altitudes), "episode")
        axes.flat[0].set_ylim(ymin * 1.3, ymax)
        for ax in axes[:, 0]:
            ax.set_ylabel("return + $J_\\mathrm{opt}$" if relative else "episode return")
        key = ("each mission's optimum (0)" if relative else "optimum $-J_\\mathrm{opt}$")
        optimum = [(key, {"color": "0.3", "linestyle": (0, (3, 1.5)), "linewidth": 0.8})]
        drew = any((ln.get_gid() or "").startswith("optimum:") for ax in axes.flat
                   for ln in ax.lines)
        _legend_below(fig, axes, extra=optimum if drew else [])
    return fig


def _q_series(g) -> list[str]:
    """The Q-learning series of the groups ``g``, in their order."""
    return [s for s in g.series if any(r["algorithm"] == "qlearning"
                                       for (n, _), rs in g.rows.items() if n == s for r in rs)]


def _curves(sweep: Sweep, g):
    """``(series, altitude) -> (rows, [(returns, offset)])``: the Q-learning runs of a curve of
    Fig. 2 and what it draws of each (many missions: each run's return relative to its own
    mission's optimum, 0 = optimal, so that missions of different optima average into one
    meaningful curve; a run without an optimum is left out)."""
    recs = {r["run_id"]: r for r in sweep.records}
    relative = len(sweep.config.missions) > 1

    def of(s, h):
        rows = [r for r in g.rows.get((s, h), []) if r["algorithm"] == "qlearning"]
        runs = [_curve(recs[r["run_id"]], relative) for r in rows]
        return rows, [(c, off) for c, off in runs if off is not None and c.size]

    return of


def smoothing_windows(sweep: Sweep, threshold_dbm: float | None = None) -> list[int]:
    """The moving-mean windows of Fig. 2's curves (1 % of each curve's longest run), sorted."""
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    of = _curves(sweep, g)
    return sorted({smoothing_window(max(c.size for c, _ in runs))
                   for s in _q_series(g) for h in g.altitudes
                   for runs in [of(s, h)[1]] if runs})


def _curve(record: dict, relative: bool) -> tuple[np.ndarray, float | None]:
    """A run's episode returns and the offset to draw them at: 0, or with ``relative`` its
    mission's J_opt (None without one: an energy budget no path keeps)."""
    curve = np.asarray(record["learning_curve"]["episode_return"], dtype=np.float64)
    if not relative:
        return curve, 0.0
    opt = record["metrics"].get("optimal_objective")
    return curve, None if opt is None else float(opt)
