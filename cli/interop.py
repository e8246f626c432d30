"""``uavho import-heatmap``: turn a user's RSRP data into a standard heatmap file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from uavho import interop, store
from uavho.cli import options as o
from uavho.cli._common import (
    check_not_input,
    check_writable_file,
    note,
    out,
    parse_point,
    set_quiet,
)
from uavho.config import check_altitude, check_threshold
from uavho.errors import DataError


def import_heatmap(
    source: Path = typer.Argument(..., metavar="INPUT", help="RSRP data: .npy / .npz array "
                                  "(J, J, M) in dBm, an HDF5 file (.h5, .hdf5) or a long-format "
                                  "CSV with columns x_m, y_m, cell, rsrp_dbm."),
    h: float = typer.Option(..., "--h", help="UAV altitude of the map in m, 1.5 < h <= 300.",
                            show_default=False),
    out_path: Path = typer.Option(..., "--out", help="The heatmap file to write (HDF5).",
                                  show_default=False),
    step: float = typer.Option(None, "--step", help="Grid step in m (required for arrays; "
                               "inferred from a CSV's coordinates if omitted)."),
    origin: str = typer.Option(None, "--origin", help="South-west corner of the grid as x,y in m "
                               "(grid point (i, j) at origin + ((i + 1/2) step, (j + 1/2) step)). "
                               "Default 0,0 for arrays, inferred for a CSV."),
    dataset: str = typer.Option(None, "--dataset", help="Array name in a .npz file or dataset "
                                "path in an HDF5 file (needed when there is more than one)."),
    cells: Path = typer.Option(None, "--cells", help="Optional CSV of cell metadata: column "
                               "'cell' and any of x_m, y_m, height_m, azimuth_deg, tilt_deg, "
                               "site, tx_power_dbm."),
    name: str = typer.Option(None, "--name", help="Name recorded as the map's scenario "
                             "(default: the input file's stem)."),
    fc_hz: float = typer.Option(None, "--fc-hz", help="Carrier frequency in Hz, if known."),
    threshold: o.Threshold = o.DEFAULTS["threshold"], quiet: o.Quiet = False,
) -> None:
    """Import RSRP data (measurements, ray tracing) as a uavho heatmap, usable with --heatmap."""
    set_quiet(quiet)
    check_altitude(h, "--h")
    thr = check_threshold(threshold, "--threshold")
    origin_m = parse_point(origin, "--origin") if origin is not None else None
    check_not_input(out_path, "--out", {"INPUT": source, "--cells": cells})
    check_writable_file(out_path, stdout_ok=False, kind="a uavho heatmap",
                        hdf5_format=store.FORMAT)
    hm = interop.import_heatmap(source, altitude_m=h, step_m=step, origin_m=origin_m,
                                dataset=dataset, cells=cells, name=name, fc_hz=fc_hz)
    try:
        store.write_heatmap(hm, out_path)
    except OSError as exc:
        raise DataError(f"cannot write {str(out_path)!r}: {exc}") from None

    n, _, m = hm.rsrp.shape
    ox, oy = hm.attrs["origin_m"]
    nan_pct = 100.0 * float(np.isnan(hm.rsrp).mean())
    table = Table(title=f"imported {source.name} ({hm.attrs['source_format']})",
                  caption="covered: share of grid points where some cell reaches T_th; NaN: "
                          "share of (point, cell) samples without signal")
    for col in ("grid", "step [m]", "origin [m]", "h [m]", "cells", f"cov@{thr:g}", "NaN",
                "key", "file"):
        table.add_column(escape(col), justify="left" if col in ("grid", "key", "file") else "right",
                         overflow="fold" if col == "file" else None)
    table.add_row(f"{n}x{n}", f"{hm.step_m:g}", f"{float(ox)!r},{float(oy)!r}",
                  f"{hm.altitude_m:g}", str(m),
                  _share(100 * interop.coverage_share(hm.rsrp, thr)), _share(nan_pct),
                  hm.key[:16], escape(str(out_path)))
    out.print(table)
    note(f"wrote {out_path}")


def _share(pct: float) -> str:
    """A share in % for the table: one above 0 never reads 0.0 %, one below 100 never 100.0 %."""
    if 0.0 < pct < 0.05:
        return "<0.1%"
    if 99.95 <= pct < 100.0:
        return ">99.9%"
    return f"{pct:.1f}%"
