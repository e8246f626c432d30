"""asv benchmarks of the Q-learning core (issue 4) on a seeded synthetic 150 x 150 map, K = 3.

Target on the 2-core machine: <= 40 ns per environment step after warm-up (>= 25 M steps/s, one
core), reported by ``track_steps_per_second``; ``time_chunk`` times a fixed number of steps;
``PurePython`` is the loop a user would otherwise write (expected >= 100x slower per step).
"""

from __future__ import annotations

import time

import numpy as np

from uavho.config import Weights
from uavho.mission import MOVE_COST, MOVE_DI, MOVE_DJ, build_mission
from uavho.rl import _kernels as K_
from uavho.rl.train import DEFAULT, build_tables, episode_args, initial_q, model_arrays, seed_rng


def synthetic_mission(grid=150, cells=64, seed=0, top_k=3):
    """A seeded map with smooth cells (log-distance from random sites + block shadowing) whose
    best-server coverage at -65 dBm is around 70 %, like the calibrated default maps."""
    rng = np.random.default_rng(seed)
    step = 20.0
    sites = rng.uniform(0, grid * step, size=(cells, 2))
    g = (np.arange(grid) + 0.5) * step
    x, y = np.meshgrid(g, g, indexing="ij")
    nb = grid // 5 + 1
    shadow = np.kron(rng.standard_normal((nb, nb, cells)), np.ones((5, 5, 1)))[:grid, :grid]
    rsrp = np.empty((grid, grid, cells), np.float32)
    for c in range(cells):
        d = np.hypot(x - sites[c, 0], y - sites[c, 1]) + 30.0
        rsrp[:, :, c] = 18.0 - 35.0 * np.log10(d) + 6.0 * shadow[:, :, c]
    side = grid * step  # warehouse and drop-off where the default scenario has them (3 km area)
    return build_mission(rsrp, step_m=step, altitude_m=80.0, top_k_cells=top_k,
                         weights=Weights(0.025, 0.9, 0.075), start_m=(0.1 * side, side / 6),
                         goal_m=(0.9 * side, side * 5 / 6))


def timed_chunk(t, cfg, q0, epsilon, episodes):
    """Run ``episodes`` episodes of the kernel at a fixed ε from the table ``q0`` (a fresh copy,
    seed 0, no replay or sweeps: the step alone): (steps, seconds in the kernel call; copying the
    table and allocating the arrays are not timed)."""
    q = q0.copy().reshape(-1)
    n1 = cfg.max_steps + 1
    counters = np.zeros(2, np.int64)
    args = (q, *episode_args(t, cfg.replace(epsilon_decay=0.0), np.array([epsilon])),
            episodes, seed_rng(0), np.zeros(episodes),
            np.zeros(episodes, np.int64), np.zeros(episodes, np.bool_), counters,
            np.zeros(n1, np.int64), np.zeros(n1, np.int64), np.zeros(n1, np.int64),
            np.zeros(n1, np.int64), np.array([-np.inf, 0.0, -1.0]), False,  # the step alone:
            np.zeros(n1, np.int64), np.zeros(n1), False,  # TrainDefaultPreset: the sweeps
            *model_arrays(q0, t, False))
    t0 = time.perf_counter()
    K_.train_episodes(*args)
    return int(counters[1]), time.perf_counter() - t0


def best_rate(t, cfg, q0, epsilon, episodes, runs=3):
    """The best of ``runs`` :func:`timed_chunk` runs, in steps per second."""
    best = 0.0
    for _ in range(runs):
        n, seconds = timed_chunk(t, cfg, q0, epsilon, episodes)
        best = max(best, n / seconds)
    return best


class _Chunk:
    """A fixed chunk of training steps from a fixed starting point (table, ε, RNG)."""

    def _prepare(self, state, epsilon, grid=150, top_k=3):
        self.m = synthetic_mission(grid=grid, top_k=top_k)
        self.cfg = DEFAULT.replace(state=state, replay="none", top_k=top_k)  # the step alone
        self.t = build_tables(self.m, state)
        self.q0 = initial_q(self.m, self.cfg, self.t)
        self.epsilon = epsilon
        self._run(10)  # warm the JIT (and load the cache)

    def _run(self, episodes):
        return timed_chunk(self.t, self.cfg, self.q0, self.epsilon, episodes)

    def _best_rate(self, episodes):
        return best_rate(self.t, self.cfg, self.q0, self.epsilon, episodes)


class TrainChunk(_Chunk):
    """200 episodes at a fixed ε (0.99: exploring; 0.3: mixed), default-preset settings."""

    params = [["position-cell", "position"], [0.99, 0.3]]
    param_names = ["state", "epsilon"]
    timeout = 120

    def setup(self, state, epsilon):
        self._prepare(state, epsilon)

    def time_chunk(self, state, epsilon):
        self._run(200)

    def track_steps_per_second(self, state, epsilon):
        return self._best_rate(200)

    track_steps_per_second.unit = "steps/s"

    def track_ns_per_step(self, state, epsilon):
        return 1e9 / self.track_steps_per_second(state, epsilon)

    track_ns_per_step.unit = "ns"


class StepCost(_Chunk):
    """The cost curve of the step: ns per step at J = 75 ... 600 and K = 1, 3, 5 (ε = 0.3,
    position-cell, no replay); measured, the step slows sharply from J = 300 at K >= 3, where
    the Q-table no longer fits the last-level cache."""

    params = [[75, 150, 300, 600], [1, 3, 5]]
    param_names = ["grid", "top_k"]
    timeout = 300

    def setup(self, grid, top_k):
        self._prepare("position-cell", 0.3, grid=grid, top_k=top_k)

    def track_ns_per_step(self, grid, top_k):
        return 1e9 / self._best_rate(100)

    track_ns_per_step.unit = "ns"


class TrainDefaultPreset:
    """A whole `default`-preset training run (until the greedy rollout settles) on the
    synthetic map."""

    timeout = 300
    number = 1
    repeat = 3

    def setup(self):
        from uavho.rl.train import train
        self.train = train
        self.m = synthetic_mission()
        train(self.m, DEFAULT.replace(episodes=5), seed=0)

    def time_train(self):
        self.train(self.m, DEFAULT, seed=0)


def python_steps(m, q, n_steps, epsilon, seed=0):
    """The plain-Python version of the same loop (3-D table indexing, np.argmax), for reference."""
    rng = np.random.default_rng(seed)
    grid, kk = m.grid_size, m.top_k
    w = m.weights
    q4 = q.reshape(grid, grid, kk, 8 * kk)
    i, j = m.start
    k = 0
    for _ in range(n_steps):
        a = int(rng.integers(8 * kk)) if rng.random() < epsilon else int(np.argmax(q4[i, j, k]))
        mv, k2 = divmod(a, kk)
        i2, j2 = i + MOVE_DI[mv], j + MOVE_DJ[mv]
        if not (0 <= i2 < grid and 0 <= j2 < grid):
            i2, j2 = i, j
        r = -w.w_en * MOVE_COST[mv] - w.w_sig * (m.top_rsrp[i2, j2, k2] < m.threshold_dbm) \
            - w.w_ho * (m.top_ids[i2, j2, k2] != m.top_ids[i, j, k])
        if (i2, j2) == m.goal:
            q4[i, j, k, a] = r
            i, j, k = m.start[0], m.start[1], 0
            continue
        q4[i, j, k, a] = r + q4[i2, j2, k2].max()
        i, j, k = i2, j2, k2


class PurePython:
    """2 000 steps of the pure-Python loop (compare per step with TrainChunk)."""

    timeout = 120

    def setup(self):
        self.m = synthetic_mission()
        self.q = initial_q(self.m, DEFAULT)

    def time_python_2000_steps(self):
        python_steps(self.m, self.q.copy(), 2000, 0.3)

    def track_ns_per_step(self):
        t0 = time.perf_counter()
        python_steps(self.m, self.q.copy(), 2000, 0.3)
        return 1e9 * (time.perf_counter() - t0) / 2000

    track_ns_per_step.unit = "ns"


class FirstCompile:
    """The first-ever import + compile of the kernels (an empty Numba cache), in a subprocess."""

    timeout = 600
    number = 1
    repeat = 1

    def timeraw_cold_compile(self):
        return """
import os, tempfile
os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp()
import numpy as np
from uavho.mission import build_mission
from uavho.rl.train import DEFAULT, train
rsrp = np.random.default_rng(0).normal(-65.0, 6.0, (30, 30, 8)).astype(np.float32)
m = build_mission(rsrp, step_m=20.0, altitude_m=80.0, start_m=(30.0, 30.0), goal_m=(570.0, 550.0))
train(m, DEFAULT.replace(episodes=5), seed=0)
"""
