"""Slow, obvious reference versions of uavho's kernels, for the tests to compare against.

Each function is written straight from the formula it implements (docs/), in plain
Python, without any of the kernels' shortcuts.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import math

# =========================================================================== radio (docs/radio.md)


def element_gain(zenith, az, g_max=8.0, th3=65.0, ph3=65.0, sla=30.0, amax=30.0):
    """TR 38.901 Table 7.3-1."""
    a_v = -min(12 * ((zenith - 90) / th3) ** 2, sla)
    a_h = -min(12 * (az / ph3) ** 2, amax)
    return g_max - min(-(a_v + a_h), amax)


def array_factor(elev_rad, tilt_deg, n, spacing):
    """|Σ_m w_m v_m|² in dB, summed explicitly over the elements (TR 36.873 §7.1)."""
    theta = math.pi / 2 - elev_rad  # zenith angle
    theta_tilt = math.pi / 2 + math.radians(tilt_deg)
    total = 0j
    for m in range(n):
        v = complex(math.cos(2 * math.pi * m * spacing * math.cos(theta)),
                    math.sin(2 * math.pi * m * spacing * math.cos(theta)))
        w = complex(math.cos(-2 * math.pi * m * spacing * math.cos(theta_tilt)),
                    math.sin(-2 * math.pi * m * spacing * math.cos(theta_tilt))) / math.sqrt(n)
        total += w * v
    return 10 * math.log10(max(abs(total) ** 2, 1e-6))


def bs_gain(dx, dy, dz, azimuth, tilt, n=8, spacing=0.5, **element):
    d2 = math.hypot(dx, dy)
    elev = math.atan2(dz, d2)
    az = math.degrees(math.atan2(dy, dx)) - azimuth
    while az > 180:
        az -= 360
    while az < -180:
        az += 360
    zen = 90 - math.degrees(elev)
    return element_gain(zen, az, **element) + array_factor(elev, tilt, n, spacing)


def p_los(d2, h):
    """TR 36.777 Table B-1, UMa-AV; TR 38.901 UMa for h <= 22.5 m."""
    if h <= 22.5:
        if d2 <= 18:
            return 1.0
        c = 0.0 if h <= 13 else ((h - 13) / 10) ** 1.5
        return min((18 / d2 + math.exp(-d2 / 63) * (1 - 18 / d2)) * (
            1 + c * 5 / 4 * (d2 / 100) ** 3 * math.exp(-d2 / 150)), 1.0)  # a probability
    if h > 100:
        return 1.0
    d1 = max(460 * math.log10(h) - 700, 18)
    p1 = 4300 * math.log10(h) - 3800
    return 1.0 if d2 <= d1 else d1 / d2 + math.exp(-d2 / p1) * (1 - d1 / d2)


def pathloss(d2, d3, h, h_bs, fc_ghz, los):
    """TR 36.777 Table B-2 UMa-AV (h > 22.5 m), TR 38.901 UMa otherwise; NLoS >= LoS."""
    if h > 22.5:
        pl_l = 28 + 22 * math.log10(d3) + 20 * math.log10(fc_ghz)
        pl_n = -17.5 + (46 - 7 * math.log10(h)) * math.log10(d3) + 20 * math.log10(
            40 * math.pi * fc_ghz / 3)
    else:
        bp = 4 * (h_bs - 1) * (h - 1) * fc_ghz * 1e9 / 3e8
        if d2 <= bp:
            pl_l = 28 + 22 * math.log10(d3) + 20 * math.log10(fc_ghz)
        else:
            pl_l = (28 + 40 * math.log10(d3) + 20 * math.log10(fc_ghz)
                    - 9 * math.log10(bp ** 2 + (h_bs - h) ** 2))
        pl_n = 13.54 + 39.08 * math.log10(d3) + 20 * math.log10(fc_ghz) - 0.6 * (h - 1.5)
    return pl_l if los else max(pl_l, pl_n)


def blocked(p0, p1, raster, res):
    """Walk the segment p0→p1 in small steps; blocked if a roof is at or above it (skipping the
    pixels of both ends)."""
    (x0, y0, z0), (x1, y1, z1) = p0, p1
    d = math.hypot(x1 - x0, y1 - y0)
    n = int(d / (0.5 * res)) + 1
    if n < 2:
        return False
    end_a = (int(x0 / res), int(y0 / res))
    end_b = (int(x1 / res), int(y1 / res))
    for s in range(1, n):
        t = s / n
        x, y, z = x0 + t * (x1 - x0), y0 + t * (y1 - y0), z0 + t * (z1 - z0)
        pix = (int(x / res), int(y / res))
        if pix in (end_a, end_b):
            continue
        if 0 <= pix[0] < raster.shape[0] and 0 <= pix[1] < raster.shape[1]:
            if raster[pix] >= z:
                return True
    return False


# ================================= mission metrics and planners (docs/planners.md, docs/metrics.md)

#: The moves of docs/qlearning.md#mdp in uavho's order E, W, N, S, NE, NW, SE, SW, restated here
#: on purpose.
NAIVE_MOVES = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)]
SQ2 = math.sqrt(2.0)


def naive_metrics(mission, trajectory, ranks) -> dict:
    """docs/metrics.md#definitions metrics of a trajectory with plain Python loops."""
    traj = [tuple(int(v) for v in p) for p in trajectory]
    ranks = [int(k) for k in ranks]
    thr = mission.threshold_dbm
    cells = [int(mission.top_ids[i, j, k]) for (i, j), k in zip(traj, ranks)]
    rsrp = [float(mission.top_rsrp[i, j, k]) for (i, j), k in zip(traj, ranks)]
    handoffs = 0
    total = disc = objective = 0.0
    w = mission.weights
    for t in range(len(traj) - 1):
        dx = abs(traj[t + 1][0] - traj[t][0])
        dy = abs(traj[t + 1][1] - traj[t][1])
        d = mission.step_m * (SQ2 if dx + dy == 2 else (1.0 if dx + dy == 1 else 0.0))
        total += d
        if rsrp[t] < thr and rsrp[t + 1] < thr:
            disc += d
        ho = cells[t + 1] != cells[t]
        handoffs += ho
        move = 1.0 if dx + dy == 2 else 1.0 / SQ2
        objective += w.w_en * move + w.w_sig * (rsrp[t + 1] < thr) + w.w_ho * ho
    outage = sum(r < thr for r in rsrp)
    return {"handoffs": handoffs, "path_length_m": total,
            "disconnectivity_pct": 100.0 * disc / total if total else 0.0,
            "outage_waypoints_pct": 100.0 * outage / len(traj), "objective": objective,
            "reached": traj[-1] == tuple(mission.goal), "cells": cells, "rsrp_dbm": rsrp}


def _step_cost(mission, cell_from, i, j, k, move_cost):
    w = mission.weights
    below = float(mission.top_rsrp[i, j, k]) < mission.threshold_dbm
    return (w.w_en * move_cost + w.w_sig * below
            + w.w_ho * (int(mission.top_ids[i, j, k]) != cell_from))


def brute_force_optimum(mission, max_len_steps: float = math.inf, association: str = "enumerate"):
    """min J over every position-simple path q_w -> q_d and every association; None if none fits.

    Why simple paths suffice although the planner's graph also has border self-loops and may revisit
    positions: cutting a cycle p(k1) -> ... -> p(k2) -> q(k3) down to p(k1) -> q(k3) removes move
    and outage costs and, by the triangle inequality of [c != c'], never adds a handoff; it also
    shortens the path, so it keeps the budget. Hence the optimum over all walks is attained by a
    position-simple path without self-loops.

    ``association``: 'enumerate' tries every sequence of ranks (K^(T-1) per path, the literal brute
    force); 'viterbi' takes the best association of each path by a per-path DP (for 4 x 4 grids).
    """
    n, kk = mission.grid_size, mission.top_k
    start, goal = tuple(mission.start), tuple(mission.goal)
    c0 = int(mission.top_ids[start[0], start[1], 0])
    best = [math.inf]

    def assoc_cost(path):
        moves = []
        for a, b in zip(path[:-1], path[1:]):
            diag = abs(a[0] - b[0]) + abs(a[1] - b[1]) == 2
            moves.append(1.0 if diag else 1.0 / SQ2)
        if association == "enumerate":
            out = math.inf
            for ks in itertools.product(range(kk), repeat=len(path) - 1):
                cell, cost = c0, 0.0
                for (i, j), k, mc in zip(path[1:], ks, moves):
                    cost += _step_cost(mission, cell, i, j, k, mc)
                    cell = int(mission.top_ids[i, j, k])
                out = min(out, cost)
            return out
        # Viterbi over ranks along the fixed path
        dist = {0: 0.0}
        prev = path[0]
        for (i, j), mc in zip(path[1:], moves):
            new = {}
            for k2 in range(kk):
                new[k2] = min(d + _step_cost(mission, int(mission.top_ids[prev[0], prev[1], k]),
                                             i, j, k2, mc) for k, d in dist.items())
            dist, prev = new, (i, j)
        return min(dist.values())

    def dfs(path, visited, length):
        p = path[-1]
        if p == goal:
            best[0] = min(best[0], assoc_cost(path))
            return
        for di, dj in NAIVE_MOVES:
            q = (p[0] + di, p[1] + dj)
            step = SQ2 if di and dj else 1.0
            if (0 <= q[0] < n and 0 <= q[1] < n and q not in visited
                    and length + step <= max_len_steps + 1e-9):
                visited.add(q)
                path.append(q)
                dfs(path, visited, length + step)
                path.pop()
                visited.remove(q)

    dfs([start], {start}, 0.0)
    return None if best[0] == math.inf else best[0]


def dijkstra_optimum(mission) -> float:
    """min J by textbook Dijkstra (heapq, dicts) on the product graph with border self-loops."""
    n, kk = mission.grid_size, mission.top_k
    start = (mission.start[0], mission.start[1], 0)
    dist = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, s = heapq.heappop(heap)
        if s in done:
            continue
        done.add(s)
        i, j, k = s
        if (i, j) == tuple(mission.goal):
            return d
        cell = int(mission.top_ids[i, j, k])
        for di, dj in NAIVE_MOVES:
            ni, nj = i + di, j + dj
            mc = 1.0 if di and dj else 1.0 / SQ2
            if not (0 <= ni < n and 0 <= nj < n):
                ni, nj, mc = i, j, 1.0 / SQ2  # blocked: stay, charged as a straight move
            for k2 in range(kk):
                t = (ni, nj, k2)
                nd = d + _step_cost(mission, cell, ni, nj, k2, mc)
                if nd < dist.get(t, math.inf):
                    dist[t] = nd
                    heapq.heappush(heap, (nd, t))
    raise AssertionError("goal unreachable")


def dijkstra_rsrp(mission, outage_first=False) -> tuple[float, float] | tuple[int, float, float]:
    """(disconnected distance, length) in grid steps, lexicographic minimum, by heapq Dijkstra;
    with ``outage_first`` (outage waypoints after the start, disconnected distance, length)."""
    n = mission.grid_size
    below = mission.top_rsrp[:, :, 0] < mission.threshold_dbm
    start, goal = tuple(mission.start), tuple(mission.goal)
    zero = (0, 0.0, 0.0)
    dist = {start: zero}
    heap = [(zero, start)]
    done = set()
    while heap:
        cost, p = heapq.heappop(heap)
        if p in done:
            continue
        done.add(p)
        if p == goal:
            return cost if outage_first else cost[1:]
        for di, dj in NAIVE_MOVES:
            q = (p[0] + di, p[1] + dj)
            if not (0 <= q[0] < n and 0 <= q[1] < n):
                continue
            step = SQ2 if di and dj else 1.0
            o, d, length = cost
            nd = (o + int(below[q]) if outage_first else 0,
                  d + (step if below[p] and below[q] else 0.0), length + step)
            if nd < dist.get(q, (math.inf, math.inf, math.inf)):
                dist[q] = nd
                heapq.heappush(heap, (nd, q))
    raise AssertionError("goal unreachable")


def all_shortest_paths(start, goal):
    """Every shortest 8-connected path from ``start`` to ``goal`` (lists of (i, j))."""
    def octile(a, b):
        dx, dy = abs(a[0] - b[0]), abs(a[1] - b[1])
        return max(dx, dy) - min(dx, dy) + SQ2 * min(dx, dy)

    total = octile(start, goal)
    out = []

    def dfs(path, length):
        p = path[-1]
        if p == tuple(goal):
            out.append(list(path))
            return
        for di, dj in NAIVE_MOVES:
            q = (p[0] + di, p[1] + dj)
            step = SQ2 if di and dj else 1.0
            if abs(length + step + octile(q, goal) - total) < 1e-9:
                path.append(q)
                dfs(path, length + step)
                path.pop()

    dfs([tuple(start)], 0.0)
    return out


def distance_to_segment(p, a, b) -> float:
    """Euclidean distance from point p to the segment a-b."""
    ax, ay = a
    bx, by = b
    vx, vy = bx - ax, by - ay
    t = ((p[0] - ax) * vx + (p[1] - ay) * vy) / (vx * vx + vy * vy)
    t = min(1.0, max(0.0, t))
    return math.hypot(p[0] - ax - t * vx, p[1] - ay - t * vy)


# =========================================================================== Q-learning (uavho.rl)


import numpy as np  # noqa: E402

from uavho.mission import MOVE_COST, MOVE_DI, MOVE_DJ, MOVE_STEPS  # noqa: E402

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
                     max_steps, state, rng_state, replay="none"):
    """Algorithm 1 of the paper written out over the mission's 3-D tables, one step at a time;
    ``mission`` may also be a layer stack (docs/qlearning.md#stack).

    ``replay="backward"``: after an episode that reached the goal, eq. (5) once more on each of
    its transitions, last to first. ``replay="sweep"``: every transition taken is remembered as
    (s, a) -> (s', r); after every episode, the states whose Q changed are processed first in,
    first out, and each whose row maximum differs from the one it last passed on updates every
    remembered transition into it (in the order: move, the point it comes from then a blocked
    move at the state itself, rank), queueing the states that changed.

    ``q`` is an (S, A) float32 table updated in place; returns (q, returns, steps, reached, eps).
    The state of ``state="position-cell"`` is (l, i, j, k) flattened as ((l J + i) J + j) K + k;
    of ``state="position"`` it is (l, i, j). Ties in argmax go to the lowest action index
    (np.argmax). A stack's actions are (move, rank) with moves E, W, N, S, NE, NW, SE, SW, climb,
    descend; a climb at the top layer (a descent at the lowest) stays and pays the climb into the
    top layer (the descent into the lowest); with several take-off layers an episode takes off
    from the one of highest max Q (the lowest on ties), or with probability ε from one drawn
    uniformly.
    """
    stack = getattr(mission, "missions", None)
    missions = list(stack) if stack else [mission]
    m0 = missions[0]
    n_layers = len(missions)
    start_layers = list(mission.start_layers) if stack else [0]
    goal_layers = list(mission.goal_layers) if stack else [0]
    n_moves = 8 if n_layers == 1 else 10
    rng = XorShift64Star(rng_state)
    grid, kk = m0.grid_size, m0.top_k
    w = m0.weights
    gi, gj = m0.goal
    en = m0.energy
    if stack:
        j_per_m = en.j_per_m
        takeoff = [mission.takeoff_j(lay) for lay in range(n_layers)]
        start_len = [(takeoff[lay] - min(takeoff[x] for x in start_layers)) / j_per_m
                     for lay in range(n_layers)]
        max_len = mission.max_path_m
    else:
        start_len = [0.0]
        max_len = en.max_path_m
    eps = epsilon
    returns, steps, reached = [], [], []

    def sidx(lay, i, j, k):
        pos = (lay * grid + i) * grid + j
        return pos * kk + k if state == "position-cell" else pos

    def layer_leg(lay, m):  # the climb or descent a vertical move flies or, blocked, tries
        if m == 8:
            lo = min(lay, n_layers - 2)
            return mission.climb_j[lo], min(lay + 1, n_layers - 1)
        lo = max(lay - 1, 0)
        return mission.descent_j[lo], max(lay - 1, 0)

    model = {}  # (s, a) -> (r, s'); the predecessors of s' in the kernel's enumeration order
    into = collections.defaultdict(list)
    passed = q.max(axis=1).astype(np.float32)  # the value each state last passed on
    queue = collections.deque()

    def queue_state(s, old, new):  # only if the row maximum may move (not queued: max = passed)
        if s not in queue and new != old and (old == passed[s] or new > passed[s]):
            queue.append(s)

    def pred_order(s, a, s2):  # the kernel's order: move, from-point (moved, blocked), rank
        return (a // kk, s // kk == s2 // kk, s % kk)

    for _ in range(episodes):
        u = 0
        if len(start_layers) > 1:
            if rng.uniform() < eps:
                u = rng.below(len(start_layers))
            else:
                values = [q[sidx(lay, *m0.start, 0)].max() for lay in start_layers]
                u = int(np.argmax(values))
        lay = start_layers[u]
        i, j = m0.start
        k = 0
        ret, length, t, done = 0.0, start_len[lay], 0, False
        transitions = []  # (s, a, r, s'), s' None at the goal
        while t < max_steps:
            s = sidx(lay, i, j, k)
            if rng.uniform() < eps:
                a = rng.below(n_moves * kk)
            else:
                a = int(np.argmax(q[s]))
            eps = max(epsilon_min, eps - epsilon_decay)
            m, k2 = divmod(a, kk)
            if m < 8:
                i2, j2, lay2 = i + int(MOVE_DI[m]), j + int(MOVE_DJ[m]), lay
                if not (0 <= i2 < grid and 0 <= j2 < grid):
                    i2, j2 = i, j
                units, flown = MOVE_COST[m], MOVE_STEPS[m] * m0.step_m
            else:
                leg_j, lay2 = layer_leg(lay, m)
                i2, j2 = i, j
                units, flown = leg_j / mission.diagonal_move_j, leg_j / j_per_m
            m2 = missions[lay2]
            below = float(m2.top_rsrp[i2, j2, k2]) < m2.threshold_dbm
            handoff = m2.top_ids[i2, j2, k2] != missions[lay].top_ids[i, j, k]
            r = -(w.w_en * units) + (-w.w_sig if below else 0.0)
            if handoff:
                r = r + -w.w_ho
            t += 1
            ret += r
            length += flown
            old = float(q[s, a])
            if (i2, j2) == (gi, gj) and lay2 in goal_layers:
                q[s, a] = np.float32((1.0 - alpha) * old + alpha * r)
                transitions.append((s, a, r, None))
                if replay == "sweep":
                    queue_state(s, np.float32(old), q[s, a])
                done = True
                break
            s2 = sidx(lay2, i2, j2, k2)
            transitions.append((s, a, r, s2))
            q[s, a] = np.float32((1.0 - alpha) * old + alpha * (r + beta * float(q[s2].max())))
            if replay == "sweep":
                if (s, a) not in model:
                    model[s, a] = (r, s2)
                    into[s2].append((s, a))
                    into[s2].sort(key=lambda sa, s2=s2: pred_order(*sa, s2))
                queue_state(s, np.float32(old), q[s, a])
            i, j, k, lay = i2, j2, k2, lay2
            if length > max_len:
                break
        if replay == "backward" and done:
            for s, a, r, s2 in reversed(transitions):
                target = r if s2 is None else r + beta * float(q[s2].max())
                q[s, a] = np.float32((1.0 - alpha) * float(q[s, a]) + alpha * target)
        while queue:
            s2 = queue.popleft()
            v = q[s2].max()
            if v == passed[s2]:
                continue
            passed[s2] = v
            for s, a in into[s2]:
                r, _ = model[s, a]
                new = np.float32((1.0 - alpha) * float(q[s, a]) + alpha * (r + beta * float(v)))
                if new != q[s, a]:
                    queue_state(s, q[s, a], new)
                    q[s, a] = new
        returns.append(ret)
        steps.append(t)
        reached.append(done)
    return q, np.array(returns), np.array(steps), np.array(reached), eps


def naive_optimal_objective(mission) -> float:
    """J_opt by Dijkstra on the product graph (i, j, k), edge cost −W ≥ 0
    (docs/planners.md#optimal)."""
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


# ====================================================================== top-K view (docs/radio.md)


def top_k(rsrp, k):
    """The K strongest cells by a stable sort of -rsrp (NaN last, ties to the lower id)."""
    vals = np.where(np.isnan(rsrp), -np.inf, rsrp).astype(np.float32)
    order = np.argsort(-vals, axis=2, kind="stable")[:, :, :min(k, rsrp.shape[2])]
    return order.astype(np.int32), np.take_along_axis(vals, order, axis=2)


def naive_q_star(mission) -> np.ndarray:
    """Q* of the position-cell MDP, (J² K, 8 K), by value iteration until nothing changes
    (deterministic, undiscounted, every reward < 0: the iteration converges to the optimum)."""
    grid, kk = mission.grid_size, mission.top_k
    w = mission.weights
    below = mission.top_rsrp.astype(np.float64) < mission.threshold_dbm
    goal = tuple(mission.goal)
    v = np.zeros((grid, grid, kk))
    v[:] = -np.inf
    v[goal] = 0.0
    q = np.full((grid * grid * kk, 8 * kk), -np.inf)
    while True:
        old = v.copy()
        for i in range(grid):
            for j in range(grid):
                for k in range(kk):
                    for m in range(8):
                        i2, j2 = i + int(MOVE_DI[m]), j + int(MOVE_DJ[m])
                        if not (0 <= i2 < grid and 0 <= j2 < grid):
                            i2, j2 = i, j
                        for k2 in range(kk):
                            r = -(w.w_en * MOVE_COST[m] + w.w_sig * below[i2, j2, k2]
                                  + w.w_ho * (mission.top_ids[i2, j2, k2]
                                              != mission.top_ids[i, j, k]))
                            future = 0.0 if (i2, j2) == goal else old[i2, j2, k2]
                            q[(i * grid + j) * kk + k, m * kk + k2] = r + future
                    if (i, j) != goal:
                        v[i, j, k] = q[(i * grid + j) * kk + k].max()
        if np.array_equal(v, old):
            return q


def naive_relaxed_cost_to_go(mission) -> np.ndarray:
    """Dijkstra from the drop-off on the 8-connected grid without handoffs, the best rank at
    every point: the cost of a move into p2 is w_en |W_mo| + w_sig [all ranks at p2 below]."""
    grid = mission.grid_size
    w = mission.weights
    below_all = (mission.top_rsrp.astype(np.float64) < mission.threshold_dbm).all(axis=2)
    dist = np.full((grid, grid), math.inf)
    gi, gj = mission.goal
    dist[gi, gj] = 0.0
    heap = [(0.0, gi, gj)]
    while heap:
        d, i2, j2 = heapq.heappop(heap)
        if d > dist[i2, j2]:
            continue
        for m in range(8):  # moves that lead into (i2, j2): from (i2 - di, j2 - dj)
            i, j = i2 - int(MOVE_DI[m]), j2 - int(MOVE_DJ[m])
            if 0 <= i < grid and 0 <= j < grid:
                nd = d + w.w_en * MOVE_COST[m] + w.w_sig * below_all[i2, j2]
                if nd < dist[i, j]:
                    dist[i, j] = nd
                    heapq.heappush(heap, (nd, i, j))
    return dist.reshape(-1)


# ============================================================ layer stacks (docs/planners.md#stack)


def naive_axial_power_w(v, uav) -> tuple[float, float]:
    """(P_climb, P_desc) of docs/energy.md#climb, from Table I's symbols."""
    rho, a, w = uav.air_density, uav.rotor_area_m2, uav.weight_n
    p0 = uav.profile_drag_coefficient / 8 * rho * uav.rotor_solidity * a \
        * uav.blade_angular_velocity ** 3 * uav.rotor_radius_m ** 3
    pi = (1 + uav.induced_power_correction) * w ** 1.5 / math.sqrt(2 * rho * a)
    v0 = math.sqrt(w / (2 * rho * a))
    x = v / (2 * v0)
    return p0 + pi * (x + math.sqrt(x * x + 1)), p0 + pi * (-x + math.sqrt(x * x + 1))


def naive_layer_change_j(h_from, h_to, uav) -> float:
    """Power of the vertical leg (climb or descent) times its duration |Δh| / V_c."""
    up, down = naive_axial_power_w(uav.climb_speed_mps, uav)
    return (up if h_to > h_from else down) * abs(h_to - h_from) / uav.climb_speed_mps


def _stack_facts(stack):
    m0 = stack.missions[0]
    en = m0.energy
    e_diag = en.power_w / en.uav.speed_mps * SQ2 * m0.step_m
    alts = [m.altitude_m for m in stack.missions]
    return m0, en, e_diag, alts


def _stack_edges(stack, state, e_diag, alts):
    """(next state, move cost |W|, horizontal steps, vertical energy J) of every action."""
    m0 = stack.missions[0]
    n, kk, nl = m0.grid_size, m0.top_k, len(stack.missions)
    lay, i, j, _ = state
    for di, dj in NAIVE_MOVES:
        ni, nj = i + di, j + dj
        mc, steps = (1.0, SQ2) if di and dj else (1.0 / SQ2, 1.0)
        if not (0 <= ni < n and 0 <= nj < n):
            ni, nj, mc, steps = i, j, 1.0 / SQ2, 0.0  # blocked: stay, charged as a straight move
        for k2 in range(kk):
            yield (lay, ni, nj, k2), mc, steps, 0.0
    for nl2 in (lay + 1, lay - 1):
        if 0 <= nl2 < nl:
            e = naive_layer_change_j(alts[lay], alts[nl2], m0.energy.uav)
            for k2 in range(kk):
                yield (nl2, i, j, k2), e / e_diag, 0.0, e


def _stack_step_cost(stack, state, nxt, mc):
    m_from, m_to = stack.missions[state[0]], stack.missions[nxt[0]]
    w = m_to.weights
    cell_from = int(m_from.top_ids[state[1], state[2], state[3]])
    _, i, j, k = nxt
    below = float(m_to.top_rsrp[i, j, k]) < m_to.threshold_dbm
    return w.w_en * mc + w.w_sig * below + w.w_ho * (int(m_to.top_ids[i, j, k]) != cell_from)


def bellman_ford_stack(stack) -> float:
    """min J over every walk on the explicit product graph (l, i, j, k) of a stack, by
    Bellman-Ford: every move (blocked ones stay, charged as straight moves), every climb and
    descent, every rank; start states (l, q_w, 0) for the take-off layers, (l, q_d, *) terminal for
    the landing layers."""
    m0, _, e_diag, alts = _stack_facts(stack)
    n, kk, nl = m0.grid_size, m0.top_k, len(stack.missions)
    states = list(itertools.product(range(nl), range(n), range(n), range(kk)))
    dist = dict.fromkeys(states, math.inf)
    for l0 in stack.start_layers:
        dist[(l0, m0.start[0], m0.start[1], 0)] = 0.0

    def terminal(s):
        return (s[1], s[2]) == tuple(m0.goal) and s[0] in stack.goal_layers

    edges = {s: [(t, _stack_step_cost(stack, s, t, mc))
                 for t, mc, _, _ in _stack_edges(stack, s, e_diag, alts)]
             for s in states if not terminal(s)}
    for _ in range(len(states)):
        changed = False
        for s, out in edges.items():
            if dist[s] == math.inf:
                continue
            for t, c in out:
                if dist[s] + c < dist[t]:
                    dist[t] = dist[s] + c
                    changed = True
        if not changed:
            break
    return min(d for s, d in dist.items() if terminal(s))


def brute_force_stack(stack, budget_j: float = math.inf):
    """min J over every position-simple 3-D path (no (l, i, j) twice, no self-loop) whose energy —
    take-off + horizontal flight + layer changes + landing, docs/energy.md#layers — is within
    ``budget_j``, each with its best association by a per-path DP; None if none fits. Simple paths
    suffice for the reason given in :func:`brute_force_optimum` (cutting a cycle removes
    non-negative costs and energies and, by the triangle inequality of [c != c'], no handoff)."""
    m0, en, e_diag, alts = _stack_facts(stack)
    kk = m0.top_k
    uav = en.uav

    def takeoff(layer):
        h = alts[layer]
        if uav.climb_model == "level":
            return en.power_w * h / uav.speed_mps
        up, down = naive_axial_power_w(uav.climb_speed_mps, uav)
        return 0.5 * (up + down) * h / uav.climb_speed_mps

    best = [math.inf]
    land_min = min(takeoff(g) for g in stack.goal_layers)

    def assoc_cost(path, mcs):
        dist = {0: 0.0}
        for a, b, mc in zip(path[:-1], path[1:], mcs):
            dist = {k2: min(d + _stack_step_cost(stack, (*a, k), (*b, k2), mc)
                            for k, d in dist.items()) for k2 in range(kk)}
        return min(dist.values())

    def dfs(path, mcs, visited, energy):
        p = path[-1]
        if (p[1], p[2]) == tuple(m0.goal) and p[0] in stack.goal_layers:
            if energy + takeoff(p[0]) <= budget_j * (1 + 1e-12):
                best[0] = min(best[0], assoc_cost(path, mcs))
            return
        for t, mc, steps, e_v in _stack_edges(stack, (*p, 0), e_diag, alts):
            q = t[:3]
            if t[3] != 0 or q in visited:  # one edge per position; the DP picks the ranks
                continue
            e = energy + en.power_w / uav.speed_mps * steps * m0.step_m + e_v
            dx, dy = abs(q[1] - m0.goal[0]), abs(q[2] - m0.goal[1])
            rest = (max(dx, dy) - min(dx, dy) + SQ2 * min(dx, dy)) * m0.step_m  # octile, m
            if e + en.power_w / uav.speed_mps * rest + land_min > budget_j * (1 + 1e-12):
                continue  # cannot reach q_d and land within the budget any more
            visited.add(q)
            path.append(q)
            mcs.append(mc)
            dfs(path, mcs, visited, e)
            mcs.pop()
            path.pop()
            visited.remove(q)

    for l0 in stack.start_layers:
        start = (l0, m0.start[0], m0.start[1])
        dfs([start], [], {start}, takeoff(l0))
    return None if best[0] == math.inf else best[0]
