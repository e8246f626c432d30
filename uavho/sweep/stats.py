"""Statistics over the runs of a sweep: means with 95 % Student-t intervals per configuration, and
the tables (``runs.csv``, ``summary.csv``, ``summary.md``, ``runs.h5``) rebuilt from the records."""

from __future__ import annotations

import csv
import io
import math

import h5py
import numpy as np
from scipy.special import stdtrit

from ..files import write_hdf5
from ..store import write_text
from .folder import SweepDir
from .spec import (
    ALGORITHMS,
    COLUMN_TYPES,
    COLUMN_UNITS,
    LAYERS_COLUMN,
    RUN_COLUMNS,
    RunSpec,
    display_label,
)


def mean_ci95(values) -> tuple[float, float]:
    """Mean and half-width of the 95 % Student-t interval (NaNs dropped; NaN for a single value:
    one sample gives no interval)."""
    v = np.array([x for x in values if x is not None and not (isinstance(x, float)
                                                              and math.isnan(x))], dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), math.nan
    t = float(stdtrit(v.size - 1, 0.975))  # the exact 97.5 % quantile, n - 1 degrees of freedom
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(v.size))


SUMMARY_KEYS = ["algorithm", "label", "altitude_m", "threshold_dbm", "w_en", "w_sig", "w_ho",
                "top_k"]
SUMMARY_METRICS = ["reached", "handoffs", "ping_pongs", "disconnectivity_pct",
                   "outage_waypoints_pct",
                   "path_length_m", "energy_kj", "battery_pct", "objective", "optimality_gap_pct",
                   "episodes", "total_steps", "first_final_episode", "stable_episode",
                   "best_objective", "best_handoffs"]


#: averaged over every run, whether its greedy rollout reached or not (what the runs cost, how many
#: reached, when they converged, their best training episode); runs without a value drop out
ALL_RUN_METRICS = ("reached", "episodes", "total_steps", "first_final_episode", "stable_episode",
                   "best_objective", "best_handoffs")


def reached(row: dict) -> bool:
    """Whether a run's row reached the drop-off (a row read back from runs.csv says "True")."""
    return row["reached"] in (True, "True")


def reached_only(rows: list[dict]) -> list[dict]:
    """The runs whose trajectory ended at the drop-off: the only ones whose path metrics mean
    anything (a loop cut short has a small J and battery use because it went nowhere)."""
    return [r for r in rows if reached(r)]


def summarize(rows: list[dict]) -> list[dict]:
    """Per configuration: the share of runs that reached the drop-off, the mean and 95 % interval
    of the training cost (episodes, steps) over all runs, and of every other metric over the
    runs that reached (NaN when none reached); over missions, when the runs are seeds of several
    (:func:`samples`)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in SUMMARY_KEYS), []).append(r)
    out = []
    for key, rs in groups.items():
        s = dict(zip(SUMMARY_KEYS, key))
        s["runs"] = len(rs)
        ok = reached_only(rs)
        s["reached_runs"] = len(ok)
        for m in SUMMARY_METRICS:
            over = rs if m in ALL_RUN_METRICS else ok
            s[f"{m}_mean"], s[f"{m}_ci95"] = mean_ci95(samples(over, m))
        out.append(s)
    return out


def mission_key(r: dict) -> tuple:
    """The mission of a run's row: (start_x, start_y, goal_x, goal_y)."""
    return tuple(r.get(k) for k in ("start_x", "start_y", "goal_x", "goal_y"))


def below_optimum(rows: list[dict]) -> str | None:
    """What to say when A3 baselines' J lies below the optimum's (A3 may serve any cell of the
    map, the optimum chooses among the top K of each point), or None: the sweep's warning and
    the report's note."""
    below = [r for r in rows if str(r.get("label", "")).endswith("(A3)")
             and r.get("optimality_gap_pct") not in (None, "")
             and float(r["optimality_gap_pct"]) < -1e-9]
    if not below:
        return None
    where = sorted({f"{r['label']} at h = {float(r['altitude_m']):g} m" for r in below})
    return (f"{len(below)} A3 run(s) lie below the optimum ({'; '.join(where[:3])}"
            f"{'; ...' if len(where) > 3 else ''}): A3 may serve any cell of the map, the "
            "optimum chooses among the top K of each point, so their gaps are negative; a "
            "larger --top-k lets the optimum choose among more cells")


def samples(rows: list[dict], metric: str) -> list[float | None]:
    """The values of ``metric`` whose mean and interval a summary gives: one per run, or, when
    the runs are several seeds of several missions, one per mission (the mean over its seeds:
    the seeds of one mission are no independent draws of the missions, and counting them as such
    would narrow the interval)."""
    vals = [(float(r[metric]) if r.get(metric) is not None else None, mission_key(r)) for r in rows]
    missions = {m for _, m in vals}
    if len(missions) < 2 or len(missions) == len(vals):
        return [v for v, _ in vals]
    per: dict[tuple, list[float]] = {}
    for v, m in vals:
        if v is not None and not math.isnan(v):
            per.setdefault(m, []).append(v)
    return [sum(v) / len(v) for v in per.values()]


def _fmt(v, column: str = "") -> str:
    if v is None:
        return "none" if column == "seed" else ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c), c) for c in columns])
    return buf.getvalue()


def format_mean_ci(s: dict, metric: str, digits: int) -> str:
    """'mean ± ci' of a summary row's metric, at ``digits`` decimals ('–' when undefined); an
    interval that rounds to zero is left out."""
    m, ci = s[f"{metric}_mean"], s[f"{metric}_ci95"]
    if isinstance(m, float) and math.isnan(m):
        return "–"
    v = round(m, digits)
    text = f"{v if v != 0 else 0.0:.{digits}f}"  # no '-0.00'
    if s["runs"] > 1 and round(ci, digits) > 0:
        text += f" ± {ci:.{digits}f}"
    return text


def averaged_over(rows: list[dict]) -> str:
    """What a summary's means run over: "seeds", or "missions and seeds" when the runs fly more
    than one mission."""
    missions = {tuple(r.get(k) for k in ("start_x", "start_y", "goal_x", "goal_y")) for r in rows}
    return "missions and seeds" if len(missions) > 1 else "seeds"


def summary_markdown(summary: list[dict], over: str = "seeds") -> str:
    cols = [("algorithm", "label", "{}"), ("h [m]", "altitude_m", "{:g}"),
            ("T_th [dBm]", "threshold_dbm", "{:g}"), ("weights", None, None),
            ("runs", "runs", "{}")]
    mets = [("reached", "reached", 2), ("handoffs", "handoffs", 1),
            ("disconn. %", "disconnectivity_pct", 1), ("battery %", "battery_pct", 2),
            ("path [m]", "path_length_m", 0), ("objective J", "objective", 3),
            ("gap %", "optimality_gap_pct", 2)]
    head = [c[0] for c in cols] + [m[0] for m in mets]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in sorted(summary, key=lambda s: (s["altitude_m"], s["threshold_dbm"], s["w_en"],
                                            s["w_sig"], s["w_ho"],
                                            ALGORITHMS.index(s["algorithm"]), s["label"])):
        cells = [display_label(s["algorithm"], s["label"]), f"{s['altitude_m']:g}",
                 f"{s['threshold_dbm']:g}",
                 f"{s['w_en']:g}, {s['w_sig']:g}, {s['w_ho']:g}", str(s["runs"])]
        cells += [f"{s['reached_runs']}/{s['runs']}" if key == "reached" else
                  format_mean_ci(s, key, nd) for _, key, nd in mets]
        lines.append("| " + " | ".join(cells) + " |")
    note = (f"\nMean over {over} ± half-width of the 95 % Student-t interval (none from one "
            "value). `reached`: runs whose trajectory ends at the drop-off, of all runs; every "
            "other column is over those runs only (– when none reached); `gap %`: (J − J_opt) "
            "/ J_opt on the same weights, K and threshold, over the runs within the energy "
            "budget (J_opt keeps to it).\n")
    return "\n".join(lines) + "\n" + note


#: the tables a sweep writes from its records, in the order it writes them
TABLES = ("runs.csv", "summary.csv", "summary.md", "runs.h5")


def write_tables(sdir: SweepDir, specs: list[RunSpec]) -> tuple[list[dict], list[dict]]:
    """Regenerate :data:`TABLES` from the records (an OSError names, in ``uavho_unwritten``, the
    tables it left unwritten)."""
    records = sdir.read_records(specs)
    rows = [r["row"] for r in records]
    summary = summarize(rows)
    scols = SUMMARY_KEYS + ["runs", "reached_runs"] + [f"{m}_{s}" for m in SUMMARY_METRICS
                                                       for s in ("mean", "ci95")]
    writers = (lambda p: write_text(p, _csv_text(rows, RUN_COLUMNS)),
               lambda p: write_text(p, _csv_text(summary, scols)),
               lambda p: write_text(p, summary_markdown(summary, averaged_over(rows))),
               lambda p: write_runs_h5(p, records))
    for n, (name, write) in enumerate(zip(TABLES, writers)):
        try:
            write(sdir.path / name)
        except OSError as exc:  # a full disk: which tables are new, which not written
            exc.uavho_unwritten = list(TABLES[n:])
            raise
    return rows, summary


# =========================================================================== runs.h5

RUNS_H5_FORMAT = "uavho.sweep-runs"
#: 2: three long tables (runs, waypoints, episodes) any netCDF reader loads; 1: a group per run
#: with its row as a JSON string.
RUNS_H5_VERSION = 2


def _column(rows: list[dict], name: str) -> tuple[np.ndarray, dict]:
    """One typed column of the run table and its attributes."""
    kind = COLUMN_TYPES[name]
    vals = [r.get(name) for r in rows]
    attrs = {"units": COLUMN_UNITS.get(name, "1")}
    if kind == "str":
        return np.array(["" if v is None else str(v) for v in vals], dtype=object), attrs
    if kind == "float":
        return np.array([math.nan if v is None else float(v) for v in vals], np.float64), attrs
    if kind in ("bool", "bool?"):
        attrs["description"] = "1 = true, 0 = false" + (", -1 = none" if kind == "bool?" else "")
        return np.array([-1 if v is None else int(v in (True, "True")) for v in vals],
                        np.int8), attrs
    if kind == "int?":
        attrs["description"] = "-1 = none" + (" (a deterministic algorithm)" if name == "seed"
                                              else " (not a Q-learning run)")
    return np.array([-1 if v is None else int(v) for v in vals], np.int64), attrs


def write_runs_h5(path, records: list[dict]) -> None:
    """``runs.h5`` (docs/formats.md#runs-h5): three tables of one dimension each, linked by the
    row number ``run`` of the run table —

    - ``runs``: the columns of runs.csv, typed, one row per run (dimension ``run``);
    - ``waypoints``: one row per waypoint of every run's trajectory (dimension ``waypoint``):
      ``run``, ``t``, grid indices ``i``, ``j``, position ``x_m``, ``y_m``, altitude ``h_m``
      (the run's altitude, or the layer's of a 3-D run), serving ``cell`` (-1: none),
      ``rsrp_dbm`` (NaN: no signal);
    - ``episodes``: one row per training episode of every Q-learning run (dimension ``episode``):
      ``run``, ``episode``, ``episode_return``, ``episode_steps``.

    Every variable carries ``units``; the three dimensions are HDF5 dimension scales, so
    ``xarray.open_dataset(path, group="runs", engine="h5netcdf").to_dataframe()`` is the table."""
    rows = [{LAYERS_COLUMN: "", **rec["row"]} for rec in records]
    wp = {k: [] for k in ("run", "t", "i", "j", "x_m", "y_m", "h_m", "cell", "rsrp_dbm")}
    ep = {k: [] for k in ("run", "episode", "episode_return", "episode_steps")}
    for n, rec in enumerate(records):
        traj = np.asarray(rec["trajectory"], np.int64).reshape(-1, 2)
        cfg = rec.get("config", {})
        step = float(cfg.get("step_m", math.nan))
        start, start_m = cfg.get("start"), cfg.get("start_m")
        if start is not None and start_m is not None:
            origin = (start_m[0] - (start[0] + 0.5) * step, start_m[1] - (start[1] + 0.5) * step)
        else:
            origin = (math.nan, math.nan)
        k = len(traj)
        wp["run"] += [n] * k
        wp["t"] += range(k)
        wp["i"] += traj[:, 0].tolist()
        wp["j"] += traj[:, 1].tolist()
        wp["x_m"] += (origin[0] + (traj[:, 0] + 0.5) * step).tolist()
        wp["y_m"] += (origin[1] + (traj[:, 1] + 0.5) * step).tolist()
        alts = rec.get("altitudes_m")
        wp["h_m"] += ([float(v) for v in alts] if isinstance(alts, list) and len(alts) == k
                      else [float(rec["row"].get("altitude_m", math.nan))] * k)
        cells = list(rec.get("cells") or [])
        rsrp = list(rec.get("rsrp_dbm") or [])
        wp["cell"] += [(-1 if c is None else int(c)) for c in (cells + [None] * k)[:k]]
        wp["rsrp_dbm"] += [(math.nan if v is None else float(v)) for v in (rsrp + [None] * k)[:k]]
        lc = rec.get("learning_curve") or {}
        ret, steps = lc.get("episode_return") or [], lc.get("episode_steps") or []
        ep["run"] += [n] * len(ret)
        ep["episode"] += range(len(ret))
        ep["episode_return"] += [float(v) for v in ret]
        ep["episode_steps"] += [int(v) for v in steps]
    wp_types = {"run": np.int64, "t": np.int64, "i": np.int64, "j": np.int64,
                "x_m": np.float64, "y_m": np.float64, "h_m": np.float64, "cell": np.int64,
                "rsrp_dbm": np.float64}
    wp_units = {"x_m": "m", "y_m": "m", "h_m": "m", "rsrp_dbm": "dBm"}
    ep_types = {"run": np.int64, "episode": np.int64, "episode_return": np.float64,
                "episode_steps": np.int64}

    def table(f, group: str, dim: str, columns: dict, attrs: dict, n: int) -> None:
        g = f.create_group(group)
        g.create_dataset(dim, data=np.arange(n, dtype=np.int64))
        g[dim].make_scale(dim)
        g[dim].attrs["units"] = "1"
        for name, data in columns.items():
            if data.dtype == object:
                g.create_dataset(name, data=data, dtype=h5py.string_dtype())
            else:
                g.create_dataset(name, data=data, **({"compression": "gzip"} if n > 1000
                                                     else {}))
            g[name].dims[0].attach_scale(g[dim])
            for k, v in attrs.get(name, {}).items():
                g[name].attrs[k] = v

    def fill(f):
        f.attrs["format"] = RUNS_H5_FORMAT
        f.attrs["format_version"] = RUNS_H5_VERSION
        cols, attrs = {}, {}
        for name in RUN_COLUMNS:
            cols[name], attrs[name] = _column(rows, name)
        table(f, "runs", "run", cols, attrs, len(rows))
        table(f, "waypoints", "waypoint", {k: np.array(v, wp_types[k]) for k, v in wp.items()},
              {k: {"units": wp_units.get(k, "1")} for k in wp}, len(wp["run"]))
        table(f, "episodes", "episode_row", {k: np.array(v, ep_types[k]) for k, v in ep.items()},
              {k: {"units": "1"} for k in ep}, len(ep["run"]))
        f["waypoints/cell"].attrs["description"] = "serving cell, -1 = none"
        f["waypoints/rsrp_dbm"].attrs["description"] = "serving RSRP, NaN = no signal"

    write_hdf5(path, fill)
