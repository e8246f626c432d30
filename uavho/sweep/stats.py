"""Statistics over the runs of a sweep: means with 95 % Student-t intervals per configuration, and
the tables (``runs.csv``, ``summary.csv``, ``summary.md``, ``runs.h5``) rebuilt from the records."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
from scipy.special import stdtrit

from ..store import atomic_path, write_text
from .folder import SweepDir
from .spec import ALGORITHMS, RUN_COLUMNS, RunSpec, display_label


def mean_ci95(values) -> tuple[float, float]:
    """Mean and half-width of the 95 % Student-t interval (0 for a single value; NaNs dropped)."""
    v = np.array([x for x in values if x is not None and not (isinstance(x, float)
                                                              and math.isnan(x))], dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), 0.0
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


def reached_only(rows: list[dict]) -> list[dict]:
    """The runs whose trajectory ended at the drop-off: the only ones whose path metrics mean
    anything (a loop cut short has a small J and battery use because it went nowhere)."""
    return [r for r in rows if r["reached"] in (True, "True")]


def summarize(rows: list[dict]) -> list[dict]:
    """Per configuration: the share of runs that reached the drop-off, the mean and 95 % interval
    of the training cost (episodes, steps) over all runs, and of every other metric over the
    runs that reached (NaN when none reached)."""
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
            vals = [float(r[m]) if r.get(m) is not None else None for r in over]
            s[f"{m}_mean"], s[f"{m}_ci95"] = mean_ci95(vals)
        out.append(s)
    return out


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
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


def summary_markdown(summary: list[dict]) -> str:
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
        cells += [format_mean_ci(s, key, nd) for _, key, nd in mets]
        lines.append("| " + " | ".join(cells) + " |")
    note = ("\nMean over seeds ± half-width of the 95 % Student-t interval. `reached`: share of "
            "runs whose trajectory ends at the drop-off; every other column is over those runs "
            "only (– when none reached); `gap %`: (J − J_opt) / J_opt on the same weights, K and "
            "threshold.\n")
    return "\n".join(lines) + "\n" + note


def write_tables(sdir: SweepDir, specs: list[RunSpec]) -> tuple[list[dict], list[dict]]:
    """Regenerate ``runs.csv``, ``summary.csv``, ``summary.md`` and ``runs.h5`` from the records."""
    import h5py
    records = sdir.read_records(specs)
    rows = [r["row"] for r in records]
    summary = summarize(rows)
    write_text(sdir.path / "runs.csv", _csv_text(rows, RUN_COLUMNS))
    scols = SUMMARY_KEYS + ["runs", "reached_runs"] + [f"{m}_{s}" for m in SUMMARY_METRICS
                                                       for s in ("mean", "ci95")]
    write_text(sdir.path / "summary.csv", _csv_text(summary, scols))
    write_text(sdir.path / "summary.md", summary_markdown(summary))
    with atomic_path(sdir.path / "runs.h5") as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = "uavho.sweep-runs"
        for rec in records:
            g = f.create_group(f"runs/{rec['run_id']}")
            g.attrs["row_json"] = json.dumps(rec["row"])
            g.create_dataset("trajectory", data=np.array(rec["trajectory"], np.int64))
            g.create_dataset("cells", data=np.array(rec["cells"], np.int64))
            g.create_dataset("rsrp_dbm", data=np.array(rec["rsrp_dbm"], np.float64))
            lc = rec.get("learning_curve")
            if lc:
                g.create_dataset("episode_return",
                                 data=np.array(lc["episode_return"], np.float64))
                g.create_dataset("episode_steps", data=np.array(lc["episode_steps"], np.int64))
    return rows, summary
