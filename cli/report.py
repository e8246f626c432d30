"""``uavho report``: draw the figures and write report.md from a sweep folder."""

from __future__ import annotations

from pathlib import Path

import typer

from uavho.cli._common import err, out
from uavho.errors import ConfigError


def report(
    sweep_dir: Path = typer.Argument(..., help="A sweep folder (made by uavho sweep --out DIR).",
                                     show_default=False, metavar="DIR"),
    fmt: str = typer.Option("png", "--format", help="Figure file format: png (300 dpi), pdf or "
                            "svg."),
    altitude: float = typer.Option(80.0, "--altitude", help="Altitude in m of the trajectory and "
                                   "RSRP-CDF figures (the nearest one in the sweep)."),
    threshold: float = typer.Option(None, "--threshold", help="T_th in dBm of the figures, one of "
                                    "the sweep's thresholds (default: -65 if swept, else the "
                                    "first)."),
    cache_dir: Path = typer.Option(None, "--cache-dir", help="Heatmap cache folder (maps missing "
                                   "there are rebuilt from the sweep's scenario)."),
) -> None:
    """Draw the paper's Figs. 1 to 5 (and more) from a sweep's records; write DIR/report.md."""
    fmt = fmt.lower()
    from uavho.report import FORMATS, write_report
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not allowed: choose {', '.join(FORMATS)}")
    res = write_report(sweep_dir, fmt=fmt, altitude_m=altitude, threshold_dbm=threshold,
                       cache_dir=cache_dir, on_warning=lambda m: err.print(f"warning: {m}"))
    render(res)


def render(res, console=out) -> None:
    """Say where the report went (on ``console``: stdout for uavho report) and any notes
    (stderr)."""
    for note in res.notes:
        err.print(f"note: {note}")
    for name, path in res.figures.items():
        console.print(f"{name:<15} {path}", soft_wrap=True)
    console.print(f"{'report':<15} {res.report}", soft_wrap=True)
    err.print(f"{len(res.figures)} figures from {res.runs} of {res.expected} runs "
              f"(Figs. 4-5 at h = {res.altitude_m:g} m, T_th = {res.threshold_dbm:g} dBm)")
