"""Q-learning for joint trajectory planning and cell association (docs/qlearning.md#mdp, the
paper's §IV).

Environment (Gymnasium-style description of the MDP the kernels implement):

Description
    A cargo UAV flies over the J × J grid of a :class:`~uavho.mission.Mission` from the warehouse
    to the drop-off, choosing at every step a move and the cell to be served by at the new point.
Action space
    ``Discrete(8 K)``: ``a = m * K + k'``, move m in (E, W, N, S, NE, NW, SE, SW) and the rank k' of
    the serving cell among the K strongest at the new position. A move that would leave the grid
    keeps the UAV in place and still pays its cost.
Observation space
    ``state="position-cell"`` (default, Markov): s = (i, j, k), J² K states; ``state="position"``
    (the paper's literal J × J × 8 M' table): s = (i, j), J² states, while the environment still
    tracks the serving cell for the handoff term.
Reward (eq. (6))
    W = w_en W_mo + w_sig W_sig + w_ho W_ho: W_mo = −1/√2 straight, −1 diagonal; W_sig = −1 when the
    new serving cell's RSRP at the new point is below T_th; W_ho = −1 when the serving cell id
    changes.
Episode end
    Reaching the drop-off terminates (terminal value 0). The step limit ``max_steps`` or a flown
    path longer than the energy budget (``mission.energy.max_path_m``) truncates: the last update
    still bootstraps from the next state.

Learning: eq. (5) with ε-greedy exploration, ε ← max(ε_min, ε − ε_dec) after every action; ties
between equal Q-values go to the lowest action index. The default preset adds model sweeps after
every episode (``replay = "sweep"``) and stops once its greedy rollout has settled
(``stop = "converged"``). See ``docs/qlearning.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import settings as S
from ..config import Weights
from ..errors import ConfigError
from ..mission import (
    MOVE_COST,
    MOVE_DI,
    MOVE_DJ,
    MOVE_STEPS,
    N_MOVES,
    Evaluation,
    Mission,
    evaluate,
    grid_moves,
)
from ..resources import check_memory
from ..settings import PRESETS, Q_INITS, REPLAYS, STATES, STOPS, check_choice
from ..stack import StackMission, evaluate_stack, single_layer
from . import _kernels as K_

# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class AgentConfig:
    """Every hyperparameter of the Q-learning agent (docs/qlearning.md#mdp).

    Attributes
    ----------
    episodes : number of training episodes; with ``stop = "converged"`` the most it may run on
        a problem of the default size or smaller, and proportionally more on a larger one
        (:func:`episode_cap`: a 4-layer stack with K = 5 has 6.7 times the states) unless
        ``scale_cap`` is false.
    alpha : learning rate α of eq. (5), in (0, 1].
    discount : discount factor β of eq. (5), in [0, 1].
    epsilon : initial exploration rate ε₀, in [0, 1].
    epsilon_min : floor ε_min, in [0, ε₀].
    epsilon_decay : ε_dec, subtracted after every action, ≥ 0.
    max_steps : step limit per episode (truncation), ≥ 1.
    top_k : K = M', the number of candidate cells per point (actions = 8 K).
    state : "position-cell" (s = (i, j, k), Markov) or "position" (the paper's J × J × 8 M' table).
    q_init : "zero" (the paper's empty table), "octile" (the admissible heuristic
        Q₀(s, a) = −w_en (|W_mo(m)| + octile distance from the next point to the drop-off, in move
        units)) or "relaxed" (the default: the move's exact reward plus the cost-to-go of the
        mission without handoffs, see :func:`initial_q`); optimistic initialisations, equivalent
        to potential-based shaping.
    replay : "none" (the paper's Algorithm 1); "backward": after every episode that reached the
        drop-off, eq. (5) is applied once more to its transitions from the last to the first
        (episodic backward update), so that with α = β = 1 the episode's return reaches the start
        in one pass instead of one step per later episode; "sweep" (the default): after every
        episode, the changed values are propagated backwards over *every* transition tried so far
        until nothing changes (Dyna-style planning over the learned model, which is exact because
        the environment is deterministic in (i, j, k); needs ``state = "position-cell"``).
    stop : "converged" (the default): stop at the first check, every :data:`CHECK_EVERY`
        episodes, where the greedy rollout reaches the drop-off within the energy budget and is
        *settled* — each of its Q-values equals its one-step target — but after ``episodes`` at
        most. With β = 1 and the Markov state a settled rollout is optimal (every initial table
        is optimistic, so max Q(start) ≥ V*); otherwise nothing proves it and the check is not
        made (:func:`proves_optimality`). It needs α = 1 in practice: with α < 1 values approach
        their targets without reaching them. "episodes": run exactly ``episodes`` episodes.
    scale_cap : with ``stop = "converged"``, whether ``episodes`` grows with the problem's states
        as above (the CLI's ``--episodes auto``) or is the cap on every problem (``auto:N``).
    chunk_episodes : episodes per jitted call at most (only the progress granularity; results do
        not depend on it); fewer, down to one, when episodes are so slow that a call would take
        more than :data:`CALL_S`, so that Ctrl-C acts within about that.
    """

    episodes: int = 30_000
    alpha: float = 1.0
    discount: float = 1.0
    epsilon: float = 0.02
    epsilon_min: float = 0.0
    epsilon_decay: float = 1e-7
    max_steps: int = 2000
    top_k: int = 3
    state: str = "position-cell"
    q_init: str = "relaxed"
    replay: str = "sweep"
    stop: str = "converged"
    scale_cap: bool = True
    chunk_episodes: int = 500

    def __post_init__(self):
        for name, rng in (("episodes", S.EPISODES), ("alpha", S.ALPHA), ("discount", S.DISCOUNT),
                          ("epsilon", S.EPSILON), ("epsilon_min", S.EPSILON),
                          ("epsilon_decay", S.EPSILON_DECAY), ("max_steps", S.MAX_STEPS),
                          ("top_k", S.TOP_K), ("chunk_episodes", S.CHUNK_EPISODES)):
            rng.check_typed(name, getattr(self, name))
        if self.epsilon_min > self.epsilon:
            raise ConfigError(f"epsilon_min = {self.epsilon_min!r} is not allowed: it must not "
                              f"exceed epsilon = {self.epsilon!r}")
        check_choice("state", self.state, STATES)
        check_choice("q_init", self.q_init, Q_INITS)
        check_choice("replay", self.replay, REPLAYS)
        check_choice("stop", self.stop, STOPS)
        if not isinstance(self.scale_cap, bool):
            raise ConfigError(f"scale_cap = {self.scale_cap!r} is not allowed: give true or false")
        if self.replay == "sweep" and self.state != "position-cell":
            raise ConfigError("state = position cannot use replay = sweep (the default preset's): "
                              "only in the Markov state (i, j, k) is a tried transition its own "
                              "model; set replay = backward (or none)")

    def replace(self, **changes) -> AgentConfig:
        """A copy with some fields changed (``None`` values are ignored), validated again."""
        changes = {k: v for k, v in changes.items() if v is not None}
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ConfigError(f"unknown agent setting {unknown[0]!r}; known: "
                              f"{', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The paper's literal values (Sec. V): α = 0.01, β = 0.9, ε₀ = 0.99, ε_min = 0.01, 10⁴ episodes,
#: K = 3, an empty (zero) Q-table. Not given by the paper, chosen here: a 2000-step limit (≈ 17×
#: the 120 moves of the shortest path, as in ``default``) and ε_dec = 1.4·10⁻⁷, which brings ε to
#: ε_min after 7·10⁶ actions, i.e. by episode ≈ 3500 if episodes run to the step limit — where the
#: paper's Fig. 2 says its agent converged.
PAPER = AgentConfig(episodes=10_000, alpha=0.01, discount=0.9, epsilon=0.99, epsilon_min=0.01,
                    epsilon_decay=1.4e-7, max_steps=2000, top_k=3, state="position-cell",
                    q_init="zero", replay="none", stop="episodes")

#: Settings that converge (docs/qlearning.md#mdp); see ``docs/qlearning.md`` for every choice.
DEFAULT = AgentConfig()


def preset(name: str) -> AgentConfig:
    """The named preset: ``"default"`` (converges) or ``"paper"`` (the paper's literal values)."""
    return {"default": DEFAULT, "paper": PAPER}[check_choice("preset", name, PRESETS)]


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True, eq=False)
class Tables:
    """The flat tables the kernels read (see :mod:`uavho.rl._kernels`), for one map (L = 1,
    8 moves) or a stack of L layers (10 moves: climb and descend too)."""

    n_states: int
    n_actions: int
    n_ranks: int
    n_moves: int
    n_layers: int
    n_plane: int
    pos_stride: int
    rank_stride: int
    act_move: np.ndarray
    act_rank: np.ndarray
    next_pos: np.ndarray
    move_dl: np.ndarray
    place_flags: np.ndarray
    move_block: np.ndarray
    move_off: np.ndarray
    cell: np.ndarray
    r_sig: np.ndarray
    code: np.ndarray
    r_below: float
    move_units: np.ndarray
    r_move: np.ndarray
    r_ho: float
    step_len: np.ndarray
    starts: np.ndarray
    start_layer: np.ndarray
    start_len: np.ndarray
    terminal: np.ndarray
    goal_len: np.ndarray
    max_len_m: float

    @property
    def n_places(self) -> int:
        """P = L J², the places (layer, point)."""
        return self.n_layers * self.n_plane

    @property
    def start_p(self) -> int:
        """The first allowed take-off place (the only one for a single map)."""
        return int(self.starts[0])

    @property
    def goal_p(self) -> int:
        """The lowest landing place (the only one for a single map)."""
        return int(np.flatnonzero(self.terminal)[0])

    @functools.cached_property
    def prev_pos(self) -> np.ndarray:
        """:func:`prev_positions` of these tables, built once for the runs that share them (a
        sweep's seeds; the model sweeps only read it)."""
        return prev_positions(self.next_pos, self.n_moves)


#: The layer change of each move of a stack: the 8 horizontal moves, climb, descend.
STACK_MOVE_DL = np.array([0] * N_MOVES + [1, -1], dtype=np.int64)
#: The move index of a climb and of a descent in a stack's action space.
CLIMB, DESCEND = N_MOVES, N_MOVES + 1


def move_blocks(grid: int, n_layers: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The moves as the learner's kernel makes them: (place_flags (P,) uint8, move_block
    (n_moves,) uint8, move_off (n_moves,) int64). Move m from place p is blocked when
    ``place_flags[p] & move_block[m]`` (p lies on a border the move would cross), else it leads to
    ``p + move_off[m]``: the same places as :func:`next_places`. The landing bit
    (:data:`uavho.rl._kernels.LANDING`) is left for the caller to set."""
    lay, i, j = np.meshgrid(np.arange(n_layers), np.arange(grid), np.arange(grid),
                            indexing="ij")
    flags = ((i == 0) * 1 | (i == grid - 1) * 2 | (j == 0) * 4 | (j == grid - 1) * 8
             | (lay == n_layers - 1) * 16 | (lay == 0) * 32)
    di = MOVE_DI if n_layers == 1 else np.concatenate([MOVE_DI, [0, 0]])
    dj = MOVE_DJ if n_layers == 1 else np.concatenate([MOVE_DJ, [0, 0]])
    dl = STACK_MOVE_DL[:di.size] if n_layers > 1 else np.zeros(di.size, np.int64)
    block = ((di < 0) * 1 | (di > 0) * 2 | (dj < 0) * 4 | (dj > 0) * 8
             | (dl > 0) * 16 | (dl < 0) * 32)
    off = (dl * grid + di) * grid + dj
    return (flags.reshape(-1).astype(np.uint8), block.astype(np.uint8),
            off.astype(np.int64))


def next_positions(grid: int) -> np.ndarray:
    """ndarray(int64, (J * J * 8,)): flat position after each move; blocked moves stay put."""
    i, j = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
    i2 = i[:, :, None] + MOVE_DI[None, None, :]
    j2 = j[:, :, None] + MOVE_DJ[None, None, :]
    inside = (i2 >= 0) & (i2 < grid) & (j2 >= 0) & (j2 < grid)
    here = (i * grid + j)[:, :, None]
    return np.where(inside, i2 * grid + j2, here).reshape(-1).astype(np.int64)


def next_places(grid: int, n_layers: int) -> np.ndarray:
    """ndarray(int64, (L J² 10,)): the place ``l J² + i J + j`` after each move of a stack (the 8
    horizontal ones within the layer, then climb and descend); blocked moves stay put. For one
    layer, :func:`next_positions`."""
    flat = next_positions(grid)
    if n_layers == 1:
        return flat
    plane = grid * grid
    here = np.arange(plane, dtype=np.int64)
    out = np.empty((n_layers, plane, N_MOVES + 2), dtype=np.int64)
    for lay in range(n_layers):
        base = lay * plane
        out[lay, :, :N_MOVES] = flat.reshape(plane, N_MOVES) + base
        out[lay, :, CLIMB] = here + (base + plane if lay + 1 < n_layers else base)
        out[lay, :, DESCEND] = here + (base - plane if lay > 0 else base)
    return out.reshape(-1)


def prev_positions(next_pos: np.ndarray, n_moves: int = N_MOVES) -> np.ndarray:
    """ndarray(int64, (P n_moves,)): the place p != p' from which move m leads to p' (-1: none)."""
    n = next_pos.size // n_moves
    out = np.full(next_pos.size, -1, np.int64)
    src = np.repeat(np.arange(n), n_moves)
    m = np.tile(np.arange(n_moves), n)
    moved = next_pos != src
    out[next_pos[moved] * n_moves + m[moved]] = src[moved]
    return out


def as_stack(mission: Mission | StackMission) -> StackMission:
    """A mission as the one-layer stack; a stack as it is."""
    return mission if isinstance(mission, StackMission) else single_layer(mission)


def build_tables(mission: Mission | StackMission, state: str = "position-cell") -> Tables:
    """Flatten a mission, or a layer stack (docs/planners.md#stack), into the kernels' tables
    (eq. (6) split into its three terms).

    For a stack, place p = l J² + i J + j and the moves are the 8 horizontal ones, climb and
    descend; a layer change costs w_en · E(h → h') / E_diag (:class:`uavho.stack.StackMission`)
    and spends E(h → h') / (J per m) of the budget, in metres of level flight. A blocked climb
    (at the top layer) or descent (at the lowest) stays and pays the layer change arriving there.
    The budget is the stack's (:attr:`uavho.stack.StackMission.max_path_m`, after the cheapest
    allowed take-off and landing); a dearer take-off or landing layer spends the difference.
    """
    stack = as_stack(mission)
    m0 = stack.base
    grid, k, n_layers = m0.grid_size, m0.top_k, stack.n_layers
    w = m0.weights
    n_moves = N_MOVES if n_layers == 1 else N_MOVES + 2
    plane = grid * grid
    n_places = n_layers * plane
    n_actions = n_moves * k
    if state == "position-cell":
        n_states, pos_stride, rank_stride = n_places * k, k, 1
    elif state == "position":
        n_states, pos_stride, rank_stride = n_places, 1, 0
    else:
        check_choice("state", state, STATES)
    below = ~stack.covered()
    start_xy = m0.start[0] * grid + m0.start[1]
    goal_xy = m0.goal[0] * grid + m0.goal[1]
    units = np.tile(MOVE_COST, (n_layers, 1))
    step_len = np.tile(MOVE_STEPS * m0.step_m, (n_layers, 1))
    if n_layers == 1:
        max_len_m = float(m0.energy.max_path_m)
        start_len = goal_len = np.zeros(1)
    else:  # the layer a climb or descent arrives at -> the leg it flew (or tried, if blocked)
        up = stack.climb_j[np.maximum(np.arange(n_layers) - 1, 0)]
        down = stack.descent_j[np.minimum(np.arange(n_layers), n_layers - 2)]
        per_m = m0.energy.j_per_m
        diag = stack.diagonal_move_j
        units = np.concatenate([units, np.stack([up, down], 1) / diag], 1)
        step_len = np.concatenate([step_len, np.stack([up, down], 1) / per_m], 1)
        max_len_m = float(stack.max_path_m)
        to_j = np.array([stack.takeoff_j(lay) for lay in range(n_layers)])
        start_len = (to_j - to_j[list(stack.start_layers)].min()) / per_m
        goal_len = (to_j - to_j[list(stack.goal_layers)].min()) / per_m
    starts = np.array([lay * plane + start_xy for lay in stack.start_layers], dtype=np.int64)
    terminal = np.zeros(n_places, dtype=np.uint8)
    terminal[[lay * plane + goal_xy for lay in stack.goal_layers]] = 1
    place_flags, move_block, move_off = move_blocks(grid, n_layers)
    place_flags[terminal == 1] |= K_.LANDING
    ids = stack.top_ids.reshape(-1).astype(np.int64)  # indices into the M cells: 2 id + 1 fits
    return Tables(
        n_states=n_states, n_actions=n_actions, n_ranks=k, n_moves=n_moves, n_layers=n_layers,
        n_plane=plane, pos_stride=pos_stride, rank_stride=rank_stride,
        act_move=np.repeat(np.arange(n_moves, dtype=np.int64), k),
        act_rank=np.tile(np.arange(k, dtype=np.int64), n_moves),
        next_pos=next_places(grid, n_layers),
        move_dl=STACK_MOVE_DL[:n_moves].copy() if n_layers > 1 else np.zeros(N_MOVES, np.int64),
        place_flags=place_flags, move_block=move_block, move_off=move_off,
        cell=np.ascontiguousarray(stack.top_ids.reshape(-1), dtype=np.int32),
        r_sig=np.where(below, -float(w.w_sig), 0.0).reshape(-1),
        code=np.ascontiguousarray(ids * 2 + below.reshape(-1), dtype=np.int32),
        r_below=-float(w.w_sig),
        move_units=np.ascontiguousarray(units.reshape(-1)),
        r_move=np.ascontiguousarray(-(float(w.w_en) * units.reshape(-1))),
        r_ho=-float(w.w_ho),
        step_len=np.ascontiguousarray(step_len.reshape(-1)),
        starts=starts,
        start_layer=np.array(stack.start_layers, dtype=np.int64),
        start_len=np.ascontiguousarray(start_len[list(stack.start_layers)], dtype=np.float64),
        terminal=terminal,
        goal_len=np.ascontiguousarray(goal_len, dtype=np.float64),
        max_len_m=max_len_m,
    )


def episode_args(t: Tables, config: AgentConfig, eps_state: np.ndarray) -> tuple:
    """The arguments of :func:`uavho.rl._kernels.train_episodes` from ``n_actions`` to
    ``max_len_m`` (everything that describes the MDP and the agent)."""
    return (t.n_actions, t.n_moves, t.act_move, t.act_rank, t.place_flags, t.move_block,
            t.move_off, t.move_dl, t.code, t.r_below, t.r_move, t.r_ho, t.step_len, t.pos_stride,
            t.rank_stride, t.n_ranks, t.n_plane, t.starts, t.start_layer, t.start_len, 0,
            float(config.alpha),
            float(config.discount), eps_state, float(config.epsilon_min),
            float(config.epsilon_decay), int(config.max_steps), t.max_len_m)


def octile_moves(mission: Mission) -> np.ndarray:
    """ndarray(float64, (J, J)): octile distance to the drop-off in move units (|W_mo| summed).

    min(|Δi|, |Δj|) diagonal moves (1 each) plus the rest straight (1/√2 each): the cheapest
    obstacle-free move cost to the goal, a lower bound on every path's Σ|W_mo|.
    """
    grid = mission.grid_size
    i, j = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
    di = np.abs(i - mission.goal[0])
    dj = np.abs(j - mission.goal[1])
    lo, hi = np.minimum(di, dj), np.maximum(di, dj)
    return lo * 1.0 + (hi - lo) * (1.0 / math.sqrt(2.0))


def _arrival_moves(t: Tables) -> np.ndarray:
    """ndarray(int64, (P n_moves,)): the ``r_move`` / ``step_len`` index l' n_moves + m of every
    (place, move)."""
    m = np.tile(np.arange(t.n_moves), t.n_places)
    return (t.next_pos // t.n_plane) * t.n_moves + m


def relaxed_cost_to_go(mission: Mission | StackMission, tables: Tables) -> np.ndarray:
    """ndarray(float64, (P, )): the cheapest cost-to-go of the *relaxed* mission, without the
    handoff term and with the best rank at every place: moving from p by m costs
    w_en |W_mo(m)| + w_sig [every rank at the next place is below T_th]. A lower bound on the
    true cost-to-go from (p, k) for every k (0 at a landing place)."""
    t = tables
    w = as_stack(mission).base.weights
    below_all = (t.r_sig.reshape(t.n_places, t.n_ranks) < 0).all(axis=1)
    nxt = t.next_pos
    step_cost = (float(w.w_en) * t.move_units[_arrival_moves(t)]
                 + float(w.w_sig) * below_all[nxt])
    out = np.empty(t.n_places, dtype=np.float64)
    K_.relaxed_cost_to_go(nxt, t.n_moves, step_cost, t.terminal, t.n_places, out)
    return out


def _relaxed_q(mission: Mission | StackMission, config: AgentConfig, t: Tables) -> np.ndarray:
    q = np.empty((t.n_states, t.n_actions), dtype=np.float32)
    K_.relaxed_q(q.reshape(-1), t.n_moves, t.next_pos, t.n_plane, t.cell, t.r_sig, t.r_move,
                 t.r_ho, relaxed_cost_to_go(mission, t), t.terminal, t.n_places, t.n_ranks,
                 config.state == "position-cell")
    return q


def initial_q(mission: Mission | StackMission, config: AgentConfig,
              tables: Tables | None = None) -> np.ndarray:
    """The initial Q-table, ndarray(float32, (S, A)), C-contiguous.

    ``zero``: the paper's empty table. ``octile``: Q₀(s, a) = −w_en (|W_mo(m)| + h(p')) with p' the
    point move m leads to and h the octile distance of :func:`octile_moves`. ``relaxed``: Q₀(s, a)
    = W(s, a) − H(p'), the exact reward of the move (eq. (6)) plus the cost-to-go H of the relaxed
    mission (:func:`relaxed_cost_to_go`: no handoff term, the best rank everywhere). Every reward
    term is ≤ 0 and h, H are lower bounds on the remaining cost, so Q₀ ≥ Q* (optimistic and
    admissible), which keeps the optimal policy (Wiewiora 2003: equivalent to potential-based
    shaping) and makes the untrained greedy policy head for the drop-off — around coverage holes
    with ``relaxed``. For a stack the same holds over places, a layer change costing its |W_mo|.
    """
    t = tables if tables is not None else build_tables(mission, config.state)
    if config.q_init == "zero":
        return np.zeros((t.n_states, t.n_actions), dtype=np.float32)
    if config.q_init == "relaxed":
        return _relaxed_q(mission, config, t)
    base = as_stack(mission).base
    h = octile_moves(base).reshape(-1)
    w_en = float(base.weights.w_en)
    units = t.move_units[_arrival_moves(t)].reshape(-1, t.n_moves)
    per_pm = -w_en * (units + h[t.next_pos.reshape(-1, t.n_moves) % t.n_plane])  # (P, moves)
    k = t.n_ranks
    per_pa = np.repeat(per_pm, k, axis=1)  # (P, n_moves K): a = m K + k'
    if config.state == "position-cell":
        q = np.repeat(per_pa[:, None, :], k, axis=1).reshape(t.n_states, t.n_actions)
    else:
        q = per_pa
    return np.ascontiguousarray(q, dtype=np.float32)


# --------------------------------------------------------------------------- results


def moving_mean(v: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving mean (the first ``window - 1`` values average what exists so far)."""
    v = np.asarray(v, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(v)])
    n = np.arange(1, v.size + 1)
    lo = np.maximum(0, n - window)
    return (c[n] - c[lo]) / (n - lo)


def smoothing_window(n_episodes: int) -> int:
    """The moving-mean window of the learning curves: 1 % of the episodes (at least 1)."""
    return max(1, n_episodes // 100)


@dataclass(frozen=True)
class LearningCurve:
    """Per-episode record: undiscounted return (float64), steps (int64), reached (bool)."""

    episode_return: np.ndarray
    episode_steps: np.ndarray
    episode_reached: np.ndarray

    def stable_episode(self, tolerance: float = 0.01) -> int | None:
        """The first episode from which the moving-mean return (window :func:`smoothing_window`)
        stays within ``tolerance`` (relative) of its final value; None for an empty curve."""
        n = self.episode_return.size
        if n == 0:
            return None
        ma = moving_mean(self.episode_return, smoothing_window(n))
        final = ma[-1]
        off = np.abs(ma - final) > tolerance * max(abs(final), 1e-12)
        return int(np.flatnonzero(off)[-1] + 1) if off.any() else 0

    def to_dict(self) -> dict:
        return {"episode_return": [float(v) for v in self.episode_return],
                "episode_steps": [int(v) for v in self.episode_steps],
                "episode_reached": [bool(v) for v in self.episode_reached]}


@dataclass(frozen=True)
class Rollout:
    """A greedy rollout of a Q-table: its evaluation and why it stopped."""

    evaluation: Evaluation
    status: str  # "reached", "loop" (revisited a state) or "step-limit"

    @property
    def reached(self) -> bool:
        return self.status == "reached"


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` learned.

    Attributes
    ----------
    q : ndarray(float32, (S, A)) the Q-table.
    config, seed : the agent settings and the master seed.
    curve : the learning curve (only the episodes that ran).
    episodes_done, total_steps : episodes run and environment steps taken.
    train_seconds, steps_per_second : wall time of the training loop and its throughput.
    interrupted : True when Ctrl-C stopped training early (everything above is still valid).
    epsilon_final : ε after the last action.
    greedy : the greedy rollout from the start state.
    best : the best training episode that reached the drop-off (lowest objective), or None;
        ``best_episode`` is its index (or None).
    settled : the greedy rollout is proven optimal: β = 1 and the Markov state
        (:func:`proves_optimality`), and it reaches the drop-off within the budget with each of
        its Q-values equal to its one-step target.
    converged_episode : with ``stop = "converged"``, the episodes run when the check found the
        rollout settled (None when it never did).
    first_final_episode, steps_to_first_final : the first training episode whose return equals
        the greedy rollout's (None when none did, or the rollout does not reach), and the
        environment steps up to and including it.
    planning_updates : states popped by the model sweeps (``replay = "sweep"``), 0 otherwise.
    episodes_allowed : the episodes the run could take (:func:`episode_cap`).
    """

    q: np.ndarray
    config: AgentConfig
    seed: int
    curve: LearningCurve
    episodes_done: int
    total_steps: int
    train_seconds: float
    steps_per_second: float
    interrupted: bool
    epsilon_final: float
    greedy: Rollout
    best: Evaluation | None
    best_episode: int | None
    settled: bool = False
    converged_episode: int | None = None
    first_final_episode: int | None = None
    steps_to_first_final: int | None = None
    planning_updates: int = 0
    episodes_allowed: int = 0



#: With ``stop = "converged"``, the greedy rollout is checked after every CHECK_EVERY episodes.
CHECK_EVERY = 100
#: The states of the problem ``episodes`` is the cap of (150 x 150 points, K = 3, one layer);
#: a larger problem may run proportionally more before it settles (:func:`episode_cap`).
REFERENCE_STATES = 150 * 150 * 3


def episode_cap(config: AgentConfig, n_states: int) -> int:
    """The episodes a run may take: ``config.episodes``, or with ``stop = "converged"`` that
    many per :data:`REFERENCE_STATES` states of the problem (never fewer): a settled run stops
    before (on the default problem by about 7 200), and a 3-D stack with K = 5, of 6.7 times
    the states, took up to 120 000 to settle where 30 000 stopped it unsettled."""
    if config.stop != "converged" or not config.scale_cap:
        return config.episodes
    return min(max(config.episodes, math.ceil(config.episodes * n_states / REFERENCE_STATES)),
               int(S.EPISODES.hi))
#: Seconds a jitted training call should take at most: Ctrl-C, SIGTERM and the progress bar act
#: between calls (the results do not depend on where calls end). A call stops after the episode
#: at which its work — steps plus the states its model sweeps pop — reaches a budget of CALL_S
#: at the speed of the call before (FIRST_CALL_WORK for the first): episodes grow slower as the
#: model grows, by 10x within a run.
CALL_S = 0.25
FIRST_CALL_WORK = 1_000_000

ProgressFn = Callable[[dict], None]


# --------------------------------------------------------------------------- public functions


def seed_rng(seed: int) -> np.ndarray:
    """ndarray(uint64, (1,)): the xorshift64* state derived from ``seed`` by ``SeedSequence``."""
    S.SEED.check_typed("seed", seed)
    state = np.random.SeedSequence(int(seed)).generate_state(1, dtype=np.uint64)
    if state[0] == 0:  # xorshift must not start at 0 (probability 2⁻⁶⁴)
        state[0] = np.uint64(0x9E3779B97F4A7C15)
    return state


def training_bytes(mission: Mission | StackMission, config: AgentConfig) -> int:
    """Bytes :func:`train` allocates: the float32 Q-table (and its float64 initialiser), the flat
    tables per place, and the per-episode curve (L times one layer's for L layers, with 10
    moves instead of 8)."""
    stack = as_stack(mission)
    moves = N_MOVES if stack.n_layers == 1 else N_MOVES + 2
    points = stack.base.grid_size ** 2 * stack.n_layers
    states = points * (config.top_k if config.state == "position-cell" else 1)
    q = states * moves * config.top_k * (4 + 8)
    tables = points * (moves * 8 + config.top_k * (4 + 8) + 1)
    model = 0
    if config.replay == "sweep":  # tried-transition bits, prev_pos, vprop/queue/in_q
        words = (moves * config.top_k + 63) // 64
        model = states * 2 * words * 8 + points * moves * 8 + states * 13
    return q + tables + model + episode_cap(config, states) * 17


def check_mission(mission: Mission | StackMission, config: AgentConfig,
                  learning: bool = True) -> None:
    """The mission must match the agent (K) and, to learn on it (``learning``), give the learner
    a reason to land — raised before any work. A rollout learns nothing: it needs K only."""
    stack = as_stack(mission)
    mission = stack.base
    if mission.top_k != config.top_k:
        raise ConfigError(f"top_k = {config.top_k} does not match the mission's {mission.top_k} "
                          "ranks; build the mission with the same top_k")
    if learning:
        check_learnable(mission.weights, least_moves(stack))


def least_moves(mission: Mission | StackMission) -> int:
    """The fewest moves from the warehouse to the drop-off (the layer changes included)."""
    stack = as_stack(mission)
    m = stack.base
    lift = min(abs(s - g) for s in stack.start_layers for g in stack.goal_layers)
    return lift + grid_moves(m.start, m.goal)


def check_learnable(weights: Weights, moves: int | None = None) -> None:
    """Q-learning needs w_en > 0: with no energy cost a move through coverage costs nothing, so
    wandering forever returns as much as landing and the greedy policy need not reach the drop-off
    (the exact planners take w_en = 0). With ``moves`` (:func:`least_moves`), also an energy term
    the float32 Q-table can hold: a straight move's w_en |W_mo| = w_en / √2 must be at least two
    float32 spacings at the size of the returns near the best paths, about ``moves`` (the weights
    sum to 1), or a loop costs nothing there either."""
    if not float(weights.w_en) > 0.0:
        raise ConfigError(f"weights {weights.text}: Q-learning needs w_en > 0 — with no energy "
                          "cost a move through coverage costs nothing, and a policy that never "
                          "lands returns as much as one that does; give w_en > 0 (the "
                          "planners, e.g. --algorithm optimal, take w_en = 0)")
    if moves is None:
        return
    least = least_w_en(moves)
    if float(weights.w_en) < least:
        step = 10.0 ** (math.floor(math.log10(least)) - 1)  # two digits, rounded up: the
        shown = f"{math.ceil(least / step) * step:.2g}"      # bound shown is one allowed
        raise ConfigError(
            f"weights {weights.text}: Q-learning needs w_en >= {shown} on this mission — its "
            f"float32 Q-table cannot hold a smaller energy term per move next to returns of "
            f"about {moves} (the {moves} moves to the drop-off), so a loop would cost nothing "
            "and the policy need not land; give a larger w_en (the training time grows about as "
            "1/w_en: on the default map seconds at 0.001, minutes at 0.0001), or a planner "
            "(--algorithm optimal takes any w_en)")


def least_w_en(moves: int) -> float:
    """The least w_en :func:`check_learnable` allows on a mission of ``moves`` least moves."""
    spacing = float(np.spacing(np.float32(max(int(moves), 1))))
    return 2.0 * spacing * math.sqrt(2.0)


def check_step_limit(mission: Mission | StackMission, config: AgentConfig) -> None:
    """The step limit must allow the shortest path, or no episode can reach the drop-off (the
    CLI refuses such a run; the library runs it, e.g. to study truncation)."""
    check_max_steps(config.max_steps, least_moves(mission))


def check_max_steps(max_steps: int, moves: int, farthest: bool = False) -> None:
    """:func:`check_step_limit` for a mission of ``moves`` least moves (``farthest``: the
    farthest of a sweep's missions)."""
    if max_steps < moves:
        which = "the farthest mission's drop-off" if farthest else "the drop-off"
        raise ConfigError(f"max_steps = {max_steps} is too small: {which} is {moves} moves from "
                          f"the warehouse, so no episode could reach it; allow at least {moves} "
                          "(a few times more to explore)")


def proves_optimality(config: AgentConfig) -> bool:
    """Whether a settled greedy rollout is provably optimal under ``config``: β = 1 (the return
    is −J) and the Markov state (i, j, k); the stop rule ``converged`` checks only then."""
    return config.discount == 1.0 and config.state == "position-cell"


def train(mission: Mission | StackMission, config: AgentConfig = DEFAULT, seed: int = 0,
          progress: ProgressFn | None = None, optimum: float | None = None,
          q0: np.ndarray | None = None, tables: Tables | None = None) -> TrainResult:
    """Train the agent on ``mission`` (Algorithm 1) and roll the learned policy out.

    Parameters
    ----------
    mission : the mission (its top-K must equal ``config.top_k``), or a layer stack
        (:class:`uavho.stack.StackMission`): the state is then (l, i, j, k) and the actions add
        climb and descend (docs/qlearning.md#stack); one code path for both.
    config : the hyperparameters.
    seed : master seed; the same seed gives a bit-identical Q-table, curve and trajectory.
    progress : called after every chunk with a dict: ``episodes``, ``total`` (episodes),
        ``epsilon``, ``mean_return`` and ``reached_share`` (over the last chunk), ``steps``.
    optimum : J_opt of the mission, for the optimality gaps.
    q0 : an initial Q-table (S, A) float32 to continue from instead of ``config.q_init`` (it is
        copied; ``initial_q(mission, config, tables)`` gives the run the table it would start from
        anyway).
    tables : ``build_tables(mission, config.state)``, when several runs on one mission share them
        (a sweep's seeds); they are only read.

    Ctrl-C (KeyboardInterrupt) stops between chunks (each about :data:`CALL_S`, cut within a model
    sweep if need be); the result then has ``interrupted=True`` and holds what was learned so far
    (a model sweep it cut short is left as it was).
    """
    check_mission(mission, config)
    stack = as_stack(mission)
    grid = stack.base.grid_size
    layers = f" x {stack.n_layers} layers" if stack.n_layers > 1 else ""
    check_memory(training_bytes(stack, config), f"training on a {grid}x{grid}{layers} grid with "
                 f"K = {config.top_k} ({config.state})",
                 "use a coarser grid, fewer layers, a smaller top_k or state = position")
    rng = seed_rng(seed)
    t = tables if tables is not None else build_tables(mission, config.state)
    if q0 is None:
        q = initial_q(mission, config, t)
    else:
        q = np.array(q0, dtype=np.float32, order="C", copy=True)
        if q.shape != (t.n_states, t.n_actions):
            raise ConfigError(f"the initial Q-table has shape {q.shape}; this mission and state "
                              f"need {(t.n_states, t.n_actions)}")
    n = episode_cap(config, t.n_states)
    ep_return = np.zeros(n, dtype=np.float64)
    ep_steps = np.zeros(n, dtype=np.int64)
    ep_reached = np.zeros(n, dtype=np.bool_)
    counters = np.zeros(3, dtype=np.int64)  # episodes, steps, the work a call may do
    eps_state = np.array([config.epsilon], dtype=np.float64)
    m1 = config.max_steps + 1
    cur_p, cur_k = np.zeros(m1, np.int64), np.zeros(m1, np.int64)
    best_p, best_k = np.zeros(m1, np.int64), np.zeros(m1, np.int64)
    cur_a, cur_r = np.zeros(m1, np.int64), np.zeros(m1, np.float64)
    best_info = np.array([-np.inf, 0.0, -1.0])
    qf = q.reshape(-1)
    sweep = config.replay == "sweep"
    model = _Model(q, t, sweep)
    visited = np.zeros(t.n_states, dtype=np.bool_)

    interrupted = False
    converged_at = None
    provable = proves_optimality(config)
    args = episode_args(t, config, eps_state)
    tail = (rng, ep_return, ep_steps, ep_reached, counters, cur_p, cur_k, best_p, best_k,
            best_info, config.replay == "backward", cur_a, cur_r, sweep, *model.arrays())
    K_.train_episodes(qf, *args, 0, *tail)  # compile (or load) now, not inside the timing
    if config.stop == "converged" and provable:
        _settled(qf, t, config, visited)  # the stop check's kernel too (it only reads q)
    start = time.perf_counter()
    counters[2] = FIRST_CALL_WORK
    reported = 0  # the episodes the progress callback has had
    try:
        while counters[0] < n or model.info[1] > 0:
            e0 = int(counters[0])
            # a model sweep cut short by the last call's budget is ended first (no episode)
            chunk = 0 if model.info[1] > 0 else min(config.chunk_episodes, n - e0,
                                                    CHECK_EVERY - e0 % CHECK_EVERY)
            work0 = int(counters[1]) + int(model.info[2])
            t_call = time.perf_counter()
            K_.train_episodes(qf, *args, int(chunk), *tail)
            seconds_per_work = (time.perf_counter() - t_call) / max(
                1, int(counters[1]) + int(model.info[2]) - work0)
            counters[2] = max(1, min(10**12, int(CALL_S / max(seconds_per_work, 1e-12))))
            e1 = int(counters[0])
            if e1 == e0 and int(counters[1]) + int(model.info[2]) == work0:
                raise RuntimeError("the training kernel returned without doing any work")
            if model.info[1] > 0:  # nothing reads the values before that sweep has ended
                continue
            if progress is not None and e1 > reported:
                progress({"episodes": e1, "total": n, "epsilon": float(eps_state[0]),
                          "mean_return": float(ep_return[reported:e1].mean()),
                          "reached_share": float(ep_reached[reported:e1].mean()),
                          "steps": int(counters[1])})
                reported = e1
            if (config.stop == "converged" and provable and e1 % CHECK_EVERY == 0
                    and _settled(qf, t, config, visited)):
                converged_at = e1
                break
    except KeyboardInterrupt:
        interrupted = True
    seconds = time.perf_counter() - start
    done = int(counters[0])
    total_steps = int(counters[1])
    curve = LearningCurve(ep_return[:done].copy(), ep_steps[:done].copy(),
                          ep_reached[:done].copy())
    best = best_ep = None
    if best_info[0] > -np.inf:
        nb = int(best_info[1])
        best = _evaluate(stack, best_p[:nb], best_k[:nb], optimum)
        best_ep = int(best_info[2])
    greedy = rollout(stack, q, config, optimum, tables=t)
    first = _first_final(curve, greedy)
    return TrainResult(q=q, config=config, seed=int(seed), curve=curve, episodes_done=done,
                       total_steps=total_steps, train_seconds=seconds,
                       steps_per_second=total_steps / seconds if seconds > 0 else 0.0,
                       interrupted=interrupted, epsilon_final=float(eps_state[0]),
                       greedy=greedy, best=best, best_episode=best_ep,
                       settled=converged_at is not None
                       or (provable and _settled(qf, t, config, visited)),
                       converged_episode=converged_at, first_final_episode=first,
                       steps_to_first_final=None if first is None
                       else int(curve.episode_steps[:first + 1].sum()),
                       planning_updates=int(model.info[2]), episodes_allowed=n)


class _Model:
    """The arrays of the model sweeps (:func:`uavho.rl._kernels.sweep_model`); 1-element
    placeholders when ``replay`` is not ``"sweep"``."""

    def __init__(self, q: np.ndarray, t: Tables, sweep: bool):
        n_states = t.n_states if sweep else 1
        n_words = (2 * t.n_moves * t.n_ranks + 63) // 64
        self.seen = np.zeros(n_states * n_words if sweep else 1, np.uint64)
        self.vprop = (q.max(axis=1) if sweep else np.zeros(1)).astype(np.float32)
        self.queue = np.zeros(n_states, np.int64)
        self.in_q = np.zeros(n_states, np.uint8)
        self.info = np.zeros(3, np.int64)
        self.prev_pos = t.prev_pos if sweep else np.zeros(1, np.int64)

    def arrays(self) -> tuple:
        """The kernel's ``seen, vprop, queue, in_q, qinfo, prev_pos`` arguments."""
        return self.seen, self.vprop, self.queue, self.in_q, self.info, self.prev_pos


def model_arrays(q: np.ndarray, tables: Tables, sweep: bool) -> tuple:
    """The model arguments of :func:`uavho.rl._kernels.train_episodes` for the (S, A) table ``q``
    (placeholders when ``sweep`` is False)."""
    return _Model(q, tables, sweep).arrays()


def _settled(qf: np.ndarray, t: Tables, config: AgentConfig, visited: np.ndarray) -> bool:
    return bool(K_.rollout_settled(
        qf, t.n_actions, t.n_moves, t.act_move, t.act_rank, t.next_pos, t.move_dl, t.cell,
        t.r_sig, t.r_move, t.r_ho, t.step_len, t.pos_stride, t.rank_stride, t.n_ranks, t.starts,
        t.start_layer, t.start_len, 0, t.terminal, t.goal_len, float(config.discount),
        int(config.max_steps), t.max_len_m, visited))


def _first_final(curve: LearningCurve, greedy: Rollout) -> int | None:
    """The first episode whose return equals the greedy rollout's (to float64 summation order)."""
    if not greedy.reached:
        return None
    target = -greedy.evaluation.metrics.objective
    hit = curve.episode_reached & np.isclose(curve.episode_return, target, rtol=1e-9,
                                             atol=1e-12)
    return int(np.argmax(hit)) if hit.any() else None


def rollout(mission: Mission | StackMission, q: np.ndarray, config: AgentConfig,
            optimum: float | None = None, tables: Tables | None = None) -> Rollout:
    """The greedy policy of ``q`` from the start state (k = 0; of a stack, from the take-off
    layer of highest max Q), measured by :func:`evaluate` (:func:`uavho.stack.evaluate_stack`).
    ``tables``: the mission's :func:`build_tables` if at hand (they are only read).

    A rollout that revisits an agent state (the deterministic policy would loop) or exceeds
    ``config.max_steps`` moves has not reached the drop-off and is reported so.
    """
    check_mission(mission, config, learning=False)
    stack = as_stack(mission)
    t = tables if tables is not None else build_tables(stack, config.state)
    q = np.ascontiguousarray(q, dtype=np.float32)
    if q.shape != (t.n_states, t.n_actions):
        raise ConfigError(f"the Q-table has shape {q.shape}; this mission and state need "
                          f"{(t.n_states, t.n_actions)}")
    if not np.isfinite(q).all():  # as a saved table's (uavho.rl.qfile): NaN never compares
        s, a = np.argwhere(~np.isfinite(q))[0]
        raise ConfigError(f"the Q-table holds {q[s, a]} at state {s}, action {a}; the greedy "
                          "policy needs finite values")
    m1 = config.max_steps + 1
    out_p, out_k = np.zeros(m1, np.int64), np.zeros(m1, np.int64)
    visited = np.zeros(t.n_states, dtype=np.bool_)
    n, status = K_.greedy_rollout(q.reshape(-1), t.n_actions, t.n_moves, t.act_move, t.act_rank,
                                  t.next_pos, t.pos_stride, t.rank_stride, t.starts, 0,
                                  t.terminal, int(config.max_steps), out_p, out_k, visited)
    ev = _evaluate(stack, out_p[:n], out_k[:n], optimum)
    name = {K_.REACHED: "reached", K_.LOOP: "loop", K_.STEP_LIMIT: "step-limit"}[int(status)]
    return Rollout(evaluation=ev, status=name)


def _evaluate(stack: StackMission, places: np.ndarray, ranks: np.ndarray,
              optimum: float | None) -> Evaluation:
    """Measure a run of places (and ranks): :func:`evaluate` for one layer, else
    :func:`uavho.stack.evaluate_stack`."""
    grid = stack.base.grid_size
    plane = grid * grid
    points = _points(places % plane, grid)
    if stack.n_layers == 1:
        return evaluate(stack.base, points, ranks, optimum)
    return evaluate_stack(stack, points, places // plane, ranks, optimum)


def _points(flat: np.ndarray, grid: int) -> np.ndarray:
    return np.stack([flat // grid, flat % grid], axis=1)
