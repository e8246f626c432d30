"""What the figures share: the colour and style of every series, the grouping of a sweep's rows
into series and altitudes, and the matplotlib setup (rc parameters, figure size, legend)."""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

from ..config import DEFAULT_THRESHOLD_DBM, Weights
from ..errors import ConfigError
from ..settings import WEIGHT_FREE
from ..sweep import ALGORITHMS, Sweep, display_label, weights_label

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
#: The altitude of the trajectory and RSRP-CDF figures: the paper's Figs. 4 and 5 are at 80 m.
FIGURE_ALTITUDE_M = 80.0
_RC = {"font.size": 7.5, "axes.titlesize": 7.5, "axes.labelsize": 7.5, "xtick.labelsize": 6.5,
       "ytick.labelsize": 6.5, "legend.fontsize": 6.5, "lines.linewidth": 1.2,
       "axes.linewidth": 0.6, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
       "legend.frameon": False, "figure.dpi": 100, "savefig.bbox": "tight",
       "savefig.pad_inches": 0.02, "svg.fonttype": "none", "pdf.fonttype": 42}


# =========================================================================== series and colours


def _wkey(row: dict) -> tuple[float, float, float]:
    return (float(row["w_en"]), float(row["w_sig"]), float(row["w_ho"]))


def series_name(row: dict, n_weight_sets: int) -> str:
    """The legend name of a run: its label, except that the optimum (which depends on the
    weights) is told apart per weight set when the sweep has several."""
    if row["algorithm"] == "optimal" and n_weight_sets > 1:
        return f"{row['label']} · {weights_label(Weights(*_wkey(row)))}"
    return display_label(row["algorithm"], row["label"])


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
    """One colour per series, fixed for the paper's labels, deterministic for the others: the
    palettes' colours first, then hues a golden angle apart (optima: grey levels), so that no
    two series of a sweep share a colour however many it has."""
    colors, extra, opt = {}, iter(_EXTRA_COLORS), iter(_OPTIMAL_COLORS)
    n_extra = n_opt = 0
    for n in names:
        if n in FIXED_COLORS:
            colors[n] = FIXED_COLORS[n]
        elif n.startswith("Optimal"):  # (a colour a fixed series has is skipped)
            colors[n] = next((c for c in opt if c not in colors.values()), None) or _grey(n_opt)
            n_opt += 1
        else:
            colors[n] = next((c for c in extra if c not in colors.values()), None) or _hue(n_extra)
            n_extra += 1
    return colors


def _hue(i: int) -> str:
    """The i-th generated series colour: hues a golden angle apart, mid lightness."""
    r, g, b = colorsys.hls_to_rgb((0.07 + 0.618034 * i) % 1.0, 0.45, 0.7)
    return f"#{round(255 * r):02X}{round(255 * g):02X}{round(255 * b):02X}"


def _grey(i: int) -> str:
    """The i-th generated grey of an optimum, between the palette's (never black or white)."""
    v = round(255 * (0.15 + 0.6 * ((0.618034 * i) % 1.0)))
    return f"#{v:02X}{v:02X}{v:02X}"


def is_learned(name: str) -> bool:
    """Whether a series is a Q-learning one (the paper's weight sets or a custom one)."""
    return name.startswith(("Prop.", "Q-learning"))


def _style(name: str) -> dict:
    if name.startswith("Optimal"):
        return {"linestyle": (0, (3, 1.5)), "linewidth": 1.0, "zorder": 4}
    if is_learned(name):
        return {"linestyle": "-", "linewidth": 1.6, "zorder": 3}
    return {"linestyle": "-", "linewidth": 1.1, "zorder": 2}


def _dedupe_baselines(sweep: Sweep, rows: list[dict]) -> list[dict]:
    """Sh. Path and RSRP do not depend on the weights but are recorded once per weight set (their
    objective does); for their trajectory metrics keep only the first weight set's copy."""
    first = tuple(float(x) for x in sweep.config.weights[0])
    return [r for r in rows if r["algorithm"] not in WEIGHT_FREE or _wkey(r) == first]


def _pick_threshold(sweep: Sweep, threshold_dbm: float | None) -> float:
    ths = [float(t) for t in sweep.config.thresholds_dbm]
    if threshold_dbm is None:
        return DEFAULT_THRESHOLD_DBM if DEFAULT_THRESHOLD_DBM in ths else ths[0]
    near = [t for t in ths if math.isclose(t, float(threshold_dbm), rel_tol=0, abs_tol=1e-9)]
    if not near:  # (as given, not rounded: -65.0000001 is not -65)
        raise ConfigError(f"--threshold {float(threshold_dbm)!r} is not in this sweep: choose "
                          f"from {', '.join(f'{t:g}' for t in ths)}")
    return near[0]


def _pick_altitude(sweep: Sweep, altitude_m: float) -> float:
    hs = [float(h) for h in sweep.config.altitudes_m]
    return min(hs, key=lambda h: (abs(h - altitude_m), h))


@dataclass
class _Groups:
    """Rows of one threshold grouped by (series, altitude)."""

    series: list[str]
    altitudes: list[float]
    rows: dict[tuple[str, float], list[dict]] = field(default_factory=dict)


def first_mission(sweep: Sweep) -> tuple | None:
    """The mission the one-mission figures (trajectories, RSRP CDF) show when the sweep runs many:
    its first; None for a one-mission sweep."""
    return tuple(sweep.config.missions[0]) if sweep.config.missions else None


def of_first_mission(sweep: Sweep, rows: list[dict]) -> list[dict]:
    """The ``rows`` of the :func:`first_mission` (all of them for a one-mission sweep), matched
    on the mission each run was given: its recorded start and goal are the grid points flown,
    which differ from a missions file's points off the grid-square centres."""
    first = first_mission(sweep)
    if first is None:
        return rows
    spec = {r["run_id"]: r.get("spec", {}).get("mission") for r in sweep.records}
    return [r for r in rows if spec.get(r["run_id"]) is not None
            and tuple(spec[r["run_id"]]) == first]


def _groups(sweep: Sweep, threshold: float, *, dedupe: bool = True,
            one_mission: bool = False) -> _Groups:
    nw = len(sweep.config.weights)
    rows = [r for r in sweep.rows if float(r["threshold_dbm"]) == threshold]
    if one_mission:
        rows = of_first_mission(sweep, rows)
    if dedupe:
        rows = _dedupe_baselines(sweep, rows)
    g = _Groups(series=series_order(sweep),
                altitudes=sorted({float(h) for h in sweep.config.altitudes_m}))
    for r in rows:
        g.rows.setdefault((series_name(r, nw), float(r["altitude_m"])), []).append(r)
    return g


def _optimum(sweep: Sweep, altitude: float, threshold: float, w: tuple,
             layers: str = "") -> float | None:
    """J_opt of the sweep's optimal run at that altitude, threshold and weights — over the layer
    stack ``layers`` (a 3-D run's ``layers``, taking off at ``altitude``) when given."""
    for r in sweep.rows:
        if (r["algorithm"] == "optimal" and (r.get("layers") or "") == layers
                and float(r["altitude_m"]) == altitude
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


def _x_labels(axes, n: int, label: str) -> None:
    """Hide the panels of ``axes`` past the first ``n`` and give the lowest panel of each column
    its x tick labels and ``label`` (a grid with an incomplete last row: the panel above a
    hidden one carries that column's x axis)."""
    nr, nc = axes.shape
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for col in range(min(nc, n)):
        ax = axes[(n - 1 - col) // nc, col]
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel(label)


def _nonnegative_axis(ax, axis: str = "y", unit: float = 1.0, *, bars: bool = False):
    """Limits for a quantity that cannot be negative (a count, a percentage): no negative ticks,
    and an axis of only zeros spans [0, unit] instead of matplotlib's ±0.05. Bars start at 0;
    markers keep a small margin below 0 so that a point at 0 is not cut in half."""
    get, put = (ax.get_ylim, ax.set_ylim) if axis == "y" else (ax.get_xlim, ax.set_xlim)
    lo, hi = get()
    data_hi = (ax.dataLim.intervaly if axis == "y" else ax.dataLim.intervalx)[1]
    top = unit if data_hi <= 1e-9 * unit else hi
    if top != hi or lo < 0:
        put(0.0 if bars else -0.04 * top, top)


#: legend rows a figure's height allows for, and the height of one more row (6.5 pt text), in
LEGEND_ROWS, LEGEND_ROW_IN = 2, 0.14


def _legend_below(fig, axes, extra=(), ncols: int = 4):
    from matplotlib.lines import Line2D
    handles, labels = [], []
    for ax in np.ravel(axes):
        for hnd, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(hnd)
                labels.append(lab)
    for lab, kw in extra:  # (label, Line2D keywords or a ready artist)
        handles.append(Line2D([], [], **kw) if isinstance(kw, dict) else kw)
        labels.append(lab)
    if handles:
        # as many columns as fit the figure's width: a 6.5 pt character is about 0.05 in wide,
        # a handle with its padding and the column spacing about 0.35 in
        longest = max(len(lab.replace("$", "").replace("\\mathrm", "")) for lab in labels)
        fit = max(1, int(fig.get_figwidth() // (0.05 * longest + 0.35)))
        cols = min(ncols, fit, len(labels))
        # the figures' heights allow two rows of legend; a longer one (many series: variants,
        # presets, weight sets) makes the figure taller instead of squashing its axes
        rows = -(-len(labels) // cols)
        if rows > LEGEND_ROWS:
            fig.set_figheight(fig.get_figheight() + LEGEND_ROW_IN * (rows - LEGEND_ROWS))
        fig.legend(handles, labels, loc="outside lower center", ncols=cols, handlelength=1.8,
                   columnspacing=1.0)
