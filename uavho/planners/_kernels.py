"""Jitted graph-search kernels of the planners (docs/development.md#layout: no validation here).

The public functions in :mod:`uavho.planners` validate, coerce and allocate; the drivers below run a
label-setting search; their jitted callees (the binary heap, array growth, the octile heuristic)
live in this file so that Numba's cache sees every change.

Labels
------
Every search stores *labels* (partial paths) in flat arrays: one int64 row per label in ``lab``
(the state, the parent label, and integer move / event counts) and one float64 row in ``key``
(the heap keys, compared column by column). A label is pushed once, so its index doubles as
the FIFO sequence number of the heap's last tie-break. Costs and lengths are recomputed from the
integer counts, never accumulated, so two partial paths with the same counts have bitwise-equal
keys.

Moves are passed in as ``move_di, move_dj`` (E, W, N, S, NE, NW, SE, SW: indices 0-3 straight,
4-7 diagonal); the state of the product graph is ``s = (i * J + j) * K + k``.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

SQRT2 = np.sqrt(2.0)

# columns of the integer label table of the optimal search
_S, _P, _NSTR, _NDIAG, _NLOOP, _NDISC, _NHO = 0, 1, 2, 3, 4, 5, 6
# columns of the integer label table of the rsrp search (position graph)
_RS, _RP, _RNSTR, _RNDIAG, _RDSTR, _RDDIAG, _ROUT = 0, 1, 2, 3, 4, 5, 6


# --------------------------------------------------------------------------- heap and storage


@jit
def _less(key, a, b):
    """Heap order: key[:, 0], key[:, 1], ... in turn, then the label index (first created
    first)."""
    for c in range(key.shape[1]):
        if key[a, c] != key[b, c]:
            return key[a, c] < key[b, c]
    return a < b


@jit
def _heap_push(heap, size, key, label):
    """Insert ``label`` into the binary min-heap ``heap[:size]``; return the new size."""
    pos = size
    heap[pos] = label
    while pos > 0:
        parent = (pos - 1) >> 1
        if _less(key, heap[pos], heap[parent]):
            tmp = heap[parent]
            heap[parent] = heap[pos]
            heap[pos] = tmp
            pos = parent
        else:
            break
    return size + 1


@jit
def _heap_pop(heap, size, key):
    """Remove and return the smallest label of ``heap[:size]``: (label, new size)."""
    top = heap[0]
    size -= 1
    if size > 0:
        heap[0] = heap[size]
        pos = 0
        while True:
            left = 2 * pos + 1
            if left >= size:
                break
            child = left
            right = left + 1
            if right < size and _less(key, heap[right], heap[left]):
                child = right
            if _less(key, heap[child], heap[pos]):
                tmp = heap[child]
                heap[child] = heap[pos]
                heap[pos] = tmp
                pos = child
            else:
                break
    return top, size


@jit
def _grow_int(a):
    """A copy of the 2-D int64 table ``a`` with twice the rows."""
    b = np.empty((2 * a.shape[0], a.shape[1]), dtype=np.int64)
    b[: a.shape[0]] = a
    return b


@jit
def _grow_float(a):
    b = np.empty((2 * a.shape[0], a.shape[1]), dtype=np.float64)
    b[: a.shape[0]] = a
    return b


@jit
def _grow_heap(a):
    b = np.empty(2 * a.shape[0], dtype=np.int64)
    b[: a.shape[0]] = a
    return b


@jit
def _octile(i, j, gi, gj):
    """Octile distance from (i, j) to (gi, gj) as (straight moves, diagonal moves)."""
    dx = abs(i - gi)
    dy = abs(j - gj)
    if dx < dy:
        return dy - dx, dx
    return dx - dy, dy


# ----------------------------------------------------------------------- optimal (docs/planners.md)


@jit
def optimal_search(top_ids, covered, si, sj, gi, gj, w_en, w_sig, w_ho, move_di, move_dj,
                   max_len, pareto):
    """Exact minimum of J on the product graph (i, j, k): A* or bi-criteria label setting.

    Parameters
    ----------
    top_ids : ndarray(int32, (J, J, K)), serving-cell ids by rank.
    covered : ndarray(bool, (J, J, K)), rank k at (i, j) has RSRP >= T_th.
    si, sj, gi, gj : int, start and goal grid points. The start state is (si, sj, 0).
    w_en, w_sig, w_ho : float, the weights of eq. (6).
    move_di, move_dj : ndarray(int64, (8,)), the moves (0-3 straight, 4-7 diagonal).
    max_len : float, path-length bound in grid steps (only with ``pareto``; pass inf otherwise).
    pareto : bool.
        False: A* with the consistent heuristic (w_en/√2 · octile, octile); a state is settled
        when first popped, so its label is lexicographically minimal in (J, length).
        True: the length-constrained problem, exactly, by bi-objective label setting (BOA*,
        Hernández et al., SoCS 2020): labels pop in (J + h_J, L + h_L) order and a label is kept
        only if its length is below every length already settled at its state; labels whose
        length plus the octile bound exceed ``max_len`` are dropped. The first goal label popped is
        the minimum of J among paths of length <= ``max_len``.

    Edge costs: a move m to (i', j') with serving rank k' costs
    w_en |W_mo,m| + w_sig [not covered[i', j', k']] + w_ho [top_ids[i', j', k'] != current id].
    A move leaving the grid is a self-loop (i, j, k) -> (i, j, k') charged as a straight move
    (w_en/√2) of length 0, generated once per label and only for k' != k (a loop to the same
    state changes nothing). Goal states (gi, gj, *) are terminal.

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points from start to goal (empty if no path).
    ranks : ndarray(int64, (T,)), serving ranks.
    counts : ndarray(int64, (5,)), straight moves, diagonal moves, self-loops, disconnected
        steps, handoffs of the path found.
    n_labels : int, labels created (a measure of the work done).
    """
    n = top_ids.shape[0]
    kk = top_ids.shape[2]
    n_states = n * n * kk
    c_str = w_en / SQRT2
    c_diag = w_en
    tol = 1e-9 * max(1.0, max_len) if pareto else 0.0

    settled = np.zeros(n_states, dtype=np.bool_)
    best_len = np.full(n_states, np.inf)  # pareto: shortest settled length per state
    best_g = np.full(n_states, np.inf)  # A*: best (J, L) pushed per state
    best_l = np.full(n_states, np.inf)

    cap = 4 * n_states
    lab = np.empty((cap, 7), dtype=np.int64)
    key = np.empty((cap, 2), dtype=np.float64)
    heap = np.empty(cap, dtype=np.int64)

    s0 = (si * n + sj) * kk
    lab[0, :] = 0
    lab[0, _S] = s0
    lab[0, _P] = -1
    hs, hd = _octile(si, sj, gi, gj)
    key[0, 0] = c_str * hs + c_diag * hd
    key[0, 1] = hs + SQRT2 * hd
    best_g[s0] = 0.0
    best_l[s0] = 0.0
    n_lab = 1
    size = _heap_push(heap, 0, key, 0)
    found = -1

    while size > 0:
        cur, size = _heap_pop(heap, size, key)
        s = lab[cur, _S]
        length = lab[cur, _NSTR] + SQRT2 * lab[cur, _NDIAG]
        if pareto:
            if length >= best_len[s]:
                continue
            best_len[s] = length
        else:
            if settled[s]:
                continue
            settled[s] = True
        k = s % kk
        pos = s // kk
        i = pos // n
        j = pos % n
        if i == gi and j == gj:
            found = cur
            break
        cell = top_ids[i, j, k]
        looped = False
        for m in range(8):
            ni = i + move_di[m]
            nj = j + move_dj[m]
            loop = ni < 0 or ni >= n or nj < 0 or nj >= n
            if loop:
                if looped:
                    continue
                looped = True
                ni = i
                nj = j
            a_str = lab[cur, _NSTR] + (1 if (m < 4 and not loop) else 0)
            a_diag = lab[cur, _NDIAG] + (1 if (m >= 4 and not loop) else 0)
            a_loop = lab[cur, _NLOOP] + (1 if loop else 0)
            new_len = a_str + SQRT2 * a_diag
            hs, hd = _octile(ni, nj, gi, gj)
            h_len = hs + SQRT2 * hd
            if pareto and new_len + h_len > max_len + tol:
                continue
            h_j = c_str * hs + c_diag * hd
            for k2 in range(kk):
                if loop and k2 == k:
                    continue
                t = (ni * n + nj) * kk + k2
                if settled[t]:
                    continue
                a_disc = lab[cur, _NDISC] + (0 if covered[ni, nj, k2] else 1)
                a_ho = lab[cur, _NHO] + (1 if top_ids[ni, nj, k2] != cell else 0)
                g = c_str * (a_str + a_loop) + c_diag * a_diag + w_sig * a_disc + w_ho * a_ho
                if pareto:
                    if new_len >= best_len[t]:
                        continue
                else:
                    if g > best_g[t] or (g == best_g[t] and new_len >= best_l[t]):
                        continue
                    best_g[t] = g
                    best_l[t] = new_len
                if n_lab == lab.shape[0]:
                    lab = _grow_int(lab)
                    key = _grow_float(key)
                    heap = _grow_heap(heap)
                lab[n_lab, _S] = t
                lab[n_lab, _P] = cur
                lab[n_lab, _NSTR] = a_str
                lab[n_lab, _NDIAG] = a_diag
                lab[n_lab, _NLOOP] = a_loop
                lab[n_lab, _NDISC] = a_disc
                lab[n_lab, _NHO] = a_ho
                key[n_lab, 0] = g + h_j
                key[n_lab, 1] = new_len + h_len
                size = _heap_push(heap, size, key, n_lab)
                n_lab += 1

    counts = np.zeros(5, dtype=np.int64)
    if found < 0:
        return np.empty((0, 2), dtype=np.int64), np.empty(0, dtype=np.int64), counts, n_lab
    counts[0] = lab[found, _NSTR]
    counts[1] = lab[found, _NDIAG]
    counts[2] = lab[found, _NLOOP]
    counts[3] = lab[found, _NDISC]
    counts[4] = lab[found, _NHO]
    steps = 0
    cur = found
    while cur >= 0:
        steps += 1
        cur = lab[cur, _P]
    path = np.empty((steps, 2), dtype=np.int64)
    ranks = np.empty(steps, dtype=np.int64)
    cur = found
    for t in range(steps - 1, -1, -1):
        s = lab[cur, _S]
        ranks[t] = s % kk
        path[t, 0] = (s // kk) // n
        path[t, 1] = (s // kk) % n
        cur = lab[cur, _P]
    return path, ranks, counts, n_lab


# -------------------------------------------------------------------------- rsrp (docs/planners.md)


@jit
def rsrp_search(below, si, sj, gi, gj, move_di, move_dj, outage_first):
    """Lexicographic shortest path on the position graph: with ``outage_first`` the number of
    outage waypoints first, then the disconnected distance, then the path length; without it the
    disconnected distance, then the length.

    Parameters
    ----------
    below : ndarray(bool, (J, J)), the strongest cell at (i, j) is below T_th.
    si, sj, gi, gj : int, start and goal grid points.
    move_di, move_dj : ndarray(int64, (8,)), the moves (0-3 straight, 4-7 diagonal).
    outage_first : bool, minimise the waypoints after the start that are ``below`` first.

    A step is disconnected when both its endpoints are ``below`` (docs/metrics.md#definitions D).
    Dijkstra on the J x J position graph with the key (O, D, L + octile) (O = 0 throughout
    without ``outage_first``): every term is non-negative, and the octile bound on the remaining
    length is consistent in the last key and adds nothing to the others. Moves leaving the grid
    are never useful here (they add no length and cannot lower O or D) and are not generated.
    Ties go to the first path created (moves in the order E, W, N, S, NE, NW, SE, SW).

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points from start to goal.
    counts : ndarray(int64, (5,)), straight moves, diagonal moves, disconnected straight moves,
        disconnected diagonal moves, outage waypoints after the start.
    """
    n = below.shape[0]
    n_states = n * n
    settled = np.zeros(n_states, dtype=np.bool_)
    best_o = np.full(n_states, np.inf)
    best_d = np.full(n_states, np.inf)
    best_l = np.full(n_states, np.inf)
    cap = 2 * n_states
    lab = np.empty((cap, 7), dtype=np.int64)
    key = np.empty((cap, 3), dtype=np.float64)
    heap = np.empty(cap, dtype=np.int64)

    s0 = si * n + sj
    lab[0, :] = 0
    lab[0, _RS] = s0
    lab[0, _RP] = -1
    hs, hd = _octile(si, sj, gi, gj)
    key[0, 0] = 0.0
    key[0, 1] = 0.0
    key[0, 2] = hs + SQRT2 * hd
    best_o[s0] = 0.0
    best_d[s0] = 0.0
    best_l[s0] = 0.0
    n_lab = 1
    size = _heap_push(heap, 0, key, 0)
    found = -1
    while size > 0:
        cur, size = _heap_pop(heap, size, key)
        s = lab[cur, _RS]
        if settled[s]:
            continue
        settled[s] = True
        i = s // n
        j = s % n
        if i == gi and j == gj:
            found = cur
            break
        for m in range(8):
            ni = i + move_di[m]
            nj = j + move_dj[m]
            if ni < 0 or ni >= n or nj < 0 or nj >= n:
                continue
            t = ni * n + nj
            if settled[t]:
                continue
            diag = m >= 4
            disc = below[i, j] and below[ni, nj]
            a_str = lab[cur, _RNSTR] + (0 if diag else 1)
            a_diag = lab[cur, _RNDIAG] + (1 if diag else 0)
            d_str = lab[cur, _RDSTR] + (1 if (disc and not diag) else 0)
            d_diag = lab[cur, _RDDIAG] + (1 if (disc and diag) else 0)
            n_out = lab[cur, _ROUT] + (1 if below[ni, nj] else 0)
            o = float(n_out) if outage_first else 0.0
            d = d_str + SQRT2 * d_diag
            length = a_str + SQRT2 * a_diag
            if o != best_o[t]:
                if o > best_o[t]:
                    continue
            elif d > best_d[t] or (d == best_d[t] and length >= best_l[t]):
                continue
            best_o[t] = o
            best_d[t] = d
            best_l[t] = length
            if n_lab == lab.shape[0]:
                lab = _grow_int(lab)
                key = _grow_float(key)
                heap = _grow_heap(heap)
            lab[n_lab, _RS] = t
            lab[n_lab, _RP] = cur
            lab[n_lab, _RNSTR] = a_str
            lab[n_lab, _RNDIAG] = a_diag
            lab[n_lab, _RDSTR] = d_str
            lab[n_lab, _RDDIAG] = d_diag
            lab[n_lab, _ROUT] = n_out
            hs, hd = _octile(ni, nj, gi, gj)
            key[n_lab, 0] = o
            key[n_lab, 1] = d
            key[n_lab, 2] = length + hs + SQRT2 * hd
            size = _heap_push(heap, size, key, n_lab)
            n_lab += 1

    counts = np.zeros(5, dtype=np.int64)
    if found < 0:
        return np.empty((0, 2), dtype=np.int64), counts
    for c in range(5):
        counts[c] = lab[found, _RNSTR + c]
    steps = 0
    cur = found
    while cur >= 0:
        steps += 1
        cur = lab[cur, _RP]
    path = np.empty((steps, 2), dtype=np.int64)
    cur = found
    for t in range(steps - 1, -1, -1):
        s = lab[cur, _RS]
        path[t, 0] = s // n
        path[t, 1] = s % n
        cur = lab[cur, _RP]
    return path, counts
