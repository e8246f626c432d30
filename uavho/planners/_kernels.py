"""Jitted graph-search kernels of the planners (docs/development.md#layout: no validation here).

The public functions in :mod:`uavho.planners` validate, coerce and allocate; the drivers below run a
label-setting search; their jitted callees (the binary heap, array growth, the octile heuristic)
live in this file so that Numba's cache sees every change.

Labels
------
Every search stores *labels* (partial paths) in flat arrays: one integer row per label in ``lab``
(the state, the parent label, and integer move / event counts; int32 in the optimal search, whose
states number fewer than 2**31, so that its table stays in cache as a stack of layers grows). The
binary heap holds rows of its own, the keys and the label index side by side (compared column by
column: no indirection through a key table, so a comparison reads one place). A label is pushed
once, so its index doubles as the FIFO sequence number of the heap's last tie-break. Costs and
lengths are recomputed from the integer counts, never accumulated, so two partial paths with the
same counts have bitwise-equal keys.

Moves are passed in as ``move_di, move_dj`` (E, W, N, S, NE, NW, SE, SW: indices 0-3 straight,
4-7 diagonal); the state of the product graph is ``s = ((l * J + i) * J + j) * K + k`` (layer l;
a single map is the one layer l = 0).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

SQRT2 = np.sqrt(2.0)

# columns of the integer label table of the optimal search (then the counts of layer changes)
_S, _P, _NSTR, _NDIAG, _NLOOP, _NDISC, _NHO, _L0 = 0, 1, 2, 3, 4, 5, 6, 7
# columns of the integer label table of the rsrp search (position graph)
_RS, _RP, _RNSTR, _RNDIAG, _RDSTR, _RDDIAG, _ROUT = 0, 1, 2, 3, 4, 5, 6


# --------------------------------------------------------------------------- heap and storage


#: columns of a heap row: three keys (a search with fewer leaves the rest 0), then the label
HEAP_COLS = 4


@jit
def _less(h, a, b):
    """Heap order of rows ``a``, ``b`` of the heap ``h`` (``HEAP_COLS`` columns): its keys in
    turn, then its last column, the label index (first created first)."""
    for c in range(HEAP_COLS):
        if h[a, c] != h[b, c]:
            return h[a, c] < h[b, c]
    return False


@jit
def _swap(h, a, b):
    for c in range(HEAP_COLS):
        t = h[a, c]
        h[a, c] = h[b, c]
        h[b, c] = t


@jit
def _heap_push(h, size):
    """Sift row ``size`` of ``h`` (its keys and label, written there by the caller) up into the
    binary min-heap ``h[:size]``; return the new size."""
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if _less(h, pos, parent):
            _swap(h, pos, parent)
            pos = parent
        else:
            break
    return size + 1


@jit
def _heap_pop(h, size):
    """Remove the smallest row of ``h[:size]``: (its label, the new size)."""
    top = np.int64(h[0, HEAP_COLS - 1])
    size -= 1
    if size > 0:
        for c in range(HEAP_COLS):
            h[0, c] = h[size, c]
        pos = np.int64(0)  # (not a literal 0: one compiled version of _less and _swap)
        while True:
            left = 2 * pos + 1
            if left >= size:
                break
            child = left
            right = left + 1
            if right < size and _less(h, right, left):
                child = right
            if _less(h, child, pos):
                _swap(h, child, pos)
                pos = child
            else:
                break
    return top, size


@jit
def _copy_rows(a, b):
    """``b[:len(a)] = a`` for 2-D tables, as a plain loop: Numba's slice assignment compiles for
    seconds per array type, this in a fraction of one."""
    for r in range(a.shape[0]):
        for c in range(a.shape[1]):
            b[r, c] = a[r, c]
    return b


@jit
def _grow_float(a):
    return _copy_rows(a, np.empty((2 * a.shape[0], a.shape[1]), dtype=np.float64))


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
def _vertical_terms(tail, n_layers, up_cost, down_cost, up_res, down_res, start_res, w_en):
    """(J part, resource part) of a label's layer changes and take-off, from its integer counts.

    ``tail`` = [start layer, climbs across boundary 0..L-2, descents across boundary 0..L-2];
    J part = w_en Σ_q (n_up,q up_cost_q + n_down,q down_cost_q), resource part =
    start_res[l_0] + Σ_q (n_up,q up_res_q + n_down,q down_res_q), summed in q order, so two labels
    with the same counts have bitwise-equal terms."""
    acc = 0.0
    acc_r = start_res[tail[0]]
    for q in range(n_layers - 1):
        acc += tail[1 + q] * up_cost[q] + tail[n_layers + q] * down_cost[q]
        acc_r += tail[1 + q] * up_res[q] + tail[n_layers + q] * down_res[q]
    return w_en * acc, acc_r


@jit
def _grow_labels(a):
    """A copy of the int32 label table ``a`` with twice the rows (at most 2**31 - 1 labels: their
    indices are int32 parents)."""
    rows = min(2 * a.shape[0], 2**31 - 1)
    if rows == a.shape[0]:
        raise MemoryError("the search needs more than 2**31 - 1 labels")
    return _copy_rows(a, np.empty((rows, a.shape[1]), dtype=np.int32))


@jit
def optimal_search(top_ids, covered, si, sj, gi, gj, start_ok, start_res, goal_ok, goal_res,
                   up_cost, down_cost, up_res, down_res, h_cost, h_res, w_en, w_sig, w_ho,
                   move_di, move_dj, max_len, pareto):
    """Exact minimum of J on the product graph (l, i, j, k): A* or bi-criteria label setting.

    One layer (L = 1, no layer change) is the 2-D problem of docs/planners.md#optimal; L layers
    are the stack of docs/planners.md#stack.

    Parameters
    ----------
    top_ids : ndarray(int32, (L, J, J, K)), serving-cell ids by rank at every layer.
    covered : ndarray(bool, (L, J, J, K)), rank k at (l, i, j) has RSRP >= T_th.
    si, sj, gi, gj : int, start and goal grid points. The start states are (l, si, sj, 0) for the
        layers l with ``start_ok[l]``; the goal states (l, gi, gj, *) with ``goal_ok[l]`` are
        terminal (q_d at another layer is an ordinary state).
    start_ok, goal_ok : ndarray(bool, (L,)), the take-off and landing layers.
    start_res, goal_res : ndarray(float64, (L,)), the resource (below) a take-off to / a landing
        from layer l adds, in grid steps of horizontal flight energy (0 for L = 1).
    up_cost, down_cost : ndarray(float64, (L - 1,)), |W_mo| of a climb from layer q to q + 1 and of
        a descent from q + 1 to q (their energy over a diagonal move's).
    up_res, down_res : ndarray(float64, (L - 1,)), the same energies in grid steps.
    h_cost, h_res : ndarray(float64, (L,)), lower bounds, from layer l, on the layer changes a
        path still needs (|W_mo|) and on those changes plus the landing (grid steps): the
        cheapest way to a landing layer in the chain of layers, so both are consistent (0 and
        the least ``goal_res`` for one layer).
    w_en, w_sig, w_ho : float, the weights of eq. (6).
    move_di, move_dj : ndarray(int64, (8,)), the moves (0-3 straight, 4-7 diagonal).
    max_len : float, bound on the resource (only with ``pareto``; pass inf otherwise).
    pareto : bool.
        False: A* with the consistent heuristic (w_en/√2 · octile, octile); a state is settled
        when first popped, so its label is lexicographically minimal in (J, resource).
        True: the resource-constrained problem, exactly, by bi-objective label setting (BOA*,
        Hernández et al., SoCS 2020): labels pop in (J + h_J, R + h_R) order and a label is kept
        only if its resource is below every resource already settled at its state; labels whose
        resource plus the octile bound exceed ``max_len`` are dropped. The first goal label popped
        is the minimum of J among paths of resource <= ``max_len``.

    The resource R of a path is its horizontal length in grid steps plus its layer changes and
    take-off and landing offsets (``*_res``) in the same unit: for L = 1, its length.

    Edge costs: a move m to (l, i', j') with serving rank k' costs
    w_en |W_mo,m| + w_sig [not covered[l, i', j', k']] + w_ho [top_ids[l, i', j', k'] != current
    id]; a climb (l + 1) or descent (l - 1) at (i, j) costs w_en up_cost / down_cost plus the same
    two terms at the new layer. A move leaving the grid is a self-loop (l, i, j, k) -> (l, i, j, k')
    charged as a straight move (w_en/√2) of length 0, generated once per label and only for
    k' != k (a loop to the same state changes nothing); no climb above the top layer or descent
    below layer 0 is generated. Actions are tried in the order E, W, N, S, NE, NW, SE, SW, climb,
    descend, and ranks k' = 0..K-1 for each.

    Returns
    -------
    path : ndarray(int64, (T, 2)), grid points from start to goal (empty if no path).
    layers : ndarray(int64, (T,)), the layer of every waypoint.
    ranks : ndarray(int64, (T,)), serving ranks.
    counts : ndarray(int64, (5 + 1 + 2 (L - 1),)), straight moves, diagonal moves, self-loops,
        disconnected steps, handoffs, the start layer, climbs across each boundary, descents
        across each boundary.
    n_labels : int, labels created (a measure of the work done).
    """
    n_layers = top_ids.shape[0]
    n = top_ids.shape[1]
    kk = top_ids.shape[3]
    n_states = n_layers * n * n * kk
    n_tail = 1 + 2 * (n_layers - 1)
    n_col = _L0 + n_tail
    c_str = w_en / SQRT2
    c_diag = w_en
    tol = 1e-9 * max(1.0, max_len) if pareto else 0.0

    # pareto: the smallest settled resource per state; A*: the best (J, R) pushed per state, side
    # by side (one cache line), J = -inf once settled. Each search allocates only its own table.
    best_len = np.full(n_states if pareto else 1, np.inf)
    best = np.full((1 if pareto else n_states, 2), np.inf)

    # labels: int32 rows (state, parent, counts; the counts of layer changes last), so a row of
    # one layer is 32 bytes and the table stays in cache as the stack grows
    # both tables start at a quarter of the states and double when full; np.empty touches no page
    # (zeroing 4 rows per state cost a third of a one-layer search)
    cap = max(min(n_states // 4, 2**31 - 1), n_layers + 16)
    lab = np.empty((cap, n_col), dtype=np.int32)
    heap = np.empty((cap, HEAP_COLS), dtype=np.float64)  # rows (J + h_J, R + h_R, 0, label)
    cur_tail = np.zeros(n_tail, dtype=np.int64)  # the popped label's layer counts
    tail = np.zeros(n_tail, dtype=np.int64)  # those of a layer change from it

    hs, hd = _octile(si, sj, gi, gj)
    n_lab = 0
    size = np.int64(0)  # (not a literal 0: one compiled version of the heap helpers)
    for l0 in range(n_layers):
        if not start_ok[l0]:
            continue
        s0 = ((l0 * n + si) * n + sj) * kk
        lab[n_lab, :] = 0
        lab[n_lab, _S] = s0
        lab[n_lab, _P] = -1
        lab[n_lab, _L0] = l0
        if not pareto:
            best[s0, 0] = 0.0
            best[s0, 1] = start_res[l0]
        heap[size, 0] = c_str * hs + c_diag * hd + w_en * h_cost[l0]
        heap[size, 1] = start_res[l0] + (hs + SQRT2 * hd) + h_res[l0]
        heap[size, 2] = 0.0
        heap[size, 3] = n_lab
        size = _heap_push(heap, size)
        n_lab += 1
    found = -1

    while size > 0:
        cur, size = _heap_pop(heap, size)
        s = np.int64(lab[cur, _S])
        for c in range(n_tail):
            cur_tail[c] = lab[cur, _L0 + c]
        v_g0, v_r0 = _vertical_terms(cur_tail, n_layers, up_cost, down_cost, up_res, down_res,
                                     start_res, w_en)
        c_str_n = np.int64(lab[cur, _NSTR])
        c_diag_n = np.int64(lab[cur, _NDIAG])
        c_loop_n = np.int64(lab[cur, _NLOOP])
        c_disc_n = np.int64(lab[cur, _NDISC])
        c_ho_n = np.int64(lab[cur, _NHO])
        length = c_str_n + SQRT2 * c_diag_n + v_r0
        k = s % kk
        pos = s // kk
        j = pos % n
        i = (pos // n) % n
        layer = pos // (n * n)
        at_goal = i == gi and j == gj and goal_ok[layer]
        if at_goal:
            length += goal_res[layer]
        if pareto:
            if length >= best_len[s]:
                continue
            best_len[s] = length
        else:
            if best[s, 0] == -np.inf:  # settled by an earlier pop
                continue
            best[s, 0] = -np.inf
        if at_goal:
            found = cur
            break
        cell = top_ids[layer, i, j, k]
        looped = False
        for m in range(10):
            nl = layer
            loop = False
            if m < 8:
                ni = i + move_di[m]
                nj = j + move_dj[m]
                loop = ni < 0 or ni >= n or nj < 0 or nj >= n
                if loop:
                    if looped:
                        continue
                    looped = True
                    ni = i
                    nj = j
                a_str = c_str_n + (1 if (m < 4 and not loop) else 0)
                a_diag = c_diag_n + (1 if (m >= 4 and not loop) else 0)
                a_loop = c_loop_n + (1 if loop else 0)
                v_g = v_g0
                v_r = v_r0
            else:
                if m == 8:
                    if layer + 1 >= n_layers:
                        continue
                    nl = layer + 1
                    col = 1 + layer  # climbs across boundary ``layer``
                else:
                    if layer == 0:
                        continue
                    nl = layer - 1
                    col = n_layers + layer - 1  # descents across boundary ``layer - 1``
                ni = i
                nj = j
                a_str = c_str_n
                a_diag = c_diag_n
                a_loop = c_loop_n
                for c in range(n_tail):
                    tail[c] = cur_tail[c]
                tail[col] += 1
                v_g, v_r = _vertical_terms(tail, n_layers, up_cost, down_cost, up_res, down_res,
                                           start_res, w_en)
            new_len = a_str + SQRT2 * a_diag + v_r
            goal_next = ni == gi and nj == gj and goal_ok[nl]
            if goal_next:
                new_len += goal_res[nl]
            hs, hd = _octile(ni, nj, gi, gj)
            h_len = hs + SQRT2 * hd
            h_j = c_str * hs + c_diag * hd
            if not goal_next:  # a landing state's resource already holds its landing
                h_len += h_res[nl]
                h_j += w_en * h_cost[nl]
            if pareto and new_len + h_len > max_len + tol:
                continue
            for k2 in range(kk):
                if loop and k2 == k:
                    continue
                t = ((nl * n + ni) * n + nj) * kk + k2
                a_disc = c_disc_n + (0 if covered[nl, ni, nj, k2] else 1)
                a_ho = c_ho_n + (1 if top_ids[nl, ni, nj, k2] != cell else 0)
                g = c_str * (a_str + a_loop) + c_diag * a_diag + w_sig * a_disc + w_ho * a_ho
                g = g + v_g
                if pareto:
                    if new_len >= best_len[t]:
                        continue
                else:  # a settled state (J = -inf) is never improved
                    if g > best[t, 0] or (g == best[t, 0] and new_len >= best[t, 1]):
                        continue
                    best[t, 0] = g
                    best[t, 1] = new_len
                if n_lab == lab.shape[0]:
                    lab = _grow_labels(lab)
                    heap = _grow_float(heap)
                lab[n_lab, _S] = t
                lab[n_lab, _P] = cur
                lab[n_lab, _NSTR] = a_str
                lab[n_lab, _NDIAG] = a_diag
                lab[n_lab, _NLOOP] = a_loop
                lab[n_lab, _NDISC] = a_disc
                lab[n_lab, _NHO] = a_ho
                if m < 8:
                    for c in range(n_tail):
                        lab[n_lab, _L0 + c] = cur_tail[c]
                else:
                    for c in range(n_tail):
                        lab[n_lab, _L0 + c] = tail[c]
                heap[size, 0] = g + h_j
                heap[size, 1] = new_len + h_len
                heap[size, 2] = 0.0
                heap[size, 3] = n_lab
                size = _heap_push(heap, size)
                n_lab += 1

    counts = np.zeros(5 + n_tail, dtype=np.int64)
    if found < 0:
        return (np.empty((0, 2), dtype=np.int64), np.empty(0, dtype=np.int64),
                np.empty(0, dtype=np.int64), counts, n_lab)
    counts[0] = lab[found, _NSTR]
    counts[1] = lab[found, _NDIAG]
    counts[2] = lab[found, _NLOOP]
    counts[3] = lab[found, _NDISC]
    counts[4] = lab[found, _NHO]
    for c in range(n_tail):
        counts[5 + c] = lab[found, _L0 + c]
    steps = 0
    cur = found
    while cur >= 0:
        steps += 1
        cur = np.int64(lab[cur, _P])
    path = np.empty((steps, 2), dtype=np.int64)
    layers = np.empty(steps, dtype=np.int64)
    ranks = np.empty(steps, dtype=np.int64)
    cur = found
    for t in range(steps - 1, -1, -1):
        s = np.int64(lab[cur, _S])
        ranks[t] = s % kk
        pos = s // kk
        path[t, 0] = (pos // n) % n
        path[t, 1] = pos % n
        layers[t] = pos // (n * n)
        cur = np.int64(lab[cur, _P])
    return path, layers, ranks, counts, n_lab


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
    cap = min(2 * n_states, 2**31 - 1)
    lab = np.empty((cap, 7), dtype=np.int32)  # (as the optimum's: one version of the helpers)
    heap = np.empty((cap, HEAP_COLS), dtype=np.float64)  # rows (O, D, L + octile, label)

    s0 = si * n + sj
    lab[0, :] = 0
    lab[0, _RS] = s0
    lab[0, _RP] = -1
    hs, hd = _octile(si, sj, gi, gj)
    heap[0, 0] = 0.0
    heap[0, 1] = 0.0
    heap[0, 2] = hs + SQRT2 * hd
    heap[0, 3] = 0
    best_o[s0] = 0.0
    best_d[s0] = 0.0
    best_l[s0] = 0.0
    n_lab = 1
    size = _heap_push(heap, np.int64(0))  # (not a literal: one compiled version of it)
    found = -1
    while size > 0:
        cur, size = _heap_pop(heap, size)
        s = np.int64(lab[cur, _RS])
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
            a_str = np.int64(lab[cur, _RNSTR]) + (0 if diag else 1)
            a_diag = np.int64(lab[cur, _RNDIAG]) + (1 if diag else 0)
            d_str = np.int64(lab[cur, _RDSTR]) + (1 if (disc and not diag) else 0)
            d_diag = np.int64(lab[cur, _RDDIAG]) + (1 if (disc and diag) else 0)
            n_out = np.int64(lab[cur, _ROUT]) + (1 if below[ni, nj] else 0)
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
                lab = _grow_labels(lab)
                heap = _grow_float(heap)
            lab[n_lab, _RS] = t
            lab[n_lab, _RP] = cur
            lab[n_lab, _RNSTR] = a_str
            lab[n_lab, _RNDIAG] = a_diag
            lab[n_lab, _RDSTR] = d_str
            lab[n_lab, _RDDIAG] = d_diag
            lab[n_lab, _ROUT] = n_out
            hs, hd = _octile(ni, nj, gi, gj)
            heap[size, 0] = o
            heap[size, 1] = d
            heap[size, 2] = length + hs + SQRT2 * hd
            heap[size, 3] = n_lab
            size = _heap_push(heap, size)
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
        cur = np.int64(lab[cur, _RP])
    path = np.empty((steps, 2), dtype=np.int64)
    cur = found
    for t in range(steps - 1, -1, -1):
        s = np.int64(lab[cur, _RS])
        path[t, 0] = s // n
        path[t, 1] = s % n
        cur = np.int64(lab[cur, _RP])
    return path, counts
