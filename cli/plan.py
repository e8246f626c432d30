"""``uavho plan``: a baseline planner or the exact optimum on one radio map (SPEC §6, §7, §9)."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from uavho.cli._common import check_writable_file, err, out, parse_point, progress_bar
from uavho import __version__, store
from uavho.config import Weights, check_altitude, check_threshold, load_scenario
from uavho.errors import ConfigError
from uavho.mission import mission_from_heatmap, snap_to_grid
from uavho.planners import check_algorithm, optimal_objective
from uavho.planners import plan as run_planner
from uavho.radio import check_los_mode


def plan(
    algorithm: str = typer.Option(..., "--algorithm", help="Planner: shortest (shortest path, "
                                  "strongest cell), rsrp (least disconnected distance, then "
                                  "shortest; strongest cell) or optimal (exact minimum of J "
                                  "over paths and top-K associations)."),
    h: float = typer.Option(None, "--h", help="UAV altitude in m (1.5 < h <= 300); required "
                            "unless --heatmap gives the map (and its altitude)."),
    threshold: float = typer.Option(-65.0, "--threshold", help="RSRP threshold T_th in dBm."),
    weights: str = typer.Option("0.025,0.9,0.075", "--weights", help="Reward weights "
                                "w_en,w_sig,w_ho: non-negative, summing to 1."),
    top_k: int = typer.Option(3, "--top-k", help="Candidate serving cells per point (K = M')."),
    start: str = typer.Option(None, "--start", help="Warehouse q_w as x,y in m (default: the "
                              "scenario's, 300,500 for leuven)."),
    goal: str = typer.Option(None, "--goal", help="Drop-off q_d as x,y in m (default: the "
                             "scenario's, 2700,2500 for leuven)."),
    scenario: str = typer.Option("leuven", "--scenario", help="Scenario preset name or a .toml "
                                 "file."),
    los: str = typer.Option("geometric", "--los", help="LoS/NLoS decision of the radio map: "
                            "geometric, expected or sampled."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Heatmap cache folder (default: "
                                   "$UAVHO_CACHE_DIR, else the user cache folder)."),
    heatmap: Path = typer.Option(None, "--heatmap", help="Use this heatmap file (built, or made "
                                 "by uavho import-heatmap) instead of building the scenario's "
                                 "map; the altitude is the file's. The scenario still gives the "
                                 "UAV and the default --start/--goal."),
    out_path: Path = typer.Option(None, "--out", help="Write the run as JSON (SPEC §9) to this "
                                  "file."),
) -> None:
    """Plan a trajectory and its serving cells, print the metrics of SPEC §7 and the gap to the
    exact optimum."""
    # validate everything before any map is loaded or built
    check_algorithm(algorithm)
    if heatmap is None and h is None:
        raise ConfigError("--h is required (the UAV altitude in m), unless --heatmap FILE gives "
                          "the map")
    altitude_m = check_altitude(h) if h is not None else None
    threshold_dbm = check_threshold(threshold)
    w = Weights.parse(weights)
    if top_k < 1:
        raise ConfigError(f"--top-k = {top_k} is not allowed: it must be at least 1")
    check_los_mode(los)
    if out_path is not None:
        check_writable_file(out_path)
    sc = load_scenario(scenario)
    start_m = parse_point(start, "--start") if start is not None else tuple(sc.warehouse_m)
    goal_m = parse_point(goal, "--goal") if goal is not None else tuple(sc.dropoff_m)
    if heatmap is not None:  # reading a file is cheap: validate against the file's grid
        hm = store.read_heatmap(heatmap)
        if altitude_m is not None and abs(altitude_m - hm.altitude_m) > 1e-9:
            raise ConfigError(f"--h {altitude_m:g} differs from the altitude of --heatmap "
                              f"{str(heatmap)!r} ({hm.altitude_m:g} m); drop --h")
        altitude_m = hm.altitude_m
        los = str(hm.attrs.get("los_mode", los))
        if top_k > hm.n_cells:
            raise ConfigError(f"--top-k = {top_k} is not allowed: the heatmap has only "
                              f"{hm.n_cells} cells")
        mission = mission_from_heatmap(hm, sc, top_k_cells=top_k, threshold_dbm=threshold_dbm,
                                       weights=w, start_m=start_m if start else None,
                                       goal_m=goal_m if goal else None)
    else:
        if top_k > sc.n_cells:
            raise ConfigError(f"--top-k = {top_k} is not allowed: scenario {sc.name!r} has only "
                              f"{sc.n_cells} cells")
        if snap_to_grid(start_m, sc.step_m, sc.grid_size, "--start") == \
                snap_to_grid(goal_m, sc.step_m, sc.grid_size, "--goal"):
            raise ConfigError(f"--start {start_m[0]:g},{start_m[1]:g} and --goal "
                              f"{goal_m[0]:g},{goal_m[1]:g} fall on the same grid point: they "
                              "must differ")
        folder = store.ensure_writable(store.resolve_cache_dir(cache_dir))

        with progress_bar(f"radio map h = {altitude_m:g} m") as update:
            hm, _ = store.load_or_build(sc, altitude_m, los, cache_dir=folder,
                                        progress=lambda d, n: update(d, n),
                                        on_warning=lambda m: err.print(f"warning: {m}"))
        mission = mission_from_heatmap(hm, sc, top_k_cells=top_k, threshold_dbm=threshold_dbm,
                                       weights=w, start_m=start_m, goal_m=goal_m)

    j_opt = None if algorithm == "optimal" else optimal_objective(mission)
    ev = run_planner(mission, algorithm, optimum=j_opt)
    if algorithm == "optimal" and ev.extra.get("budget") != "infeasible":
        j_opt = ev.metrics.objective

    config = {"algorithm": algorithm, "scenario": sc.name, "scenario_file": sc.source,
              "los_mode": los, "heatmap_file": None if heatmap is None else str(heatmap),
              "start_m": list(start_m), "goal_m": list(goal_m), "seed": None,
              "speed_mps": sc.uav.speed_mps, "energy_budget_kj": sc.uav.energy_budget_kj,
              "uavho_version": __version__, **mission.config()}
    out.print(_table(algorithm, config, ev, j_opt))
    if out_path is not None:
        record = {"algorithm": algorithm, "config": config,
                  "metrics": {**ev.metrics.to_dict(), "optimal_objective": j_opt},
                  **{k: v for k, v in ev.to_dict().items() if k != "metrics"},
                  "ranks": ev.ranks.tolist(), "extra": ev.extra}
        store.write_json(out_path, record)
        err.print(f"wrote {out_path}")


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


def _table(algorithm: str, config: dict, ev, j_opt: float | None) -> Table:
    m = ev.metrics
    where = Path(config["heatmap_file"]).name if config.get("heatmap_file") else config["scenario"]
    table = Table(title=f"{algorithm} on {escape(where)}, h = {config['altitude_m']:g} m, "
                        f"T_th = {config['threshold_dbm']:g} dBm, weights {config['w_en']:g},"
                        f"{config['w_sig']:g},{config['w_ho']:g}, K = {config['top_k']}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [("reached", m.reached), ("feasible (energy <= E_A)", m.feasible),
            ("waypoints", m.waypoints), ("handoffs", m.handoffs),
            ("disconnectivity [% of distance]", m.disconnectivity_pct),
            ("outage [% of waypoints]", m.outage_waypoints_pct),
            ("path length [m]", m.path_length_m), ("flight time [s]", m.flight_time_s),
            ("energy [kJ]", m.energy_kj), ("battery [%]", m.battery_pct),
            ("objective J", m.objective), ("optimal J", j_opt),
            ("optimality gap [%]", m.optimality_gap_pct)]
    if "budget" in ev.extra:
        rows.append(("energy budget", ev.extra["budget"]))
    for name, value in rows:
        table.add_row(escape(name), _fmt(value))
    return table
