"""``uavho sweep``: run a grid of configurations and write the result tables."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import time
from pathlib import Path

import typer
from rich.table import Table

from uavho.cli._common import err, out, parse_floats, parse_point, progress_bar
from uavho.config import Weights
from uavho.errors import ConfigError
from uavho.sweep import ALGORITHMS, SweepConfig, format_mean_ci, run_sweep, weights_label


def _parse_seeds(text: str) -> tuple[int, ...]:
    vals = parse_floats(text, "--seeds")
    if any(not v.is_integer() or v < 0 for v in vals):
        raise ConfigError(f"--seeds {text!r} is not allowed: give a count N (seeds 0..N-1) or a "
                          "list of integers >= 0 such as 0,3,7")
    if "," not in text:
        n = int(vals[0])
        if not 1 <= n <= 10_000:
            raise ConfigError(f"--seeds {text!r} is not allowed: a count must be in [1, 10000]")
        return tuple(range(n))
    return tuple(int(v) for v in vals)


def _parse_list(text: str, option: str) -> tuple[str, ...]:
    items = tuple(p.strip() for p in text.split(","))
    if not items or any(not p for p in items):
        raise ConfigError(f"{option} {text!r} is not allowed: give a comma-separated list")
    return items


def sweep(
    altitudes: str = typer.Option(None, "--altitudes", help="UAV altitudes in m (default: the "
                                  "paper's 20,40,80,120; with --heatmap: the file's)."),
    thresholds: str = typer.Option("-65", "--thresholds", help="RSRP thresholds T_th in dBm."),
    weights: list[str] = typer.Option(None, "--weights", help="A weight set w_en,w_sig,w_ho "
                                      "(repeat for several). Default: the paper's Prop. 1 "
                                      "(0.025,0.9,0.075) and Prop. 2 (0.04,0.8,0.16)."),
    algorithms: str = typer.Option(",".join(ALGORITHMS), "--algorithms",
                                   help="Algorithms to compare."),
    seeds: str = typer.Option("5", "--seeds", help="Seeds for Q-learning: a count N (0..N-1) or "
                              "a list such as 0,3,7."),
    preset: str = typer.Option("default", "--preset", help="Q-learning hyperparameters: "
                               "default, paper, or both (two labelled variants)."),
    top_k: int = typer.Option(3, "--top-k", help="K, candidate cells per point for Q-learning "
                              "and the optimum."),
    episodes: int = typer.Option(None, "--episodes", help="Override the preset's number of "
                                 "training episodes."),
    jobs: int = typer.Option(None, "--jobs", help="Local worker processes (default: all cores)."),
    scheduler: str = typer.Option(None, "--scheduler", help="Address of an existing Dask "
                                  "scheduler, e.g. tcp://10.0.0.5:8786 (needs uavho[dask])."),
    out_dir: Path = typer.Option(None, "--out", help="Sweep folder (default: results/paper for "
                                 "the paper's sweep, else results/sweep-<id>)."),
    resume: bool = typer.Option(False, "--resume", help="Finish an interrupted sweep in --out: "
                                "run only what is missing."),
    scenario: str = typer.Option("leuven", "--scenario", help="Scenario preset or .toml file."),
    los: str = typer.Option("geometric", "--los", help="LoS mode of the heatmaps."),
    start: str = typer.Option(None, "--start", help="Warehouse x,y in m (default: scenario's)."),
    goal: str = typer.Option(None, "--goal", help="Drop-off x,y in m (default: scenario's)."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Heatmap cache folder."),
    heatmap: Path = typer.Option(None, "--heatmap", help="Sweep over this heatmap file (built, "
                                 "or made by uavho import-heatmap) instead of the scenario's "
                                 "maps: one altitude, the file's. The scenario still gives the "
                                 "UAV and the default --start/--goal."),
    no_report: bool = typer.Option(False, "--no-report", help="Do not draw the figures and "
                                   "report.md at the end (uavho report DIR does it later)."),
) -> None:
    """Sweep altitude x threshold x weights x algorithm (x seeds): Fig. 3 of the paper."""
    presets = {"default": ("default",), "paper": ("paper",), "both": ("default", "paper")}
    if preset not in presets:
        raise ConfigError(f"--preset {preset!r} is not allowed: choose default, paper or both")
    if jobs is not None and not 1 <= jobs <= 256:
        raise ConfigError(f"--jobs {jobs} is not allowed: give a number of workers in [1, 256]")
    from uavho.radio import check_los_mode
    check_los_mode(los)
    wsets = tuple(Weights.parse(w).as_tuple() for w in weights) if weights else None
    kw = {} if wsets is None else {"weights": wsets}
    alts = tuple(parse_floats(altitudes, "--altitudes")) if altitudes is not None else None
    if heatmap is not None:
        from uavho.store import read_heatmap
        hm = read_heatmap(heatmap)
        if alts is not None and alts != (hm.altitude_m,):
            raise ConfigError(f"--altitudes {altitudes} does not match --heatmap "
                              f"{str(heatmap)!r}, a map at {hm.altitude_m:g} m; drop --altitudes")
        alts = (hm.altitude_m,)
        los = str(hm.attrs.get("los_mode", los))
        kw.update(heatmap_file=str(Path(heatmap).resolve()), heatmap_key=hm.key)
    if alts is not None:
        kw["altitudes_m"] = alts
    cfg = SweepConfig(scenario=scenario, los_mode=los,
                      thresholds_dbm=tuple(parse_floats(thresholds, "--thresholds")),
                      algorithms=_parse_list(algorithms, "--algorithms"),
                      seeds=_parse_seeds(seeds), presets=presets[preset], top_k=top_k,
                      episodes=episodes,
                      start_m=parse_point(start, "--start") if start else None,
                      goal_m=parse_point(goal, "--goal") if goal else None, **kw)
    if out_dir is None:
        if cfg == SweepConfig(scenario=cfg.scenario):
            out_dir = Path("results") / "paper"
        else:
            digest = hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True).encode())
            out_dir = Path("results") / f"sweep-{digest.hexdigest()[:8]}"
    n_jobs = jobs or os.cpu_count() or 1

    def on_term(signum, frame):  # SIGTERM: stop like Ctrl-C, keeping every finished run
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    t0 = time.perf_counter()
    try:
        with progress_bar("sweep") as update:
            def progress(done, total, info):
                minutes = (time.perf_counter() - t0) / 60
                rate = f"{done / minutes:.0f} runs/min" if minutes > 0 and done else ""
                update(done, total, f"{rate}  {info}")

            res = run_sweep(cfg, out_dir, resume=resume, jobs=n_jobs, scheduler=scheduler,
                            cache_dir=cache_dir, progress=progress,
                            on_warning=lambda m: err.print(f"warning: {m}"))
    finally:
        signal.signal(signal.SIGTERM, old)
    _print_summary(res.summary)
    err.print(f"{res.ran} runs this time, {res.done_before} already recorded, {res.total} in all; "
              f"{res.seconds:.1f} s; tables in {res.path}")
    if res.interrupted:
        err.print(f"interrupted: {res.done_before + res.ran} of {res.total} runs are recorded; "
                  f"finish with: uavho sweep --out {res.path} --resume")
        raise typer.Exit(130)
    if not no_report:
        from uavho.cli.report import render
        from uavho.report import write_report
        render(write_report(res.path, cache_dir=cache_dir,
                            on_warning=lambda m: err.print(f"warning: {m}")), console=err)


def _print_summary(summary: list[dict]) -> None:
    """One table per (threshold, weight set), a section per altitude (fits 80 columns)."""
    if not summary:
        return
    groups: dict[tuple, list[dict]] = {}
    for s in summary:
        groups.setdefault((s["threshold_dbm"], s["w_en"], s["w_sig"], s["w_ho"]), []).append(s)
    for (thr, *w), rows in sorted(groups.items(), key=lambda kv: (-kv[0][0], kv[0][1:])):
        weights = Weights(*w)
        table = Table(title=f"T_th = {thr:g} dBm, weights {weights.text} "
                            f"({weights_label(weights)}): mean ± 95 % interval over seeds",
                      caption="path metrics over the runs that reached the drop-off")
        for name in ("algorithm", "runs", "reached", "handoffs", "disc. %", "battery %", "J",
                     "gap %"):
            table.add_column(name, justify="left" if name == "algorithm" else "right")
        last = None
        for s in sorted(rows, key=lambda s: (s["altitude_m"], ALGORITHMS.index(s["algorithm"]),
                                             s["label"])):
            if s["altitude_m"] != last:
                if last is not None:
                    table.add_section()
                table.add_row(f"h = {s['altitude_m']:g} m", *[""] * 7, style="bold")
                last = s["altitude_m"]
            table.add_row(s["label"], str(s["runs"]), format_mean_ci(s, "reached", 2),
                          format_mean_ci(s, "handoffs", 1),
                          format_mean_ci(s, "disconnectivity_pct", 1),
                          format_mean_ci(s, "battery_pct", 2), format_mean_ci(s, "objective", 3),
                          format_mean_ci(s, "optimality_gap_pct", 1))
        out.print(table)
