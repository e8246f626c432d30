"""The report: every figure drawn into ``figures/`` and ``report.md`` with its captions."""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import BrokenExecutor, Executor, wait
from dataclasses import dataclass, field
from pathlib import Path
from shlex import quote

from .. import __version__
from ..config import Weights
from ..errors import ConfigError, DataError
from ..settings import FIGURE_FORMATS
from ..store import atomic_path, read_heatmap, sharing, write_text
from ..sweep import Sweep, load_sweep, summarize, summary_markdown, weights_label
from ..sweep.folder import SweepDir, resume_command
from ..sweep.spec import display_label
from ..sweep.stats import averaged_over, below_optimum, mission_key, reached
from .altitude import altitude_figure, has_layers, stack_markdown
from .cdf import cdf_figure
from .common import FIGURE_ALTITUDE_M, _mpl, _pick_altitude, _pick_threshold
from .comparison import comparison_figure, gap_figure
from .coverage import _site_positions, coverage_figure, share_text
from .learning import learning_figure, smoothing_windows
from .loading import load_heatmaps
from .missions import beats_shortest_counted, missions_figure
from .pareto import pareto_figure
from .trajectories import trajectories_figure

FORMATS = FIGURE_FORMATS
FIGURES = ("coverage", "learning", "comparison", "trajectories", "rsrp_cdf", "optimality_gap",
           "pareto", "missions", "altitude")
_PNG_DPI = 300


@dataclass
class ReportResult:
    """What :func:`write_report` wrote."""

    path: Path                      #: the sweep folder
    report: Path                    #: report.md
    figures: dict[str, Path]        #: figure name -> file
    captions: dict[str, str]
    altitude_m: float               #: the altitude of Figs. 4 and 5
    threshold_dbm: float
    runs: int
    expected: int
    notes: list[str] = field(default_factory=list)
    threshold_runs: int | None = None  #: runs at ``threshold_dbm``, if the sweep has others


def _save(fig, path: Path, fmt: str) -> None:
    matplotlib, _ = _mpl()
    # SVG ids from a fixed salt (matplotlib draws a random one per file): the same figure, the
    # same file, as PNG and PDF already are
    with atomic_path(path) as tmp, matplotlib.rc_context({"svg.hashsalt": "uavho"}):
        fig.savefig(tmp, format=fmt, dpi=_PNG_DPI if fmt == "png" else None,
                    metadata=_metadata(fmt))


def _metadata(fmt: str) -> dict:
    if fmt == "png":
        return {"Software": f"uavho {__version__}"}
    if fmt == "pdf":
        return {"Creator": f"uavho {__version__}", "CreationDate": None}
    return {"Creator": f"uavho {__version__}", "Date": None}


def write_report(path: str | os.PathLike, fmt: str = "png", altitude_m: float | None = None,
                 threshold_dbm: float | None = None, cache_dir=None,
                 on_warning: Callable[[str], None] | None = None,
                 progress: Callable[[str], None] | None = None,
                 executor: Executor | None = None, heatmap_file=None,
                 maps: Iterable | Mapping | None = ()) -> ReportResult:
    """Draw every figure of the sweep in ``path`` into ``path/figures`` and write ``report.md``
    (for a threshold other than the sweep's main one, ``figures/<name>_T<T_th>dBm.<fmt>`` and
    ``report_T<T_th>dBm.md``, so that one threshold's report never overwrites another's).

    Parameters
    ----------
    fmt : "png" (300 dpi), "pdf" or "svg".
    altitude_m : the altitude of the trajectory and CDF figures (the nearest in the sweep; a
        note says so when it is not swept). Default: the paper's 80 m, or the nearest swept.
    threshold_dbm : the T_th of the figures (default −65 dBm if swept, else the first threshold).
    cache_dir : heatmap cache (default ``$UAVHO_CACHE_DIR`` or the user cache); maps missing there
        are rebuilt from the sweep's scenario.
    progress : called with the name of each figure before it is drawn (with ``executor``: when
        it is handed out).
    heatmap_file : for a sweep over one given map that has moved since, its new place (its key
        must be the recorded one).
    maps : maps already read (Heatmaps, or a mapping of them: the sweep's own,
        ``SweepResult.heatmaps``): the report takes them for their unchanged files instead of
        reading them again (:func:`uavho.store.sharing`).
    executor : a ``concurrent.futures`` executor of local processes (the sweep's workers) that
        draw the figures side by side, each reading the sweep and the maps it needs from their
        files; the same files as drawn here, byte for byte.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not allowed: choose {', '.join(FORMATS)}")
    asked = altitude_m is not None  # else the paper's 80 m, or the nearest swept: no note
    altitude_m = FIGURE_ALTITUDE_M if altitude_m is None else altitude_m
    if not (isinstance(altitude_m, (int, float)) and math.isfinite(altitude_m)):
        raise ConfigError(f"--altitude {altitude_m!r} is not allowed: give a number of metres")
    sweep = load_sweep(path)
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, float(altitude_m))
    notes = []
    if not sweep.complete:
        writer = None
        with contextlib.suppress(DataError):  # a lock file it may not read: no word of it
            writer = SweepDir(sweep.path).writer()
        notes.append(f"partial sweep: {len(sweep.records)} of {sweep.expected} runs are recorded; "
                     f"the figures show those ("
                     + (f"finish it with {resume_command(sweep.path)})" if writer is None else
                        f"a sweep, pid {writer}, is still writing them: draw the report again "
                        "when it has ended)"))
    if asked and h != float(altitude_m):
        notes.append(f"altitude {altitude_m:g} m is not in the sweep; Figs. 4 and 5 use the "
                     f"nearest, {h:g} m")
    if progress:
        progress("heatmaps")
    with sharing(maps):
        heatmaps = load_heatmaps(sweep, cache_dir=cache_dir, on_warning=on_warning,
                                 heatmap_file=heatmap_file)
    captions = _captions(sweep, heatmaps, th, h)
    has_q = any(r["algorithm"] == "qlearning" for r in sweep.rows)
    # every run's gap is measured against the optimum, swept as a series or not
    has_gap = any(r["algorithm"] != "optimal" and r.get("optimality_gap_pct") is not None
                  and float(r["threshold_dbm"]) == th for r in sweep.rows)
    skip = set()
    if not has_q:
        skip.add("learning")
        notes.append("no Q-learning runs: no learning curves")
    if all(r["algorithm"] == "optimal" for r in sweep.rows):
        skip.add("optimality_gap")
        notes.append("only optimal runs: no optimality gaps to draw")
    elif not has_gap:
        skip.add("optimality_gap")
        notes.append("no run reached the drop-off within the energy budget: no optimality gaps")
    below = below_optimum([r for r in sweep.rows if float(r["threshold_dbm"]) == th])
    if below:
        notes.append(below)
    if len(sweep.config.missions) < 2:
        skip.add("missions")  # one mission: nothing to distribute
    if not has_layers(sweep):
        skip.add("altitude")  # no 3-D runs (uavho sweep --layers)
    # the figures of the sweep's main threshold keep their plain names; those of another
    # threshold (report --threshold) get it in their names, so that neither overwrites the other
    tag = "" if th == _pick_threshold(sweep, None) else f"_T{th:g}dBm"
    fig_dir = sweep.path / "figures"
    report = sweep.path / f"report{tag}.md"
    if fig_dir.is_symlink():
        raise DataError(f"{fig_dir} is a symbolic link; the report writes its figures only into "
                        "a real folder inside the sweep folder: remove the link and run again")
    names = [n for n in FIGURES if n not in skip]
    files = {a: hm.path for a, hm in heatmaps.items()}
    if executor is not None and not all(files.values()):
        executor = None  # a map that is not a file (none from a cache or a sweep is so)
    try:
        fig_dir.mkdir(exist_ok=True)
        written = {name: fig_dir / f"{name}{tag}.{fmt}" for name in names}
        token = os.urandom(8).hex()  # this report's inputs, as the workers keep them
        jobs, pool = {}, executor

        def here(name):  # drawn in this process
            _save(_figure(name, sweep, heatmaps, h, th), written[name], fmt)

        try:
            for name in sorted(names, key=_PARALLEL_ORDER.index) if executor else names:
                if progress:
                    progress(name)
                if executor is not None:
                    need = files if name == "coverage" else (
                        {h: files[h]} if name in ("trajectories", "altitude") else {})
                    try:
                        jobs[name] = executor.submit(draw_figure, token, str(sweep.path), name,
                                                     str(written[name]), fmt, h, th, need)
                        continue
                    except BrokenExecutor:  # a worker died since the runs: drawn here
                        executor = None
                here(name)
            for name, job in jobs.items():
                try:
                    job.result()
                except BrokenExecutor:  # a worker died (killed): drawn here instead
                    here(name)
        except BaseException:  # Ctrl-C: the figures being drawn are finished whole, the rest
            for job in jobs.values():  # dropped, before the caller stops the workers
                job.cancel()
            _settle(list(jobs.values()), pool)
            raise
        write_text(report, _markdown(sweep, written, captions, notes, fmt, th))
    except OSError as exc:
        raise DataError(f"cannot write the report into {sweep.path}: "
                        f"{exc.strerror or exc}") from None
    return ReportResult(path=sweep.path, report=report, figures=written,
                        captions={k: captions[k] for k in written}, altitude_m=h,
                        threshold_dbm=th, runs=len(sweep.records), expected=sweep.expected,
                        notes=notes, threshold_runs=None if len(sweep.config.thresholds_dbm) < 2
                        else sum(float(r["threshold_dbm"]) == th for r in sweep.rows))


def _settle(jobs: list, executor) -> None:
    """Wait for the figures in progress to be written — while the pool can still finish them.
    A SIGTERM to the whole process group (``timeout``, a batch scheduler) kills the workers as
    well: the pool breaks, and Python's pool thread (3.11), racing the cancels, can die before it
    settles the futures it was running, which then never complete. Each figure is written
    atomically, so what is dropped leaves nothing half-written."""
    pending = set(jobs)
    while pending:
        _, pending = wait(pending, timeout=0.1)
        if pending and not _pool_alive(executor):
            return


def _pool_alive(executor) -> bool:
    """Whether a process pool's thread and some worker still run (other executors: True)."""
    thread = getattr(executor, "_executor_manager_thread", None)  # no public way to ask
    procs = getattr(executor, "_processes", None)
    if thread is None or procs is None:
        return True
    return thread.is_alive() and any(p.is_alive() for p in list(procs.values()))


def _figure(name: str, sweep: Sweep, heatmaps: dict, h: float, th: float):
    """Figure ``name`` of the sweep at altitude ``h`` (Figs. 4, 5) and threshold ``th``."""
    if name == "coverage":
        return coverage_figure(heatmaps, th)
    if name == "trajectories":
        return trajectories_figure(sweep, heatmaps[h], h, th)
    if name == "altitude":
        return altitude_figure(sweep, heatmaps[h], h, th)
    if name == "rsrp_cdf":
        return cdf_figure(sweep, h, th)
    return {"learning": learning_figure, "comparison": comparison_figure,
            "optimality_gap": gap_figure, "pareto": pareto_figure,
            "missions": missions_figure}[name](sweep, th)


#: the figures handed to workers, the costliest first (coverage reads every map), so that the
#: workers end together
_PARALLEL_ORDER = ("coverage", "trajectories", "altitude", "learning", "pareto",
                   "optimality_gap", "missions", "comparison", "rsrp_cdf")


def draw_figure(token: str, sweep_path: str, name: str, target: str, fmt: str,
                altitude_m: float, threshold_dbm: float, map_files: dict[float, str]) -> str:
    """Draw figure ``name`` of the sweep in ``sweep_path`` into ``target``: what
    :func:`write_report` hands to a worker. The sweep and the maps ``map_files`` (altitude ->
    heatmap file) are read from their files once per process and report (``token``)."""
    if _worker_inputs.get("token") != token:
        _worker_inputs.clear()
        _worker_inputs.update(token=token, sweep=load_sweep(sweep_path), maps={})
    maps = _worker_inputs["maps"]
    for h, file in map_files.items():
        if h not in maps:
            maps[h] = read_heatmap(file)
    heatmaps = {h: maps[h] for h in map_files}
    _save(_figure(name, _worker_inputs["sweep"], heatmaps, altitude_m, threshold_dbm),
          Path(target), fmt)
    return target


#: what :func:`draw_figure` read for the report of ``token``
_worker_inputs: dict = {}


def _bar_marks(sweep: Sweep, within: str = "") -> str:
    """What the marks over the bars of Fig. 3 and the gap figure mean."""
    partial = "; not run: no run recorded yet (a partial sweep)" if not sweep.complete else ""
    return (f"n/r: no run reached the drop-off{within}; k/n at a bar's foot: only k of its n "
            f"runs reached it{within}, the bar is their mean{partial}.")


def _captions(sweep: Sweep, heatmaps: dict, th: float, h: float) -> dict[str, str]:
    cfg = sweep.config
    alts = ", ".join(f"{a:g}" for a in sorted(heatmaps))
    cov = ", ".join(f"{share_text(100 * heatmaps[a].coverage(th))} %" for a in sorted(heatmaps))
    seeds = len(cfg.seeds)
    q_rows = [r for r in sweep.rows if r["algorithm"] == "qlearning"]
    eps = sorted({int(r.get("episodes") or 0) for r in q_rows})
    eps_txt = ("/".join(str(e) for e in eps) if len(eps) <= 3 else  # (auto: one per run)
               f"{eps[0]}–{eps[-1]}") if eps else "–"
    presets = ", ".join(cfg.presets)
    weights = "; ".join(f"{weights_label(Weights(*w))} = ({w[0]:g}, {w[1]:g}, {w[2]:g})"
                        for w in cfg.weights)
    first_w = cfg.weights[0]
    windows = smoothing_windows(sweep, th) or [1]  # the figure's own
    window = (f"{windows[0]}" if len(windows) == 1 else f"{windows[0]}–{windows[-1]}")
    # a map of one's own: not the scenario; a scenario file: its name, as the maps record it
    named = next((str(hm.attrs.get("scenario")) for hm in heatmaps.values()
                  if hm.attrs.get("scenario")), Path(cfg.scenario).stem)
    source = (f"heatmap file {Path(cfg.heatmap_file).name}" if getattr(cfg, "heatmap_file", None)
              else f"scenario {named}" + (f" ({Path(cfg.scenario).name})"
                                          if cfg.scenario.endswith(".toml") else ""))
    sites = any(len(_site_positions(hm)[0]) for hm in heatmaps.values())
    return {
        "coverage": f"Fig. 1 — best RSRP over all cells at h = {alts} m ({source}, LoS mode "
                    f"{cfg.los_mode}); white contour: T_th = {th:g} dBm; "
                    + ("triangles: sites; " if sites else "") +
                    f"grey: no signal (no cell reaches the point). Covered share: {cov}.",
        "learning": f"Fig. 2 — episode return of Q-learning ({presets} preset, {eps_txt} "
                    f"episodes) per weight set and altitude: mean over "
                    + (f"the {len(cfg.missions)} missions × {seeds} seed(s)"
                       if len(cfg.missions) > 1 else f"{seeds} seed(s)") + " of a "
                    f"{window}-episode moving mean (1 % of the longest run of the curve; at "
                    f"each episode over the runs still "
                    f"training: a run that settles stops), band from the lowest to the highest "
                    f"{'run' if len(cfg.missions) > 1 else 'seed'}; dashed: the optimum's "
                    f"return −J_opt (of the 3-D optimum for a 3-D "
                    f"series)" + (" — of many missions: each run's return plus its own "
                                  "mission's J_opt, 0 being its optimum" if len(cfg.missions) > 1
                                  else "") + ". Symmetric-log y axis.",
        "comparison": f"Fig. 3 — handoffs, disconnectivity (% of the distance flown in steps "
                      f"with RSRP < {th:g} dBm at both ends)"
                      " and battery use per altitude; "
                      + (f"mean over the {len(cfg.missions)} missions (each its mean over "
                         f"{seeds} seed(s) for Q-learning) with 95 % Student-t intervals over "
                         "the missions" if len(cfg.missions) > 1 else
                         "Q-learning: one seed (no interval)" if seeds == 1 else
                         f"Q-learning: mean over {seeds} seed(s) with 95 % Student-t intervals")
                      + f"; weights {weights}. Sh. Path and RSRP do not depend on the weights. "
                      + _bar_marks(sweep),
        "trajectories": f"Fig. 4 — trajectories at h = {h:g} m over the best-server map (dark: "
                        f"best RSRP < {th:g} dBm; white lines: borders between best-server "
                        "regions); dots: handoffs; legend: number of handoffs (HO), n/r: did "
                        "not reach the drop-off. Q-learning: greedy rollout of the lowest seed."
                        + (" A (3-D) series changes altitude on its way: its path is drawn over "
                           f"this {h:g} m map, but flies the layers of the altitude figure."
                           if has_layers(sweep) else ""),
        "rsrp_cdf": f"Fig. 5 — CDF of the serving RSRP along each trajectory at h = {h:g} m "
                    f"(Q-learning: all seeds pooled); dotted line: T_th = {th:g} dBm.",
        "optimality_gap": f"Optimality gap (J − J_opt) / J_opt in % per altitude and algorithm, "
                          f"one panel per weight set (J in the reward's units, T_th = {th:g} dBm,"
                          f" K = {cfg.top_k}). " + _bar_marks(sweep, " within the energy budget"),
        "pareto": f"Handoffs against disconnectivity per altitude (T_th = {th:g} dBm) for every "
                  f"algorithm and weight set ({weights}); "
                  + ("open diamonds: the exact optimum of each weight set; "
                     if any(r["algorithm"] == "optimal" for r in sweep.rows) else "")
                  + "grey staircase: non-dominated points. Baselines use the "
                  f"first weight set's runs ({weights_label(Weights(*first_w))}).",
        "altitude": f"Altitude as a decision (layers "
                    f"{', '.join(f'{v:g}' for v in getattr(cfg, 'layers_m', ()))} m, T_th = "
                    f"{th:g} dBm): top, the 3-D optimum taking off and landing at {h:g} m over "
                    "the best-server map at that altitude, coloured by the altitude h it flies at "
                    "(triangles: layer changes, drawn over the warehouse and drop-off markers); "
                    "bottom, the altitude profile of the 3-D optimum (solid) and of Q-learning's "
                    "3-D greedy rollout (dashed, lowest seed; of the default preset's series when "
                    "the sweep has several; × n/r: where a rollout that does not reach the "
                    "drop-off stops) from every take-off altitude of the sweep, coloured by that "
                    "take-off and landing altitude.",
        "missions": f"Across the {len(cfg.missions)} missions (T_th = {th:g} dBm): handoffs, "
                    "disconnectivity and battery use per altitude and algorithm, one value per "
                    "mission (its mean over seeds); boxes: quartiles, whiskers: 1.5 IQR, white "
                    "dots: means. Figs. 4 and 5 show the first mission.",
    }


def _markdown(sweep: Sweep, figures: dict[str, Path], captions: dict, notes: list[str],
              fmt: str, th: float) -> str:
    cfg = sweep.config
    lines = [f"# uavho sweep report: {sweep.path.name}", ""]
    learner = "qlearning" in cfg.algorithms  # (seeds, presets, episodes: its settings only)
    source = (f"Heatmap file `{cfg.heatmap_file}`" if getattr(cfg, "heatmap_file", None)
              else f"Scenario `{cfg.scenario}`")  # a map of one's own: not the scenario's
    lines.append(f"{source}, LoS mode `{cfg.los_mode}`; altitudes "
                 f"{', '.join(f'{h:g}' for h in cfg.altitudes_m)} m; thresholds "
                 f"{', '.join(f'{t:g}' for t in cfg.thresholds_dbm)} dBm; weights "
                 + "; ".join(f"({w[0]:g}, {w[1]:g}, {w[2]:g})" for w in cfg.weights)
                 + (f"; layers {', '.join(f'{h:g}' for h in cfg.layers_m)} m (3-D runs)"
                    if getattr(cfg, "layers_m", ()) else "")
                 + f"; algorithms {', '.join(cfg.algorithms)}"
                 + (f"; {len(cfg.seeds)} Q-learning seed(s), preset(s) "
                    f"{', '.join(cfg.presets)}" + (f", {cfg.episodes} episodes" if cfg.episodes
                                                   else "") if learner else "")
                 + f"; K = {cfg.top_k}. "
                 f"{len(sweep.records)} of {sweep.expected} runs recorded. "
                 f"Drawn by uavho {__version__} from `records/` (`uavho report "
                 f"{quote(str(sweep.path))}`).")
    lines.append("")
    for n in notes:
        lines.append(f"> **Note:** {n}")
        lines.append("")
    lines += ["## Summary", "", summary_markdown(summarize(sweep.rows),
                                                    averaged_over(sweep.rows)).rstrip(), ""]
    if len(cfg.missions) > 1:
        lines += _fewer_missions(sweep)
        lines += _beats_markdown(sweep, th)
    if has_layers(sweep):
        lines += ["## Altitude as a decision: the best fixed altitude against 3-D", "",
                  f"Per weight set and take-off/landing altitude (T_th = {th:g} dBm"
                  + (f"; the first of the {len(cfg.missions)} missions, warehouse "
                     f"({cfg.missions[0][0]:g}, {cfg.missions[0][1]:g}) m, drop-off "
                     f"({cfg.missions[0][2]:g}, {cfg.missions[0][3]:g}) m, as in Figs. 4 "
                     "and 5" if len(cfg.missions) > 1 else "") + "): J; "
                  "handoffs; disconnectivity in % of the distance; energy in kJ (take-off and "
                  "landing included). The 3-D optimum contains the fixed optimum at its take-off "
                  "altitude, so its J is never higher than that one's (a negative change is a "
                  "gain); the best fixed altitude is the lowest J among the sweep's altitudes "
                  f"({', '.join(f'{h:g}' for h in cfg.altitudes_m)} m; a layer not swept is not "
                  "among them; equal J: less energy), and it may take off and land elsewhere. "
                  "Q-learning 3-D: per series, runs that reached the drop-off, and their mean "
                  "gap to the 3-D optimum.",
                  "", *stack_markdown(sweep, th), ""]
    lines += ["## Figures", ""]
    titles = {"coverage": "Coverage (Fig. 1)", "learning": "Learning (Fig. 2)",
              "comparison": "Comparison (Fig. 3)", "trajectories": "Trajectories (Fig. 4)",
              "rsrp_cdf": "RSRP CDF (Fig. 5)", "optimality_gap": "Optimality gap",
              "pareto": "Handoffs vs disconnectivity", "missions": "Across missions",
              "altitude": "Altitude as a decision"}
    for name, p in figures.items():
        rel = p.relative_to(sweep.path).as_posix()
        lines.append(f"### {titles[name]}")
        lines.append("")
        if fmt == "pdf":  # Markdown viewers do not inline PDF
            lines.append(f"[{name}.pdf]({rel})")
        else:
            lines.append(f"![{titles[name]}]({rel})")
        lines.append("")
        lines.append(f"*{captions[name]}*")
        lines.append("")
    return "\n".join(lines)


def _fewer_missions(sweep: Sweep) -> list[str]:
    """Of a many-missions sweep: the series that reached only some of the missions, whose means
    of J and of the path metrics are then over other missions than the optimum's (a J below
    Optimal's is no better path): compare their gaps, each to its own mission's optimum."""
    n = len(sweep.config.missions)
    by_series: dict[tuple, set] = {}
    for r in sweep.rows:
        key = (display_label(r["algorithm"], r["label"]), float(r["altitude_m"]),
               float(r["threshold_dbm"]))
        mine = by_series.setdefault(key, set())
        if reached(r):
            mine.add(mission_key(r))
    short = [(k, len(v)) for k, v in by_series.items() if len(v) < n]
    if not short:
        return []
    listed = "; ".join(f"{s} at {h:g} m, {th:g} dBm: {m} of {n}" for (s, h, th), m in
                       sorted(short)[:6]) + ("; …" if len(short) > 6 else "")
    return [f"Some series reached only some of the {n} missions (a mission counts when one of "
            f"its runs reached it): {listed}. Their means of J, handoffs, disconnectivity and "
            "battery are over those missions only, not over all of the optimum's, so a J below "
            "Optimal's is no better path: compare their gaps, each taken to its own mission's "
            "optimum.", ""]


def _beats_markdown(sweep: Sweep, th: float) -> list[str]:
    shares = beats_shortest_counted(sweep, th)
    if not shares:  # no shortest-path runs to compare with (or none of a mission reached)
        return []
    alts = sorted({h for _, h in shares})
    series = [s for s in dict.fromkeys(s for s, _ in shares)]
    lines = ["## Against the shortest path, mission by mission", "",
             f"Share of the {len(sweep.config.missions)} missions on which each algorithm's "
             f"objective J (mean over seeds) is lower than Sh. Path's on the same mission and "
             f"weights (T_th = {th:g} dBm; over the missions both reached: \"(of m)\" where "
             f"they are fewer).", "",
             "| algorithm | " + " | ".join(f"h = {h:g} m" for h in alts) + " |",
             "|---|" + "---|" * len(alts)]
    n = len(sweep.config.missions)
    for s in series:  # (of fewer missions than all: those both reached, counted)
        cells = [("–" if (s, h) not in shares else f"{100 * shares[(s, h)][0]:.0f} %"
                  + ("" if shares[(s, h)][1] == n else f" (of {shares[(s, h)][1]})"))
                 for h in alts]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return lines + [""]
