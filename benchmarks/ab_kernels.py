"""The Q-learning step of another revision's kernels against this tree's, in one process.

This VM's speed drifts by up to 2x between processes, so two separate asv runs cannot resolve a
10 % change. Here the kernels module of ``REV`` (``uavho/rl/_kernels.py`` and ``uavho/_jit.py``
from git, copied into a temporary package) and the working tree's are imported side by side and
run interleaved on the same tables: ``--reps`` runs of each, the best kept, the Q-tables and
step counts asserted identical bit for bit. Only valid while ``train_episodes`` keeps the same
arguments in both revisions.

    python -m benchmarks.ab_kernels main --reps 20
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_rl import synthetic_mission
from benchmarks.bench_stack import synthetic_stack
from uavho.rl import _kernels as NEW
from uavho.rl.train import DEFAULT, build_tables, episode_args, initial_q, model_arrays, seed_rng


def load_revision(rev: str, root: Path, kernels: str = "rl", package: str = "abbase"):
    """The kernels module ``uavho/<kernels>/_kernels.py`` of git revision ``rev`` (with the
    ``_jit.py`` it imports) as package ``package`` under ``root``."""
    pkg = root / package
    (pkg / kernels).mkdir(parents=True)
    for path in ("_jit.py", f"{kernels}/_kernels.py"):
        text = subprocess.run(["git", "show", f"{rev}:uavho/{path}"], check=True,
                              capture_output=True, text=True).stdout
        (pkg / path).write_text(text)
    (pkg / "__init__.py").write_text("")
    (pkg / kernels / "__init__.py").write_text("")
    sys.path.insert(0, str(root))
    return importlib.import_module(f"{package}.{kernels}._kernels")


def compare(mods, mission, episodes, reps, top_k=3):
    """Best ns per step of each module at ε = 0.3 and 0.99 (no replay, ε fixed)."""
    cfg = DEFAULT.replace(replay="none", top_k=top_k)
    t = build_tables(mission)
    q0 = initial_q(mission, cfg, t)
    n1 = cfg.max_steps + 1

    def run(mod, eps, n_ep):
        q = q0.copy().reshape(-1)
        counters = np.zeros(2, np.int64)
        args = episode_args(t, cfg.replace(epsilon_decay=0.0), np.array([eps]))
        tail = (n_ep, seed_rng(0), np.zeros(n_ep), np.zeros(n_ep, np.int64),
                np.zeros(n_ep, np.bool_), counters, np.zeros(n1, np.int64),
                np.zeros(n1, np.int64), np.zeros(n1, np.int64), np.zeros(n1, np.int64),
                np.array([-np.inf, 0.0, -1.0]), False, np.zeros(n1, np.int64), np.zeros(n1),
                False, *model_arrays(q0, t, False))
        t0 = time.perf_counter()
        mod.train_episodes(q, *args, *tail)
        return (time.perf_counter() - t0) / counters[1] * 1e9, q, int(counters[1])

    out = {}
    for eps in (0.3, 0.99):
        for mod in mods.values():
            run(mod, eps, 5)  # compile or load
        best = dict.fromkeys(mods, np.inf)
        for _ in range(reps):
            ref = None
            for key, mod in mods.items():
                ns, q, steps = run(mod, eps, episodes)
                ref = ref or (q, steps)
                assert steps == ref[1] and np.array_equal(q.view(np.uint32), ref[0].view(np.uint32))
                best[key] = min(best[key], ns)
        out[eps] = (best, t.n_actions, steps)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the git revision to compare with (e.g. main)")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--top-k", type=int, default=3)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        mods = {a.rev: load_revision(a.rev, Path(tmp)), "this tree": NEW}
        cases = [(f"150 x 150, K = {a.top_k}", synthetic_mission(top_k=a.top_k), a.top_k),
                 ("stack of 4 layers, K = 3", synthetic_stack(4), 3)]
        for name, mission, top_k in cases:
            for eps, (best, n_actions, steps) in compare(mods, mission, 100, a.reps,
                                                         top_k).items():
                old, new = best.values()
                print(f"{name} (A = {n_actions}), eps {eps}: {steps} steps per run, "
                      f"{a.rev} {old:.1f} ns, this tree {new:.1f} ns ({new / old - 1:+.1%}), "
                      "the same Q-table", flush=True)


if __name__ == "__main__":
    main()
