"""``uavho plan``: a baseline planner or the exact optimum on one radio map."""

from __future__ import annotations

import contextlib
import math

from rich.markup import escape
from rich.table import Table

from uavho import app, settings, store
from uavho.cli import options as o
from uavho.cli._common import (
    check_not_input,
    check_writable_file,
    note,
    parse_floats,
    parse_point,
    print_json,
    progress_bar,
    say,
    set_quiet,
    table_console,
    warn,
    write_output,
)
from uavho.errors import ConfigError, UavhoError
from uavho.planners import fixed_altitude_optima, optimal_objective, plan_stack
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
    heatmap: o.HeatmapFile = None,
    layers: o.Layers = None, start_h: o.StartH = None, goal_h: o.GoalH = None,
    out_path: o.Out = None, json_out: o.Json = False,
    quiet: o.Quiet = False,
) -> None:
    """Plan a trajectory and its serving cells; print its metrics and the gap to the optimum."""
    set_quiet(quiet)
    console = table_console(json_out=json_out, out_path=out_path)
    check_not_input(out_path, "--out", {"--heatmap": heatmap, "--scenario": scenario},
                    cache_dir)  # (first: an input is named as such, not as a file of a kind)
    check_writable_file(out_path)
    if layers is not None:
        check_stack_options(h, heatmap)
        check_layer_options(algorithm.value, association.value)
        problem = open_stack(scenario, parse_floats(layers, "--layers"), start_h, goal_h,
                             los.value, cache_dir, top_k, threshold, weights, start, goal)
        ev = plan_stack(problem.stack)
        optimum = None if ev.extra["budget"] == "infeasible" else ev.metrics.objective
        fixed = fixed_altitude_optima(problem.stack)
        ev.extra["fixed_altitude"] = [
            {"altitude_m": float(hm), "objective": f.metrics.objective,
             "handoffs": f.metrics.handoffs, "disconnectivity_pct": f.metrics.disconnectivity_pct,
             "battery_pct": f.metrics.battery_pct, "feasible": f.metrics.feasible}
            for hm, f in zip(problem.stack.altitudes_m, fixed)]
        record = app.run_record(app.stack_config(problem), ev, optimum=optimum, extra=ev.extra)
        console.print(_table(record))
        console.print(_fixed_table(record))
        write_output(out_path, record)
        if json_out:
            print_json(summary(record))
        return
    check_no_layer_ends(start_h, goal_h)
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
    gap = record["metrics"]["optimality_gap_pct"]
    if association.value != "strongest" and gap is not None and gap < -1e-9:
        warn(f"J lies below the optimum's (gap {gap:.2f} %): --association "
             f"{association.value} may serve any cell of the map, the optimum chooses among "
             f"the top K = {mission.top_k} of each point; a larger --top-k lets it choose among "
             "more cells")
    write_output(out_path, record)
    if json_out:
        print_json(summary(record))


def open_problem(scenario, h, los, heatmap, cache_dir, top_k, threshold, weights, start, goal):
    """Parse the map options and open the problem, with a progress bar for a build."""
    start_m = parse_point(start, "--start") if start is not None else None
    goal_m = parse_point(goal, "--goal") if goal is not None else None
    shown = settings.DEFAULT_ALTITUDE_M if h is None and heatmap is None else h
    label = "radio map" if shown is None else f"radio map h = {shown:g} m"
    with progress_bar(label) as update, _saying_what_is_cached(
            scenario, [] if heatmap is not None else [shown], los, cache_dir):
        problem = app.prepare(scenario, h, los_mode=los, heatmap_file=heatmap,
                              cache_dir=cache_dir, top_k=top_k, threshold_dbm=threshold,
                              weights=weights, start_m=start_m, goal_m=goal_m,
                              progress=lambda d, n: update(d, n), on_warning=warn)
    if problem.built:
        note(f"built and cached {problem.heatmap.path}")
    return problem


@contextlib.contextmanager
def _saying_what_is_cached(scenario, altitudes, los: str, cache_dir):
    """Ctrl-C or SIGTERM while the radio maps open (a build takes seconds to minutes): one line
    saying which maps are cached whole (the same command reads them) before the exit."""
    try:
        yield
    except KeyboardInterrupt:
        if altitudes:
            try:
                sc = app.scenario_of(scenario)
                done = [h for h in altitudes
                        if store.cache_path(sc, h, los, cache_dir).is_file()]
            except (UavhoError, OSError):  # (the scenario itself was still being read)
                done = []
            n = len(altitudes)
            what = "the radio map" if n == 1 else f"the {n} radio maps"
            say(f"interrupted while opening {what}: {len(done)} of {n} cached (h = "
                f"{', '.join(f'{h:g}' for h in done)} m); the same command reads "
                f"{'it' if n == 1 else 'them'}" + (" and builds the rest" if len(done) < n
                                                   else "")
                if done else f"interrupted while opening {what}: none was cached yet")
        raise


def check_stack_options(h, heatmap) -> None:
    """``--layers`` stacks the scenario's maps: refuse what does not go with it, before any map
    is opened."""
    if h is not None:
        raise ConfigError("--layers and --h are exclusive: give the altitudes of the stack with "
                          "--layers, or one altitude with --h")
    if heatmap is not None:
        raise ConfigError("--layers and --heatmap are exclusive: a stack is made of the "
                          "scenario's maps at the --layers altitudes")


def check_no_layer_ends(start_h, goal_h) -> None:
    """``--start-h`` / ``--goal-h`` without ``--layers`` are a mistake, not ignored."""
    for option, given in (("--start-h", start_h), ("--goal-h", goal_h)):
        if given is not None:
            raise ConfigError(f"{option} applies to a layer stack: give --layers too (or --h "
                              "alone for one altitude)")


def check_layer_options(algorithm: str, association: str) -> None:
    """``plan --layers`` plans the exact 3-D optimum: refuse the other planners' options."""
    if algorithm != "optimal":
        raise ConfigError(f"--layers applies to --algorithm optimal (the exact 3-D optimum), not "
                          f"{algorithm}")
    if association != "strongest":
        raise ConfigError(f"--association {association} applies to the baselines; optimal "
                          "chooses its own cells")


def open_stack(scenario, layers_m, start_h, goal_h, los, cache_dir, top_k, threshold, weights,
               start, goal):
    """Parse the stack options and open the 3-D problem, with a progress bar per map built."""
    if len(layers_m) < 2:  # as sweep --layers: one altitude is --h (the library takes it)
        raise ConfigError("--layers needs two or more altitudes (a stack of one layer is the "
                          "fixed altitude: give it with --h)")
    start_m = parse_point(start, "--start") if start is not None else None
    goal_m = parse_point(goal, "--goal") if goal is not None else None
    with progress_bar("radio maps") as update, _saying_what_is_cached(scenario, layers_m, los,
                                                                     cache_dir):
        problem = app.prepare_stack(scenario, layers_m, start_h=start_h, goal_h=goal_h,
                                    los_mode=los, cache_dir=cache_dir, top_k=top_k,
                                    threshold_dbm=threshold, weights=weights, start_m=start_m,
                                    goal_m=goal_m, progress=lambda d, n, h: update(
                                        d, n, f"h = {h:g} m"), on_warning=warn)
    for hm, built in zip(problem.heatmaps, problem.built):
        if built:
            note(f"built and cached {hm.path}")
    return problem


def summary(record: dict) -> dict:
    """The machine-readable summary of a run (``--json``): settings, status and metrics."""
    keys = ("algorithm", "status", "config", "metrics", "training")
    out = {k: record[k] for k in keys if record.get(k) is not None}
    if "layers" in record:  # a layer stack: how the path used the altitude
        alts = record["altitudes_m"]
        out["stack"] = {"take_off_m": alts[0], "landing_m": alts[-1],
                        "layer_changes": sum(a != b for a, b in zip(alts[:-1], alts[1:])),
                        "altitudes_flown_m": sorted(set(alts))}
        if "fixed_altitude" in record.get("extra", {}):
            out["stack"]["fixed_altitude"] = record["extra"]["fixed_altitude"]
    return out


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
    if c.get("layers_m"):
        h = "layers " + ",".join(f"{v:g}" for v in c["layers_m"]) + " m (" + ", ".join(
            f"{name} {_fmt_h(c[key])}" for name, key in (("take-off", "start_h"),
                                                         ("landing", "goal_h"))) + ")"
    else:
        h = f"h = {c['altitude_m']:g} m"
    return (f"{what} on {escape(str(where))}, {h}, T_th = "
            f"{c['threshold_dbm']:g} dBm, weights {c['w_en']:g},{c['w_sig']:g},{c['w_ho']:g}, "
            f"K = {c['top_k']}")


def _fmt_h(value) -> str:
    return value if isinstance(value, str) else f"{value:g} m"


def _fixed_table(record: dict) -> Table:
    """The exact optimum of every layer flown alone, for comparison with the 3-D optimum."""
    rows = record["extra"]["fixed_altitude"]
    best = min((r for r in rows if r["feasible"]),  # equal J: the one of less energy
               key=lambda r: (r["objective"], r["battery_pct"]), default=None)
    over = any(not r["feasible"] for r in rows)
    table = Table(title="fixed altitude (the exact optimum of each layer alone, taking off and "
                        "landing on it)")
    names = ["h [m]", "objective J", "handoffs", "disconnectivity [%]", "battery [%]"]
    for name in names + (["within E_A"] if over else []):
        table.add_column(escape(name), justify="right")
    for r in rows:
        mark = " (best)" if r is best else ""
        cells = [f"{r['altitude_m']:g}{mark}", _fmt(r["objective"]), _fmt(r["handoffs"]),
                 _fmt(r["disconnectivity_pct"]), _fmt(r["battery_pct"])]
        table.add_row(*cells, *(["yes" if r["feasible"] else "NO"] if over else []))
    if over:
        table.caption = ("NO: no path of that layer alone is within the energy budget (its row is "
                         "the path of least J, over the budget); (best): the least J within it")
    return table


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
    if "layers" in record:
        alts = record["altitudes_m"]
        rows[3:3] = [("layer changes", record["extra"]["layer_changes"]),
                     ("altitudes flown [m]", ",".join(f"{a:g}" for a in sorted(set(alts)))),
                     ("take-off, landing [m]", f"{alts[0]:g}, {alts[-1]:g}")]
        fixed = [r["objective"] for r in record["extra"]["fixed_altitude"] if r["feasible"]]
        rows.append(("best fixed-altitude J", min(fixed) if fixed else None))
        if fixed and m["objective"] is not None and min(fixed) < m["objective"]:
            # a fixed altitude the mission may not take off or land at: its J leaves out the
            # layer changes to and from it, which the 3-D path must fly
            table.caption = (f"the best fixed altitude's J is below this J: it takes off and "
                             f"lands on its own layer, while this mission takes off at "
                             f"{alts[0]:g} m and lands at {alts[-1]:g} m")
    for name, value in rows:
        table.add_row(escape(name), _fmt(value))
    return table
