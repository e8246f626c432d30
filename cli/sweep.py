"""``uavho sweep``: run a grid of configurations and write the result tables."""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from pathlib import Path
from shlex import quote
from typing import Annotated, Optional

import typer
from rich.table import Table

from uavho import app, settings
from uavho.cli import options as o
from uavho.cli._common import (
    err,
    exit_interrupted,
    note,
    parse_floats,
    parse_point,
    parse_seeds,
    print_json,
    progress_bar,
    say,
    set_quiet,
    sigterm_as_ctrl_c,
    table_console,
    warn,
)
from uavho.cli.report import render
from uavho.config import RT_OPTIONS, SCENE_PREFIX, Weights
from uavho.errors import ConfigError, UavhoError
from uavho.files import name_bytes, probe_folder
from uavho.inputs import path_text
from uavho.mission import heatmap_origin
from uavho.report import write_report
from uavho.store import read_heatmap, resolve_cache_dir
from uavho.sweep import (
    SweepConfig,
    SweepDir,
    display_label,
    format_mean_ci,
    run_sweep,
    weights_label,
)
from uavho.sweep.cluster import (
    CONNECT_TIMEOUT_S,
    EXAMPLE_ADDRESS,
    WORKER_TIMEOUT_S,
    check_address,
)
from uavho.sweep.folder import resume_command
from uavho.sweep.missions import MISSIONS, draw_missions, read_missions
from uavho.sweep.stats import averaged_over, below_optimum, reached_only

_PRESETS = {"default": ("default",), "paper": ("paper",), "both": ("default", "paper")}


def sweep(
    altitudes: o.Altitudes = None, thresholds: o.Thresholds = f"{o.DEFAULTS['threshold']:g}",
    weights: Annotated[Optional[list[str]], typer.Option(
        "--weight-sets", "--weights", show_default=False, metavar="W_EN,W_SIG,W_HO",
        help="One or several weight sets w_en,w_sig,w_ho (repeat the option for several) "
             "[default: the paper's Prop. 1 0.025,0.9,0.075 and Prop. 2 0.04,0.8,0.16].")] = None,
    algorithms: Annotated[str, typer.Option(
        "--algorithms", help="Algorithms to compare, comma-separated, from: "
                             f"{', '.join(settings.ALGORITHMS)}.")] = ",".join(
                                 settings.PAPER_ALGORITHMS),
    seeds: Annotated[str, typer.Option(
        "--seeds", help="Q-learning seeds: a count N (seeds 0..N-1) or a list such as 0,3,7; one "
                        "seed: 5, (or --seed 5).")] = "5",
    seed: Annotated[Optional[int], typer.Option(
        "--seed", show_default=False, parser=o.seed,
        help="One Q-learning seed (instead of --seeds).")] = None,
    preset: Annotated[o.SweepPreset, typer.Option(
        "--presets", "--preset", help="Q-learning hyperparameter presets: default, paper, or "
                                      "both (two labelled variants).")] = o.SweepPreset("default"),
    top_k: o.TopK = o.DEFAULTS["top_k"], episodes: o.Episodes = None,
    missions: Annotated[Optional[str], typer.Option(
        "--missions", show_default=False,
        help="Many missions: a count N (N seeded warehouse/drop-off pairs inside the area, at "
             "least --min-separation apart) or a CSV file with the columns start_x, start_y, "
             "goal_x, goal_y (m) [default: the one mission of --start/--goal].")] = None,
    min_separation: Annotated[Optional[float], typer.Option(
        "--min-separation", show_default=False,
        help="Least distance between a drawn mission's warehouse and drop-off, m [default: half "
             "the map's side, 1500 on the default 3 km map].")] = None,
    associations: Annotated[str, typer.Option(
        "--associations", help="Serving cells of the baselines along their paths, comma-"
                               "separated: strongest (the paper's) and/or a3 (the LTE A3 "
                               "event; labelled variants such as RSRP (A3)).")] = "strongest",
    layers: Annotated[Optional[str], typer.Option(
        "--layers", show_default=False,
        help="Altitude as a decision: layer altitudes in m, e.g. 20,40,80,120; the optimum and "
             "Q-learning also run over this stack, taking off and landing at each sweep "
             "altitude (a '(3-D)' series beside each fixed one). Every --altitudes value must "
             "be a layer.")] = None,
    alpha: o.Alpha = None, discount: o.Discount = None, epsilon: o.Epsilon = None,
    epsilon_min: o.EpsilonMin = None, epsilon_decay: o.EpsilonDecay = None,
    max_steps: o.MaxSteps = None, state: o.StateOpt = None, q_init: o.QInitOpt = None,
    replay: o.ReplayOpt = None,
    jobs: Annotated[Optional[int], typer.Option(
        "--jobs", show_default=False, parser=o.count,
        help="Local worker processes [default: all cores].")] = None,
    scheduler: Annotated[Optional[str], typer.Option(
        "--scheduler", show_default=False, help="Address of an existing Dask scheduler, e.g. "
        f"{EXAMPLE_ADDRESS} (needs uavho[dask]); the sweep prints its dashboard address.")
    ] = None,
    connect_timeout: Annotated[float, typer.Option(
        "--connect-timeout", metavar="SECONDS",
        help="With --scheduler: seconds the scheduler may take to answer, when connecting and "
             "while the sweep runs (then the sweep stops, keeping what is recorded).")
    ] = CONNECT_TIMEOUT_S,
    worker_timeout: Annotated[float, typer.Option(
        "--worker-timeout", metavar="SECONDS",
        help="With --scheduler: seconds the sweep waits while the cluster has no worker (then "
             "it stops, keeping what is recorded; --resume finishes it).")
    ] = WORKER_TIMEOUT_S,
    out_dir: Annotated[Optional[Path], typer.Option(
        "--out", show_default=False, help="Sweep folder [default: results/paper for the paper's "
                                          "sweep, else results/sweep-<id>].")] = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Finish the sweep recorded in --out, running only what is missing: the "
                         "options not given are the recorded ones, those given must agree.")
    ] = False,
    scenario: o.Scenario = o.DEFAULTS["scenario"], source: o.Source = None,
    scene: o.SceneOpt = None, sites: o.Sites = None, lattice: o.Lattice = None,
    isd: o.Isd = None, rooftops: o.Rooftops = None, area: o.Area = None,
    samples: o.Samples = None, max_depth: o.MaxDepth = None, reflection: o.Reflection = None,
    diffraction: o.Diffraction = None, scattering: o.Scattering = None,
    refraction: o.Refraction = None,
    los: o.Los = o.DEFAULTS["los"], start: o.Start = None, goal: o.Goal = None,
    cache_dir: o.CacheDir = None,
    heatmap: o.HeatmapFile = None,
    no_report: Annotated[bool, typer.Option(
        "--no-report", help="Do not draw the figures and report.md at the end (uavho report DIR "
                            "does it later).")] = False,
    json_out: o.Json = False, quiet: o.Quiet = False, ctx: typer.Context = None,
) -> None:
    """Sweep altitude x threshold x weights x algorithm (x seeds): Fig. 3 of the paper.

    The altitudes default to the paper's 20,40,80,120 m (with --heatmap, the file's). The same
    command again runs only what is missing (nothing, if the sweep is complete). uavho
    sweep --out DIR --resume finishes the sweep recorded in DIR; options given with it must agree
    with the recorded ones."""
    set_quiet(quiet)
    if seed is not None and not _only_defaults(ctx, ("seeds",)):
        raise ConfigError("--seed and --seeds both choose the seeds; give one of them")
    given = [name for name in _FIELDS_OF if not _only_defaults(ctx, (name,))]
    fields = {f for name in given for f in _FIELDS_OF[name]} if resume else None
    if resume and out_dir is not None and not given:
        cfg = None  # finish the sweep recorded in --out
    else:
        recorded_scene = None
        if resume and out_dir is not None:  # what was not given is the recorded sweep's
            scenario, heatmap, altitudes, recorded_scene = _recorded_inputs(
                out_dir, given, scenario, heatmap, altitudes, layers)
        ref, scene_set = o.scene_settings(scenario, source, scene, sites, lattice, isd, rooftops,
                                          area)
        if ref.endswith(".toml") and Path(ref).is_file():  # recorded absolute: a resume from
            ref = str(Path(ref).resolve())  # another folder finds it (a missing one: as typed)
        if recorded_scene is not None and not set(given) & set(_SCENE_OPTIONS):
            scene_set = recorded_scene
        agent = o.agent_changes(alpha, discount, epsilon, epsilon_min, epsilon_decay, max_steps,
                                state, q_init, replay)
        rt = o.raytracing_changes(samples, max_depth, reflection, diffraction, scattering,
                                  refraction)
        cfg = sweep_config(altitudes, thresholds, weights, algorithms, seeds, seed, preset.value,
                           top_k, episodes, ref, los.value, start, goal, heatmap, agent,
                           associations, missions, min_separation, layers, scene_set, rt)
    if jobs is not None:
        settings.JOBS.check("--jobs", jobs)
    settings.TIMEOUT_S.check("--connect-timeout", connect_timeout)
    settings.TIMEOUT_S.check("--worker-timeout", worker_timeout)
    if scheduler is not None:
        if jobs is not None:
            raise ConfigError("--jobs sets the local worker processes and --scheduler runs on a "
                              "Dask cluster's workers instead: give one of them")
        scheduler = check_address(scheduler)
    folder = check_folder(out_dir or default_folder(cfg))
    _apart_from_cache(folder, cache_dir)
    if resume and not (Path(folder) / "sweep.json").exists():
        default = " (the default --out of these options)" if out_dir is None else ""
        raise ConfigError(f"--out {str(folder)!r}{default} holds no sweep to resume: give the "
                          "sweep's --out, or leave out --resume to start a new sweep")
    with sigterm_as_ctrl_c() as exit_code:
        res = _run(cfg, folder, resume, fields, jobs or os.cpu_count() or 1, scheduler,
                   cache_dir, connect_timeout, worker_timeout, keep_workers=not no_report)
        try:
            table_console(json_out=json_out).print(
                *_summary_tables(res.summary, averaged_over(res.rows)))
            _say_unreached(res.summary, res.rows)
            _say_over_budget(res.rows)
            _say_below_optimum(res.rows)
            note(f"{res.ran} runs this time, {res.done_before} already recorded, {res.total} in "
                 f"all; {res.seconds:.1f} s; tables in {res.path}")
            if json_out:
                print_json({"folder": str(res.path), "runs": res.total, "ran": res.ran,
                            "interrupted": res.interrupted, "summary": res.summary})
            if not res.interrupted and not no_report:
                render(_report(res, cache_dir))
            elif no_report and res.ran and any(res.path.glob("report*.md")):
                warn(f"{res.path}'s report.md was drawn before {res.ran} of its runs; uavho "
                     f"report {quote(str(res.path))} draws it again with them")
        except KeyboardInterrupt:  # the tables were written before: say so
            res.interrupted = True
        finally:
            if res.workers is not None:  # the workers that drew the figures
                res.workers.close(stop=res.interrupted)
        if res.interrupted:
            lost = res.worker_lost and exit_code() == 130  # no signal came to the sweep itself
            say(_interrupted(res, no_report, lost))
            exit_interrupted(1 if lost else exit_code())


#: The options that define a sweep and the SweepConfig fields each sets (what --resume compares);
#: the other options only say how to run it.
_FIELDS_OF = {
    "altitudes": ("altitudes_m",), "thresholds": ("thresholds_dbm",), "weights": ("weights",),
    "algorithms": ("algorithms",), "seeds": ("seeds",), "seed": ("seeds",),
    "preset": ("presets",), "top_k": ("top_k",), "episodes": ("episodes",),
    "scenario": ("scenario",), "source": ("scenario", "scene"), "scene": ("scenario", "scene"),
    **{name: ("scene",) for name in ("sites", "lattice", "isd", "rooftops", "area")},
    "los": ("los_mode",), "start": ("start_m",), "goal": ("goal_m",),
    "heatmap": ("heatmap_file", "heatmap_key"), "associations": ("associations",),
    "missions": ("missions",), "min_separation": (),  # it shapes --missions N only
    "layers": ("layers_m",),
    **{name: ("raytracing",) for name in ("samples", "max_depth", "reflection", "diffraction",
                                           "scattering", "refraction")},
    **{name: ("agent",) for name in ("alpha", "discount", "epsilon", "epsilon_min",
                                      "epsilon_decay", "max_steps", "state", "q_init", "replay")},
}


#: The options that choose the scenario, and those of them that set a bare scene's settings.
_SCENARIO_OPTIONS = ("scenario", "source", "scene")
_SCENE_OPTIONS = ("source", "scene", "sites", "lattice", "isd", "rooftops", "area")


def _only_defaults(ctx, names=tuple(_FIELDS_OF)) -> bool:
    """True when none of the options ``names`` (default: the sweep-defining ones) was given (on
    the command line or through the environment)."""
    sources = [ctx.get_parameter_source(name) for name in names]
    return all(src is None or src.name in ("DEFAULT", "DEFAULT_MAP") for src in sources)


def _recorded_inputs(folder: Path, given, scenario, heatmap, altitudes, layers=None):
    """The scenario, heatmap file, altitudes and scene settings that options given with
    --resume are read against: the recorded sweep's, unless given (--missions N is drawn over
    that map; --layers must contain the sweep's altitudes). The scene settings are None when
    there is no record."""
    recorded = SweepDir(folder).read_config() if Path(folder).is_dir() else None
    if recorded is None:
        return scenario, heatmap, altitudes, None
    if not set(given) & set(_SCENARIO_OPTIONS):
        scenario = recorded.scenario
    if "heatmap" not in given and recorded.heatmap_file and Path(recorded.heatmap_file).is_file():
        heatmap = Path(recorded.heatmap_file)
    if "layers" in given and layers is not None:  # compared first: the altitudes depend on it
        asked = sorted(parse_floats(layers, "--layers"))
        if asked != list(recorded.layers_m):
            raise ConfigError(f"--out {str(folder)!r} holds another sweep (layers_m: "
                              f"{list(recorded.layers_m)} vs {asked}: recorded vs given); leave "
                              "out the options that differ to finish it, or use another --out")
    if "altitudes" not in given and "heatmap" not in given and not recorded.heatmap_file:
        altitudes = ",".join(repr(h) for h in recorded.altitudes_m)
    return scenario, heatmap, altitudes, recorded.scene


def _report(res, cache_dir):
    """The report of a finished sweep; when it cannot be drawn, the error says that the sweep
    itself is complete."""
    try:
        return write_report(res.path, cache_dir=cache_dir, on_warning=warn,
                            executor=None if res.workers is None else res.workers.executor,
                            maps=res.heatmaps)
    except UavhoError as exc:
        raise type(exc)(f"{exc}; the sweep itself is complete: all {res.total} runs are "
                        f"recorded and their tables written to {res.path}") from None


def _interrupted(res, no_report: bool, lost: bool = False) -> str:
    """The line an interrupted sweep ends with: what is recorded, that its tables are written,
    and the command that finishes it (``lost``: stopped because a worker process was killed)."""
    done = res.done_before + res.ran
    if lost:
        return (f"a worker process died (killed from outside, or by the out-of-memory killer: "
                f"fewer --jobs need less memory); {done} of {res.total} runs are recorded and "
                f"their tables written to {res.path}; finish with: {resume_command(res.path)}")
    if done < res.total:
        return (f"interrupted: {done} of {res.total} runs are recorded and their tables written "
                f"to {res.path}; finish with: {resume_command(res.path)}")
    tail = "" if no_report else f"; the report was not drawn: uavho report {quote(str(res.path))}"
    return (f"interrupted: all {res.total} runs are recorded and their tables written to "
            f"{res.path}{tail}")


def _apart_from_cache(folder, cache_dir) -> None:
    """Refuse a sweep folder that is, lies in or holds the heatmap cache folder (whose maps are
    every command's inputs; a sweep folder takes only its own files), before any map is built."""
    cache = resolve_cache_dir(cache_dir)
    try:
        here, there = Path(folder).resolve(), Path(cache).resolve()
    except (OSError, RuntimeError):  # a symlink loop: the folder checks say so
        return
    how = ("is" if here == there else "is inside" if there in here.parents
           else "holds" if here in there.parents else None)
    if how is not None:
        raise ConfigError(f"--out {str(folder)!r} {how} the heatmap cache {str(cache)!r}; a "
                          "sweep folder and the cache of the maps are kept apart: give a folder "
                          "elsewhere (or another --cache-dir)")


def check_folder(path: Path) -> Path:
    """The sweep folder: not stdout, names the file system takes, inside (or itself) a folder
    that exists and takes new files (not on a read-only file system)."""
    if str(path) == "-":
        raise ConfigError("--out - is not allowed: a sweep writes a folder of tables and records; "
                          "give a folder name")
    shown = path_text(path)
    long = [p for p in Path(path).parts if name_bytes(p, "--out") > 255]
    if long:
        raise ConfigError(f"--out {shown}: a folder name is {name_bytes(long[0], '--out')} bytes "
                          "long; a file or folder name may have at most 255")
    if name_bytes(str(Path(path).absolute()), "--out") > 3800:  # PATH_MAX 4096, less the files
        raise ConfigError(f"--out {shown}: the path is longer than the 3800 bytes allowed")
    target = Path(path).absolute()
    while not target.exists() and not target.is_symlink():
        target = target.parent
    if not target.is_dir():
        raise ConfigError(f"--out {shown}: {path_text(target)} is a file, not a folder")
    try:  # the sweep creates its folder, .lock, sweep.json and records/ there
        probe_folder(target)
    except OSError as exc:
        raise ConfigError(f"--out {shown}: cannot write in folder {path_text(target)} "
                          f"({exc.strerror or exc})") from None
    return Path(path)


def sweep_config(altitudes, thresholds, weights, algorithms, seeds, seed, preset, top_k,
                 episodes, scenario, los, start, goal, heatmap, agent=None,
                 associations="strongest", missions=None,
                 min_separation=None, layers=None, scene=(),
                 raytracing=None) -> SweepConfig:
    """The :class:`SweepConfig` of the command's options (validated by the library); ray-tracing
    settings on a model city are refused here, before any work, as build-heatmap refuses them."""
    kw = {}
    if raytracing and heatmap is not None:
        first = RT_OPTIONS[next(iter(raytracing))]
        raise ConfigError(f"{first} ray-traces the scenario's maps; it does not go with "
                          "--heatmap, whose map is the file's")
    if weights:
        kw["weights"] = tuple(Weights.parse(w).as_tuple() for w in weights)
    alts = tuple(parse_floats(altitudes, "--altitudes")) if altitudes is not None else None
    if heatmap is not None:
        hm = read_heatmap(heatmap)
        if alts is not None and alts != (hm.altitude_m,):
            raise ConfigError(f"--altitudes {altitudes} does not match --heatmap "
                              f"{str(heatmap)!r}, a map at {hm.altitude_m:g} m; drop --altitudes")
        alts, los = (hm.altitude_m,), str(hm.attrs.get("los_mode", los))
        kw.update(heatmap_file=str(Path(heatmap).resolve()), heatmap_key=hm.key)
    if alts is not None:
        kw["altitudes_m"] = alts
    if missions is not None:
        if start or goal:
            raise ConfigError("--missions and --start/--goal both choose the missions; give one")
        kw["missions"] = _missions(missions, min_separation, scenario, heatmap, scene)
    if min_separation is not None and (missions is None or not missions.strip().isdigit()):
        raise ConfigError("--min-separation shapes the missions that --missions N draws; "
                          "give --missions N, or leave --min-separation out")
    if seed is not None:
        seeds = f"{settings.SEED.check('--seed', seed)},"
    if layers is not None:
        kw["layers_m"] = tuple(parse_floats(layers, "--layers"))
        if "altitudes_m" not in kw:  # the default altitudes: say so, not "--altitudes ..."
            off = [h for h in SweepConfig.altitudes_m
                   if not any(math.isclose(h, x, abs_tol=1e-9) for x in kw["layers_m"])]
            if off:
                raise ConfigError(
                    f"the default altitudes {', '.join(f'{h:g}' for h in off)} m are not layers "
                    f"of --layers {layers}: the 3-D runs take off and land at each sweep altitude;"
                    " give --altitudes among the layers")
    cfg = SweepConfig(scenario=scenario, los_mode=los,
                      thresholds_dbm=tuple(parse_floats(thresholds, "--thresholds")),
                      algorithms=tuple(p.strip() for p in algorithms.split(",")),
                      seeds=parse_seeds(seeds), presets=_PRESETS[preset], top_k=top_k,
                      episodes=settings.episodes_of(episodes),
                      agent=tuple(sorted((agent or {}).items())),
                      associations=tuple(p.strip() for p in associations.split(",")),
                      start_m=parse_point(start, "--start") if start else None,
                      goal_m=parse_point(goal, "--goal") if goal else None,
                      scene=tuple(scene), raytracing=tuple(sorted((raytracing or {}).items())),
                      **kw)
    if cfg.raytracing and not cfg.scenario.startswith(SCENE_PREFIX):
        cfg.load_scenario()  # a scenario file may name a scene; a model city's is one line
    return cfg


def _missions(text: str, min_separation: float | None, scenario, heatmap, scene=()) -> tuple:
    """--missions N (drawn inside the map) or --missions FILE.csv."""
    if text.strip().isdigit():
        if heatmap is not None:
            hm = read_heatmap(heatmap)
            area, step, origin = hm.rsrp.shape[0] * hm.step_m, hm.step_m, heatmap_origin(hm)
        else:
            sc = app.scenario_of(scenario, scene)
            area, step, origin = sc.area_m, sc.step_m, (0.0, 0.0)
        return draw_missions(MISSIONS.check("--missions", text.strip()), area, step,
                             min_separation_m=min_separation, origin_m=origin)
    if not Path(text).is_file():
        if Path(text).is_dir():
            raise ConfigError(f"--missions {text!r} is a folder: give a count or a CSV file")
        if text.lower().endswith(".csv") or "/" in text or os.sep in text:
            raise ConfigError(f"--missions {text!r}: the missions file does not exist")
        raise ConfigError(f"--missions {text!r} is neither a count nor a CSV file")
    return read_missions(text)


def default_folder(cfg: SweepConfig) -> Path:
    """results/paper for the paper's sweep, results/paper-<scenario> or paper-sionna-<scene> for
    its settings over another scenario or a bare scene, else results/sweep-<hash of the
    settings>."""
    if cfg == SweepConfig(scenario=cfg.scenario):
        if cfg.scenario.startswith(SCENE_PREFIX):  # the paper's sweep over a bare scene
            stem = Path(cfg.scenario[len(SCENE_PREFIX):]).stem
            return Path("results") / f"paper-sionna-{stem}"
        if cfg.scenario != SweepConfig().scenario:  # over a scenario file, or another preset
            return Path("results") / f"paper-{Path(cfg.scenario).stem}"
        return Path("results") / "paper"
    digest = hashlib.sha256(json.dumps(cfg.to_dict(), sort_keys=True).encode())
    return Path("results") / f"sweep-{digest.hexdigest()[:8]}"


def _run(cfg, folder, resume, fields, jobs, scheduler, cache_dir, connect_timeout,
         worker_timeout, keep_workers=False):
    t0 = time.perf_counter()
    with progress_bar("sweep", thread=False) as update:
        def progress(done, total, info):
            minutes = (time.perf_counter() - t0) / 60
            rate = f"{done / minutes:.0f} runs/min" if minutes > 0 and done else ""
            update(done, total, f"{rate}  {info}")

        return run_sweep(cfg, folder, resume=resume, fields=fields, jobs=jobs,
                         scheduler=scheduler, cache_dir=cache_dir, progress=progress,
                         on_warning=warn, on_note=note, connect_timeout=connect_timeout,
                         worker_timeout=worker_timeout, keep_workers=keep_workers)


def _say_unreached(summary: list[dict], rows: list[dict]) -> None:
    """One line on stderr when some runs did not reach the drop-off, and what to change."""
    bad = [s for s in summary if s["reached_runs"] < s["runs"]]
    if not bad:
        return
    n = sum(s["runs"] - s["reached_runs"] for s in bad)
    where = "; ".join(f"{s['label']} at h = {s['altitude_m']:g} m, T_th = {s['threshold_dbm']:g}"
                      for s in bad[:3]) + ("; ..." if len(bad) > 3 else "")
    learners = [r for r in rows if r["algorithm"] == "qlearning"
                and r["reached"] not in (True, "True")]
    fix = ("" if not learners else
           "; for Q-learning, the paper preset's literal settings rarely converge: --preset "
           "default" if all(r.get("preset") == "paper" for r in learners) else
           "; for Q-learning give more --episodes (auto:N: until each run settles, at most N)")
    runs = "1 run" if n == 1 else f"{n} runs"
    err.print(f"warning: {runs} did not reach the drop-off ({where}); their path metrics are "
              f"left out of the means{fix}.", markup=False)


def _say_over_budget(rows: list[dict]) -> None:
    """One line on stderr when some runs reached the drop-off over the energy budget."""
    over = [r for r in reached_only(rows) if r["feasible"] in (False, "False")]
    if not over:
        return
    where = sorted({f"{r['label']} at h = {float(r['altitude_m']):g} m" for r in over})
    runs = "1 run exceeds" if len(over) == 1 else f"{len(over)} runs exceed"
    why = (" (Q-learning's state does not hold the energy spent)"
           if any(r["algorithm"] == "qlearning" for r in over) else "")
    err.print(f"warning: {runs} the energy budget ({'; '.join(where[:3])}"
              f"{'; ...' if len(where) > 3 else ''}): they get no optimality gap, and their J "
              f"can lie below the optimum's, which keeps to the budget{why}.", markup=False)


def _say_below_optimum(rows: list[dict]) -> None:
    """One line on stderr when an A3 baseline's J lies below the optimum's."""
    text = below_optimum(rows)
    if text:
        err.print(f"warning: {text}.", markup=False)


def _summary_tables(summary: list[dict], over: str = "seeds") -> list[Table]:
    """One table per (threshold, weight set), a section per altitude (fits 80 columns)."""
    groups: dict[tuple, list[dict]] = {}
    for s in summary:
        groups.setdefault((s["threshold_dbm"], s["w_en"], s["w_sig"], s["w_ho"]), []).append(s)
    return [_summary_table(thr, Weights(*w), rows, over)
            for (thr, *w), rows in sorted(groups.items(), key=lambda kv: (-kv[0][0], kv[0][1:]))]


def _summary_table(thr: float, weights: Weights, rows: list[dict], over: str) -> Table:
    name = weights_label(weights)  # (a paper name, or w=(…) which would repeat the weights)
    table = Table(title=f"T_th = {thr:g} dBm, weights {weights.text}"
                        + ("" if name.startswith("w=") else f" ({name})")
                        + f": mean ± 95 % interval over {over}",
                  caption="path metrics over the runs that reached the drop-off")
    for name in ("algorithm", "runs", "reached", "handoffs", "disc. %", "battery %", "J",
                 "gap %"):
        table.add_column(name, justify="left" if name == "algorithm" else "right")
    last = None
    for s in sorted(rows, key=lambda s: (s["altitude_m"], settings.ALGORITHMS.index(
            s["algorithm"]), s["label"])):
        if s["altitude_m"] != last:
            if last is not None:
                table.add_section()
            table.add_row(f"h = {s['altitude_m']:g} m", *[""] * 7, style="bold")
            last = s["altitude_m"]
        table.add_row(display_label(s["algorithm"], s["label"]), str(s["runs"]),
                      f"{s['reached_runs']}/{s['runs']}",
                      *[format_mean_ci(s, k, d) for k, d in (
                          ("handoffs", 1), ("disconnectivity_pct", 1), ("battery_pct", 2),
                          ("objective", 3), ("optimality_gap_pct", 1))])
    return table
