"""``uavho train`` and ``uavho rollout``: the Q-learning agent (SPEC §5, §9, §10)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from uavho.cli._common import check_writable_file, err, out, parse_point, progress_bar
from uavho.config import Weights, check_altitude, check_threshold, load_scenario
from uavho.errors import ConfigError, DataError
from uavho.store import write_json

_STATE_HELP = "Agent state: position-cell (i, j, serving rank; Markov) or position (the paper's " \
              "J x J x 8M' table)."


def train(
    weights: str = typer.Option(..., "--weights", help="Reward weights w_en,w_sig,w_ho "
                                "(non-negative, sum 1), e.g. 0.025,0.9,0.075 (Prop. 1) or "
                                "0.04,0.8,0.16 (Prop. 2)."),
    h: float = typer.Option(None, "--h", help="UAV altitude in m (1.5 < h <= 300) [80; with "
                            "--heatmap: the file's]."),
    threshold: float = typer.Option(-65.0, "--threshold", help="RSRP threshold T_th in dBm."),
    preset: str = typer.Option("default", "--preset", help="Hyperparameter preset: default "
                               "(converges) or paper (the paper's literal values)."),
    episodes: int = typer.Option(None, "--episodes", help="Training episodes [preset: 30000 "
                                 "default, 10000 paper]."),
    seed: int = typer.Option(0, "--seed", help="Master seed (same seed => identical results)."),
    alpha: float = typer.Option(None, "--alpha", help="Learning rate alpha in (0, 1] [preset]."),
    discount: float = typer.Option(None, "--discount", help="Discount beta in [0, 1] [preset]."),
    epsilon: float = typer.Option(None, "--epsilon", help="Initial exploration rate in [0, 1] "
                                  "[preset: 0.99]."),
    epsilon_min: float = typer.Option(None, "--epsilon-min", help="Floor of epsilon [0.01]."),
    epsilon_decay: float = typer.Option(None, "--epsilon-decay", help="Subtracted from epsilon "
                                        "after every action [preset]."),
    max_steps: int = typer.Option(None, "--max-steps", help="Step limit per episode [2000]."),
    top_k: int = typer.Option(None, "--top-k", help="Candidate cells per point K (8K actions) "
                              "[3]."),
    state: str = typer.Option(None, "--state", help=_STATE_HELP + " [position-cell]"),
    q_init: str = typer.Option(None, "--q-init", help="Initial Q-table: zero (paper) or octile "
                               "(admissible heuristic, default)."),
    scenario: str = typer.Option("leuven", "--scenario", help="Scenario preset name or .toml."),
    los: str = typer.Option("geometric", "--los", help="LoS mode: geometric, expected, sampled."),
    start: str = typer.Option(None, "--start", help="Warehouse x,y in m [scenario's]."),
    goal: str = typer.Option(None, "--goal", help="Drop-off x,y in m [scenario's]."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Heatmap cache folder."),
    heatmap: Path = typer.Option(None, "--heatmap", help="Train on this heatmap file (built, or "
                                 "made by uavho import-heatmap) instead of the scenario's map; "
                                 "the altitude is the file's. The scenario still gives the UAV "
                                 "and the default --start/--goal."),
    out_file: Path = typer.Option(None, "--out", help="Write the run JSON (SPEC §9) here."),
    save_q: Path = typer.Option(None, "--save-q", help="Write the Q-table and its config to "
                                "this HDF5 file (replay it with uavho rollout)."),
) -> None:
    """Train the Q-learning agent (trajectory + cell association) and report its policy."""
    from uavho.radio import check_los_mode
    from uavho.rl.train import preset as get_preset
    from uavho.rl.train import seed_rng

    # ---- validate everything before any work
    w = Weights.parse(weights)
    h = check_altitude(h) if h is not None else (None if heatmap is not None else 80.0)
    threshold = check_threshold(threshold)
    config = get_preset(preset).replace(
        episodes=episodes, alpha=alpha, discount=discount, epsilon=epsilon,
        epsilon_min=epsilon_min, epsilon_decay=epsilon_decay, max_steps=max_steps, top_k=top_k,
        state=state, q_init=q_init)
    seed_rng(seed)
    check_los_mode(los)
    start_m = parse_point(start, "--start") if start is not None else None
    goal_m = parse_point(goal, "--goal") if goal is not None else None
    if out_file is not None:
        check_writable_file(out_file, "--out")
    if save_q is not None:
        check_writable_file(save_q, "--save-q")
        if out_file is not None and Path(save_q).resolve() == Path(out_file).resolve():
            raise ConfigError(f"--out and --save-q name the same file {str(out_file)!r}; give "
                              "two files (run JSON and Q-table)")
    sc = load_scenario(scenario)

    hm = None
    if heatmap is not None:
        from uavho.store import read_heatmap
        hm = read_heatmap(heatmap)
        if h is not None and abs(h - hm.altitude_m) > 1e-9:
            raise ConfigError(f"--h {h:g} differs from the altitude of --heatmap "
                              f"{str(heatmap)!r} ({hm.altitude_m:g} m); drop --h")
        h = hm.altitude_m
        los = str(hm.attrs.get("los_mode", los))
    mission = _mission(sc, h, los, cache_dir, config.top_k, threshold, w, start_m, goal_m, hm)
    optimum = _optimum(mission)

    from uavho.rl import train as run_training

    t0 = time.perf_counter()
    with progress_bar("training", total=config.episodes) as update:
        def progress(p):
            update(p["episodes"], info=f"eps {p['epsilon']:.3f}  return {p['mean_return']:.2f}  "
                                       f"reached {100 * p['reached_share']:.0f}%")
        result = run_training(mission, config, seed=seed, progress=progress, optimum=optimum)
    wall = time.perf_counter() - t0
    if result.interrupted:
        err.print(f"interrupted after {result.episodes_done} of {config.episodes} episodes; "
                  "reporting what was learned")

    scenario_ref = str(Path(scenario).resolve()) if scenario.endswith(".toml") else scenario
    run_config = {**result.config_dict(mission), "scenario": scenario_ref,
                  "scenario_name": sc.name, "los_mode": los, "preset": preset,
                  "heatmap_file": None if heatmap is None else str(Path(heatmap).resolve())}
    _render(mission, result.greedy, result.best, optimum,
            title=f"Q-learning ({preset} preset, {config.state}), h = {h:g} m, weights {w.text}, "
                  f"seed {seed}")
    out.print(f"{result.episodes_done} episodes, {result.total_steps:,} steps in "
              f"{result.train_seconds:.2f} s ({result.steps_per_second / 1e6:.1f} M steps/s, "
              f"{_ns(result):.1f} ns/step); wall {wall:.2f} s; final epsilon "
              f"{result.epsilon_final:.3f}; best episode "
              f"{'-' if result.best_episode is None else result.best_episode}")

    if out_file is not None:
        doc = {"algorithm": "qlearning", "config": run_config,
               **result.greedy.evaluation.to_dict(),
               "rollout_status": result.greedy.status, "optimum": optimum,
               "learning_curve": {"episode_return": result.curve.to_dict()["episode_return"],
                                  "episode_steps": result.curve.to_dict()["episode_steps"],
                                  "episode_reached": result.curve.to_dict()["episode_reached"]},
               "episodes_done": result.episodes_done, "interrupted": result.interrupted,
               "total_steps": result.total_steps, "train_seconds": result.train_seconds,
               "steps_per_second": result.steps_per_second,
               "best_episode": None if result.best is None else
               {**result.best.to_dict(), "episode": result.best_episode}}
        write_json(out_file, doc)
        err.print(f"wrote {out_file}")
    if save_q is not None:
        from uavho.rl.qfile import save_q as write_q
        write_q(save_q, result.q, run_config)
        err.print(f"wrote {save_q}")


def rollout(
    qfile: Path = typer.Argument(..., help="A Q-table written by uavho train --save-q."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Heatmap cache folder."),
    out_file: Path = typer.Option(None, "--out", help="Write the run JSON of the rollout here."),
) -> None:
    """Replay a saved policy greedily (no training) and print its metrics."""
    from uavho.rl.qfile import load_q
    from uavho.rl.train import rollout as greedy

    if out_file is not None:
        check_writable_file(out_file, "--out")
    q, agent, cfg = load_q(qfile)
    try:
        sc = load_scenario(cfg["scenario"])
        w = Weights(cfg["w_en"], cfg["w_sig"], cfg["w_ho"])
        hm, origin = None, (0.0, 0.0)
        if cfg.get("heatmap_file"):  # trained on a given heatmap file: replay on the same file
            from uavho.mission import heatmap_origin
            from uavho.store import read_heatmap
            hm = read_heatmap(cfg["heatmap_file"])
            origin = heatmap_origin(hm)
        start_m = [o + (v + 0.5) * cfg["step_m"] for o, v in zip(origin, cfg["start"])]
        goal_m = [o + (v + 0.5) * cfg["step_m"] for o, v in zip(origin, cfg["goal"])]
        mission = _mission(sc, cfg["altitude_m"], cfg["los_mode"], cache_dir, agent.top_k,
                           cfg["threshold_dbm"], w, start_m, goal_m, hm)
    except KeyError as exc:
        raise DataError(f"Q-table file {str(qfile)!r} lacks the setting {exc.args[0]!r}") from None
    if mission.heatmap_key != cfg.get("heatmap_key"):
        raise DataError(f"the radio map of Q-table file {str(qfile)!r} is no longer the one it was "
                        "trained on (the scenario or heatmap file changed); retrain it")
    optimum = _optimum(mission)
    r = greedy(mission, q, agent, optimum)
    _render(mission, r, None, optimum, show_best=False,
            title=f"rollout of {qfile} (h = {cfg['altitude_m']:g} m, weights {w.text}, seed "
                  f"{cfg.get('seed')})")
    if out_file is not None:
        write_json(out_file, {"algorithm": "qlearning", "config": cfg, **r.evaluation.to_dict(),
                              "rollout_status": r.status, "optimum": optimum})
        err.print(f"wrote {out_file}")


# --------------------------------------------------------------------------- helpers


def _mission(sc, h, los, cache_dir, top_k, threshold, w, start_m, goal_m, hm=None):
    """The mission on heatmap ``hm`` (a given file) or, when None, the scenario's cached map."""
    from uavho.mission import mission_from_heatmap
    from uavho.store import load_or_build

    if hm is None:
        with progress_bar(f"radio map h = {h:g} m") as update:
            hm, _ = load_or_build(sc, h, los, cache_dir=cache_dir,
                                  progress=lambda d, n: update(d, n),
                                  on_warning=lambda m: err.print(f"warning: {m}"))
    mission = mission_from_heatmap(hm, sc, top_k_cells=top_k, threshold_dbm=threshold,
                                   weights=w, start_m=start_m, goal_m=goal_m)
    if mission.top_k != top_k:
        raise ConfigError(f"--top-k {top_k} is not allowed: the scenario has only "
                          f"{mission.top_k} cells")
    return mission


def _optimum(mission):
    """J_opt from the exact planner when it is available (the planners package), else None."""
    try:
        from uavho.planners import optimal_objective
    except ImportError:
        return None
    return optimal_objective(mission)


def _ns(result) -> float:
    return 1e9 * result.train_seconds / result.total_steps if result.total_steps else math.nan


def _render(mission, greedy, best, optimum, title: str, show_best: bool = True) -> None:
    """The SPEC §7 metrics, one row per metric and one column per policy (fits 80 columns)."""
    table = Table(title=title, caption=None if optimum is None else
                  f"exact optimum J_opt = {optimum:.4f}")
    table.add_column("metric")
    policies = [("greedy rollout", greedy.status, greedy.evaluation.metrics)]
    if show_best:
        policies.append(("best episode", "reached" if best is not None else "none reached",
                         None if best is None else best.metrics))
    for name, _, _ in policies:
        table.add_column(name, justify="right")

    def each(fn):
        return ["-" if m is None else fn(m) for _, _, m in policies]

    def row(label, *cells):  # labels hold brackets: not Rich markup
        table.add_row(escape(label), *cells)

    row("status", *[status for _, status, _ in policies])
    row("waypoints", *each(lambda m: str(m.waypoints)))
    row("handoffs", *each(lambda m: str(m.handoffs)))
    row("disconnectivity [% of distance]", *each(lambda m: f"{m.disconnectivity_pct:.2f}"))
    row("outage [% of waypoints]", *each(lambda m: f"{m.outage_waypoints_pct:.2f}"))
    row("path length [m]", *each(lambda m: f"{m.path_length_m:.0f}"))
    row("energy [kJ]", *each(lambda m: f"{m.energy_kj:.1f}"))
    row("battery [%]", *each(lambda m: f"{m.battery_pct:.2f}"))
    row("feasible (energy budget)", *each(lambda m: "yes" if m.feasible else "NO"))
    row("objective J", *each(lambda m: f"{m.objective:.4f}"))
    row("optimality gap [%]", *each(
        lambda m: "-" if m.optimality_gap_pct is None else f"{m.optimality_gap_pct:.2f}"))
    out.print(table)


