"""Measure how fast three Q-learning agents find the optimum, and draw
``docs/img/sample-efficiency.png`` (docs/qlearning.md#efficiency).

    python docs/sample_efficiency.py [--jobs 2]

On the default scenario at the paper's four altitudes, T_th = -65 dBm, both paper weight sets and
seeds 0-4 (40 runs per agent) it trains

- ``previous default``: the default preset before the model sweeps (ε per action from 0.99 by
  2·10⁻⁷, 30 000 episodes, relaxed initial table, backward replay);
- ``default``: today's default preset (ε 0.02 → 0, model sweeps, stop once the greedy rollout has
  settled);
- ``paper``: the paper's literal preset (10 000 episodes);

and records per run the first episode whose return equals the exact optimum, the environment
steps up to it, and the steps of the whole run. It prints a markdown table and draws the figure.
The radio maps come from the heatmap cache (``$UAVHO_CACHE_DIR``) or are built there first.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

TARGET = Path(__file__).resolve().parent / "img" / "sample-efficiency.png"
ALTITUDES = (20.0, 40.0, 80.0, 120.0)
WEIGHTS = {"Prop. 1": (0.025, 0.9, 0.075), "Prop. 2": (0.04, 0.8, 0.16)}
SEEDS = range(5)
AGENTS = {
    "previous default": {"epsilon": 0.99, "epsilon_min": 0.01, "epsilon_decay": 2e-7,
                    "replay": "backward", "stop": "episodes"},
    "default": {},
    "paper": None,  # the paper preset itself
}


def _runs(task):
    """All seeds of one (agent, altitude, weights) cell."""
    agent, h, label = task
    from uavho import app
    from uavho.planners import optimal_objective
    from uavho.rl.train import DEFAULT, PAPER, train

    problem = app.prepare("leuven", h, weights=WEIGHTS[label])
    opt = optimal_objective(problem.mission)
    cfg = PAPER if AGENTS[agent] is None else DEFAULT.replace(**AGENTS[agent])
    out = []
    for seed in SEEDS:
        res = train(problem.mission, cfg, seed=seed, optimum=opt)
        c = res.curve
        hit = c.episode_reached & np.isclose(c.episode_return, -opt, rtol=1e-6, atol=1e-9)
        first = int(np.argmax(hit)) if hit.any() else None
        out.append({"agent": agent, "h": h, "weights": label, "seed": seed, "first": first,
                    "steps_to_first": None if first is None
                    else int(c.episode_steps[:first + 1].sum()),
                    "steps": res.total_steps, "episodes": res.episodes_done,
                    "gap": res.greedy.evaluation.metrics.optimality_gap_pct
                    if res.greedy.reached else None})
    return out


def _table(rows) -> str:
    lines = ["| agent | runs that reach J_opt in training | first optimal episode (median, max) "
             "| steps to it (median, max) | steps per run (median, max) | greedy rollout "
             "within 1 % |", "|---|---|---|---|---|---|"]
    for agent in AGENTS:
        rs = [r for r in rows if r["agent"] == agent]
        firsts = [r["first"] for r in rs if r["first"] is not None]
        to_first = [r["steps_to_first"] for r in rs if r["first"] is not None]
        steps = [r["steps"] for r in rs]
        ok = sum(r["gap"] is not None and r["gap"] <= 1.0 for r in rs)

        def mm(v, scale=1.0, fmt="{:,.0f}"):
            return "–" if not v else (fmt.format(np.median(v) / scale) + ", "
                                      + fmt.format(max(v) / scale))
        lines.append(f"| {agent} | {len(firsts)} of {len(rs)} | {mm(firsts)} | "
                     f"{mm(to_first, 1e6, '{:.2f} M')} | {mm(steps, 1e6, '{:.2f} M')} | "
                     f"{ok} of {len(rs)} |")
    return "\n".join(lines)


def _figure(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"previous default": "#999999", "default": "#009E73", "paper": "#CC79A7"}
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.9), constrained_layout=True)
    for ax, key, label in ((axes[0], "first", "first episode with the optimal return"),
                           (axes[1], "steps", "environment steps per run")):
        for a, agent in enumerate(AGENTS):
            rs = [r for r in rows if r["agent"] == agent]
            x = np.array([ALTITUDES.index(r["h"]) for r in rs], float)
            x += (a - 1) * 0.25 + np.array([0.03 * (r["seed"] - 2) for r in rs])
            y = [r[key] if r[key] is not None else np.nan for r in rs]
            never = [np.isnan(v) for v in y]
            ax.scatter(x[~np.array(never)], np.array(y)[~np.array(never)], s=12,
                       color=colours[agent], label=agent)
            if any(never) and key == "first":
                top = 3.2e4
                ax.scatter(x[np.array(never)], np.full(sum(never), top), marker="x", s=14,
                           color=colours[agent])
        if key == "first":
            ax.axhline(3500, color="k", lw=0.8, ls="--")
            ax.text(3.45, 3500 * 1.15, "paper: 3 500", ha="right", fontsize=8)
            ax.text(3.45, 3.2e4 * 0.75, "× never", ha="right", fontsize=8)
        else:
            ax.axhline(2e6, color="k", lw=0.8, ls="--")
            ax.text(3.45, 2e6 * 1.15, "target: 2 M", ha="right", fontsize=8)
        ax.set_yscale("log")
        ax.set_xticks(range(len(ALTITUDES)), [f"{h:g} m" for h in ALTITUDES])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="major")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3,
               fontsize=8, frameon=False)
    fig.suptitle("Q-learning on the default scenario, T_th = −65 dBm, both weight sets, "
                 "seeds 0–4", fontsize=10)
    TARGET.parent.mkdir(exist_ok=True)
    fig.savefig(TARGET, dpi=150, metadata={"Software": "uavho"})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    tasks = [(a, h, w) for a in AGENTS for h in ALTITUDES for w in WEIGHTS]
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        rows = [r for rs in pool.map(_runs, tasks) for r in rs]
    print(_table(rows))
    _figure(rows)
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
