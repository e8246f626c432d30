"""Jitted kernels of the Q-learning core (docs/qlearning.md#mdp, the paper's Algorithm 1). No
validation here.

Everything is passed in as flat tables prepared by :mod:`uavho.rl.train`:

- places are flattened ``p = l * J² + i * J + j`` (l the altitude layer, 0 for a single map);
  a (place, rank) pair is ``pk = p * K + k``;
- a place has ``n_moves`` moves: the 8 horizontal ones, and with several layers climb (8) and
  descend (9). The per-move tables ``r_move`` and ``step_len`` are indexed by the layer the move
  *arrives at* and the move, ``l' * n_moves + m``: a climb's cost depends on the layers it joins.
  A move that is blocked (at the grid's border, a climb at the top layer, a descent at the
  lowest) stays in place and pays the same as the move arriving there would. The learner's step
  finds the next place from one byte of border flags per place (:func:`train_episodes`); the
  other kernels read it from ``next_pos`` (P · n_moves,), the same places (tested);
- the agent's state index is ``s = p * pos_stride + k * rank_stride``: ``(K, 1)`` for the Markov
  state (i, j, k) (``--state position-cell``), ``(1, 0)`` for the paper's position-only Q-table
  (``--state position``). The *environment* always tracks the serving rank k, so the reward (the
  handoff term) is the same in both variants; only what the agent sees differs;
- the action index is ``a = m * K + k'`` (move m, rank k' at the new place); ``act_move[a]`` and
  ``act_rank[a]`` undo it without an integer division in the inner loop;
- the Q-table is a flat float32 view of the C-contiguous (S, A) table, ``q[s * A + a]``.

Random numbers come from xorshift64* (Vigna 2016) whose single 64-bit word of state lives in a
``uint64`` array owned by the caller, so a run cut into chunks draws exactly the same stream as
one long call. Per step the kernel draws one uniform ``u`` in [0, 1) (53 bits) and, only when
``u < ε``, a second draw for the random action, ``(x >> 32) * A >> 32`` (multiply-shift; its bias
is below A / 2³², i.e. < 10⁻⁸ for A = 24).

Ties among equal Q-values go to the **lowest action index** (the first maximum, like
``np.argmax``): E before W before N ... and, within a move, the strongest cell first.

No fastmath (docs/development.md#layout): the Bellman update is evaluated exactly as eq. (5),
``Q ← (1 − α) Q + α (W + β max Q(s', ·))``, in float64 and rounded to float32 on store, so a
pure-Python reference with the same operation order reproduces the table bit for bit.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.cpython.unsafe.numbers import trailing_zeros
from numba.extending import intrinsic

from .._jit import jit

_XS_MULT = np.uint64(0x2545F4914F6CDD1D)
_S12 = np.uint64(12)
_S25 = np.uint64(25)
_S27 = np.uint64(27)
_S11 = np.uint64(11)
_S32 = np.uint64(32)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53

#: the bit of ``place_flags`` that marks a landing place (the lower bits mark borders)
LANDING = np.uint8(128)

# status codes of a greedy rollout
REACHED = 0
LOOP = 1
STEP_LIMIT = 2


@jit
def xs_step(x):
    """One xorshift64* step on a state held in a variable: (next state, output), both uint64."""
    x ^= x >> _S12
    x ^= x << _S25
    x ^= x >> _S27
    return x, x * _XS_MULT


@jit
def xs_uniform(y):
    """The float64 uniform in [0, 1) of the output ``y`` of one draw (its top 53 bits)."""
    return np.float64(y >> _S11) * _INV53


@jit
def xs_below(y, n):
    """The integer in [0, n) of the output ``y`` of one draw (top 32 bits, multiply-shift)."""
    return np.int64(((y >> _S32) * np.uint64(n)) >> _S32)


@jit
def rng_next(rng):
    """One xorshift64* output (uint64); advances ``rng[0]`` (must be non-zero)."""
    x, y = xs_step(rng[0])
    rng[0] = x
    return y


@jit
def rng_uniform(rng):
    """A float64 uniform in [0, 1) from the top 53 bits of one draw."""
    return xs_uniform(rng_next(rng))


@jit
def rng_below(rng, n):
    """An integer in [0, n) from the top 32 bits of one draw (multiply-shift)."""
    return xs_below(rng_next(rng), n)


@jit
def row_argmax(q, base, n):
    """(max, first index of the max) of ``q[base : base + n]``, n ≥ 8; lowest index wins ties.

    The first 8 ⌊n / 8⌋ values are split into 8 blocks of ⌊n / 8⌋ consecutive actions (for
    n = 8 K, one block per move); the n mod 8 values after them (the layer changes of a stack with
    K odd, say) are scanned last, each taken only when strictly larger. Each block keeps
    its first maximum (strict ``>`` while scanning up), then a three-level tournament merges the
    blocks, taking the right one only when strictly larger; since every index of a left block is
    below every index of a right block, the winner is the lowest-index maximum, as ``np.argmax``.
    The eight chains are independent (instruction-level parallelism) and the selects compile to
    branch-free code. Indices are unsigned so that no negative-index wraparound is emitted.
    """
    kk = np.uint64(n >> 3)
    b0 = np.uint64(base)
    b1 = b0 + kk
    b2 = b1 + kk
    b3 = b2 + kk
    b4 = b3 + kk
    b5 = b4 + kk
    b6 = b5 + kk
    b7 = b6 + kk
    v0 = q[b0]
    i0 = b0
    v1 = q[b1]
    i1 = b1
    v2 = q[b2]
    i2 = b2
    v3 = q[b3]
    i3 = b3
    v4 = q[b4]
    i4 = b4
    v5 = q[b5]
    i5 = b5
    v6 = q[b6]
    i6 = b6
    v7 = q[b7]
    i7 = b7
    for dd in range(1, n >> 3):
        d = np.uint64(dd)
        w = q[b0 + d]
        g = w > v0
        v0 = w if g else v0
        i0 = b0 + d if g else i0
        w = q[b1 + d]
        g = w > v1
        v1 = w if g else v1
        i1 = b1 + d if g else i1
        w = q[b2 + d]
        g = w > v2
        v2 = w if g else v2
        i2 = b2 + d if g else i2
        w = q[b3 + d]
        g = w > v3
        v3 = w if g else v3
        i3 = b3 + d if g else i3
        w = q[b4 + d]
        g = w > v4
        v4 = w if g else v4
        i4 = b4 + d if g else i4
        w = q[b5 + d]
        g = w > v5
        v5 = w if g else v5
        i5 = b5 + d if g else i5
        w = q[b6 + d]
        g = w > v6
        v6 = w if g else v6
        i6 = b6 + d if g else i6
        w = q[b7 + d]
        g = w > v7
        v7 = w if g else v7
        i7 = b7 + d if g else i7
    g = v1 > v0
    v0 = v1 if g else v0
    i0 = i1 if g else i0
    g = v3 > v2
    v2 = v3 if g else v2
    i2 = i3 if g else i2
    g = v5 > v4
    v4 = v5 if g else v4
    i4 = i5 if g else i4
    g = v7 > v6
    v6 = v7 if g else v6
    i6 = i7 if g else i6
    g = v2 > v0
    v0 = v2 if g else v0
    i0 = i2 if g else i0
    g = v6 > v4
    v4 = v6 if g else v4
    i4 = i6 if g else i4
    g = v4 > v0
    v0 = v4 if g else v0
    i0 = i4 if g else i0
    for dd in range(8 * (n >> 3), n):
        d = b0 + np.uint64(dd)
        w = q[d]
        g = w > v0
        v0 = w if g else v0
        i0 = d if g else i0
    return v0, np.int64(i0 - b0)


#: the row lengths n = A with a vector argmax (:func:`argmax_row`): K = 1, 2, 3, 5 on one map
#: (8 moves) and on a layer stack (10 moves). Every other n takes :func:`row_argmax`.
SIMD_ROW_LENGTHS = (8, 10, 16, 20, 24, 30, 40, 50)


def _emit_vector_argmax(builder, data, base, n):
    """LLVM IR of (max, first index of the max) of ``data[base : base + n]`` for a fixed
    8 ≤ n ≤ 64, with 8-wide float32 vectors (one AVX register); ``data`` a float*, ``base`` an
    i64. Returns the two IR values (float, i64).

    The row is covered by ⌈n / 8⌉ unaligned ``<8 x float>`` loads at offsets 0, 8, 16, ... and,
    when 8 ∤ n, one last load at n − 8 that overlaps the one before it. Their lane-wise maximum
    (``fcmp ogt`` + ``select``, i.e. ``vmaxps``: exact, no ``maxnum``, no fastmath) is reduced
    across lanes by three butterfly shuffles, which leave the maximum M in every lane; each load
    is then compared with M (``fcmp oeq``), its ``<8 x i1>`` mask becomes the bits
    [offset, offset + 8) of one 64-bit word (an overlapping load sets again bits an earlier load
    set, so OR is exact) and ``cttz`` of that word is the first index i with q[i] == M. The value
    returned is q[i] loaded again, so every bit of it (the sign of a zero maximum) is the first
    maximum's: exactly what :func:`row_argmax` returns, **for every row without NaN** (Q-values
    are never NaN: finite rewards, a finite initial table; tests/test_rl_kernels.py checks ties,
    ±0.0, ±inf, huge and subnormal values at every alignment). With a NaN in the row the result
    may differ from the scalar path's but stays in the row: bit n − 1 is always set, so the index
    is at most n − 1. The IR is target-independent: without AVX LLVM splits each vector into
    two SSE registers, with the same result.
    """
    offsets = list(range(0, n - 7, 8))
    if n % 8:
        offsets.append(n - 8)
    v8 = ir.VectorType(ir.FloatType(), 8)
    i64 = ir.IntType(64)
    row = builder.gep(data, [base])
    vecs = [builder.load(builder.bitcast(builder.gep(row, [ir.Constant(i64, o)]),
                                         v8.as_pointer()), align=4) for o in offsets]
    acc = vecs[0]
    for v in vecs[1:]:
        acc = builder.select(builder.fcmp_ordered(">", v, acc), v, acc)
    for h in (4, 2, 1):
        perm = ir.Constant(ir.VectorType(ir.IntType(32), 8), [i ^ h for i in range(8)])
        sh = builder.shuffle_vector(acc, acc, perm)
        acc = builder.select(builder.fcmp_ordered(">", sh, acc), sh, acc)
    bits = ir.Constant(i64, 1 << (n - 1))
    for o, v in zip(offsets, vecs):
        m8 = builder.zext(builder.bitcast(builder.fcmp_ordered("==", v, acc), ir.IntType(8)), i64)
        bits = builder.or_(bits, builder.shl(m8, ir.Constant(i64, o)) if o else m8)
    idx = builder.cttz(bits, ir.Constant(ir.IntType(1), 1))
    return builder.load(builder.gep(row, [idx]), align=4), idx


def _is_flat_q(q):
    return (isinstance(q, types.Array) and q.ndim == 1 and q.dtype == types.float32
            and q.layout == "C")


def vector_argmax(n):
    """An intrinsic ``(q, base) -> (max, first index of the max)`` of ``q[base : base + n]``
    running :func:`_emit_vector_argmax` for a fixed 8 ≤ n ≤ 64, whatever n (for the tests; the
    kernels call :func:`argmax_row`)."""
    if not 8 <= n <= 64:
        raise ValueError("n must be in [8, 64]")

    @intrinsic
    def vector_argmax_n(typingctx, q, base):
        if not (_is_flat_q(q) and isinstance(base, types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            arr = context.make_array(signature.args[0])(context, builder, args[0])
            b = context.cast(builder, args[1], signature.args[1], types.int64)
            return context.make_tuple(builder, signature.return_type,
                                      list(_emit_vector_argmax(builder, arr.data, b, n)))

        return types.Tuple((types.float32, types.int64))(q, base), codegen

    return vector_argmax_n


@intrinsic
def argmax_row(typingctx, q, base, n):
    """``argmax_row(q, base, n)``: (max, first index of the max) of ``q[base : base + n]``, what
    every kernel calls. A switch on n: the vector code of :func:`_emit_vector_argmax` for the n of
    :data:`SIMD_ROW_LENGTHS`, a call of :func:`row_argmax` (the reference, any n ≥ 8) for the
    others; the same result bit for bit. ``q``: the flat C-contiguous float32 Q-table.

    An intrinsic rather than a jitted helper: the vector code is emitted in place, with no call
    and no reference counting of ``q`` (a helper inlined at Numba-IR level increfs and decrefs
    its array arguments around every call site, two calls into the runtime per argmax); the
    scalar fallback stays one out-of-line call, as before.
    """
    if not (_is_flat_q(q) and isinstance(base, types.Integer) and isinstance(n, types.Integer)):
        return None
    ret = types.Tuple((types.float32, types.int64))
    sig = ret(q, base, n)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        b = context.cast(builder, args[1], signature.args[1], types.int64)
        nn = context.cast(builder, args[2], signature.args[2], types.int64)
        i64 = ir.IntType(64)
        fallback = builder.append_basic_block("argmax_scalar")
        merge = builder.append_basic_block("argmax_done")
        switch = builder.switch(nn, fallback)
        results = []
        for width in SIMD_ROW_LENGTHS:
            block = builder.append_basic_block(f"argmax_simd{width}")
            switch.add_case(ir.Constant(i64, width), block)
            builder.position_at_end(block)
            results.append((*_emit_vector_argmax(builder, arr.data, b, width), builder.block))
            builder.branch(merge)
        builder.position_at_end(fallback)
        tup = context.compile_internal(
            builder, row_argmax.py_func, ret(signature.args[0], types.int64, types.int64),
            [args[0], b, nn])
        results.append((builder.extract_value(tup, 0), builder.extract_value(tup, 1),
                        builder.block))
        builder.branch(merge)
        builder.position_at_end(merge)
        val = builder.phi(ir.FloatType())
        idx = builder.phi(i64)
        for v, i, blk in results:
            val.add_incoming(v, blk)
            idx.add_incoming(i, blk)
        return context.make_tuple(builder, ret, [val, idx])

    return sig, codegen


@jit
def best_start(q, n_actions, starts, start_k, pos_stride, rank_stride):
    """The index u of the take-off place ``starts[u]`` whose state (rank ``start_k``) has the
    highest max Q (the lowest u on ties): with several allowed take-off layers the choice of one
    is a decision of value max Q(s_u, ·), as take-off is not in J."""
    best = 0
    best_v = np.float32(0.0)
    for u in range(starts.shape[0]):
        s = starts[u] * pos_stride + start_k * rank_stride
        v, a = argmax_row(q, s * n_actions, n_actions)
        if u == 0 or v > best_v:
            best = u
            best_v = v
    return best


@jit
def train_episodes(q, n_actions, n_moves, act_move, act_rank, place_flags, move_block, move_off,
                   move_dl, code, r_below, r_move, r_ho, step_len, pos_stride, rank_stride,
                   n_ranks, n_plane, starts, start_layer, start_len, start_k, alpha, beta,
                   eps_state, eps_min, eps_dec, max_steps, max_len_m, n_episodes, rng, ep_return,
                   ep_steps, ep_reached, counters, cur_p, cur_k, best_p, best_k, best_info,
                   replay, cur_a, cur_r, sweep, seen, vprop, queue, in_q, qinfo, prev_pos):
    """Run ``n_episodes`` whole Q-learning episodes in place (Algorithm 1, eqs. (5), (6)).

    Parameters
    ----------
    q : ndarray(float32, (S * A,)) the flat Q-table, updated in place.
    n_actions : A = n_moves K.
    n_moves : 8 (one map) or 10 (a stack: climb and descend too).
    act_move, act_rank : ndarray(int64, (A,)) move m and rank k' of each action.
    place_flags : ndarray(uint8, (P,)) per place: the borders it lies on (bits of ``move_block``)
        and :data:`LANDING` at a landing place.
    move_block, move_off, move_dl : ndarray (n_moves,): move m is blocked (stays in place) at p
        when ``place_flags[p] & move_block[m]``, else it leads to p + ``move_off[m]`` and changes
        the layer by ``move_dl[m]`` (0, +1 climb, -1 descend). No table of next places: the next
        place is a few instructions, not a load from a table of P · n_moves entries.
    code : ndarray(int32, (P * K,)) 2 · (serving cell id of (p, k)) + 1 where its RSRP < T_th:
        the cell and the flag of the signal term in one load.
    r_below : -w_sig, the signal term where the flag is set (0 elsewhere).
    r_move : ndarray(float64, (L * n_moves,)) -w_en |W_mo| of move m arriving at layer l';
        ``r_ho`` = -w_ho.
    step_len : ndarray(float64, (L * n_moves,)) what the move spends of the budget, in metres of
        horizontal flight (a blocked move still pays it).
    pos_stride, rank_stride, n_ranks : state index s = p * pos_stride + k * rank_stride; K.
    n_plane : J², the places per layer.
    starts, start_layer, start_len : ndarray (U,) the allowed take-off places, their layers and
        the budget their take-off spends above the cheapest one's (m). With U > 1 an episode takes
        off from :func:`best_start`'s place, or with probability ε from a uniformly drawn one.
    start_k : the start rank.
    alpha, beta : learning rate and discount of eq. (5).
    eps_state : ndarray(float64, (1,)) ε, carried across calls; ``eps_min``, ``eps_dec``: ε
        schedule, ε ← max(ε_min, ε − ε_dec) after every action.
    max_steps, max_len_m : truncation by step count and by path length (the energy budget).
    rng : ndarray(uint64, (1,)) xorshift64* state, carried across calls.
    ep_return, ep_steps, ep_reached : per-episode learning curve (float64, int64, bool), written at
        ``counters[0]``, ``counters[0] + 1``, ...
    counters : ndarray(int64, (2,) or (3,)) episodes done, environment steps done (updated per
        episode); a third element above 0 bounds the work of this call, its steps plus the states
        its model sweeps pop: it returns once they reach it, after an episode or within the
        episode's sweep (the rest of the sweep left queued, ``qinfo[1]`` > 0: the next call ends
        it first, even with ``n_episodes`` = 0). How the caller bounds a call's time: the results
        do not depend on where calls end.
    cur_p, cur_k : ndarray(int64, (max_steps + 1,)) scratch for the running episode.
    best_p, best_k : ndarray(int64, (max_steps + 1,)) the best reaching episode's places, ranks.
    best_info : ndarray(float64, (3,)) [its return, its number of waypoints, its episode index];
        return -inf while no episode has reached the goal.
    replay : bool. After an episode that reached the goal, apply eq. (5) once more to each of its
        transitions, last to first (episodic backward update): with α = β = 1 the episode's
        return reaches the start state in one pass.
    cur_a, cur_r : ndarray(int64 / float64, (max_steps + 1,)) scratch: the running episode's
        actions and rewards (read only when ``replay``).
    sweep : bool. Remember every transition taken (``seen``) and, after every episode, propagate
        the changed values backwards over all of them (:func:`sweep_model`). Only for the Markov
        state (``rank_stride`` = 1, ``pos_stride`` = K), where the model is deterministic.
    seen, vprop, queue, in_q, qinfo, prev_pos : the model of :func:`sweep_model`. ``seen``:
        uint64 (S · W,), W = ⌈2 n_moves K / 64⌉ words per state s': bit (2 m + b) K + k of the
        words of s' is set once (p, k) → s' by move m was tried, b = 0 from another place,
        b = 1 the blocked move m at s' itself (the transitions into the goal are not kept:
        nothing bootstraps from the goal). The bits run in the order the sweep visits the
        predecessors, so that it visits them by the set bits alone. ``vprop``: float32 (S,)
        the value each state last propagated; ``queue``: int64 (S,) FIFO ring of states to
        propagate, ``in_q`` uint8 (S,) its membership flags; ``qinfo``: int64 (3,) [head,
        length, states popped so far]; ``prev_pos``: int64 (P n_moves,) the place from which
        move m leads to p (-1: none).

    Episode end (docs/qlearning.md#mdp): reaching a landing place terminates (target = W,
    terminal value 0); the step limit, or a path length above ``max_len_m``, truncates (the last
    update still bootstraps).
    """
    one_minus_alpha = 1.0 - alpha
    n_words = (2 * n_moves * n_ranks + 63) >> 6
    n_starts = starts.shape[0]
    eps = eps_state[0]
    e0 = counters[0]
    total = counters[1]
    budget = counters[2] if counters.shape[0] > 2 else 0
    total0 = total
    pops0 = qinfo[2]
    if sweep and qinfo[1] > 0:  # the last episode's sweep, cut short by the last call's budget
        sweep_model(q, n_actions, n_moves, n_ranks, n_plane, prev_pos, code, r_below, r_move,
                    r_ho, alpha, beta, seen, vprop, queue, in_q, qinfo, budget)
        if qinfo[1] > 0:
            return total
    # the generator's state in a variable (a register), not in rng[0]: a store to q could
    # alias rng, so rng[0] would be stored and reloaded around every draw
    x = rng[0]
    for e in range(e0, e0 + n_episodes):
        u0 = 0
        if n_starts > 1:  # the take-off layer: ε-greedy on max Q (no draw for one layer)
            x, y = xs_step(x)
            if xs_uniform(y) < eps:
                x, y = xs_step(x)
                u0 = xs_below(y, n_starts)
            else:
                u0 = best_start(q, n_actions, starts, start_k, pos_stride, rank_stride)
        p = starts[u0]
        lay = start_layer[u0]
        k = start_k
        fl = place_flags[p]
        c = code[p * n_ranks + k] >> 1
        s = p * pos_stride + k * rank_stride
        mx, am = argmax_row(q, s * n_actions, n_actions)
        ret = 0.0
        length = start_len[u0]
        reached = False
        changed = False
        cur_p[0] = p
        cur_k[0] = k
        t = 0
        while t < max_steps:
            x, y = xs_step(x)
            if xs_uniform(y) < eps:
                x, y = xs_step(x)
                a = xs_below(y, n_actions)
            else:
                a = am
            eps = max(eps_min, eps - eps_dec)
            ua = np.uint64(a)
            m = act_move[ua]
            k2 = act_rank[ua]
            um = np.uint64(m)
            blocked = (fl & move_block[um]) != 0
            p2 = p if blocked else p + move_off[um]
            lay2 = lay if blocked else lay + move_dl[um]
            mi = np.uint64(lay2 * n_moves + m)
            code2 = code[np.uint64(p2 * n_ranks + k2)]
            c2 = code2 >> 1
            # the signal and handoff terms without a branch: 0.0 where the flag is clear, and
            # r_ho * 0 adds -0.0, which leaves r unchanged
            r = r_move[mi] + (r_below if code2 & 1 else 0.0) + r_ho * (c2 != c)
            idx = np.uint64(s * n_actions + a)
            cur_a[np.uint64(t)] = a
            cur_r[np.uint64(t)] = r
            t += 1
            ret += r
            length += step_len[mi]
            cur_p[np.uint64(t)] = p2
            cur_k[np.uint64(t)] = k2
            fl = place_flags[np.uint64(p2)]
            if fl & LANDING:
                new = np.float32(one_minus_alpha * q[idx] + alpha * r)
                old = q[idx]
                changed |= new != old
                q[idx] = new
                if sweep:
                    qinfo[1] = enqueue(queue, in_q, vprop, s, old, new, qinfo[0], qinfo[1])
                reached = True
                break
            s2 = p2 * pos_stride + k2 * rank_stride
            mx2, am2 = argmax_row(q, s2 * n_actions, n_actions)
            new = np.float32(one_minus_alpha * q[idx] + alpha * (r + beta * mx2))
            old = q[idx]
            changed |= new != old
            q[idx] = new
            if sweep:
                # remember the transition: bit (2 m + blocked) K + k of the words of s2
                b = (2 * m + (p2 == p)) * n_ranks + k
                wi = s2 * n_words + (b >> 6)
                seen[wi] |= np.uint64(1) << np.uint64(b & 63)
                qinfo[1] = enqueue(queue, in_q, vprop, s, old, new, qinfo[0], qinfo[1])
            if s2 == s:  # the row we just changed is the next state's row
                mx2, am2 = argmax_row(q, s2 * n_actions, n_actions)
            if length > max_len_m:
                break
            p = p2
            lay = lay2
            k = k2
            c = c2
            s = s2
            am = am2
        # a pass over an episode none of whose updates changed a value would change nothing
        # either (the same targets from the same rows): skipping it is exact
        if replay and reached and changed:
            backward_update(q, n_actions, cur_p, cur_k, cur_a, cur_r, t, pos_stride,
                            rank_stride, alpha, beta)
        ep_return[e] = ret  # (the bookkeeping reads no value: it may come before the sweep)
        ep_steps[e] = t
        ep_reached[e] = reached
        total += t
        if reached and ret > best_info[0]:
            for u in range(t + 1):
                best_p[u] = cur_p[u]
                best_k[u] = cur_k[u]
            best_info[0] = ret
            best_info[1] = t + 1
            best_info[2] = e
        counters[0] = e + 1
        counters[1] = total
        eps_state[0] = eps
        rng[0] = x
        if sweep and qinfo[1] > 0:
            left = 0  # pops this call may still do (0: no bound)
            if budget > 0:
                left = max(1, budget - (total - total0) - (qinfo[2] - pops0))
            sweep_model(q, n_actions, n_moves, n_ranks, n_plane, prev_pos, code, r_below, r_move,
                        r_ho, alpha, beta, seen, vprop, queue, in_q, qinfo, left)
            if qinfo[1] > 0:  # cut short: the next call ends it before anything reads q
                break
        if budget > 0 and (total - total0) + (qinfo[2] - pops0) >= budget:
            break
    return total


@jit
def relaxed_cost_to_go(next_pos, n_moves, step_cost, terminal, n_pos, out):
    """Cheapest cost from every place to the nearest ``terminal`` place over the moves of
    ``next_pos`` (Bellman-Ford sweeps, alternating in direction, until nothing changes).

    ``next_pos`` (P · n_moves,) gives the place after move m (itself when blocked, such moves are
    skipped); ``step_cost`` (P · n_moves,) the cost ≥ 0 of moving from p with move m. ``out`` (P,)
    float64 receives the costs (inf where no landing place can be reached).
    """
    for p in range(n_pos):
        out[p] = 0.0 if terminal[p] else np.inf
    changed = True
    forward = True
    while changed:
        changed = False
        for u in range(n_pos):
            p = u if forward else n_pos - 1 - u
            if terminal[p]:
                continue
            best = out[p]
            for m in range(n_moves):
                p2 = next_pos[p * n_moves + m]
                if p2 != p:
                    c = step_cost[p * n_moves + m] + out[p2]
                    if c < best:
                        best = c
            if best < out[p]:
                out[p] = best
                changed = True
        forward = not forward


@jit
def relaxed_q(q, n_moves, next_pos, n_plane, cell, r_sig, r_move, r_ho, h, terminal, n_pos,
              n_ranks, with_rank):
    """Fill ``q`` (S, n_moves K) float32 with Q₀(s, a) = W(s, a) − H(p'): the move's reward
    (eq. (6); without the handoff term when the state has no rank, ``with_rank`` False) plus the
    relaxed cost-to-go ``h`` of the place p' it leads to (0 at a landing place)."""
    n_actions = n_moves * n_ranks
    for p in range(n_pos):
        for m in range(n_moves):
            p2 = next_pos[p * n_moves + m]
            mi = (p2 // n_plane) * n_moves + m
            future = 0.0 if terminal[p2] else -h[p2]
            for k2 in range(n_ranks):
                a = m * n_ranks + k2
                base = r_move[mi] + r_sig[p2 * n_ranks + k2] + future
                if with_rank:
                    c2 = cell[p2 * n_ranks + k2]
                    for k in range(n_ranks):
                        ho = r_ho if cell[p * n_ranks + k] != c2 else 0.0
                        q[(p * n_ranks + k) * n_actions + a] = np.float32(base + ho)
                else:
                    q[p * n_actions + a] = np.float32(base)


@jit
def backward_update(q, n_actions, cur_p, cur_k, cur_a, cur_r, t, pos_stride, rank_stride, alpha,
                    beta):
    """Eq. (5) on the transitions of an episode that reached the goal, from the last (terminal:
    target = W) back to the first, each bootstrapping on the row its successor just updated."""
    one_minus_alpha = 1.0 - alpha
    for u in range(t - 1, -1, -1):
        s = cur_p[u] * pos_stride + cur_k[u] * rank_stride
        idx = np.uint64(s * n_actions + cur_a[u])
        if u == t - 1:
            target = cur_r[u]
        else:
            s2 = cur_p[u + 1] * pos_stride + cur_k[u + 1] * rank_stride
            mx2, am2 = argmax_row(q, s2 * n_actions, n_actions)
            target = cur_r[u] + beta * mx2
        q[idx] = np.float32(one_minus_alpha * q[idx] + alpha * target)


@jit
def greedy_rollout(q, n_actions, n_moves, act_move, act_rank, next_pos, pos_stride, rank_stride,
                   starts, start_k, terminal, max_steps, out_p, out_k, visited):
    """Follow argmax Q (lowest index on ties) from (starts[u], start_k), u of :func:`best_start`.

    Stops at a landing place (``REACHED``), on revisiting an agent state (``LOOP``: a
    deterministic policy would cycle forever) or after ``max_steps`` moves (``STEP_LIMIT``).
    ``visited`` is a bool (S,) scratch array (cleared here). Writes the waypoints into ``out_p``,
    ``out_k`` (length ``max_steps + 1``) and returns (number of waypoints, status).
    """
    visited[:] = False
    p = starts[best_start(q, n_actions, starts, start_k, pos_stride, rank_stride)]
    k = start_k
    out_p[0] = p
    out_k[0] = k
    t = 0
    while True:
        s = p * pos_stride + k * rank_stride
        if visited[s]:
            return t + 1, LOOP
        visited[s] = True
        if t >= max_steps:
            return t + 1, STEP_LIMIT
        mx, a = argmax_row(q, s * n_actions, n_actions)
        p = next_pos[p * n_moves + act_move[a]]
        k = act_rank[a]
        t += 1
        out_p[t] = p
        out_k[t] = k
        if terminal[p]:
            return t + 1, REACHED


@jit
def enqueue(queue, in_q, vprop, s, old, new, head, length):
    """One Q-value of state ``s`` went from ``old`` to ``new``: append ``s`` to the FIFO ring
    ``queue`` (``length`` states from ``head``) if that can change its row maximum and it is not
    queued yet; return the new length. A state that is not queued has the maximum it last
    propagated, ``vprop[s]``; the maximum moves only if ``old`` was it or ``new`` exceeds it.

    Without a branch (which the data would mispredict): the slot after the ring's last entry is
    always free — no state is queued twice and a landing state never is (no transition starts
    there), so the ring never holds all S states — and ``s`` is written there in any case,
    counted in only when it joins."""
    vp = vprop[s]
    flag = in_q[s]
    join = (new != old) & (flag == 0) & ((old == vp) | (new > vp))
    n_states = vprop.shape[0]
    tail = head + length
    tail = tail - n_states if tail >= n_states else tail
    queue[tail] = s
    in_q[s] = flag | np.uint8(join)
    return length + np.int64(join)


@jit
def sweep_model(q, n_actions, n_moves, n_ranks, n_plane, prev_pos, code, r_below, r_move, r_ho,
                alpha, beta, seen, vprop, queue, in_q, qinfo, max_pops):
    """Dyna-style planning over the transitions tried so far (Sutton 1990; the queue of changed
    states as in prioritized sweeping, Moore & Atkeson 1993, here in FIFO order).

    The environment is deterministic in the state (p, k), so a tried transition (s, a) is its own
    model: its next state and reward are those it gave. States whose row may have changed wait in
    ``queue``; popping s', its value V = max Q(s', ·) is compared with the value it propagated
    last (``vprop``) and, when it differs, eq. (5) is applied to every tried (s, a) that leads to
    s', target W(s, a) + β V; each s whose row maximum may have changed is queued in turn
    (:func:`enqueue`). Runs until the queue is
    empty: with α = 1 the tried transitions are then Bellman-consistent (every Q(s, a) equals its
    target). Goal states never enter the queue (no transition starts there), so nothing
    bootstraps from them. Predecessors are enumerated move by move (the point reached backwards,
    then a blocked move at s' itself) and, for each, rank by rank: the set bits of ``seen``,
    lowest first, found by their trailing zeros — no test, and no mispredicted branch, per
    transition never tried.

    With ``max_pops`` > 0 it returns after that many pops, the rest still queued: the next call
    goes on from there, so a sweep cut into calls does exactly what one call does.
    """
    n_words = (2 * n_moves * n_ranks + 63) >> 6
    one_minus_alpha = 1.0 - alpha
    n_states = vprop.shape[0]
    # no integer division in the loops (tens of cycles each): b // K as a multiply and a shift
    # (exact while b K < 2^20: b < 2 n_moves K + 63), s // K through the reciprocal in float64,
    # set right by one where it is off (exact while s < 2^52)
    k_magic = ((1 << 20) + n_ranks - 1) // n_ranks
    inv_k = 1.0 / n_ranks
    inv_plane = 1.0 / n_plane  # (p // J², the layer, the same way)
    done = 0
    # the ring's head and length in variables (a store to q could alias qinfo), written back once
    head = qinfo[0]
    length = qinfo[1]
    while length > 0 and (max_pops <= 0 or done < max_pops):
        s2 = queue[head]
        head += 1
        if head >= n_states:
            head = 0
        length -= 1
        in_q[s2] = 0
        done += 1
        v, am = argmax_row(q, s2 * n_actions, n_actions)
        if v == vprop[s2]:
            continue
        vprop[s2] = v
        p2 = np.int64(s2 * inv_k)
        p2 += (p2 + 1) * n_ranks <= s2
        p2 -= p2 * n_ranks > s2
        k2 = s2 - p2 * n_ranks
        code2 = code[p2 * n_ranks + k2]
        c2 = code2 >> 1
        sig = r_below if code2 & 1 else 0.0
        lay2 = np.int64(p2 * inv_plane)
        lay2 += (lay2 + 1) * n_plane <= p2
        lay2 -= lay2 * n_plane > p2
        l2n = lay2 * n_moves
        base = s2 * n_words
        for wi in range(n_words):
            word = seen[base + wi]
            while word != 0:  # the set bits, lowest first: (move, blocked, rank) in order
                b = (wi << 6) + np.int64(trailing_zeros(word))
                word &= word - np.uint64(1)
                mw = (b * k_magic) >> 20
                k = b - mw * n_ranks
                m = mw >> 1
                p = p2 if mw & 1 else prev_pos[p2 * n_moves + m]
                s = p * n_ranks + k
                idx = s * n_actions + m * n_ranks + k2
                r = r_move[l2n + m] + sig + r_ho * ((code[p * n_ranks + k] >> 1) != c2)
                new = np.float32(one_minus_alpha * q[idx] + alpha * (r + beta * v))
                old = q[idx]
                q[idx] = new if new != old else old
                length = enqueue(queue, in_q, vprop, s, old, new, head, length)
    qinfo[0] = head
    qinfo[1] = length
    qinfo[2] += done


@jit
def rollout_settled(q, n_actions, n_moves, act_move, act_rank, next_pos, move_dl, cell, r_sig,
                    r_move, r_ho, step_len, pos_stride, rank_stride, n_ranks, starts, start_layer,
                    start_len, start_k, terminal, goal_len, beta, max_steps, max_len_m, visited):
    """True when the greedy rollout (:func:`greedy_rollout`) reaches a landing place within
    ``max_steps`` moves and a path length of ``max_len_m`` (``start_len`` of its take-off and
    ``goal_len`` (L,) of its landing layer included), and every Q-value on it equals, in float32,
    its one-step target: W at the landing place, W + β max Q(s', ·) before it.

    With β = 1 and a table that never fell below Q* (every initial table here is optimistic), the
    rollout's return then equals max Q(start, ·) ≥ V*(start) for the best take-off: the rollout is
    optimal."""
    visited[:] = False
    u0 = best_start(q, n_actions, starts, start_k, pos_stride, rank_stride)
    p = starts[u0]
    lay = start_layer[u0]
    k = start_k
    c = cell[p * n_ranks + k]
    length = start_len[u0]
    for _ in range(max_steps):
        s = p * pos_stride + k * rank_stride
        if visited[s]:
            return False
        visited[s] = True
        mx, a = argmax_row(q, s * n_actions, n_actions)
        m = act_move[a]
        k2 = act_rank[a]
        p2 = next_pos[p * n_moves + m]
        lay2 = lay + move_dl[m] * (p2 != p)
        mi = lay2 * n_moves + m
        pk2 = p2 * n_ranks + k2
        c2 = cell[pk2]
        r = r_move[mi] + r_sig[pk2] + r_ho * (c2 != c)
        length += step_len[mi]
        if length > max_len_m:
            return False
        if terminal[p2]:
            return mx == np.float32(r) and length + goal_len[lay2] <= max_len_m
        s2 = p2 * pos_stride + k2 * rank_stride
        mx2, am2 = argmax_row(q, s2 * n_actions, n_actions)
        if mx != np.float32(r + beta * mx2):
            return False
        p = p2
        lay = lay2
        k = k2
        c = c2
    return False
