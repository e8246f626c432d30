"""A Gymnasium environment of uavho's MDP (docs/qlearning.md#mdp), for RL algorithms beyond
tabular Q-learning.

Importing this module needs ``gymnasium`` (``pip install uavho[gym]``) and registers the id
``uavho/CargoUav-v0``; ``import uavho`` alone never imports gymnasium::

    import gymnasium as gym
    import uavho.gym  # noqa: F401  (registers the id)
    env = gym.make("uavho/CargoUav-v0", heatmap="measured.h5", start_m=(30, 30), goal_m=(370, 350))

The environment is the MDP of the jitted Q-learning core, step for step: it reads the same flat
tables (:func:`uavho.rl.train.build_tables`), and a test replays the core's own action stream
through it and gets the same returns, step counts and terminations.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import app
from .app import DEFAULT_WEIGHTS
from .config import DEFAULT_THRESHOLD_DBM
from .errors import ConfigError
from .mission import MOVE_DI, MOVE_DJ, MOVE_NAMES, Mission
from .rl.train import as_stack, build_tables
from .settings import DEFAULT_ALTITUDE_M, DEFAULT_LOS_MODE, DEFAULT_TOP_K, STATES, check_choice
from .stack import StackMission, layer_of

ENV_ID = "uavho/CargoUav-v0"
#: The moves of a layer stack: the 8 horizontal ones, then the layer changes.
STACK_MOVE_NAMES = (*MOVE_NAMES, "climb", "descend")
#: The env's step limit per episode (as the Q-learning presets').
DEFAULT_MAX_STEPS = 2000


def _has_display() -> bool:
    return os.name == "nt" or sys.platform == "darwin" or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class CargoUavEnv(gymnasium.Env):
    """A cargo UAV flies from the warehouse to the drop-off over a radio map, choosing at every
    step a move and the cell that serves it at the new point.

    ## Description
    The grid is the J × J grid of a :class:`~uavho.mission.Mission` (grid step Δ, fixed altitude
    h): a built uavho heatmap, an imported one (``uavho import-heatmap``), or any mission made with
    :func:`uavho.mission.build_mission`. Every grid point offers its K strongest cells (the top-K
    view, K = M'). The UAV starts at the warehouse q_w served by the strongest cell (rank 0) and
    must reach the drop-off q_d with few handoffs, little disconnected flight and little energy:
    problem P1 of Cherif et al., as the MDP of docs/qlearning.md#mdp — the one uavho's jitted
    Q-learning core (:mod:`uavho.rl`) trains on.

    With ``layers`` (or a :class:`~uavho.stack.StackMission`), the UAV flies over a stack of
    per-altitude maps and may climb or descend between neighbouring layers
    (docs/qlearning.md#stack): altitude is part of the decision.

    ## Action Space
    ``Discrete(8 K)``: action ``a = m * K + k'`` is move ``m`` in (E, W, N, S, NE, NW, SE, SW)
    (``MOVE_NAMES``; x east = i, y north = j) and the rank ``k'`` (0 = strongest) of the cell to
    be served by **at the new position**. A move that would leave the grid keeps the UAV in place;
    it still pays its move cost and its length. Over a layer stack, ``Discrete(10 K)``: moves 8
    and 9 climb and descend to the next layer at the same point (``STACK_MOVE_NAMES``); a climb at
    the top layer (a descent at the lowest) is blocked and pays the layer change arriving there.

    ## Observation Space
    ``Discrete(S)``, the state index of the core:

    - ``state="position-cell"`` (default, Markov): ``s = (i J + j) K + k``, S = J² K, where
      (i, j) is the grid point and k the serving cell's rank there;
    - ``state="position"`` (the paper's literal table): ``s = i J + j``, S = J². The environment
      still tracks the serving cell, so the reward is the same; only the observation differs.
    - over a layer stack of L layers, the place ``l J² + i J + j`` stands for ``i J + j``:
      S = L J² K (or L J²).

    With ``observation="features"`` (for function approximators: DQN, PPO), a
    ``Box(-1, 1, (5 + 9 K,), float32)`` instead (see :data:`FEATURES`): the position
    (i, j) / (J − 1); the goal offset (i_d − i, j_d − j) / (J − 1); the serving rank k / max(K − 1,
    1); then for the UAV's point and its 8 neighbours (in ``MOVE_NAMES`` order; the point itself
    where a move would leave the grid) the RSRP of the K candidate cells as
    clip((RSRP − T_th) / 20 dB, −1, 1), −1 where there is no signal. The reward and the dynamics
    do not change. Over a layer stack: ``Box(-1, 1, (6 + 11 K,))``: the same, then the layer
    l / (L − 1), and after the 9 K values those of the point one layer up and one layer down
    (the point itself at the top and lowest layers).

    ## Reward
    Eq. (6): ``W = w_en W_mo + w_sig W_sig + w_ho W_ho`` with W_mo = −1/√2 for E, W, N, S and −1
    for diagonals (a layer change: minus its energy over a diagonal move's), W_sig = −1 if the new
    serving cell's RSRP at the new point is below T_th (a missing sample, NaN in an imported map,
    counts as below), W_ho = −1 if the serving cell id changes. Every reward is ≤ 0; the
    undiscounted return is −J(T, C), the P1 objective.

    ## Starting State
    (q_w, k = 0), always: the MDP is deterministic, so ``reset(seed=...)`` only seeds
    ``self.np_random`` (for agents that draw from the environment's generator). Over a layer
    stack, at the take-off layer ``start_h``; with ``start_h="any"``, ``reset`` draws the layer
    uniformly from ``self.np_random``, or takes ``options={"start_h": h}``.

    ## Episode End
    - Termination: the UAV reaches the drop-off q_d (terminal value 0), whatever the serving cell
      (over a layer stack: at a landing layer, ``goal_h``).
    - Truncation: ``max_steps`` moves were taken, or the flown path is longer than the energy
      budget allows (``mission.energy.max_path_m``, constraint P1.a) — checked after the goal,
      exactly like the core. Stepping after the end raises ``RuntimeError``: call ``reset()``.

    ## Info
    ``reset`` and every ``step`` return ``info`` with ``position`` (i, j), ``cell`` (serving cell
    id), ``rank`` (its rank k), ``rsrp_dbm`` (serving RSRP, −inf where there is no signal),
    ``connected`` (RSRP ≥ T_th), ``handoff`` (the serving cell changed on this step; False on
    reset), ``move`` (its name; None on reset), ``blocked`` (the move hit the border),
    ``path_length_m`` (the horizontal distance flown so far, m: a blocked move or a layer change
    adds none, as in the run's metrics) and ``budget_length_m`` (what the energy budget has been
    charged so far, as the level flight of the same energy: every move taken, blocked or not,
    and over a layer stack every layer change and a take-off above the cheapest allowed one:
    the take-off and landing every path pays are off the budget beforehand; the episode is
    truncated when it passes ``max_path_m`` of the mission or stack), ``steps`` so far,
    ``layer`` and ``altitude_m`` (0 and the map's altitude for a single map).

    ## Arguments
    mission : Mission or StackMission, optional. The problem to solve; when given, the arguments
        below that build a mission are ignored.
    heatmap : str, Path or Heatmap, optional. A heatmap file (built or imported) or object; its
        altitude is used. Default: the map of ``scenario`` at ``altitude_m`` from the cache
        (built on first use, a few seconds for ``leuven``).
    scenario : str. Scenario preset or TOML file: the UAV, the default start and goal and (without
        ``heatmap``) the radio map. Default ``"leuven"``.
    altitude_m : float. h in m when the map is built. Default 40 (not with ``layers``); with
        ``heatmap``, the map's altitude (another one is refused).
    los_mode : str. LoS mode when the map is built. Default ``"geometric"``.
    threshold_dbm : float. T_th in dBm. Default −65.
    weights : (w_en, w_sig, w_ho). Default the paper's Prop. 1, (0.025, 0.9, 0.075).
    top_k : int. K, candidate cells per point. Default 3.
    start_m, goal_m : (x, y) in m, in the map's frame. Default the scenario's q_w and q_d.
    state : ``"position-cell"`` (default) or ``"position"``: what the agent observes.
    max_steps : int. Step limit per episode (truncation). Default 2000, as the core's presets.
    layers : altitudes in m (e.g. (20, 40, 80, 120)): fly over the stack of the scenario's maps at
        these altitudes instead of one map (not with ``heatmap``); ``start_h`` / ``goal_h``: the
        take-off and landing altitude (one of the layers, or ``"any"``; default the lowest).
    cache_dir : heatmap cache folder (default ``$UAVHO_CACHE_DIR`` or the user cache).
    observation : ``"index"`` (default, the tabular state above) or ``"features"`` (a Box).
    render_mode : None, ``"ansi"`` (a text picture of the grid, for small maps), ``"rgb_array"``
        (an RGB image: the covered map, the path so far coloured by serving cell, the UAV, the
        warehouse and the drop-off; drawn by matplotlib) or ``"human"`` (the same picture in a
        window; needs a display).

    ## Version History
    - v0: initial version.
    """

    #: "human" only where there is a display to show it on
    metadata = {"render_modes": ["ansi", "rgb_array"] + (["human"] if _has_display() else []),
                "render_fps": 4}

    def __init__(self, mission: Mission | None = None, *, heatmap=None, scenario: str = "leuven",
                 altitude_m: float | None = None, los_mode: str = DEFAULT_LOS_MODE,
                 threshold_dbm: float = DEFAULT_THRESHOLD_DBM,
                 weights=DEFAULT_WEIGHTS.as_tuple(), top_k: int = DEFAULT_TOP_K,
                 start_m=None, goal_m=None, state: str = "position-cell",
                 max_steps: int = DEFAULT_MAX_STEPS,
                 cache_dir=None, render_mode: str | None = None, observation: str = "index",
                 layers=None, start_h=None, goal_h=None):
        check_choice("state", state, STATES)
        check_choice("observation", observation, OBSERVATIONS)
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) \
                or max_steps < 1:
            raise ConfigError(f"max_steps = {max_steps!r} is not allowed: give an integer >= 1")
        if render_mode == "human" and not _has_display():
            raise ConfigError("render_mode = 'human' needs a display (no DISPLAY or "
                              "WAYLAND_DISPLAY here); use 'rgb_array' for images")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode = {render_mode!r} is not allowed: choose None, "
                              f"{', '.join(map(repr, self.metadata['render_modes']))}")
        if mission is None and layers is not None:
            if heatmap is not None or altitude_m is not None:
                other = "heatmap" if heatmap is not None else "altitude_m"
                raise ConfigError(f"layers stacks the scenario's maps at its altitudes; it does "
                                  f"not go with {other}")
            try:
                mission = app.prepare_stack(scenario, layers, start_h=start_h, goal_h=goal_h,
                                            los_mode=los_mode, cache_dir=cache_dir, top_k=top_k,
                                            threshold_dbm=threshold_dbm, weights=weights,
                                            start_m=start_m, goal_m=goal_m, parallel=False).stack
            except ConfigError as exc:  # the library's setting is layers_m; here it is layers
                raise ConfigError(str(exc).replace("layers_m", "layers")) from None
        elif mission is None:
            if start_h is not None or goal_h is not None:
                raise ConfigError("start_h and goal_h apply to a layer stack: give layers too")
            mission = _mission(heatmap=heatmap, scenario=scenario,
                               altitude_m=DEFAULT_ALTITUDE_M if altitude_m is None and heatmap
                               is None else altitude_m,  # with a map: its own, or refused
                               los_mode=los_mode, threshold_dbm=threshold_dbm, weights=weights,
                               top_k=top_k, start_m=start_m, goal_m=goal_m, cache_dir=cache_dir)
        self.stack = stack = as_stack(mission)
        #: the mission of a single map, or layer 0's of a stack (grid, endpoints, weights, UAV)
        self.mission = mission = stack.base
        self.state_kind = state
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.tables = t = build_tables(stack, state)
        self.observation_kind = observation
        self._move_names = MOVE_NAMES if t.n_layers == 1 else STACK_MOVE_NAMES
        k = mission.top_k
        if observation == "features":
            n_feat = 5 + 9 * k if t.n_layers == 1 else 6 + 11 * k
            self.observation_space = spaces.Box(-1.0, 1.0, (n_feat,), np.float32)
            self._features = _neighbour_rsrp(stack, t)
        else:
            self.observation_space = spaces.Discrete(t.n_states)
        self.action_space = spaces.Discrete(t.n_actions)
        # per-step lookups as plain Python lists: much faster than numpy scalars in a Python loop
        self._act_move = t.act_move.tolist()
        self._act_rank = t.act_rank.tolist()
        self._next_pos = t.next_pos.tolist()
        self._cell = t.cell.tolist()
        self._r_sig = t.r_sig.tolist()
        self._r_move = t.r_move.tolist()
        self._step_len = t.step_len.tolist()
        self._move_dl = t.move_dl.tolist()
        self._terminal = t.terminal.astype(bool).tolist()
        self._rsrp = stack.top_rsrp.reshape(-1).astype(np.float64).tolist()
        self._connected = stack.covered().reshape(-1).tolist()
        self._p = self._k = self._c = self._t = self._l = 0
        self._length = 0.0  # the budget's resource (level-flight metres of the energy spent)
        self._flown = 0.0  # the horizontal distance flown
        # a move's horizontal metres (a layer change: none)
        self._move_m = [float(np.hypot(di, dj)) * self.mission.step_m
                        for di, dj in zip(MOVE_DI, MOVE_DJ)] + [0.0] * (t.n_moves - len(MOVE_DI))
        self._done = True
        self._started = False
        self._path: list[tuple[int, int, int]] = []  # (i, j, serving cell) so far
        self._window = None

    # ------------------------------------------------------------------ the MDP

    def _obs(self, p: int, k: int):
        t = self.tables
        if self.observation_kind == "index":
            return p * t.pos_stride + k * t.rank_stride
        grid = self.mission.grid_size
        i, j = divmod(p % t.n_plane, grid)
        gi, gj = self.mission.goal
        span = max(grid - 1, 1)
        head = [i / span, j / span, (gi - i) / span, (gj - j) / span, k / max(t.n_ranks - 1, 1)]
        if t.n_layers > 1:
            head.append(self._l / (t.n_layers - 1))
        return np.concatenate([np.array(head, np.float32), self._features[p]])

    def _info(self, p: int, k: int, move: str | None, handoff: bool, blocked: bool) -> dict:
        grid = self.mission.grid_size
        pk = p * self.tables.n_ranks + k
        rsrp = self._rsrp[pk]
        q = p % self.tables.n_plane
        return {"position": (q // grid, q % grid), "cell": self._cell[pk], "rank": k,
                "rsrp_dbm": rsrp, "connected": self._connected[pk],
                "handoff": handoff, "move": move, "blocked": blocked,
                "path_length_m": self._flown, "budget_length_m": self._length,
                "steps": self._t, "layer": self._l,
                "altitude_m": float(self.stack.altitudes_m[self._l])}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a new episode at (q_w, k = 0). Returns (observation, info)."""
        super().reset(seed=seed)
        unknown = sorted(set(options or {}) - {"start_h"}, key=str)
        if unknown:  # a misspelt option would be ignored without a word
            raise ConfigError(f"reset options {unknown[0]!r} is not allowed: the env takes "
                              "options={'start_h': altitude in m}")
        t = self.tables
        u = 0
        if options and options.get("start_h") is not None:
            chosen = layer_of(options["start_h"], self.stack.altitudes_m, "start_h")
            if len(chosen) != 1 or chosen[0] not in self.stack.start_layers:
                raise ConfigError(f"start_h = {options['start_h']} is not a take-off layer of "
                                  "this env")
            u = self.stack.start_layers.index(chosen[0])
        elif len(t.starts) > 1:  # a free take-off: drawn from the env's generator
            u = int(self.np_random.integers(len(t.starts)))
        self._p = int(t.starts[u])
        self._l = int(t.start_layer[u])
        self._k = 0
        self._c = self._cell[self._p * t.n_ranks]
        self._t = 0
        self._length = float(t.start_len[u])
        self._flown = 0.0
        self._done = False
        self._started = True
        grid = self.mission.grid_size
        q = self._p % t.n_plane
        self._path = [(q // grid, q % grid, self._c)]
        return self._obs(self._p, 0), self._info(self._p, 0, None, False, False)

    def step(self, action):
        """Take action ``a = m * K + k'``. Returns (obs, reward, terminated, truncated, info)."""
        if self._done:
            raise RuntimeError("the episode has ended (or reset() was never called): call "
                               "reset() first")
        a = _action(action, self.tables.n_actions)
        t = self.tables
        m = self._act_move[a]
        k2 = self._act_rank[a]
        p2 = self._next_pos[self._p * t.n_moves + m]
        blocked = p2 == self._p
        l2 = self._l + (0 if blocked else self._move_dl[m])
        mi = l2 * t.n_moves + m  # the move arriving at layer l2 (docs/qlearning.md#stack)
        pk2 = p2 * t.n_ranks + k2
        c2 = self._cell[pk2]
        # the same float64 operations in the same order as the kernel (uavho.rl._kernels)
        r = self._r_move[mi] + self._r_sig[pk2]
        handoff = c2 != self._c
        if handoff:
            r = r + t.r_ho
        self._t += 1
        self._length += self._step_len[mi]
        if not blocked:
            self._flown += self._move_m[m]
        terminated = self._terminal[p2]
        truncated = (not terminated) and (self._t >= self.max_steps
                                          or self._length > t.max_len_m)
        self._p, self._k, self._c, self._l = p2, k2, c2, l2
        q = p2 % t.n_plane
        self._path.append((q // self.mission.grid_size, q % self.mission.grid_size, c2))
        self._done = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return (self._obs(p2, k2), float(r), bool(terminated), bool(truncated),
                self._info(p2, k2, self._move_names[m], bool(handoff), bool(blocked)))

    def render(self):
        """``"ansi"``: the grid, north up: U = UAV, W = warehouse, D = drop-off, # = no cell of
        the top-K reaches T_th, . = covered. ``"rgb_array"``: an (H, W, 3) uint8 image of the same
        (light = covered, dark = hole), the path so far coloured by serving cell, the UAV as a
        ring. ``"human"``: that image in a window."""
        if self.render_mode in ("rgb_array", "human"):
            return self._render_image()
        if self.render_mode != "ansi":
            return None
        grid = self.mission.grid_size
        covered = self.stack.missions[self._l].covered().any(axis=2)
        here = self._p % self.tables.n_plane
        rows = []
        for j in reversed(range(grid)):
            line = []
            for i in range(grid):
                p = i * grid + j
                if self._started and p == here:
                    line.append("U")
                elif (i, j) == tuple(self.mission.start):
                    line.append("W")
                elif (i, j) == tuple(self.mission.goal):
                    line.append("D")
                else:
                    line.append("." if covered[i, j] else "#")
            rows.append("".join(line))
        return "\n".join(rows) + "\n"


    def _render_image(self):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        grid = self.mission.grid_size
        covered = self.stack.missions[self._l].covered().any(axis=2)
        fig = Figure(figsize=(4, 4), dpi=80, layout="constrained")
        canvas = FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.imshow(np.where(covered, 0.88, 0.45).T, origin="lower", cmap="gray", vmin=0, vmax=1,
                  extent=(-0.5, grid - 0.5, -0.5, grid - 0.5), interpolation="nearest")
        if self._path:
            path = np.array(self._path)
            ax.plot(path[:, 0], path[:, 1], color="black", linewidth=1.0)
            ax.scatter(path[:, 0], path[:, 1], c=path[:, 2] % 10, cmap="tab10", vmin=0, vmax=9,
                       s=10, zorder=3)
        for (i, j), mk in ((self.mission.start, "s"), (self.mission.goal, "*")):
            ax.plot(i, j, marker=mk, color="white", markeredgecolor="black", markersize=8,
                    zorder=4)
        if self._started:
            i, j = divmod(self._p % self.tables.n_plane, grid)
            ax.plot(i, j, marker="o", markerfacecolor="none", markeredgecolor="red",
                    markersize=10, markeredgewidth=2, zorder=5)
        ax.set_xlim(-0.5, grid - 0.5)
        ax.set_ylim(-0.5, grid - 0.5)
        ax.set_xticks([])
        ax.set_yticks([])
        layer = (f", h = {self.stack.altitudes_m[self._l]:g} m" if self.tables.n_layers > 1
                 else "")
        ax.set_title(f"step {self._t}, cell {self._c if self._started else '-'}{layer}",
                     fontsize=9)
        canvas.draw()
        image = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
        if self.render_mode == "human":
            self._show(image)
            return None
        return image

    def _show(self, image) -> None:
        import matplotlib.pyplot as plt
        if self._window is None:
            plt.ion()
            fig, ax = plt.subplots()
            ax.set_axis_off()
            self._window = (fig, ax.imshow(image))
        else:
            self._window[1].set_data(image)
        self._window[0].canvas.draw_idle()
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self):
        if self._window is not None:
            import matplotlib.pyplot as plt
            plt.close(self._window[0])
            self._window = None
        super().close()


#: What ``observation`` may be: the tabular state index, or a feature vector (Box).
OBSERVATIONS = ("index", "features")
#: The layout of the ``"features"`` observation.
FEATURES = ("i / (J-1)", "j / (J-1)", "(i_goal - i) / (J-1)", "(j_goal - j) / (J-1)",
            "rank / max(K-1, 1)", "9 K values: clip((RSRP - T_th) / 20 dB, -1, 1) of the K "
            "candidates at the point and its 8 neighbours (E, W, N, S, NE, NW, SE, SW)")


def _neighbour_rsrp(stack: StackMission, t) -> np.ndarray:
    """float32 (P, (1 + n_moves) K): per place, the scaled RSRP of the K candidates at the place
    and at the place each move leads to (8 neighbours in the layer, then one layer up and down
    for a stack; a blocked move stays at the place)."""
    k = t.n_ranks
    rsrp = stack.top_rsrp.reshape(t.n_places, k).astype(np.float64)
    scaled = np.clip((rsrp - stack.base.threshold_dbm) / 20.0, -1.0, 1.0)
    scaled[~np.isfinite(rsrp)] = -1.0
    nb = t.next_pos.reshape(t.n_places, t.n_moves)
    here = np.arange(t.n_places)[:, None]
    cols = np.concatenate([here, nb], axis=1)  # (P, 1 + n_moves)
    return scaled[cols].reshape(t.n_places, (1 + t.n_moves) * k).astype(np.float32)


def _action(action, n: int) -> int:
    """An action as an integer in [0, n): Python or NumPy integers, or a one-element integer
    array (what vectorised agents pass); a float such as 3.0, a bool or anything else is refused."""
    a = action
    if isinstance(a, np.ndarray):
        if a.size != 1 or a.dtype.kind not in "iu":
            raise ValueError(f"action {action!r} is not an integer action of Discrete({n})")
        a = a.reshape(()).item()
    if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
        raise ValueError(f"action {action!r} is not an integer action of Discrete({n}): give an "
                         "int")
    if not 0 <= int(a) < n:
        raise ValueError(f"action {action!r} is not in Discrete({n})")
    return int(a)


def _mission(*, heatmap, scenario, altitude_m, los_mode, threshold_dbm, weights, top_k, start_m,
             goal_m, cache_dir) -> Mission:
    """The env's mission through the application layer (a Heatmap object is used as given). A
    missing map is built with the serial kernels: vector envs fork their workers, and a process
    that has started GNU OpenMP's thread pool cannot fork safely."""
    if heatmap is None or isinstance(heatmap, (str, bytes)) or hasattr(heatmap, "__fspath__"):
        return app.prepare(scenario, altitude_m,
                           los_mode=los_mode, heatmap_file=heatmap, cache_dir=cache_dir,
                           top_k=top_k, threshold_dbm=threshold_dbm, weights=weights,
                           start_m=start_m, goal_m=goal_m, parallel=False).mission
    app.check_map_altitude(altitude_m, heatmap, "the heatmap")
    return app.make_mission(heatmap, app.scenario_of(scenario), top_k=top_k,
                            threshold_dbm=threshold_dbm, weights=weights, start_m=start_m,
                            goal_m=goal_m)


def register() -> None:
    """Register :class:`CargoUavEnv` as ``uavho/CargoUav-v0`` (idempotent; done on import)."""
    if ENV_ID not in gymnasium.registry:
        # the env truncates at its own max_steps (default 2000) too; the spec says so, and
        # gym.make(ENV_ID, max_steps=N, max_episode_steps=N) changes both
        gymnasium.register(id=ENV_ID, entry_point="uavho.gym:CargoUavEnv",
                           max_episode_steps=DEFAULT_MAX_STEPS)


register()

__all__ = ["CargoUavEnv", "ENV_ID", "FEATURES", "OBSERVATIONS", "STACK_MOVE_NAMES", "register"]
