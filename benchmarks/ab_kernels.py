"""The Q-learning step of another revision's kernels against this tree's, in one process.

This VM's speed drifts by up to 2x between processes, so two separate asv runs cannot resolve a
10 % change. Here the ``uavho`` package of ``REV`` (from git, unpacked under another name into a
temporary folder) and the working tree's are imported side by side and run interleaved on the
same missions, each revision's kernels on the tables its own ``uavho.rl.train`` builds:
``--reps`` runs of each, the best kept, the Q-tables and step counts asserted identical bit for
bit. Valid while ``train_episodes`` ends with the same run-state arguments (from ``n_episodes``
on) in both revisions.

    python -m benchmarks.ab_kernels main --reps 20
    python -m benchmarks.ab_kernels main --reps 7 --train   # whole training runs
"""

from __future__ import annotations

import argparse
import importlib
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_rl import synthetic_mission
from benchmarks.bench_stack import synthetic_stack

NEW = importlib.import_module("uavho.rl.train")


def load_revision(rev: str, root: Path, module: str = "rl._kernels", package: str = "abbase"):
    """Module ``uavho.<module>`` of git revision ``rev``, imported as ``<package>.<module>``.

    The revision's subpackage of ``module`` (``rl``, ``planners``) and ``_jit.py`` are unpacked
    from git under ``root``; every other module they import relatively (``..mission``, ...) is
    this tree's, so that both revisions see the same mission classes."""
    sub = module.split(".")[0]
    archive = subprocess.run(["git", "archive", rev, f"uavho/{sub}", "uavho/_jit.py"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
    pkg = root / package
    (root / "uavho").rename(pkg)
    (pkg / "__init__.py").write_text("")
    source = "\n".join(path.read_text() for path in (pkg / sub).glob("*.py"))
    names = set(re.findall(r"^\s*from \.\.(\w+) import", source, re.M))
    for group in re.findall(r"^\s*from \.\. import (.+)$", source, re.M):
        names |= {part.split(" as ")[0].strip() for part in group.split(",")}
    for name in names - {"_jit"}:
        sys.modules[f"{package}.{name}"] = importlib.import_module(f"uavho.{name}")
    sys.path.insert(0, str(root))
    return importlib.import_module(f"{package}.{module}")


def compare(mods, mission, episodes, reps, top_k=3):
    """Best ns per step of each revision's ``uavho.rl.train`` module (and its kernels) at
    ε = 0.3 and 0.99 (no replay, ε fixed)."""
    prepared = {}
    for key, train in mods.items():
        cfg = train.DEFAULT.replace(replay="none", top_k=top_k)
        t = train.build_tables(mission)
        prepared[key] = (cfg, t, train.initial_q(mission, cfg, t))

    def run(key, eps, n_ep):
        train = mods[key]
        cfg, t, q0 = prepared[key]
        n1 = cfg.max_steps + 1
        q = q0.copy().reshape(-1)
        counters = np.zeros(2, np.int64)
        args = train.episode_args(t, cfg.replace(epsilon_decay=0.0), np.array([eps]))
        tail = (n_ep, train.seed_rng(0), np.zeros(n_ep), np.zeros(n_ep, np.int64),
                np.zeros(n_ep, np.bool_), counters, np.zeros(n1, np.int64),
                np.zeros(n1, np.int64), np.zeros(n1, np.int64), np.zeros(n1, np.int64),
                np.array([-np.inf, 0.0, -1.0]), False, np.zeros(n1, np.int64), np.zeros(n1),
                False, *train.model_arrays(q0, t, False))
        t0 = time.perf_counter()
        train.K_.train_episodes(q, *args, *tail)
        return (time.perf_counter() - t0) / counters[1] * 1e9, q, int(counters[1])

    out = {}
    for eps in (0.3, 0.99):
        for key in mods:
            run(key, eps, 5)  # compile or load
        best = dict.fromkeys(mods, np.inf)
        for _ in range(reps):
            ref = None
            for key in mods:
                ns, q, steps = run(key, eps, episodes)
                ref = ref or (q, steps)
                assert steps == ref[1] and np.array_equal(q.view(np.uint32), ref[0].view(np.uint32))
                best[key] = min(best[key], ns)
        out[eps] = (best, prepared[key][1].n_actions, steps)
    return out


def compare_training(mods, mission, reps):
    """Best seconds of a whole ``default``-preset training run (seed 0: model sweeps, the stop
    rule and all) of each revision's ``uavho.rl.train``; the Q-tables asserted identical."""
    best, q = dict.fromkeys(mods, np.inf), {}
    for train in mods.values():
        train.train(mission, train.DEFAULT, seed=0)  # compile or load
    for _ in range(reps):
        for key, train in mods.items():
            t0 = time.perf_counter()
            res = train.train(mission, train.DEFAULT, seed=0)
            best[key] = min(best[key], time.perf_counter() - t0)
            q[key] = res.q.view(np.uint32)
        assert np.array_equal(*q.values())
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the git revision to compare with (e.g. main)")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--top-k", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=100, help="episodes per timed run")
    ap.add_argument("--train", action="store_true",
                    help="whole default-preset training runs on the default scenario's maps at "
                         "20 and 80 m (read from the map cache, or built) instead of the step")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        mods = {a.rev: load_revision(a.rev, Path(tmp), "rl.train"), "this tree": NEW}
        if a.train:
            from uavho.app import prepare  # reads (or builds) the default scenario's maps

            for h in (20.0, 80.0):
                old, new = compare_training(mods, prepare(altitude_m=h).mission, a.reps).values()
                print(f"default scenario, h = {h:g} m, a default-preset training run: {a.rev} "
                      f"{old * 1e3:.0f} ms, this tree {new * 1e3:.0f} ms ({new / old - 1:+.1%}), "
                      "the same Q-table", flush=True)
            return
        cases = [(f"150 x 150, K = {a.top_k}", synthetic_mission(top_k=a.top_k), a.top_k),
                 ("stack of 4 layers, K = 3", synthetic_stack(4), 3)]
        for name, mission, top_k in cases:
            for eps, (best, n_actions, steps) in compare(mods, mission, a.episodes, a.reps,
                                                         top_k).items():
                old, new = best.values()
                print(f"{name} (A = {n_actions}), eps {eps}: {steps} steps per run, "
                      f"{a.rev} {old:.1f} ns, this tree {new:.1f} ns ({new / old - 1:+.1%}), "
                      "the same Q-table", flush=True)


if __name__ == "__main__":
    main()
