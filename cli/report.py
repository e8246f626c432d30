"""``uavho report``: draw the figures and write report.md from a sweep folder."""

from __future__ import annotations

from pathlib import Path
from shlex import quote
from typing import Annotated, Optional

import typer

from uavho.cli import options as o
from uavho.cli._common import exit_interrupted, note, out, say, set_quiet, sigterm_as_ctrl_c, warn
from uavho.config import check_altitude
from uavho.report import FIGURE_ALTITUDE_M, write_report


def report(
    sweep_dir: Annotated[Path, typer.Argument(
        help="A sweep folder (made by uavho sweep --out DIR).", show_default=False,
        metavar="DIR")],
    fmt: Annotated[o.FigureFormat, typer.Option(
        "--format", help="Figure file format: png (300 dpi), pdf or svg.")] = o.FigureFormat.png,
    h: Annotated[Optional[float], typer.Option(
        "--h", "--altitude", show_default=False,
        help="Altitude in m of the trajectory and RSRP-CDF figures (the nearest one in the "
             f"sweep) [default: {FIGURE_ALTITUDE_M:g}, or the nearest swept].")] = None,
    threshold: Annotated[Optional[float], typer.Option(
        "--threshold", show_default=False,
        help="T_th in dBm of the figures, one of the sweep's thresholds [default: -65 if swept, "
             "else the first].")] = None,
    heatmap: Annotated[Optional[Path], typer.Option(
        "--heatmap", show_default=False,
        help="For a sweep over one given map (sweep --heatmap FILE) whose file has moved: its "
             "new place (the recorded key is checked).")] = None,
    cache_dir: o.CacheDir = None, quiet: o.Quiet = False,
) -> None:
    """Draw the paper's Figs. 1 to 5 (and more) from a sweep's records; write DIR/report.md."""
    set_quiet(quiet)
    altitude = None if h is None else check_altitude(h, "--h")
    with sigterm_as_ctrl_c() as exit_code:
        try:
            res = write_report(sweep_dir, fmt=fmt.value, altitude_m=altitude,
                               threshold_dbm=threshold, cache_dir=cache_dir, on_warning=warn,
                               heatmap_file=heatmap)
        except KeyboardInterrupt:  # each figure is written whole or not at all
            say(f"interrupted: the figures written so far are whole, report.md was not "
                 f"written; uavho report {quote(str(sweep_dir))} draws them all again")
            exit_interrupted(exit_code())
    render(res, to_stdout=True)


def render(res, to_stdout: bool = False) -> None:
    """Say where the report went (stdout for uavho report, stderr notes after a sweep)."""
    for n in res.notes:
        note(f"note: {n}")
    lines = [f"{name:<15} {path}" for name, path in res.figures.items()]
    lines.append(f"{'report':<15} {res.report}")
    for line in lines:
        out.print(line, soft_wrap=True, markup=False) if to_stdout else note(line)
    drawn = (f"{res.runs} of {res.expected} runs" if res.threshold_runs is None else
             f"the {res.threshold_runs} runs at T_th = {res.threshold_dbm:g} dBm ({res.runs} of "
             f"{res.expected} runs recorded)")
    note(f"{len(res.figures)} figures from {drawn} (Figs. 4-5 at h = {res.altitude_m:g} m, "
         f"T_th = {res.threshold_dbm:g} dBm)")
