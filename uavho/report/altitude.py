"""Altitude as a decision (docs/planners.md#stack): the 3-D paths of a sweep run with ``--layers``
— their altitude along the way over the best-server map, and their altitude profiles — and the
comparison of the 3-D optimum with the best fixed altitude."""

from __future__ import annotations

import numpy as np

from ..config import Weights
from ..sweep import Sweep, weights_label
from ..sweep.spec import LAYERS_COLUMN
from ..sweep.stats import reached
from .common import (
    _figure,
    _legend_below,
    _pick_threshold,
    _rc,
    _wkey,
    of_first_mission,
)
from .trajectories import _representative, best_server, best_server_borders


def has_layers(sweep: Sweep) -> bool:
    """Whether the sweep has 3-D runs (``uavho sweep --layers``)."""
    return any(r.get(LAYERS_COLUMN) for r in sweep.rows)


def _mission_rows(sweep: Sweep, th: float) -> list[dict]:
    return of_first_mission(sweep, [r for r in sweep.rows if float(r["threshold_dbm"]) == th])


def distance_along(traj: np.ndarray, step_m: float) -> np.ndarray:
    """ndarray(float64, (T,)): the horizontal distance flown up to every waypoint, m (a layer
    change adds none)."""
    d = np.hypot(*np.diff(np.asarray(traj, dtype=np.float64), axis=0).T) * step_m
    return np.concatenate([[0.0], np.cumsum(d)])


def altitude_figure(sweep: Sweep, heatmap, altitude_m: float, threshold_dbm: float | None = None):
    """The 3-D optimum's path from ``altitude_m`` over that altitude's best-server map, coloured by
    the layer it flies at, one column per weight set (top), and below it the altitude profile —
    altitude against horizontal distance — of the 3-D optimum from every take-off altitude of the
    sweep (solid) and of Q-learning's 3-D greedy rollout (lowest seed; dashed where it differs).
    """
    from matplotlib.collections import LineCollection

    th = _pick_threshold(sweep, threshold_dbm)
    rows = _mission_rows(sweep, th)
    recs = {r["run_id"]: r for r in sweep.records}
    weight_sets = sorted({_wkey(r) for r in rows if r.get(LAYERS_COLUMN)})
    layers = sorted({float(v) for r in rows if r.get(LAYERS_COLUMN)
                     for v in str(r[LAYERS_COLUMN]).split(",")})
    takeoffs = sorted({float(r["altitude_m"]) for r in rows if r.get(LAYERS_COLUMN)})
    hm = heatmap
    best = hm.best_rsrp().astype(np.float64)
    half = hm.step_m / 2
    extent = (hm.x[0] - half, hm.x[-1] + half, hm.y[0] - half, hm.y[-1] + half)
    cmap_name = "viridis"
    with _rc():
        import matplotlib
        cmap = matplotlib.colormaps[cmap_name]
        lo, hi = min(layers), max(layers)
        norm = matplotlib.colors.Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0)
        n = max(len(weight_sets), 1)
        fig = _figure(height_in=2.2 + 2.6, width_in=max(3.5, 2.6 * n))
        axes = fig.subplots(2, n, squeeze=False, height_ratios=[1.35, 1.0])
        changed = False  # whether a drawn optimum changes its layer somewhere
        for col, w in enumerate(weight_sets):
            top, bottom = axes[0, col], axes[1, col]
            top.imshow(np.where(best >= th, 0.86, 0.5).T, origin="lower", extent=extent,
                       cmap="gray", vmin=0, vmax=1, interpolation="nearest", gid="background")
            top.add_collection(LineCollection(best_server_borders(best_server(hm), hm.x, hm.y,
                                                                  hm.step_m),
                                              colors="white", linewidths=0.4))
            for s_h in takeoffs:
                opt = _pick(rows, w, s_h, "optimal")
                rl = _pick(rows, w, s_h, "qlearning")
                for row, style in ((opt, "-"), (rl, "--")):
                    if row is None:
                        continue
                    rec = recs[row["run_id"]]
                    traj = np.asarray(rec["trajectory"], dtype=np.int64).reshape(-1, 2)
                    alts = np.asarray(rec.get("altitudes_m") or [s_h] * len(traj), float)
                    dist = distance_along(traj, hm.step_m)
                    kind = "optimum" if style == "-" else "Q-learning"
                    bottom.plot(dist / 1000.0, alts, linestyle=style, color=cmap(norm(s_h)),
                                linewidth=1.1 if style == "-" else 0.9, drawstyle="default",
                                gid=f"profile:{kind}:{s_h:g}:{col}", zorder=2 if style == "-"
                                else 3)
                    if style == "--" and not reached(row):  # where the rollout stopped
                        bottom.plot(dist[-1] / 1000.0, alts[-1], marker="x", markersize=4,
                                    color="black", linestyle="none", zorder=4,
                                    gid=f"not-reached:{s_h:g}:{col}")
                        bottom.annotate("n/r", (dist[-1] / 1000.0, alts[-1]), fontsize=5.5,
                                        xytext=(3, 2), textcoords="offset points", zorder=4)
                    if style == "-" and s_h == altitude_m and len(traj) > 1:
                        px, py = hm.x[traj[:, 0]], hm.y[traj[:, 1]]
                        segs = np.stack([np.column_stack([px[:-1], py[:-1]]),
                                         np.column_stack([px[1:], py[1:]])], axis=1)
                        top.add_collection(LineCollection(
                            segs, colors=cmap(norm(alts[1:])), linewidths=1.6,
                            gid=f"path3d:{col}", zorder=3))
                        change = np.flatnonzero(np.diff(alts) != 0) + 1
                        changed |= change.size > 0
                        top.plot(px[change], py[change], linestyle="none", marker="^",
                                 markersize=3, color="black", markerfacecolor="white",
                                 markeredgewidth=0.5, zorder=6, gid=f"layer-changes:{col}")
                        # several layers changed at one point (a climb of two layers) share a
                        # marker: say how many
                        where, count = np.unique(np.column_stack([px[change], py[change]]),
                                                 axis=0, return_counts=True)
                        for (x, y), n in zip(where, count):
                            if n > 1:
                                top.annotate(f"×{n}", (x, y), xytext=(2.5, 1.5), fontsize=5.5,
                                             textcoords="offset points", zorder=7,
                                             gid=f"layer-changes-count:{col}")
                        top.plot(px[0], py[0], marker="s", markersize=4, color="white",
                                 markeredgecolor="black", zorder=5, linestyle="none")
                        top.plot(px[-1], py[-1], marker="*", markersize=6, color="white",
                                 markeredgecolor="black", zorder=5, linestyle="none")
            top.set_xlim(extent[:2])
            top.set_ylim(extent[2:])
            top.set_aspect("equal")
            top.set_xlabel("x [m]")
            top.set_ylabel("y [m]" if col == 0 else "")
            name = weights_label(Weights(*w))  # (w=(…) is long: then on a line of its own)
            top.set_title(f"{name}{chr(10) if name.startswith('w=') else ': '}3-D optimum from "
                          f"{altitude_m:g} m", pad=6)  # (clear of the top y tick's label)
            top.tick_params(length=2)
            bottom.set_yticks(layers)
            bottom.set_ylim(lo - 0.08 * (hi - lo + 1), hi + 0.08 * (hi - lo + 1))
            bottom.set_xlabel("horizontal distance flown [km]")
            bottom.set_ylabel("altitude [m]" if col == 0 else "")
            bottom.grid(axis="y", linewidth=0.3, alpha=0.6)
            bottom.tick_params(length=2)
        from matplotlib.lines import Line2D
        shown = sorted(set(layers) | set(takeoffs))
        extra = [(f"h = {v:g} m", Line2D([], [], color=cmap(norm(v)))) for v in shown]
        extra += [("3-D optimum", {"color": "0.2", "linestyle": "-"}),
                  ("Q-learning (3-D)", {"color": "0.2", "linestyle": "--"})]
        if changed:  # (an optimum that keeps its layer marks none)
            extra.append(("layer change", {"color": "black", "marker": "^", "linestyle": "none",
                                           "markerfacecolor": "white", "markersize": 3}))
        if any(not reached(r) for r in (_pick(rows, w, s_h, "qlearning") for w in weight_sets
                                          for s_h in takeoffs) if r is not None):
            extra.append(("n/r: did not reach (stops there)",
                          {"color": "black", "marker": "x", "linestyle": "none",
                           "markersize": 4}))
        _legend_below(fig, list(axes.flat), extra=extra, ncols=3)
    return fig


def _pick(rows, w, h, algorithm) -> dict | None:
    """The run drawn for a 3-D series: the lowest seed; of Q-learning's series (a sweep of
    several presets), the default preset's (else the first label's), never a mix of them."""
    runs = [r for r in rows if r.get(LAYERS_COLUMN) and _wkey(r) == w
            and float(r["altitude_m"]) == h and r["algorithm"] == algorithm]
    labels = sorted({r["label"] for r in runs}, key=lambda lab: (
        not any(r["label"] == lab and r.get("preset") == "default" for r in runs), lab))
    return _representative([r for r in runs if r["label"] == labels[0]]) if runs else None


def stack_comparison(sweep: Sweep, threshold_dbm: float | None = None) -> list[dict]:
    """Per weight set and take-off/landing altitude: the 3-D optimum against the best fixed
    altitude (the lowest J among the sweep's fixed-altitude optima, at its ``--altitudes``; equal
    J: less energy) and against the fixed optimum at that altitude — J, handoffs,
    disconnectivity, energy — and per Q-learning 3-D series (``q3d``: label, runs, reached, mean
    gap). Rows are dicts; values None where a run is missing."""
    th = _pick_threshold(sweep, threshold_dbm)
    rows = _mission_rows(sweep, th)
    out = []
    for w in sorted({_wkey(r) for r in rows if r.get(LAYERS_COLUMN)}):
        fixed = [r for r in rows if r["algorithm"] == "optimal" and not r.get(LAYERS_COLUMN)
                 and _wkey(r) == w]
        # equal J: the one of less energy (as plan --layers' table), not the first swept; only
        # a path within the energy budget is a best altitude
        best = min((r for r in fixed if flown(r)), key=lambda r: (r["objective"], r["energy_kj"]),
                   default=None)
        for h in sorted({float(r["altitude_m"]) for r in rows if r.get(LAYERS_COLUMN)}):
            opt = _pick(rows, w, h, "optimal")
            here = next((r for r in fixed if float(r["altitude_m"]) == h), None)
            rl = [r for r in rows if r.get(LAYERS_COLUMN) and _wkey(r) == w
                  and float(r["altitude_m"]) == h and r["algorithm"] == "qlearning"]
            q3d = []  # per Q-learning series (its preset and settings): never pooled
            for label in sorted({r["label"] for r in rl}):
                runs = [r for r in rl if r["label"] == label]
                gaps = [r["optimality_gap_pct"] for r in runs
                        if r["optimality_gap_pct"] is not None]
                q3d.append({"label": label, "runs": len(runs),
                            "reached": sum(bool(r["reached"]) for r in runs),
                            "gap_mean": float(np.mean(gaps)) if gaps else None})
            out.append({"weights": weights_label(Weights(*w)), "altitude_m": h,
                        "opt3d": opt, "fixed_here": here, "best_fixed": best, "q3d": q3d})
    return out


def flown(row) -> bool:
    """A run whose path reaches the drop-off within the energy budget: one whose J may be
    compared (an optimum over budget is the least J of a path the UAV cannot fly)."""
    return reached(row) and row["feasible"] in (True, "True")


def stack_markdown(sweep: Sweep, threshold_dbm: float | None = None) -> list[str]:
    """The report's table "best fixed altitude vs 3-D" (:func:`stack_comparison`)."""
    def cell(r):
        if r is None:
            return "–"
        if not r["reached"]:
            return "not reached"
        return (f"{r['objective']:.3f}; {r['handoffs']}; {r['disconnectivity_pct']:.1f}; "
                f"{r['energy_kj']:.1f}" + ("" if r["feasible"] else " (over budget)"))

    def change(o, ref):
        if o is None or ref is None or not flown(o) or not flown(ref) or not ref["objective"]:
            return "–"
        return f"{100 * (o['objective'] - ref['objective']) / ref['objective']:+.1f} %"

    lines = ["| weights | take-off/landing | 3-D optimum | fixed optimum there | 3-D J vs fixed "
             "there | best fixed altitude | 3-D J vs best fixed | Q-learning 3-D (reached, mean "
             "gap) |", "|---|---|---|---|---|---|---|---|"]
    for c in stack_comparison(sweep, threshold_dbm):
        o, b = c["opt3d"], c["best_fixed"]
        best_text = "–" if b is None else f"{cell(b)} ({float(b['altitude_m']):g} m)"
        q = "; ".join((f"{s['label']}: " if len(c["q3d"]) > 1 else "")
                      + f"{s['reached']}/{s['runs']}, "
                      + ("–" if s["gap_mean"] is None else f"{s['gap_mean']:.2f} %")
                      for s in c["q3d"]) or "–"
        lines.append(f"| {c['weights']} | {c['altitude_m']:g} m | {cell(o)} | "
                     f"{cell(c['fixed_here'])} | {change(o, c['fixed_here'])} | {best_text} | "
                     f"{change(o, b)} | {q} |")
    return lines
