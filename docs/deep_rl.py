"""Deep RL against the exact optimum: stable-baselines3 DQN and PPO on uavho's Gymnasium env over a
small imported map, next to uavho's own Q-learning and its exact planner (docs/interop.md#deep-rl).

    pip install torch --index-url https://download.pytorch.org/whl/cpu   # a CPU build first
    pip install -e ".[sb3]"
    python docs/deep_rl.py [--size 30] [--origin 200,400] [--start 300,500] [--goal 700,800]
                           [--steps 200000] [--seconds 300] [--seed 0] [--json out.json]

What it does, in order:

1. crops the default scenario's 80 m map (``leuven``, from the heatmap cache ``$UAVHO_CACHE_DIR``,
   built there first if missing) to a ``size`` × ``size`` window whose south-west corner is
   ``origin`` (m), saves the crop as ``.npy`` and imports it with ``uavho import-heatmap`` (with
   ``--origin``, so start and goal keep the map's frame);
2. on that file, with the scenario's UAV, T_th = −65 dBm, the paper's Prop. 1 weights and K = 3:
   the exact optimum (``uavho plan --algorithm optimal``), uavho's Q-learning (the default preset,
   ``uavho train``), and stable-baselines3 DQN and PPO (``MlpPolicy``) trained on
   ``gym.make("uavho/CargoUav-v0", heatmap=..., observation="features")`` for ``steps``
   environment steps each, or until ``seconds`` of wall time, whichever comes first;
3. rolls every learned policy out greedily (``deterministic=True``) and measures it with uavho's
   own metrics: reached the drop-off?, the objective J, handoffs, disconnectivity, energy.

It prints a markdown table (and writes the rows as JSON with ``--json``). Same seed, same numbers:
the planner and the Q-learning core are bit-identical; SB3 on CPU with ``--threads 1`` gives the
same policy again as long as the step budget, not the wall-time budget, ends training (a budget in
seconds stops after a machine-dependent number of steps).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
except ImportError as exc:  # pragma: no cover - the message is the point
    _MISSING = (f"deep_rl.py needs stable-baselines3 ({exc}): install a CPU build of PyTorch, "
                "then pip install -e '.[sb3]' (docs/install.md#sb3)")
    if not {"-h", "--help"} & set(sys.argv[1:]):  # --help shows the options without them
        sys.exit(_MISSING)
    gym = torch = DQN = PPO = make_vec_env = None
    BaseCallback = object
else:
    _MISSING = None

if _MISSING is None:  # (--help without the extras: gymnasium may be missing too)
    import uavho.gym  # noqa: F401  (registers "uavho/CargoUav-v0")
from uavho import app, store
from uavho.cli.app import main as uavho_cli
from uavho.mission import evaluate, heatmap_origin
from uavho.planners import plan
from uavho.rl.train import DEFAULT, train

#: The learners' settings: SB3's defaults, with the replay buffer, warm-up, exploration schedule
#: and target-network period scaled to budgets of 10⁴-10⁵ steps, and 4 parallel envs for PPO.
DQN_KWARGS = {"learning_rate": 5e-4, "buffer_size": 50_000, "learning_starts": 1_000,
              "batch_size": 64, "gamma": 0.99, "train_freq": 4, "target_update_interval": 1_000,
              "exploration_fraction": 0.3, "exploration_final_eps": 0.05}
PPO_KWARGS = {"n_steps": 512, "batch_size": 128, "gamma": 0.99, "ent_coef": 0.01}
PPO_ENVS = 4
LEARNERS = {"dqn": (DQN, DQN_KWARGS, 1), "ppo": (PPO, PPO_KWARGS, PPO_ENVS)}
COLUMNS = ("method", "reached", "J", "gap %", "handoffs", "disconn. %", "energy kJ",
           "train steps", "wall s")


# --------------------------------------------------------------------------- the map


def crop_to_npy(heatmap, origin_m, size: int, path: str | Path) -> tuple[float, float]:
    """Save the ``size`` × ``size`` window of ``heatmap`` whose south-west corner is ``origin_m``
    (x, y in m, on the map's grid lines) as a (size, size, M) ``.npy``; returns that corner."""
    x0, y0 = heatmap_origin(heatmap)
    step = heatmap.step_m
    i0, j0 = round((origin_m[0] - x0) / step), round((origin_m[1] - y0) / step)
    n = heatmap.rsrp.shape[0]
    if not (0 <= i0 and 0 <= j0 and i0 + size <= n and j0 + size <= n and size >= 2):
        raise SystemExit(f"the {size} x {size} window at {origin_m} does not fit in the "
                         f"{n} x {n} map")
    np.save(path, np.ascontiguousarray(heatmap.rsrp[i0:i0 + size, j0:j0 + size, :]))
    return x0 + i0 * step, y0 + j0 * step


def import_heatmap(npy: str | Path, out: str | Path, *, altitude_m: float, step_m: float,
                   origin_m) -> Path:
    """``uavho import-heatmap NPY --h H --step STEP --origin X,Y --out OUT``, in this process."""
    with contextlib.redirect_stdout(sys.stderr):  # its summary row: a note, not the result
        code = uavho_cli(["import-heatmap", str(npy), "--h", f"{altitude_m:g}", "--step",
                          f"{step_m:g}", "--origin", f"{origin_m[0]:g},{origin_m[1]:g}",
                          "--out", str(out)])
    if code != 0:
        raise SystemExit(f"uavho import-heatmap failed (exit code {code})")
    return Path(out)


# --------------------------------------------------------------------------- the learners


class _WallClock(BaseCallback):
    """Stops ``learn`` once ``seconds`` of wall time have passed (None: never)."""

    def __init__(self, seconds: float | None):
        super().__init__()
        self.seconds = seconds
        self.t0 = time.perf_counter()

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        return self.seconds is None or time.perf_counter() - self.t0 < self.seconds


def greedy_rollout(env, policy, mission, optimum: float | None, max_steps: int):
    """Roll ``policy(obs) -> action`` out from the start; returns (Evaluation, status) with
    status "reached", "loop" (a deterministic policy revisited a state), "step-limit" or
    "energy" (the path exceeded the energy budget)."""
    obs, info = env.reset(seed=0)
    path, ranks = [info["position"]], [info["rank"]]
    seen = {(info["position"], info["rank"])}
    status = "step-limit"
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        state = (info["position"], info["rank"])
        path.append(state[0])
        ranks.append(state[1])
        if terminated:
            status = "reached"
            break
        if state in seen:
            status = "loop"
            break
        seen.add(state)
        if truncated:
            status = "energy" if info["steps"] < max_steps else "step-limit"
            break
    return evaluate(mission, np.array(path), np.array(ranks), optimum), status


def _sb3(name: str, env_kwargs: dict, mission, optimum, *, steps: int, seconds, seed: int,
         max_steps: int) -> dict:
    cls, kwargs, n_envs = LEARNERS[name]
    vec = make_vec_env(uavho.gym.ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)
    t0 = time.perf_counter()
    model = cls("MlpPolicy", vec, seed=seed, device="cpu", verbose=0, **kwargs)
    model.learn(total_timesteps=steps, callback=_WallClock(seconds))
    wall = time.perf_counter() - t0
    env = gym.make(uavho.gym.ENV_ID, **env_kwargs)
    ev, status = greedy_rollout(env, lambda o: int(model.predict(o, deterministic=True)[0]),
                                mission, optimum, max_steps)
    vec.close()
    env.close()
    return _row(name.upper(), ev, status, int(model.num_timesteps), wall)


def _row(method: str, ev, status: str, train_steps: int | None, wall_s: float) -> dict:
    m = ev.metrics
    return {"method": method, "reached": m.reached, "status": status, "J": m.objective,
            "gap_pct": m.optimality_gap_pct, "handoffs": m.handoffs,
            "disconnectivity_pct": m.disconnectivity_pct, "energy_kj": m.energy_kj,
            "waypoints": m.waypoints, "train_steps": train_steps, "wall_s": wall_s}


def compare(heatmap_file: str | Path, *, start_m, goal_m, scenario: str = "leuven",
            learners=("dqn", "ppo"), steps: int = 200_000, seconds: float | None = 300.0,
            seed: int = 0, max_steps: int = 300, progress=None) -> list[dict]:
    """The table's rows: the exact optimum, uavho's Q-learning, then each of ``learners`` (SB3
    DQN / PPO) trained for ``steps`` environment steps or ``seconds`` of wall time; every policy
    rolled out greedily and measured by :func:`uavho.mission.evaluate`.

    Each row: method, reached, status (why the rollout stopped), J, gap_pct, handoffs,
    disconnectivity_pct, energy_kj, waypoints, train_steps (None for the planner), wall_s (the
    training's wall time, or the planner's)."""
    say = progress or (lambda _msg: None)
    env_kwargs = {"heatmap": str(heatmap_file), "scenario": scenario, "start_m": tuple(start_m),
                  "goal_m": tuple(goal_m), "observation": "features", "max_steps": max_steps}
    mission = app.prepare(scenario, heatmap_file=heatmap_file, start_m=start_m,
                          goal_m=goal_m).mission
    t0 = time.perf_counter()
    best = plan(mission, "optimal")
    rows = [_row("optimal", best, "reached" if best.metrics.reached else "infeasible", None,
                 time.perf_counter() - t0)]
    optimum = best.metrics.objective if best.metrics.optimality_gap_pct is not None else None
    say(f"optimal: J = {best.metrics.objective:.4f}")
    res = train(mission, DEFAULT.replace(top_k=mission.top_k), seed=seed, optimum=optimum)
    rows.append(_row("Q-learning", res.greedy.evaluation, res.greedy.status, res.total_steps,
                     res.train_seconds))
    say(f"Q-learning: {res.greedy.status}, {res.total_steps} steps, {res.train_seconds:.2f} s")
    for name in learners:
        rows.append(_sb3(name, env_kwargs, mission, optimum, steps=steps, seconds=seconds,
                         seed=seed, max_steps=max_steps))
        r = rows[-1]
        say(f"{r['method']}: {r['status']}, {r['train_steps']} steps, {r['wall_s']:.0f} s")
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    def num(v, fmt):
        return "–" if v is None else format(v, fmt)
    lines = ["| " + " | ".join(COLUMNS) + " |", "|---" * len(COLUMNS) + "|"]
    for r in rows:
        ok = r["reached"]
        reached = "yes" if ok else f"no ({r['status']}, {r['waypoints']} waypoints)"
        lines.append(f"| {r['method']} | {reached} | {num(r['J'] if ok else None, '.4f')} | "
                     f"{num(r['gap_pct'] if ok else None, '.1f')} | "
                     f"{r['handoffs']} | {r['disconnectivity_pct']:.1f} | "
                     f"{r['energy_kj']:.1f} | {num(r['train_steps'], ',')} | "
                     f"{r['wall_s']:.2f} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the command


def _point(text: str) -> tuple[float, float]:
    x, y = (float(v) for v in text.split(","))
    return x, y


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--size", type=int, default=30, help="crop size J (grid points per side)")
    ap.add_argument("--origin", type=_point, default=(200.0, 400.0),
                    help="south-west corner of the crop, x,y in m")
    ap.add_argument("--start", type=_point, default=(300.0, 500.0), help="q_w, x,y in m")
    ap.add_argument("--goal", type=_point, default=(700.0, 800.0), help="q_d, x,y in m")
    ap.add_argument("--altitude", type=float, default=80.0, help="the map's altitude h in m")
    ap.add_argument("--steps", type=int, default=200_000, help="env steps per SB3 learner")
    ap.add_argument("--seconds", type=float, default=300.0,
                    help="wall-time limit per SB3 learner (0: none)")
    ap.add_argument("--max-steps", type=int, default=300, help="episode step limit of the env")
    ap.add_argument("--learners", default="dqn,ppo", help="comma-separated: dqn, ppo")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args(argv)
    if _MISSING:
        sys.exit(_MISSING)
    learners = [n for n in args.learners.split(",") if n]
    if any(n not in LEARNERS for n in learners):
        ap.error(f"--learners: choose from {', '.join(LEARNERS)}")
    torch.set_num_threads(args.threads)
    built = app.prepare("leuven", args.altitude).heatmap
    with tempfile.TemporaryDirectory() as tmp:
        crop = Path(tmp) / f"leuven-{args.size}.npy"
        corner = crop_to_npy(built, args.origin, args.size, crop)
        h5 = import_heatmap(crop, Path(tmp) / "crop.h5", altitude_m=built.altitude_m,
                            step_m=built.step_m, origin_m=corner)
        print(f"map: {args.size} x {args.size} crop at {corner} m of leuven h = "
              f"{built.altitude_m:g} m (key {store.read_heatmap(h5).key[:16]})", file=sys.stderr)
        rows = compare(h5, start_m=args.start, goal_m=args.goal, learners=learners,
                       steps=args.steps, seconds=args.seconds or None, seed=args.seed,
                       max_steps=args.max_steps,
                       progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    print(table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps({"args": {k: (str(v) if isinstance(v, Path) else v)
                                                  for k, v in vars(args).items()},
                                         "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
