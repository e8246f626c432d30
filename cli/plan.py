"""``uavho plan``: a baseline planner or the exact optimum on one radio map."""

from __future__ import annotations

import math

from rich.markup import escape
from rich.table import Table

from uavho import app, settings
from uavho.cli import options as o
from uavho.cli._common import (
    check_not_input,
    check_writable_file,
    note,
    parse_point,
    print_json,
    progress_bar,
    set_quiet,
    table_console,
    warn,
    write_output,
)
from uavho.planners import optimal_objective
from uavho.planners import plan as run_planner


def plan(
    algorithm: o.Annotated[o.Planner, o.typer.Option(
        "--algorithm", help="shortest: shortest path; rsrp: least time below T_th, then least "
                            "disconnected distance, then shortest; rsrp-distance: least "
                            "disconnected distance, then shortest; optimal: the exact minimum "
                            "of J over paths and top-K associations.")],
    association: o.Annotated[o.Association, o.typer.Option(
        "--association", help="Serving cells of a baseline along its path: strongest (the "
                              "paper's) or a3 (the LTE A3 event: 3 dB margin, 160 ms "
                              "time-to-trigger).")] = o.Association("strongest"),
    h: o.Altitude = None, threshold: o.Threshold = o.DEFAULTS["threshold"],
    weights: o.Weights = o.DEFAULTS["weights"], top_k: o.TopK = o.DEFAULTS["top_k"],
    start: o.Start = None, goal: o.Goal = None, scenario: o.Scenario = o.DEFAULTS["scenario"],
    los: o.Los = o.DEFAULTS["los"], cache_dir: o.CacheDir = None,
    heatmap: o.HeatmapFile = None, out_path: o.Out = None, json_out: o.Json = False,
    quiet: o.Quiet = False,
) -> None:
    """Plan a trajectory and its serving cells; print its metrics and the gap to the optimum."""
    set_quiet(quiet)
    console = table_console(json_out=json_out, out_path=out_path)
    check_writable_file(out_path)
    check_not_input(out_path, "--out", {"--heatmap": heatmap, "--scenario": scenario})
    problem = open_problem(scenario, h, los.value, heatmap, cache_dir, top_k, threshold,
                           weights, start, goal)
    mission = problem.mission
    exact = algorithm.value == "optimal"
    optimum = None if exact else optimal_objective(mission)
    ev = run_planner(mission, algorithm.value, optimum=optimum, association=association.value,
                     rsrp=problem.heatmap.rsrp if association.value != "strongest" else None)
    if exact and ev.extra.get("budget") != "infeasible":
        optimum = ev.metrics.objective
    config = app.problem_config(problem, algorithm=algorithm.value)
    if association.value != "strongest":
        config["association"] = association.value
    record = app.run_record(config, ev, optimum=optimum, extra=ev.extra)
    console.print(_table(record))
    write_output(out_path, record)
    if json_out:
        print_json(summary(record))


def open_problem(scenario, h, los, heatmap, cache_dir, top_k, threshold, weights, start, goal):
    """Parse the map options and open the problem, with a progress bar for a build."""
    start_m = parse_point(start, "--start") if start is not None else None
    goal_m = parse_point(goal, "--goal") if goal is not None else None
    shown = settings.DEFAULT_ALTITUDE_M if h is None and heatmap is None else h
    label = "radio map" if shown is None else f"radio map h = {shown:g} m"
    with progress_bar(label) as update:
        problem = app.prepare(scenario, h, los_mode=los, heatmap_file=heatmap,
                              cache_dir=cache_dir, top_k=top_k, threshold_dbm=threshold,
                              weights=weights, start_m=start_m, goal_m=goal_m,
                              progress=lambda d, n: update(d, n), on_warning=warn)
    if problem.built:
        note(f"built and cached {problem.heatmap.path}")
    return problem


def summary(record: dict) -> dict:
    """The machine-readable summary of a run (``--json``): settings, status and metrics."""
    keys = ("algorithm", "status", "config", "metrics", "training")
    return {k: record[k] for k in keys if record.get(k) is not None}


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf"
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def title(record: dict, what: str) -> str:
    c = record["config"]
    where = c["heatmap_file"] or c["scenario"]
    return (f"{what} on {escape(str(where))}, h = {c['altitude_m']:g} m, T_th = "
            f"{c['threshold_dbm']:g} dBm, weights {c['w_en']:g},{c['w_sig']:g},{c['w_ho']:g}, "
            f"K = {c['top_k']}")


def _table(record: dict) -> Table:
    m = record["metrics"]
    table = Table(title=title(record, record["algorithm"]))
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [("reached", m["reached"]), ("feasible (energy <= E_A)", m["feasible"]),
            ("waypoints", m["waypoints"]), ("handoffs", m["handoffs"]),
            ("ping-pongs (back within 1 s)", m["ping_pongs"]),
            ("disconnectivity [% of distance]", m["disconnectivity_pct"]),
            ("outage [% of waypoints]", m["outage_waypoints_pct"]),
            ("path length [m]", m["path_length_m"]), ("flight time [s]", m["flight_time_s"]),
            ("energy [kJ]", m["energy_kj"]), ("battery [%]", m["battery_pct"]),
            ("objective J", m["objective"]), ("optimal J", m["optimal_objective"]),
            ("optimality gap [%]", m["optimality_gap_pct"])]
    if "budget" in record["extra"]:
        rows.append(("energy budget", record["extra"]["budget"]))
    for name, value in rows:
        table.add_row(escape(name), _fmt(value))
    return table
