"""Figures and a Markdown report from a sweep directory (SPEC §8, §9; the paper's Figs. 1–5).

``write_report(DIR)`` reads ``DIR/sweep.json`` and ``DIR/records/*.json`` (never re-running
anything), checks them, and writes ``DIR/figures/<name>.<fmt>`` and ``DIR/report.md``:

========================  ==========================================================================
``coverage``              Fig. 1: best-RSRP map per altitude, shared dBm scale, T_th contour, sites
``learning``              Fig. 2: smoothed episode return per weight set, band over seeds, −J_opt
``comparison``            Fig. 3: handoffs, disconnectivity %, battery % per altitude and algorithm
``trajectories``          Fig. 4: every algorithm's path at one altitude over the best-server map
``rsrp_cdf``              Fig. 5: CDF of the serving RSRP along each trajectory, T_th line
``optimality_gap``        beyond the paper: (J − J_opt) / J_opt per altitude, algorithm, weight set
``pareto``                beyond the paper: handoffs against disconnectivity, non-dominated points
========================  ==========================================================================

Each figure has its own function returning a :class:`matplotlib.figure.Figure` (built without
pyplot, so no global state and no display are involved; files are drawn by the Agg renderer), so
that tests can inspect what was drawn before anything is saved. matplotlib is imported only here,
and only when a figure is made: ``import uavho`` stays light.

Every algorithm label ("Sh. Path", "RSRP", "Prop. 1", …) keeps one colour of the Okabe–Ito
colour-blind-safe palette across all figures (:func:`series_colors`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .config import DEFAULT_THRESHOLD_DBM, Weights
from .errors import ConfigError, DataError
from .sweep import (ALGORITHMS, CONFIG_COLUMNS, METRIC_COLUMNS, SWEEP_FORMAT, SweepConfig,
                    mean_ci95, reached_only, summarize, summary_markdown,
                    weights_label)

FORMATS = ("png", "pdf", "svg")
FIGURES = ("coverage", "learning", "comparison", "trajectories", "rsrp_cdf", "optimality_gap",
           "pareto")

#: Okabe & Ito (2008) colour-blind-safe palette; the paper draws the proposed method in green and
#: purple, so Prop. 1 / Prop. 2 keep those.
OKABE_ITO = {"orange": "#E69F00", "sky": "#56B4E9", "green": "#009E73", "yellow": "#F0E442",
             "blue": "#0072B2", "vermillion": "#D55E00", "purple": "#CC79A7", "black": "#000000"}
FIXED_COLORS = {"Sh. Path": OKABE_ITO["vermillion"], "RSRP": OKABE_ITO["blue"],
                "Prop. 1": OKABE_ITO["green"], "Prop. 2": OKABE_ITO["purple"],
                "Optimal": OKABE_ITO["black"]}
_EXTRA_COLORS = (OKABE_ITO["orange"], OKABE_ITO["sky"], "#882255", "#44AA99", OKABE_ITO["yellow"],
                 "#332288", "#999933")
_OPTIMAL_COLORS = ("#000000", "#6E6E6E", "#A8A8A8", "#444444", "#8C8C8C")

#: single-column width of a two-column paper, inches
COLUMN_WIDTH_IN = 3.5
_RC = {"font.size": 7.5, "axes.titlesize": 7.5, "axes.labelsize": 7.5, "xtick.labelsize": 6.5,
       "ytick.labelsize": 6.5, "legend.fontsize": 6.5, "lines.linewidth": 1.2,
       "axes.linewidth": 0.6, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
       "legend.frameon": False, "figure.dpi": 100, "savefig.bbox": "tight",
       "savefig.pad_inches": 0.02, "svg.fonttype": "none", "pdf.fonttype": 42}
_PNG_DPI = 300


# =========================================================================== reading a sweep


@dataclass
class Sweep:
    """A sweep directory, read and checked: its configuration and its run records."""

    path: Path
    config: SweepConfig
    records: list[dict]
    expected: int  #: number of runs the sweep's configuration expands to

    @property
    def complete(self) -> bool:
        return len(self.records) == self.expected

    @property
    def rows(self) -> list[dict]:
        return [r["row"] for r in self.records]


def _damaged(path: Path, why: str) -> DataError:
    return DataError(f"record {path} is damaged ({why}); move it away and finish the sweep with "
                     "uavho sweep --out DIR --resume")


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and check the sweep directory ``path``.

    Raises
    ------
    DataError
        one line saying what is missing, foreign or damaged: the folder, ``sweep.json``, a record
        (unreadable JSON, a file that belongs to no run of this sweep, missing fields, trajectory,
        cells and RSRP samples of different lengths), or no finished run at all.
    """
    root = Path(path)
    if not root.exists():
        raise DataError(f"{root} does not exist; give a folder made by uavho sweep --out")
    if not root.is_dir():
        raise DataError(f"{root} is a file, not a sweep folder; give a folder made by uavho sweep")
    cfg_file = root / "sweep.json"
    if not cfg_file.is_file():
        raise DataError(f"{root} has no sweep.json, so it is not a uavho sweep folder; give a "
                        "folder made by uavho sweep --out")
    try:
        doc = json.loads(cfg_file.read_text(encoding="utf-8"))
        if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
            raise ValueError(f"format is {doc.get('format') if isinstance(doc, dict) else None!r}, "
                             f"not {SWEEP_FORMAT!r}")
        cfg = SweepConfig.from_dict(doc["config"])
    except (ValueError, KeyError, TypeError, OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{cfg_file} is damaged or not a uavho sweep ({exc})") from None
    specs = cfg.expand()
    by_id = {s.run_id: s for s in specs}
    rec_dir = root / "records"
    files = sorted(rec_dir.glob("*.json")) if rec_dir.is_dir() else []
    foreign = [p.name for p in files if p.stem not in by_id]
    if foreign:
        raise DataError(f"{rec_dir} holds {len(foreign)} file(s) of no run of this sweep "
                        f"({', '.join(foreign[:3])}{', …' if len(foreign) > 3 else ''}); move them "
                        "away")
    found = {p.stem: p for p in files}
    records = []
    for spec in specs:  # in the sweep's own order
        p = found.get(spec.run_id)
        if p is None:
            continue
        records.append(_check_record(p, spec.run_id))
    if not records:
        raise DataError(f"{root} holds no finished run yet; run or resume the sweep first "
                        f"(uavho sweep --out {root} --resume)")
    return Sweep(path=root, config=cfg, records=records, expected=len(specs))


def _check_record(p: Path, run_id: str) -> dict:
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise _damaged(p, f"not readable JSON: {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != "uavho.run":
        raise _damaged(p, "not a uavho run record")
    if rec.get("run_id") != run_id:
        raise _damaged(p, f"its run_id {rec.get('run_id')!r} does not match its file name")
    row = rec.get("row")
    if not isinstance(row, dict):
        raise _damaged(p, "no 'row'")
    missing = [c for c in CONFIG_COLUMNS + METRIC_COLUMNS if c not in row]
    if missing:
        raise _damaged(p, f"'row' lacks {', '.join(missing)}")
    lengths = set()
    for key in ("trajectory", "cells", "rsrp_dbm"):
        v = rec.get(key)
        if not isinstance(v, list):
            raise _damaged(p, f"no '{key}' list")
        lengths.add(len(v))
    if len(lengths) != 1:
        raise _damaged(p, "trajectory, cells and rsrp_dbm have different lengths")
    try:
        traj = np.asarray(rec["trajectory"], dtype=np.int64)
        np.asarray(rec["rsrp_dbm"], dtype=np.float64)
        np.asarray(rec["cells"], dtype=np.int64)
    except (ValueError, TypeError) as exc:
        raise _damaged(p, f"non-numeric samples: {exc}") from None
    if traj.size and (traj.ndim != 2 or traj.shape[1] != 2):
        raise _damaged(p, "trajectory is not a list of [i, j] grid points")
    if row.get("algorithm") == "qlearning":
        lc = rec.get("learning_curve")
        if not isinstance(lc, dict) or not isinstance(lc.get("episode_return"), list):
            raise _damaged(p, "a Q-learning record without learning_curve.episode_return")
    return rec


# =========================================================================== series and colours


def _wkey(row: dict) -> tuple[float, float, float]:
    return (float(row["w_en"]), float(row["w_sig"]), float(row["w_ho"]))


def series_name(row: dict, n_weight_sets: int) -> str:
    """The legend name of a run: its label, except that the optimum (which depends on the
    weights) is told apart per weight set when the sweep has several."""
    if row["algorithm"] == "optimal" and n_weight_sets > 1:
        return f"Optimal · {weights_label(Weights(*_wkey(row)))}"
    return row["label"]


def series_order(sweep: Sweep) -> list[str]:
    """Every series of the sweep, in a fixed order: Sh. Path, RSRP, Q-learning labels, optima."""
    cfg = sweep.config
    nw = len(cfg.weights)
    names: dict[str, tuple] = {}
    for spec in cfg.expand():
        row = {"algorithm": spec.algorithm, "label": spec.label, "w_en": spec.w_en,
               "w_sig": spec.w_sig, "w_ho": spec.w_ho}
        name = series_name(row, nw)
        if name not in names:
            names[name] = (ALGORITHMS.index(spec.algorithm), len(names))
    return sorted(names, key=lambda n: names[n])


def series_colors(names: list[str]) -> dict[str, str]:
    """One colour per series, fixed for the paper's labels, deterministic for the others."""
    colors, extra, opt = {}, iter(_EXTRA_COLORS), iter(_OPTIMAL_COLORS)
    for n in names:
        if n in FIXED_COLORS:
            colors[n] = FIXED_COLORS[n]
        elif n.startswith("Optimal"):
            colors[n] = next(opt, "#000000")
        else:
            colors[n] = next(extra, "#777777")
    return colors


def _style(name: str) -> dict:
    if name.startswith("Optimal"):
        return {"linestyle": (0, (3, 1.5)), "linewidth": 1.0, "zorder": 4}
    if name.startswith("Prop.") or name.startswith("w="):
        return {"linestyle": "-", "linewidth": 1.6, "zorder": 3}
    return {"linestyle": "-", "linewidth": 1.1, "zorder": 2}


def _dedupe_baselines(sweep: Sweep, rows: list[dict]) -> list[dict]:
    """Sh. Path and RSRP do not depend on the weights but are recorded once per weight set (their
    objective does); for their trajectory metrics keep only the first weight set's copy."""
    first = tuple(float(x) for x in sweep.config.weights[0])
    return [r for r in rows if r["algorithm"] not in ("shortest", "rsrp") or _wkey(r) == first]


def _pick_threshold(sweep: Sweep, threshold_dbm: float | None) -> float:
    ths = [float(t) for t in sweep.config.thresholds_dbm]
    if threshold_dbm is None:
        return DEFAULT_THRESHOLD_DBM if DEFAULT_THRESHOLD_DBM in ths else ths[0]
    if float(threshold_dbm) not in ths:
        raise ConfigError(f"--threshold {threshold_dbm:g} is not in this sweep: choose from "
                          f"{', '.join(f'{t:g}' for t in ths)}")
    return float(threshold_dbm)


def _pick_altitude(sweep: Sweep, altitude_m: float) -> float:
    hs = [float(h) for h in sweep.config.altitudes_m]
    return min(hs, key=lambda h: (abs(h - altitude_m), h))


@dataclass
class _Groups:
    """Rows of one threshold grouped by (series, altitude)."""

    series: list[str]
    altitudes: list[float]
    rows: dict[tuple[str, float], list[dict]] = field(default_factory=dict)


def _groups(sweep: Sweep, threshold: float, *, dedupe: bool = True) -> _Groups:
    nw = len(sweep.config.weights)
    rows = [r for r in sweep.rows if float(r["threshold_dbm"]) == threshold]
    if dedupe:
        rows = _dedupe_baselines(sweep, rows)
    g = _Groups(series=series_order(sweep),
                altitudes=sorted({float(h) for h in sweep.config.altitudes_m}))
    for r in rows:
        g.rows.setdefault((series_name(r, nw), float(r["altitude_m"])), []).append(r)
    return g


def _optimum(sweep: Sweep, altitude: float, threshold: float, w: tuple) -> float | None:
    for r in sweep.rows:
        if (r["algorithm"] == "optimal" and float(r["altitude_m"]) == altitude
                and float(r["threshold_dbm"]) == threshold and _wkey(r) == w
                and r.get("objective") is not None):
            return float(r["objective"])
    return None


# =========================================================================== figure helpers


def _mpl():
    """matplotlib, imported on first use (never pyplot: figures are drawn by Agg, headless)."""
    import matplotlib
    from matplotlib.figure import Figure
    return matplotlib, Figure


def _figure(height_in: float, width_in: float = COLUMN_WIDTH_IN, **kw):
    matplotlib, Figure = _mpl()
    with matplotlib.rc_context(_RC):
        return Figure(figsize=(width_in, height_in), layout="constrained", **kw)


def _rc():
    matplotlib, _ = _mpl()
    return matplotlib.rc_context(_RC)


def _grid(n: int) -> tuple[int, int]:
    if n <= 1:
        return 1, 1
    if n <= 2:
        return 1, 2
    if n <= 4:
        return 2, 2
    cols = 3 if n <= 9 else 4
    return math.ceil(n / cols), cols


# =========================================================================== Fig. 1: coverage


def coverage_figure(heatmaps: dict[float, object], threshold_dbm: float):
    """Best-RSRP map per altitude (the paper's Fig. 1).

    Parameters
    ----------
    heatmaps : {altitude_m: Heatmap}; each map's ``rsrp`` is ndarray(float32, (J, J, M)), dBm,
        indexed [i, j] = [x, y] (drawn transposed, origin lower left).
    threshold_dbm : T_th, drawn as a white contour.

    The colour scale (dBm) is shared by all panels; sites are white triangles; each panel's title
    gives the altitude and the share of grid points with best RSRP >= T_th.
    """
    hs = sorted(heatmaps)
    best = {h: heatmaps[h].best_rsrp().astype(np.float64) for h in hs}
    allv = np.concatenate([b.ravel() for b in best.values()])
    vmin = math.floor(np.percentile(allv, 1) / 5) * 5
    vmax = math.ceil(np.percentile(allv, 99.5) / 5) * 5
    nr, nc = _grid(len(hs))
    with _rc():
        fig = _figure(height_in=0.55 + 1.35 * nr if nc > 1 else 3.0)
        axes = fig.subplots(nr, nc, squeeze=False, sharex=True, sharey=True)
        im = None
        for ax, h in zip(axes.flat, hs):
            hm, b = heatmaps[h], best[h]
            half = hm.step_m / 2
            extent = (hm.x[0] - half, hm.x[-1] + half, hm.y[0] - half, hm.y[-1] + half)
            im = ax.imshow(b.T, origin="lower", extent=extent, cmap="viridis", vmin=vmin,
                           vmax=vmax, interpolation="nearest")
            if b.min() < threshold_dbm < b.max():
                cs = ax.contour(hm.x, hm.y, b.T, levels=[threshold_dbm], colors="white",
                                linewidths=0.35, linestyles="solid")
                cs.set_gid("threshold")
            sx, sy = _site_positions(hm)
            ax.plot(sx, sy, linestyle="none", marker="^", markersize=3.2, markerfacecolor="white",
                    markeredgecolor="black", markeredgewidth=0.4, gid="sites")
            cov = 100 * float((b >= threshold_dbm).mean())
            ax.set_title(f"{h:g} m: {cov:.0f} % covered", pad=2)
            ax.set_aspect("equal")
            ax.tick_params(length=2)
        for ax in axes.flat[len(hs):]:
            ax.set_visible(False)
        for ax in axes[-1, :]:
            ax.set_xlabel("x [m]")
        for ax in axes[:, 0]:
            ax.set_ylabel("y [m]")
        cb = fig.colorbar(im, ax=axes, shrink=0.95, pad=0.02, aspect=35)
        cb.set_label(f"best RSRP [dBm] (white: T_th = {threshold_dbm:g} dBm)")
        cb.ax.axhline(threshold_dbm, color="white", linewidth=1.0)
    return fig


def _site_positions(hm) -> tuple[np.ndarray, np.ndarray]:
    """x, y (m) of each site (the cells of a site share a mast)."""
    site = np.asarray(hm.cells["site"])
    _, first = np.unique(site, return_index=True)
    return np.asarray(hm.cells["x"])[first], np.asarray(hm.cells["y"])[first]


# =========================================================================== Fig. 2: learning


def moving_mean(v: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving mean (the first ``window - 1`` values average what exists so far)."""
    v = np.asarray(v, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(v)])
    n = np.arange(1, v.size + 1)
    lo = np.maximum(0, n - window)
    return (c[n] - c[lo]) / (n - lo)


def smoothing_window(n_episodes: int) -> int:
    """The moving-mean window of the learning curves: 1 % of the episodes (at least 1)."""
    return max(1, n_episodes // 100)


def learning_figure(sweep: Sweep, threshold_dbm: float | None = None, max_points: int = 400):
    """Episode return against episode (the paper's Fig. 2): one panel per altitude, one line per
    Q-learning label (the mean over seeds of the moving mean), the band from the lowest to the
    highest seed, and the optimum's return −J_opt as a dashed line in the same colour.

    The y axis is symmetric-log (linear within ±10) so that both the early random walks (returns
    of −10³) and the approach to −J_opt (a few units) are visible.
    """
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    q_series = [s for s in g.series if any(r["algorithm"] == "qlearning"
                                           for (n, _), rs in g.rows.items() if n == s
                                           for r in rs)]
    recs = {r["run_id"]: r for r in sweep.records}
    nr, nc = _grid(len(g.altitudes))
    with _rc():
        fig = _figure(height_in=0.9 + 1.35 * nr if nc > 1 else 2.4)
        axes = fig.subplots(nr, nc, squeeze=False, sharex=True, sharey=True)
        ymin = -10.0
        for ax, h in zip(axes.flat, g.altitudes):
            for s in q_series:
                rows = [r for r in g.rows.get((s, h), []) if r["algorithm"] == "qlearning"]
                curves = [np.asarray(recs[r["run_id"]]["learning_curve"]["episode_return"],
                                     dtype=np.float64) for r in rows]
                curves = [c for c in curves if c.size]
                if not curves:
                    continue
                n = min(c.size for c in curves)
                w = smoothing_window(n)
                sm = np.array([moving_mean(c[:n], w) for c in curves])
                idx = np.unique(np.linspace(0, n - 1, min(n, max_points)).round().astype(int))
                ep = idx + 1
                mean = sm.mean(axis=0)[idx]
                ax.fill_between(ep, sm.min(axis=0)[idx], sm.max(axis=0)[idx], color=colors[s],
                                alpha=0.25, linewidth=0, gid=f"band:{s}")
                ax.plot(ep, mean, color=colors[s], linewidth=1.1, label=s, gid=f"return:{s}")
                ymin = min(ymin, float(sm.min()))
                opt = _optimum(sweep, h, th, _wkey(rows[0]))
                if opt is not None:
                    ax.axhline(-opt, color=colors[s], linestyle=(0, (3, 1.5)), linewidth=0.8,
                               gid=f"optimum:{s}")
            ax.set_yscale("symlog", linthresh=10)
            ax.set_title(f"h = {h:g} m", pad=2)
            ax.tick_params(length=2)
            ax.grid(True, which="major", linewidth=0.3, alpha=0.5)
        for ax in axes.flat[len(g.altitudes):]:
            ax.set_visible(False)
        axes.flat[0].set_ylim(ymin * 1.3, 2)
        for ax in axes[-1, :]:
            ax.set_xlabel("episode")
        for ax in axes[:, 0]:
            ax.set_ylabel("episode return")
        _legend_below(fig, axes, extra=[("optimum −J_opt", {"color": "0.3",
                                                            "linestyle": (0, (3, 1.5)),
                                                            "linewidth": 0.8})])
    return fig


def _legend_below(fig, axes, extra=(), ncols: int = 4):
    from matplotlib.lines import Line2D
    handles, labels = [], []
    for ax in np.ravel(axes):
        for hnd, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(hnd)
                labels.append(lab)
    for lab, kw in extra:
        handles.append(Line2D([], [], **kw))
        labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(ncols, len(labels)),
                   handlelength=1.8, columnspacing=1.0)


# =========================================================================== Fig. 3: comparison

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
        means, cis = [], []
        for h in g.altitudes:
            rows = reached_only(g.rows.get((s, h), []))  # a run that went nowhere has no bar
            m, ci = mean_ci95([None if r[metric] is None else float(r[metric]) for r in rows])
            means.append(m)
            cis.append(ci)
        pos = x - 0.4 + width * (k + 0.5)
        cont = ax.bar(pos, np.nan_to_num(means, nan=0.0), width, color=colors[s], label=s,
                      linewidth=0, gid=f"bars:{s}")
        cont.set_label(s)
        for rect, m in zip(cont.patches, means):
            rect.set_gid(f"bar:{s}")
            xc = rect.get_x() + rect.get_width() / 2
            if math.isnan(m):
                ax.text(xc, 0, "n/r", rotation=90, ha="center", va="bottom", fontsize=5,
                        gid=f"nr:{s}")
            elif label_below is not None and abs(m) < label_below:
                shown = m if abs(m) >= 0.05 else 0.0  # no "-0.0" for a rounding residue
                ax.text(xc, max(m, 0.0), f"{shown:.1f}", rotation=90, ha="center",
                        va="bottom", fontsize=5, gid=f"value:{s}")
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
    Fig. 3): grouped bars, mean over seeds with 95 % Student-t intervals (uavho.sweep.mean_ci95).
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
            ax.set_ylabel(ylabel)
        axes[-1].set_xlabel("altitude h [m]")
        _legend_below(fig, axes[:1])
    return fig


# =========================================================================== Fig. 4: trajectories


def best_server(hm) -> np.ndarray:
    """ndarray(int64, (J, J)): the id of the strongest cell at every grid point."""
    return np.argmax(hm.rsrp, axis=2)


def best_server_borders(bs: np.ndarray, x: np.ndarray, y: np.ndarray, step_m: float) -> np.ndarray:
    """ndarray(float64, (n, 2, 2)), m: the grid-cell edges that separate two best-server regions
    (vertical segments where bs[i, j] != bs[i + 1, j], horizontal where bs[i, j] != bs[i, j + 1]),
    collinear neighbours merged."""
    half = step_m / 2
    segs = []
    vi, vj = np.nonzero(bs[:-1, :] != bs[1:, :])  # edge between columns i and i+1 at row j
    for i in np.unique(vi):
        segs += [((x[i] + half, y[a] - half), (x[i] + half, y[b] + half))
                 for a, b in _runs(np.sort(vj[vi == i]))]
    hi, hj = np.nonzero(bs[:, :-1] != bs[:, 1:])
    for j in np.unique(hj):
        segs += [((x[a] - half, y[j] + half), (x[b] + half, y[j] + half))
                 for a, b in _runs(np.sort(hi[hj == j]))]
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 2)


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive runs [(first, last), ...] of sorted integers."""
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [idx.size - 1]])
    return [(int(idx[a]), int(idx[b])) for a, b in zip(starts, ends)]


def _representative(rows: list[dict]) -> dict | None:
    """The run drawn for a series: the lowest seed (deterministic algorithms have one run)."""
    if not rows:
        return None
    return min(rows, key=lambda r: (r["seed"] is not None, r["seed"] or 0))


def handoff_indices(cells) -> np.ndarray:
    """Indices t with c_t != c_{t-1}: the waypoints where a handoff takes effect."""
    c = np.asarray(cells)
    return np.flatnonzero(c[1:] != c[:-1]) + 1


def trajectories_figure(sweep: Sweep, heatmap, altitude_m: float = 80.0,
                        threshold_dbm: float | None = None):
    """Every algorithm's trajectory at one altitude (the paper's Fig. 4) over the best-server map.

    Background: the best RSRP in grey (dark where below T_th), with white lines at the borders of
    the best-server regions; each path in its series colour with its handoff points marked by
    dots; warehouse (W, square) and drop-off (D, star) labelled. For Q-learning the lowest seed's
    greedy rollout is drawn.
    """
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, altitude_m)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    recs = {r["run_id"]: r for r in sweep.records}
    hm = heatmap
    best = hm.best_rsrp().astype(np.float64)
    bs = best_server(hm)
    half = hm.step_m / 2
    extent = (hm.x[0] - half, hm.x[-1] + half, hm.y[0] - half, hm.y[-1] + half)
    with _rc():
        fig = _figure(height_in=3.9)
        ax = fig.subplots()
        shade = np.where(best >= th, 0.86, 0.5)
        ax.imshow(shade.T, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1,
                  interpolation="nearest", gid="background")
        from matplotlib.collections import LineCollection
        ax.add_collection(LineCollection(best_server_borders(bs, hm.x, hm.y, hm.step_m),
                                         colors="white", linewidths=0.45, gid="best-server"))
        start = goal = None
        n_q = 0
        for s in g.series:
            rec_row = _representative(g.rows.get((s, h), []))
            if rec_row is None:
                continue
            rec = recs[rec_row["run_id"]]
            traj = np.asarray(rec["trajectory"], dtype=np.int64)
            if traj.size == 0:
                continue
            px, py = hm.x[traj[:, 0]], hm.y[traj[:, 1]]
            st = _style(s)
            if rec_row["algorithm"] == "qlearning":  # shared stretches: the later, thinner line
                st["linewidth"] = max(1.0, 2.2 - 0.6 * n_q)  # drawn on top, both stay visible
                n_q += 1
            n_ho = int(rec_row["handoffs"])
            ax.plot(px, py, color=colors[s], label=f"{s} ({n_ho} HO)", gid=f"path:{s}",
                    solid_capstyle="round", **st)
            ho = handoff_indices(rec["cells"])
            ax.plot(px[ho], py[ho], linestyle="none", marker="o", markersize=2.2,
                    markerfacecolor=colors[s], markeredgecolor="white", markeredgewidth=0.3,
                    zorder=st["zorder"] + 0.5, gid=f"handoffs:{s}")
            start = (px[0], py[0])
            if rec_row["reached"]:
                goal = (px[-1], py[-1])
        sc = _scenario_points(sweep, hm)
        start = sc[0] if sc else start
        goal = sc[1] if sc else goal
        for pt, mk, txt in ((start, "s", "W"), (goal, "*", "D")):
            if pt is None:
                continue
            ax.plot(*pt, marker=mk, markersize=6 if mk == "*" else 4.5, color="white",
                    markeredgecolor="black", markeredgewidth=0.6, zorder=6, linestyle="none",
                    gid="warehouse" if txt == "W" else "dropoff")
            ax.annotate({"W": "warehouse", "D": "drop-off"}[txt], pt, xytext=(4, -8),
                        textcoords="offset points", fontsize=6.5, zorder=7,
                        bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                              "edgecolor": "none", "alpha": 0.8})
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"h = {h:g} m, T_th = {th:g} dBm", pad=2)
        ax.tick_params(length=2)
        _legend_below(fig, [ax], ncols=2)
    return fig


def _scenario_points(sweep: Sweep, hm):
    """Warehouse and drop-off in metres snapped to the grid (sweep overrides, else scenario's)."""
    cfg = sweep.config
    pts = [cfg.start_m, cfg.goal_m]
    if pts[0] is None or pts[1] is None:
        try:
            from .config import load_scenario
            sc = load_scenario(cfg.scenario)
        except ConfigError:
            return None
        pts = [pts[0] or sc.warehouse_m, pts[1] or sc.dropoff_m]

    def snap(p):
        i = int(np.argmin(np.abs(hm.x - p[0])))
        j = int(np.argmin(np.abs(hm.y - p[1])))
        return float(hm.x[i]), float(hm.y[j])
    return snap(pts[0]), snap(pts[1])


# =========================================================================== Fig. 5: RSRP CDF


def ecdf(samples) -> tuple[np.ndarray, np.ndarray]:
    """Sorted samples and their empirical CDF values (k / n, k = 1..n)."""
    v = np.sort(np.asarray(samples, dtype=np.float64))
    return v, np.arange(1, v.size + 1) / max(1, v.size)


def cdf_figure(sweep: Sweep, altitude_m: float = 80.0, threshold_dbm: float | None = None):
    """CDF of the serving RSRP along each trajectory (the paper's Fig. 5), one line per series
    (Q-learning: samples of all seeds pooled), with T_th as a vertical line (gid "threshold")."""
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, altitude_m)
    g = _groups(sweep, th)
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
        ax.annotate(f"T_th = {th:g} dBm", (th, 0.98), xytext=(3, 0), textcoords="offset points",
                    va="top", fontsize=6.5)
        ax.set_xlabel(f"serving RSRP [dBm] (h = {h:g} m)")
        ax.set_ylabel("CDF")
        ax.set_ylim(0, 1.0)
        ax.tick_params(length=2)
        ax.grid(True, linewidth=0.3, alpha=0.5)
        _legend_below(fig, [ax])
    return fig


# =========================================================================== beyond the paper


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
            top = max([float(r["optimality_gap_pct"]) for rs in g.rows.values() for r in rs
                       if r["optimality_gap_pct"] is not None] + [1.0])
            ax.set_ylim(0, top * 2.5)
            ax.set_ylabel("gap to optimum [%]")
            ax.set_title(f"weights {weights_label(Weights(*w))}: "
                         f"w = ({w[0]:g}, {w[1]:g}, {w[2]:g})", pad=2)
        axes[-1].set_xlabel("altitude h [m]")
        _legend_below(fig, axes)
    return fig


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
    (filled: trajectories of an algorithm; open: the optimum of a weight set), 95 % whiskers, and
    the non-dominated points joined by a grey staircase (gid "front")."""
    th = _pick_threshold(sweep, threshold_dbm)
    g = _groups(sweep, th)
    colors = series_colors(g.series)
    nr, nc = _grid(len(g.altitudes))
    markers = {}
    for s in g.series:
        markers[s] = "D" if s.startswith("Optimal") else ("o" if s.startswith(("Prop.", "w="))
                                                          else "s")
    with _rc():
        fig = _figure(height_in=0.9 + 1.4 * nr if nc > 1 else 2.6)
        axes = fig.subplots(nr, nc, squeeze=False)
        for ax, h in zip(axes.flat, g.altitudes):
            pts, names = [], []
            for s in g.series:
                rows = reached_only(g.rows.get((s, h), []))  # only runs that delivered
                if not rows:
                    continue
                mx, cx = mean_ci95([float(r["handoffs"]) for r in rows])
                my, cy = mean_ci95([float(r["disconnectivity_pct"]) for r in rows])
                pts.append((mx, my))
                names.append(s)
                opt = s.startswith("Optimal")
                ax.errorbar([mx], [my], xerr=[cx] if cx > 0 else None,
                            yerr=[cy] if cy > 0 else None, linestyle="none", marker=markers[s],
                            markersize=5 if opt else 3.6, color=colors[s],
                            markerfacecolor="none" if opt else colors[s],
                            markeredgewidth=0.9, elinewidth=0.6, label=s, zorder=4 if opt else 3,
                            gid=f"point:{s}")
            front = pareto_front(pts)
            if len(front) >= 1:
                fx = [pts[i][0] for i in front]
                fy = [pts[i][1] for i in front]
                ax.step(fx, fy, where="post", color="0.6", linewidth=0.7, zorder=1, gid="front")
            ax.set_title(f"h = {h:g} m", pad=2)
            ax.tick_params(length=2)
            ax.grid(True, linewidth=0.3, alpha=0.5)
            ax.margins(0.12)
        for ax in axes.flat[len(g.altitudes):]:
            ax.set_visible(False)
        for ax in axes[-1, :]:
            ax.set_xlabel("handoffs")
        for ax in axes[:, 0]:
            ax.set_ylabel("disconnectivity [%]")
        _legend_below(fig, axes, extra=[("non-dominated", {"color": "0.6", "linewidth": 0.7})])
    return fig


# =========================================================================== the report


@dataclass
class ReportResult:
    """What :func:`write_report` wrote."""

    path: Path                      #: the sweep folder
    report: Path                    #: report.md
    figures: dict[str, Path]        #: figure name -> file
    captions: dict[str, str]
    altitude_m: float               #: the altitude of Figs. 4 and 5
    threshold_dbm: float
    runs: int
    expected: int
    notes: list[str] = field(default_factory=list)


def load_heatmaps(sweep: Sweep, cache_dir=None, on_warning: Callable[[str], None] | None = None,
                  progress: Callable[[int, int], None] | None = None) -> dict[float, object]:
    """The heatmap of every altitude of the sweep, the very ones its runs used.

    A sweep over a given heatmap file (``uavho sweep --heatmap FILE``) reads that file (or, if it
    moved, the cache's copy with the same key). Otherwise looks first in the cache for the file
    whose key the records carry; when it is not there, rebuilds it from the sweep's scenario (the key must then match, else the scenario changed
    since the sweep and the maps would not be the ones the runs saw: DataError).
    """
    from .store import find_heatmap, load_or_build, read_heatmap, resolve_cache_dir

    cfg = sweep.config
    keys: dict[float, str] = {}
    for r in sweep.rows:
        keys.setdefault(float(r["altitude_m"]), r.get("heatmap_key"))
    folder = resolve_cache_dir(cache_dir)
    out: dict[float, object] = {}
    file = getattr(cfg, "heatmap_file", None)
    if file is not None:  # a sweep over one given (built or imported) heatmap file
        key = cfg.heatmap_key
        try:
            return {float(cfg.altitudes_m[0]): read_heatmap(file, expect_key=key)}
        except DataError as exc:
            copy = find_heatmap(folder, key)
            if copy is not None:
                return {float(cfg.altitudes_m[0]): copy}
            raise DataError(f"the sweep ran over the heatmap file {file!r}, which cannot be used "
                            f"now ({exc}); put it back, or give with --cache-dir a cache that "
                            f"holds the map of key {key[:16]}") from None
    scenario = None
    for h in sorted(float(x) for x in cfg.altitudes_m):
        key = keys.get(h)
        hit = find_heatmap(folder, key, on_warning) if key else None
        if hit is None:
            if scenario is None:
                from .config import load_scenario
                try:
                    scenario = load_scenario(cfg.scenario)
                except ConfigError as exc:
                    raise DataError(f"the heatmap of h = {h:g} m is not in the cache "
                                    f"{folder} and cannot be rebuilt: {exc}") from None
            hit, _ = load_or_build(scenario, h, cfg.los_mode, cache_dir=cache_dir,
                                   on_warning=on_warning, progress=progress)
            if key and hit.key != key:
                raise DataError(f"the heatmap of h = {h:g} m rebuilt from {cfg.scenario} has key "
                                f"{hit.key[:16]}, but the sweep's runs used {key[:16]}: the "
                                "scenario changed since the sweep; give the cache that holds the "
                                "original maps with --cache-dir")
        out[h] = hit
    return out


def _save(fig, path: Path, fmt: str) -> None:
    from .store import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=_PNG_DPI if fmt == "png" else None,
                    metadata=_metadata(fmt))


def _metadata(fmt: str) -> dict:
    from . import __version__
    if fmt == "png":
        return {"Software": f"uavho {__version__}"}
    if fmt == "pdf":
        return {"Creator": f"uavho {__version__}", "CreationDate": None}
    return {"Creator": f"uavho {__version__}", "Date": None}


def write_report(path: str | os.PathLike, fmt: str = "png", altitude_m: float = 80.0,
                 threshold_dbm: float | None = None, cache_dir=None,
                 on_warning: Callable[[str], None] | None = None,
                 progress: Callable[[str], None] | None = None) -> ReportResult:
    """Draw every figure of the sweep in ``path`` into ``path/figures`` and write ``report.md``.

    Parameters
    ----------
    fmt : "png" (300 dpi), "pdf" or "svg".
    altitude_m : the altitude of the trajectory and CDF figures (the nearest in the sweep).
    threshold_dbm : the T_th of the figures (default −65 dBm if swept, else the first threshold).
    cache_dir : heatmap cache (default ``$UAVHO_CACHE_DIR`` or the user cache); maps missing there
        are rebuilt from the sweep's scenario.
    progress : called with the name of each figure before it is drawn.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not allowed: choose {', '.join(FORMATS)}")
    if not (isinstance(altitude_m, (int, float)) and math.isfinite(altitude_m)):
        raise ConfigError(f"--altitude {altitude_m!r} is not allowed: give a number of metres")
    sweep = load_sweep(path)
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, float(altitude_m))
    cfg = sweep.config
    notes = []
    if not sweep.complete:
        notes.append(f"partial sweep: {len(sweep.records)} of {sweep.expected} runs are recorded; "
                     "the figures show those (finish it with uavho sweep --out DIR --resume)")
    if h != float(altitude_m):
        notes.append(f"altitude {altitude_m:g} m is not in the sweep; Figs. 4 and 5 use the "
                     f"nearest, {h:g} m")
    if progress:
        progress("heatmaps")
    heatmaps = load_heatmaps(sweep, cache_dir=cache_dir, on_warning=on_warning)
    captions = _captions(sweep, heatmaps, th, h)
    makers = {
        "coverage": lambda: coverage_figure(heatmaps, th),
        "learning": lambda: learning_figure(sweep, th),
        "comparison": lambda: comparison_figure(sweep, th),
        "trajectories": lambda: trajectories_figure(sweep, heatmaps[h], h, th),
        "rsrp_cdf": lambda: cdf_figure(sweep, h, th),
        "optimality_gap": lambda: gap_figure(sweep, th),
        "pareto": lambda: pareto_figure(sweep, th),
    }
    has_q = any(r["algorithm"] == "qlearning" for r in sweep.rows)
    has_opt = any(r["algorithm"] == "optimal" for r in sweep.rows)
    skip = set()
    if not has_q:
        skip.add("learning")
        notes.append("no Q-learning runs: no learning curves")
    if not has_opt:
        skip.add("optimality_gap")
        notes.append("no optimal runs: no optimality gaps")
    fig_dir = sweep.path / "figures"
    report = sweep.path / "report.md"
    written: dict[str, Path] = {}
    try:
        fig_dir.mkdir(exist_ok=True)
        for name in FIGURES:
            if name in skip:
                continue
            if progress:
                progress(name)
            fig = makers[name]()
            target = fig_dir / f"{name}.{fmt}"
            _save(fig, target, fmt)
            written[name] = target
        from .store import write_text
        write_text(report, _markdown(sweep, written, captions, notes, fmt))
    except OSError as exc:
        raise DataError(f"cannot write the report into {sweep.path}: {exc}") from None
    return ReportResult(path=sweep.path, report=report, figures=written,
                        captions={k: captions[k] for k in written}, altitude_m=h,
                        threshold_dbm=th, runs=len(sweep.records), expected=sweep.expected,
                        notes=notes)


def _captions(sweep: Sweep, heatmaps: dict, th: float, h: float) -> dict[str, str]:
    cfg = sweep.config
    alts = ", ".join(f"{a:g}" for a in sorted(heatmaps))
    cov = ", ".join(f"{100 * heatmaps[a].coverage(th):.0f} %" for a in sorted(heatmaps))
    seeds = len(cfg.seeds)
    q_rows = [r for r in sweep.rows if r["algorithm"] == "qlearning"]
    eps = sorted({int(r.get("episodes") or 0) for r in q_rows})
    eps_txt = "/".join(str(e) for e in eps) if eps else "–"
    presets = ", ".join(cfg.presets)
    weights = "; ".join(f"{weights_label(Weights(*w))} = ({w[0]:g}, {w[1]:g}, {w[2]:g})"
                        for w in cfg.weights)
    first_w = cfg.weights[0]
    n_lc = sweep.rows and len(q_rows) and min(
        len(r["learning_curve"]["episode_return"]) for r in sweep.records
        if r["row"]["algorithm"] == "qlearning")
    window = smoothing_window(int(n_lc or 1))
    return {
        "coverage": f"Fig. 1 — best RSRP over all cells at h = {alts} m (scenario "
                    f"{Path(cfg.scenario).stem}, LoS mode {cfg.los_mode}); white contour: T_th = "
                    f"{th:g} dBm; triangles: sites. Covered share: {cov}.",
        "learning": f"Fig. 2 — episode return of Q-learning ({presets} preset, {eps_txt} "
                    f"episodes) per weight set and altitude: mean over {seeds} seed(s) of a "
                    f"{window}-episode moving mean, band from the lowest to the highest seed; "
                    f"dashed: the optimum's return −J_opt. Symmetric-log y axis.",
        "comparison": f"Fig. 3 — handoffs, disconnectivity (% of distance with RSRP < {th:g} dBm)"
                      f" and battery use per altitude; Q-learning: mean over {seeds} seed(s) with "
                      f"95 % Student-t intervals; weights {weights}. Sh. Path and RSRP do not "
                      "depend on the weights.",
        "trajectories": f"Fig. 4 — trajectories at h = {h:g} m over the best-server map (dark: "
                        f"best RSRP < {th:g} dBm; white lines: borders between best-server "
                        "regions); dots: handoffs; legend: number of handoffs (HO). Q-learning: "
                        "greedy rollout of the lowest seed.",
        "rsrp_cdf": f"Fig. 5 — CDF of the serving RSRP along each trajectory at h = {h:g} m "
                    f"(Q-learning: all seeds pooled); dotted line: T_th = {th:g} dBm.",
        "optimality_gap": f"Optimality gap (J − J_opt) / J_opt in % per altitude and algorithm, "
                          f"one panel per weight set (J in the reward's units, T_th = {th:g} dBm,"
                          f" K = {cfg.top_k}); n/r: did not reach the drop-off.",
        "pareto": f"Handoffs against disconnectivity per altitude (T_th = {th:g} dBm) for every "
                  f"algorithm and weight set ({weights}); open diamonds: the exact optimum of "
                  "each weight set; grey staircase: non-dominated points. Baselines use the "
                  f"first weight set's runs ({weights_label(Weights(*first_w))}).",
    }


def _markdown(sweep: Sweep, figures: dict[str, Path], captions: dict, notes: list[str],
              fmt: str) -> str:
    from . import __version__
    cfg = sweep.config
    lines = [f"# uavho sweep report: {sweep.path.name}", ""]
    lines.append(f"Scenario `{cfg.scenario}`, LoS mode `{cfg.los_mode}`; altitudes "
                 f"{', '.join(f'{h:g}' for h in cfg.altitudes_m)} m; thresholds "
                 f"{', '.join(f'{t:g}' for t in cfg.thresholds_dbm)} dBm; weights "
                 + "; ".join(f"({w[0]:g}, {w[1]:g}, {w[2]:g})" for w in cfg.weights)
                 + f"; algorithms {', '.join(cfg.algorithms)}; {len(cfg.seeds)} seed(s); "
                 f"preset(s) {', '.join(cfg.presets)}; K = {cfg.top_k}"
                 + (f"; {cfg.episodes} episodes" if cfg.episodes else "") + ". "
                 f"{len(sweep.records)} of {sweep.expected} runs recorded. "
                 f"Drawn by uavho {__version__} from `records/` (`uavho report {sweep.path}`).")
    lines.append("")
    for n in notes:
        lines.append(f"> **Note:** {n}")
        lines.append("")
    lines += ["## Summary", "", summary_markdown(summarize(sweep.rows)).rstrip(), ""]
    lines += ["## Figures", ""]
    titles = {"coverage": "Coverage (Fig. 1)", "learning": "Learning (Fig. 2)",
              "comparison": "Comparison (Fig. 3)", "trajectories": "Trajectories (Fig. 4)",
              "rsrp_cdf": "RSRP CDF (Fig. 5)", "optimality_gap": "Optimality gap",
              "pareto": "Handoffs vs disconnectivity"}
    for name, p in figures.items():
        rel = p.relative_to(sweep.path).as_posix()
        lines.append(f"### {titles[name]}")
        lines.append("")
        if fmt == "pdf":  # Markdown viewers do not inline PDF
            lines.append(f"[{name}.pdf]({rel})")
        else:
            lines.append(f"![{titles[name]}]({rel})")
        lines.append("")
        lines.append(f"*{captions[name]}*")
        lines.append("")
    return "\n".join(lines)
