"""asv benchmarks of altitude as a decision (docs/planners.md#stack, docs/qlearning.md#stack):
the exact 3-D optimum and the Q-learning core over a stack of L = 1, 2, 4 synthetic 150 x 150 x 64
layers. The claim held here: L layers cost about L times one layer, no more — in memory (the
tables and the Q-table) and in time per environment step.
"""

from __future__ import annotations

import time

import numpy as np

from uavho.config import PAPER_WEIGHTS
from uavho.mission import build_mission
from uavho.planners import plan_stack
from uavho.rl.train import DEFAULT, build_tables, initial_q, model_arrays
from uavho.rl.train import train as train_agent
from uavho.stack import stack_mission

from .bench_planners import STEP_M, synthetic_map
from .bench_rl import best_rate, timed_chunk

ALTITUDES_M = (20.0, 40.0, 80.0, 120.0)


def synthetic_stack(n_layers: int, start_h=20.0, goal_h=20.0):
    """L seeded synthetic layers (a different map per altitude), warehouse and drop-off as in
    bench_planners, take-off and landing at the lowest layer."""
    missions = [build_mission(synthetic_map(seed=layer), step_m=STEP_M, altitude_m=h,
                              weights=PAPER_WEIGHTS["Prop. 1"])
                for layer, h in enumerate(ALTITUDES_M[:n_layers])]
    return stack_mission(missions, start_h, goal_h)


class LayerStack:
    """The 3-D optimum, a default-preset training run, the step and the tables' memory at
    L = 1, 2, 4 layers."""

    params = [[1, 2, 4]]
    param_names = ["layers"]
    timeout = 300

    def setup(self, layers):
        self.stack = synthetic_stack(layers)
        plan_stack(self.stack)  # warm the JIT (and its on-disk cache)
        self.cfg = DEFAULT.replace(replay="none")  # the step alone, at a fixed ε
        self.t = build_tables(self.stack)
        self.q0 = initial_q(self.stack, self.cfg, self.t)
        self._run(5)

    def _run(self, episodes, epsilon=0.3):
        return timed_chunk(self.t, self.cfg, self.q0, epsilon, episodes)

    def time_optimal(self, layers):
        plan_stack(self.stack)

    def _over_one_layer(self, run, reps):
        """Best time of ``run(stack)`` on this stack over the same on one layer, the two run in
        turn (each run after the other, as in a sweep that moves from problem to problem: one
        layer's tables are then no longer in the cache either)."""
        one = synthetic_stack(1)
        best = [np.inf, np.inf]
        for _ in range(reps):
            for u, stack in enumerate((one, self.stack)):
                t0 = time.perf_counter()
                run(stack)
                best[u] = min(best[u], time.perf_counter() - t0)
        return best[1] / best[0]

    def track_optimal_over_one_layer(self, layers):
        """The exact 3-D optimum's time over one layer's (about L x is the target)."""
        return self._over_one_layer(plan_stack, 9)

    track_optimal_over_one_layer.unit = "x one layer"

    def track_train_over_one_layer(self, layers):
        """A default-preset training run's time over one layer's."""
        return self._over_one_layer(lambda stack: train_agent(stack, DEFAULT, seed=0), 5)

    track_train_over_one_layer.unit = "x one layer"

    def time_train_default(self, layers):
        train_agent(self.stack, DEFAULT, seed=0)

    def track_ns_per_step(self, layers):
        return 1e9 / best_rate(self.t, self.cfg, self.q0, 0.3, 100)

    track_ns_per_step.unit = "ns"

    def peakmem_tables(self, layers):
        t = build_tables(self.stack)
        q = initial_q(self.stack, DEFAULT, t)
        model_arrays(q, t, True)

    def track_table_mib(self, layers):
        """The Q-table, the tables and the model of the default preset, MiB (L x one layer's,
        x 10/8 for the climb and descend actions of a stack)."""
        t = build_tables(self.stack)
        q = initial_q(self.stack, DEFAULT, t)
        tables = [v for v in vars(t).values() if isinstance(v, np.ndarray)]
        return sum(a.nbytes for a in [q, *model_arrays(q, t, True), *tables]) / 2**20

    track_table_mib.unit = "MiB"
