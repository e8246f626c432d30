"""``uavho train`` and ``uavho rollout``: the Q-learning agent."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from uavho import app, interrupts, settings
from uavho.cli import options as o
from uavho.cli._common import (
    check_not_input,
    check_writable_file,
    err,
    exit_interrupted,
    note,
    parse_floats,
    print_json,
    progress_bar,
    set_quiet,
    sigterm_as_ctrl_c,
    table_console,
    write_output,
)
from uavho.cli.plan import (
    check_no_layer_ends,
    check_stack_options,
    open_problem,
    open_stack,
    summary,
    title,
)
from uavho.errors import ConfigError, DataError
from uavho.planners import optimal_objective, plan, plan_stack
from uavho.rl import qfile
from uavho.rl.train import (
    check_learnable,
    check_step_limit,
    episode_cap,
    proves_optimality,
    seed_rng,
)
from uavho.rl.train import preset as get_preset
from uavho.rl.train import rollout as greedy_rollout
from uavho.rl.train import train as run_training


def _opt(flag: str, help: str):
    return typer.Option(flag, help=help, show_default=False)


def train(
    weights: o.Weights = o.DEFAULTS["weights"], h: o.Altitude = None,
    threshold: o.Threshold = o.DEFAULTS["threshold"],
    preset: Annotated[o.Preset, typer.Option(
        "--preset", help="Hyperparameters: default (converges) or paper (the paper's literal "
                         "values).")] = o.Preset("default"),
    episodes: o.Episodes = None, seed: o.Seed = o.DEFAULTS["seed"],
    alpha: o.Alpha = None, discount: o.Discount = None, epsilon: o.Epsilon = None,
    epsilon_min: o.EpsilonMin = None, epsilon_decay: o.EpsilonDecay = None,
    max_steps: o.MaxSteps = None, top_k: o.TopK = o.DEFAULTS["top_k"], state: o.StateOpt = None,
    q_init: o.QInitOpt = None, replay: o.ReplayOpt = None,
    scenario: o.Scenario = o.DEFAULTS["scenario"], los: o.Los = o.DEFAULTS["los"],
    start: o.Start = None, goal: o.Goal = None, cache_dir: o.CacheDir = None,
    heatmap: o.HeatmapFile = None, layers: o.Layers = None, start_h: o.StartH = None,
    goal_h: o.GoalH = None, out_file: o.Out = None,
    save_q: Annotated[Optional[Path], _opt("--save-q", "Write the Q-table and its settings to "
                                           "this HDF5 file (replay it with uavho rollout).")
                      ] = None,
    json_out: o.Json = False, quiet: o.Quiet = False,
) -> None:
    """Train the Q-learning agent (trajectory + cell association, and with --layers the
    altitude) and report its policy."""
    set_quiet(quiet)
    console = table_console(json_out=json_out, out_path=out_file)
    config = get_preset(preset.value).replace(
        **settings.episodes_changes(episodes), top_k=top_k, **o.agent_changes(
            alpha, discount, epsilon, epsilon_min, epsilon_decay, max_steps, state, q_init,
            replay))
    seed_rng(seed)
    check_learnable(app.weights_of(weights))
    _check_outputs(out_file, save_q, {"--heatmap": heatmap, "--scenario": scenario}, cache_dir)
    run = {"seed": seed, "preset": preset.value, "agent": config.to_dict()}
    if layers is not None:
        check_stack_options(h, heatmap)
        problem = open_stack(scenario, parse_floats(layers, "--layers"), start_h, goal_h,
                             los.value, cache_dir, top_k, threshold, weights, start, goal)
        mission = problem.stack
        exact = plan_stack(mission)
        optimum = None if exact.extra["budget"] == "infeasible" else exact.metrics.objective
        run_config = app.stack_config(problem, algorithm="qlearning", **run)
    else:
        check_no_layer_ends(start_h, goal_h)
        problem = open_problem(scenario, h, los.value, heatmap, cache_dir, top_k, threshold,
                               weights, start, goal)
        mission = problem.mission
        exact = plan(mission, "optimal")
        optimum = None if exact.extra["budget"] == "infeasible" else exact.metrics.objective
        run_config = app.problem_config(problem, algorithm="qlearning", **run)
    binding = exact.extra["budget"] == "binding"  # the optimum needs the budget
    check_step_limit(mission, config)
    with sigterm_as_ctrl_c() as exit_code:
        result = _train(mission, config, seed, optimum, preset.value, binding)
        record = app.run_record(run_config, result.greedy.evaluation, optimum=optimum,
                                training=result, status=result.greedy.status)
        console.print(_table(record, best=result.best))
        console.print(_speed(result), soft_wrap=True)
        with interrupts.deferred():  # record and Q-table whole; a signal meanwhile acts after
            write_output(out_file, record)
            if save_q is not None:
                try:
                    qfile.save_q(save_q, result.q, run_config)
                except OSError as exc:
                    raise DataError(f"cannot write Q-table {str(save_q)!r}: "
                                    f"{exc.strerror or exc}") from None
                note(f"wrote Q-table {save_q}")
        if json_out:
            print_json(summary(record))
        if result.interrupted:  # what was learned is reported and saved, but training was cut
            exit_interrupted(exit_code())


def _check_outputs(out_file, save_q, inputs: dict, cache_dir=None) -> None:
    check_not_input(out_file, "--out", inputs, cache_dir)
    check_not_input(save_q, "--save-q", inputs, cache_dir)
    check_writable_file(out_file, "--out")
    if save_q is not None:
        check_writable_file(save_q, "--save-q", stdout_ok=False, kind="a uavho Q-table",
                            hdf5_format=qfile.FORMAT)
        if out_file is not None and Path(save_q).resolve() == Path(out_file).resolve():
            raise ConfigError(f"--out and --save-q name the same file {str(out_file)!r}; give "
                              "two files (run record and Q-table)")


def _train(mission, config, seed, optimum, preset: str, binding: bool = False):
    with progress_bar("training", total=config.episodes) as update:
        def progress(p):
            update(p["episodes"], p["total"],
                   info=f"eps {p['epsilon']:.3f}  return {p['mean_return']:.2f}  "
                        f"reached {100 * p['reached_share']:.0f}%")
        result = run_training(mission, config, seed=seed, progress=progress, optimum=optimum)
    if result.interrupted:
        err.print(f"interrupted after {result.episodes_done} of {result.episodes_allowed} "
                  "episodes; "
                  "reporting what was learned")
    for line in _warnings(config, result, preset, feasible=optimum is not None,
                          binding=binding):
        err.print(f"warning: {line}", markup=False)
    return result


def _warnings(config, result, preset: str, feasible: bool = True,
              binding: bool = False) -> list[str]:
    """What the user should know about a run that did not end on a proven optimum, and what to
    change."""
    provable = proves_optimality(config)
    why, fixes = [], []
    if result.greedy.status == "step-limit":
        fixes.append(f"raise --max-steps (now {config.max_steps})")
    if config.discount < 1.0:
        why.append(f"--discount {config.discount:g} < 1 optimises a discounted return, not J")
    if config.state != "position-cell":
        why.append("--state position is not Markov (the serving cell is hidden)")
    if config.alpha < 1.0:
        why.append(f"with --alpha {config.alpha:g} < 1 values never settle exactly")
    if preset != "default":
        fixes.append("--preset default")
    else:
        fixes += [f for bad, f in ((config.discount < 1.0, "--discount 1"),
                                   (config.state != "position-cell", "--state position-cell"),
                                   (config.alpha < 1.0, "--alpha 1")) if bad]
    auto = episode_cap(get_preset(preset).replace(stop="converged"), result.q.shape[0])
    # more episodes: with an early stop that can act, a larger cap keeps it (auto:N)
    more = (f"--episodes auto:{min(2 * result.episodes_allowed, int(settings.EPISODES.hi))}"
            if config.stop == "converged" and provable
            else f"--episodes {2 * result.episodes_done}")
    if result.interrupted:  # cut short: running what was asked for is the first thing to try
        fixes.insert(0, f"letting it run its {result.episodes_allowed} episodes")
    elif config.stop == "episodes" and provable and config.episodes < auto:
        fixes.append(f"--episodes auto (train until the greedy rollout settles, at most {auto} "
                     "episodes here)")
    elif preset == "default":  # the paper preset's rollout still loops after 50 000 episodes
        fixes.append(f"more episodes (e.g. {more})")
    caveat = f" ({'; '.join(why)})" if why else ""
    lines = []
    over_budget = result.greedy.reached and not result.greedy.evaluation.metrics.feasible
    gap = getattr(result.greedy.evaluation.metrics, "optimality_gap_pct", None)
    state = "(i, j, k)" if result.greedy.evaluation.layers is None else "(l, i, j, k)"
    if over_budget and not feasible:  # no path is within it: no planner can do better
        m = result.greedy.evaluation.metrics
        lines.append(f"the learned path exceeds the energy budget (battery {m.battery_pct:.1f} "
                     "%), and no path is within it (the exact planner finds none), so it gets "
                     "no optimality gap: raise the budget (uav.energy_budget_kj in the "
                     "scenario) or choose a nearer drop-off")
    elif over_budget:
        m = result.greedy.evaluation.metrics
        lines.append(f"the learned path exceeds the energy budget (battery {m.battery_pct:.1f} "
                     f"%), so it gets no optimality gap: Q-learning's state {state} does not "
                     "hold the energy spent, and where the budget binds it learns the path "
                     "that is best regardless of the budget; the best path within it is "
                     "uavho plan --algorithm optimal")
    elif not result.greedy.reached and not feasible:  # no training can help
        lines.append("the learned policy does not reach the drop-off, and no path does within "
                     "the energy budget (the exact planner finds none): raise the budget "
                     "(uav.energy_budget_kj in the scenario) or choose a nearer drop-off")
    elif not result.greedy.reached and binding:  # more episodes do not teach it the budget
        lines.append("the learned policy does not reach the drop-off within the energy budget, "
                     "which binds (the exact optimum needs it: uavho plan --algorithm optimal): "
                     f"Q-learning's state {state} does not hold the energy spent, so its "
                     "episodes end at the budget wherever they are, and more episodes are "
                     "unlikely to help; raise uav.energy_budget_kj in the scenario, or fly the "
                     "exact optimum")
    elif not result.greedy.reached:
        lines.append(f"the learned policy does not reach the drop-off (its greedy rollout ends "
                     f"in a {result.greedy.status}) after {result.episodes_done} episodes"
                     f"{caveat}; try {', or '.join(fixes)}")
    elif config.stop == "converged" and not provable and not result.interrupted:
        lines.append(f"--episodes auto stops early only when it can prove the rollout optimal, "
                     f"which needs --discount 1 and --state position-cell; here "
                     f"{'; '.join(why)}, so all {result.episodes_done} episodes ran and the "
                     f"rollout may not be optimal")
    elif not result.interrupted and not over_budget and not result.settled and (
            config.stop == "converged" or (gap is not None and gap > 1.0)):
        # not settled: say by how much it misses the optimum, when that is known
        off = (f": its J is {gap:.1f} % above the exact optimum's" if gap is not None and gap > 0
               else ", so it may not be optimal")
        allowed = (f"the {result.episodes_allowed} episodes allowed" if config.stop == "converged"
                   else f"{result.episodes_done} episodes")
        lines.append(f"the greedy rollout reaches the drop-off but had not settled after "
                     f"{allowed}{off}{caveat}; allow more (e.g. {more})")
    return lines


def _speed(result) -> str:
    ns = 1e9 * result.train_seconds / result.total_steps if result.total_steps else math.nan
    best = "-" if result.best_episode is None else result.best_episode
    stop = (" (stopped: the greedy rollout settled)" if result.converged_episode is not None
            else " (the greedy rollout is settled)" if result.settled else "")
    sweeps = (f", {result.planning_updates:,} model-sweep updates" if result.planning_updates
              else "")
    return (f"{result.episodes_done} episodes{stop}, {result.total_steps:,} steps{sweeps} in "
            f"{result.train_seconds:.2f} s ({ns:.1f} ns/step); final epsilon "
            f"{result.epsilon_final:.3f}; best episode {best}")


def rollout(
    qtable: Annotated[Path, typer.Argument(help="A Q-table written by uavho train --save-q.",
                                           metavar="QTABLE", show_default=False)],
    cache_dir: o.CacheDir = None,
    heatmap: Annotated[Optional[Path], _opt(
        "--heatmap", "The heatmap file the table was trained on, if it moved (its key must be "
                     "the recorded one).")] = None,
    out_file: o.Out = None, json_out: o.Json = False, quiet: o.Quiet = False,
) -> None:
    """Replay a saved policy greedily (no training) and print its metrics."""
    set_quiet(quiet)
    console = table_console(json_out=json_out, out_path=out_file)
    check_not_input(out_file, "--out", {"QTABLE": qtable, "--heatmap": heatmap}, cache_dir)
    agent, cfg, _ = qfile.read_q_config(qtable)  # the table itself once its size is known right
    recorded = cfg.get("heatmap_file") if heatmap is None else None  # the map it names
    check_not_input(out_file, "--out", {"(the table's heatmap file)": recorded
                                        if isinstance(recorded, str) else None}, cache_dir)
    check_writable_file(out_file, "--out")
    problem = qfile.problem_of(cfg, qtable, cache_dir=cache_dir, heatmap_file=heatmap)
    stacked = hasattr(problem, "stack")
    for hm, built in (zip(problem.heatmaps, problem.built) if stacked
                      else [(problem.heatmap, problem.built)]):
        if built:  # the table's map was missing from the cache: rebuilt (its key is checked)
            note(f"built and cached {hm.path}")
    mission = problem.stack if stacked else problem.mission  # a layer stack, or one mission
    q, agent, cfg = qfile.load_q(qtable, expect_rows=qfile.table_rows(mission, agent))
    if stacked:
        exact = plan_stack(mission)
        optimum = None if exact.extra["budget"] == "infeasible" else exact.metrics.objective
    else:
        optimum = optimal_objective(mission)
    r = greedy_rollout(mission, q, agent, optimum)
    record = app.run_record({**cfg, "algorithm": "qlearning"}, r.evaluation, optimum=optimum,
                            status=r.status, extra={"qtable": str(Path(qtable).resolve())})
    console.print(_table(record, best=None))
    write_output(out_file, record)
    if json_out:
        print_json(summary(record))


def _table(record: dict, best) -> Table:
    """The metrics, one row per metric and one column per policy (fits 80 columns)."""
    m = record["metrics"]
    c = record["config"]
    table = Table(title=title(record, f"Q-learning ({c.get('preset')} preset, seed "
                                      f"{c.get('seed')})"),
                  caption=None if m["optimal_objective"] is None else
                  f"exact optimum J_opt = {m['optimal_objective']:.4f}")
    table.add_column("metric")
    policies = [("greedy rollout", record["status"], m)]
    if best is not None or record.get("training") is not None:
        policies.append(("best episode", "reached" if best is not None else "none reached",
                         None if best is None else best.metrics.to_dict()))
    for name, _, _ in policies:
        table.add_column(name, justify="right")
    table.add_row("status", *[status for _, status, _ in policies])
    for label, key, fmt in _ROWS:
        table.add_row(escape(label), *["-" if d is None else fmt(d[key]) + (
            " (partial)" if key == "objective" and not d["reached"] else "")
            for _, _, d in policies])
    if not m["reached"]:  # a loop cut short has a small J because it went nowhere
        table.caption = ((table.caption + "; ") if table.caption else "") + (
            "partial: the metrics of a path that does not reach the drop-off are those of the "
            "path flown, not comparable with J_opt")
    if "layers" in record:  # a layer stack: how the policies used the altitude
        flown = [record["layers"], None if best is None else best.layers][:len(policies)]
        alts = [record["altitudes_m"], None if best is None else best.altitudes_m]
        table.add_row("layer changes", *["-" if f is None else str(int(np.count_nonzero(
            np.diff(f)))) for f in flown])
        table.add_row(escape("altitudes flown [m]"), *["-" if a is None else ",".join(
            f"{v:g}" for v in sorted(set(np.asarray(a).tolist()))) for a in alts[:len(flown)]])
        table.add_row(escape("take-off, landing [m]"), *["-" if a is None else
                                                        f"{a[0]:g}, {a[-1]:g}"
                                                        for a in alts[:len(flown)]])
    return table


def _gap(v) -> str:
    return "-" if v is None else f"{v:.2f}"


_ROWS = [("waypoints", "waypoints", str), ("handoffs", "handoffs", str),
         ("ping-pongs", "ping_pongs", str),
         ("disconnectivity [% of distance]", "disconnectivity_pct", lambda v: f"{v:.2f}"),
         ("outage [% of waypoints]", "outage_waypoints_pct", lambda v: f"{v:.2f}"),
         ("path length [m]", "path_length_m", lambda v: f"{v:.0f}"),
         ("energy [kJ]", "energy_kj", lambda v: f"{v:.1f}"),
         ("battery [%]", "battery_pct", lambda v: f"{v:.2f}"),
         ("feasible (energy budget)", "feasible", lambda v: "yes" if v else "NO"),
         ("objective J", "objective", lambda v: f"{v:.4f}"),
         ("optimality gap [%]", "optimality_gap_pct", _gap)]
