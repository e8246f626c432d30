"""The exact search of another revision's planner kernels against this tree's, in one process.

As :mod:`benchmarks.ab_kernels` does for the learner: the ``uavho`` package of ``REV`` is
unpacked from git under another name and its ``uavho.planners._kernels`` imported beside the
working tree's; both run interleaved on the same stacks (synthetic 150 x 150 x 64 layers,
L = 1, 2, 4, take-off and landing at the lowest; with ``--leuven`` the default scenario's layers
from the map cache), the best of ``--reps`` kept, and the found paths' objectives asserted equal.
The arguments of ``optimal_search`` of both revisions are taken from this tree's
``uavho.planners._search_inputs`` (a revision before the layer heuristic gets none).

    python -m benchmarks.ab_planners main --reps 9 [--leuven]
"""

from __future__ import annotations

import argparse
import inspect
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.ab_kernels import load_revision
from benchmarks.bench_stack import synthetic_stack
from uavho.mission import MOVE_DI, MOVE_DJ
from uavho.planners import _kernels as NEW
from uavho.planners import _search_inputs
from uavho.stack import evaluate_stack


def search(mod, stack, arrays):
    """``mod.optimal_search`` on ``stack`` (unconstrained): its (path, layers, ranks, counts,
    labels)."""
    m0 = stack.base
    w = m0.weights
    (si, sj), (gi, gj) = m0.start, m0.goal
    params = inspect.signature(mod.optimal_search.py_func).parameters
    heuristic = (arrays["h_cost"], arrays["h_res"]) if "h_cost" in params else ()
    return mod.optimal_search(
        stack.top_ids, stack.covered(), si, sj, gi, gj, arrays["start_ok"], arrays["start_res"],
        arrays["goal_ok"], arrays["goal_res"], np.ascontiguousarray(arrays["up_cost"]),
        np.ascontiguousarray(arrays["down_cost"]), np.ascontiguousarray(arrays["up_res"]),
        np.ascontiguousarray(arrays["down_res"]), *heuristic, float(w.w_en), float(w.w_sig),
        float(w.w_ho), MOVE_DI, MOVE_DJ, np.inf, False)


def stacks(leuven: bool):
    if not leuven:
        for n in (1, 2, 4):
            yield f"synthetic, L = {n}", synthetic_stack(n)
        return
    from uavho.app import prepare_stack  # reads (or builds) the default scenario's maps

    for layers in ((20.0,), (20.0, 40.0), (20.0, 40.0, 80.0, 120.0)):
        yield f"leuven {', '.join(f'{h:g}' for h in layers)} m", prepare_stack(
            "leuven", layers).stack


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the git revision to compare with (e.g. main)")
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--leuven", action="store_true", help="the default scenario's layers")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = load_revision(a.rev, Path(tmp), "planners._kernels", "abplan")
        mods = {a.rev: old, "this tree": NEW}
        for name, stack in stacks(a.leuven):
            arrays = _search_inputs(stack)
            best, out = dict.fromkeys(mods, np.inf), {}
            for mod in mods.values():
                search(mod, stack, arrays)  # compile or load
            for _ in range(a.reps):
                for key, mod in mods.items():
                    t0 = time.perf_counter()
                    out[key] = search(mod, stack, arrays)
                    best[key] = min(best[key], time.perf_counter() - t0)
            objective = [evaluate_stack(stack, r[0], r[1], r[2]).metrics.objective
                         for r in out.values()]
            assert abs(objective[0] - objective[1]) <= 1e-9 * abs(objective[0]), objective
            (old, new), (lo, ln) = best.values(), (int(r[4]) for r in out.values())
            print(f"{name}: {a.rev} {old * 1e3:.1f} ms ({lo} labels), this tree "
                  f"{new * 1e3:.1f} ms ({ln} labels, {new / old - 1:+.0%}), J {objective[1]:.6f}",
                  flush=True)


if __name__ == "__main__":
    main()
