"""Slow, obvious reference versions of uavho's kernels (STYLE.md rule 9).

Each section belongs to one part of uavho; tests compare the fast kernels against these.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from uavho.mission import MOVE_COST, MOVE_DI, MOVE_DJ, MOVE_STEPS


# =========================================================================== Q-learning (uavho.rl)

_MASK64 = (1 << 64) - 1


class XorShift64Star:
    """xorshift64* in plain Python integers: the same stream as ``uavho.rl._kernels.rng_*``."""

    def __init__(self, state: int):
        self.state = int(state) & _MASK64

    def next(self) -> int:
        x = self.state
        x ^= x >> 12
        x ^= (x << 25) & _MASK64
        x ^= x >> 27
        self.state = x
        return (x * 0x2545F4914F6CDD1D) & _MASK64

    def uniform(self) -> float:
        return (self.next() >> 11) / 9007199254740992.0

    def below(self, n: int) -> int:
        return ((self.next() >> 32) * n) >> 32


def naive_q_learning(mission, q, *, episodes, alpha, beta, epsilon, epsilon_min, epsilon_decay,
                     max_steps, state, rng_state):
    """Algorithm 1 of the paper written out over the mission's 3-D tables, one step at a time.

    ``q`` is an (S, A) float32 table updated in place; returns (q, returns, steps, reached, eps).
    The state of ``state="position-cell"`` is (i, j, k) flattened as (i J + j) K + k; of
    ``state="position"`` it is (i, j). Ties in argmax go to the lowest action index (np.argmax).
    """
    rng = XorShift64Star(rng_state)
    grid, kk = mission.grid_size, mission.top_k
    w = mission.weights
    gi, gj = mission.goal
    eps = epsilon
    returns, steps, reached = [], [], []

    def sidx(i, j, k):
        return (i * grid + j) * kk + k if state == "position-cell" else i * grid + j

    for _ in range(episodes):
        i, j = mission.start
        k = 0
        ret, length, t, done = 0.0, 0.0, 0, False
        while t < max_steps:
            s = sidx(i, j, k)
            if rng.uniform() < eps:
                a = rng.below(8 * kk)
            else:
                a = int(np.argmax(q[s]))
            eps = max(epsilon_min, eps - epsilon_decay)
            m, k2 = divmod(a, kk)
            i2, j2 = i + int(MOVE_DI[m]), j + int(MOVE_DJ[m])
            if not (0 <= i2 < grid and 0 <= j2 < grid):
                i2, j2 = i, j
            below = float(mission.top_rsrp[i2, j2, k2]) < mission.threshold_dbm
            handoff = mission.top_ids[i2, j2, k2] != mission.top_ids[i, j, k]
            r = -(w.w_en * MOVE_COST[m]) + (-w.w_sig if below else 0.0)
            if handoff:
                r = r + -w.w_ho
            t += 1
            ret += r
            length += MOVE_STEPS[m] * mission.step_m
            old = float(q[s, a])
            if (i2, j2) == (gi, gj):
                q[s, a] = np.float32((1.0 - alpha) * old + alpha * r)
                done = True
                break
            s2 = sidx(i2, j2, k2)
            q[s, a] = np.float32((1.0 - alpha) * old + alpha * (r + beta * float(q[s2].max())))
            i, j, k = i2, j2, k2
            if length > mission.energy.max_path_m:
                break
        returns.append(ret)
        steps.append(t)
        reached.append(done)
    return q, np.array(returns), np.array(steps), np.array(reached), eps


def naive_optimal_objective(mission) -> float:
    """J_opt by Dijkstra on the product graph (i, j, k), edge cost −W ≥ 0 (SPEC §6 'optimal')."""
    grid, kk = mission.grid_size, mission.top_k
    w = mission.weights
    below = mission.top_rsrp.astype(np.float64) < mission.threshold_dbm
    si, sj = mission.start
    dist = {(si, sj, 0): 0.0}
    heap = [(0.0, si, sj, 0)]
    while heap:
        d, i, j, k = heapq.heappop(heap)
        if d > dist[(i, j, k)]:
            continue
        if (i, j) == tuple(mission.goal):
            return d
        for m in range(8):
            i2, j2 = i + int(MOVE_DI[m]), j + int(MOVE_DJ[m])
            if not (0 <= i2 < grid and 0 <= j2 < grid):
                continue
            for k2 in range(kk):
                c = (w.w_en * MOVE_COST[m] + w.w_sig * below[i2, j2, k2]
                     + w.w_ho * (mission.top_ids[i2, j2, k2] != mission.top_ids[i, j, k]))
                nd = d + c
                if nd < dist.get((i2, j2, k2), math.inf):
                    dist[(i2, j2, k2)] = nd
                    heapq.heappush(heap, (nd, i2, j2, k2))
    return math.inf
