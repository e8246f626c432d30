"""``uavho layout`` and ``uavho calibrate``: make a network of sites; scan its power and tilt."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from uavho.cli import options as o
from uavho.cli._common import (
    check_writable_file,
    out,
    parse_floats,
    progress_bar,
    set_quiet,
    warn,
)
from uavho.config import check_threshold, load_scenario, scenario_from_dict
from uavho.errors import ConfigError
from uavho.radio import calibrate as cal
from uavho.radio import layout as lay
from uavho.settings import DEFAULT_TOP_K
from uavho.store import write_text

MAX_VALUES = 1000  # tilts or powers in one scan


def layout(
    sites: int = typer.Option(22, "--sites", parser=o.count,
                              help=f"Number of sites N (1 to {lay.MAX_SITES})."),
    isd: float = typer.Option(650.0, "--isd", help="Inter-site distance M in m (200 to 100000)."),
    seed: int = typer.Option(2023, "--layout-seed", parser=o.seed,
                             help="Seed of the jitter and the sector draws."),
    area: float = typer.Option(None, "--area", help="Side of the square area in m, a whole number "
                               "of --step [default: 3000, grown until every site fits]."),
    step: float = typer.Option(20.0, "--step", help="Grid step D in m (5 to 1000)."),
    two_sector: int = typer.Option(None, "--two-sector", show_default=False, parser=o.count,
                                   help="How many sites (drawn at random) have two sectors "
                                        "instead of three (0 to N) [default: 2, or N if fewer]."),
    tx_power: float = typer.Option(27.0, "--tx-power", help="P_T per cell in dBm (-50 to 80)."),
    tilt: float = typer.Option(8.0, "--tilt", help="Electrical downtilt in degrees (-90 to 90)."),
    name: str = typer.Option(None, "--name", help="Scenario name [default: leuven for the "
                             "default plan, else hex<N>-isd<M>]."),
    out_file: str = typer.Option(None, "--out", help="Write the scenario to this .toml file "
                                 "(default or '-': print it to stdout)."),
) -> None:
    """Write a scenario TOML: N sites on a jittered hexagonal plan at ISD M m, centred in the area.

    The defaults re-create the 'leuven' preset (data/scenarios/leuven.toml) exactly.
    """
    path = None if out_file in (None, "-") else _toml_path(out_file)
    if two_sector is None:  # the leuven plan's two, as far as the sites go
        two_sector = min(2, sites) if isinstance(sites, int) and sites >= 0 else 2
    text = lay.city_toml(sites, isd, seed, area, step, two_sector, tx_power, tilt, name)
    # read back as a command would read the file, before a byte is written: a scenario no
    # command could load (too many cells for its grid, ...) is one line, and no file
    sc = scenario_from_dict(tomllib.loads(text), source="the layout",
                            base_dir=None if path is None else path.parent)
    if path is None:
        typer.echo(text, nl=False)
        return
    write_text(path, text)
    out.print(f"{sc.name}: {len(sc.sites)} sites / {sc.n_cells} cells in {sc.area_m:g} m x "
              f"{sc.area_m:g} m, grid {sc.grid_size}x{sc.grid_size} -> {path}", soft_wrap=True)
    if sc.n_cells < DEFAULT_TOP_K:  # the default K cannot be used on it
        warn(f"{sc.n_cells} cells are fewer than the default K = {DEFAULT_TOP_K} serving ranks: "
             f"give --top-k {sc.n_cells} (or less) to plan, train and sweep on it")


def _toml_path(text: str) -> Path:
    if not text.endswith(".toml"):
        raise ConfigError(f"--out {text!r} is not allowed: give a file name ending in .toml "
                          "(--scenario reads only .toml files), or '-' for stdout")
    return check_writable_file(Path(text), "--out", kind="a scenario file (TOML)")


def calibrate(
    scenario: o.Scenario = o.DEFAULTS["scenario"],
    tilts: str = typer.Option("8", "--tilts", help="Tilts in degrees (-90 to 90): a comma-"
                              "separated list or lo:hi:step."),
    powers: str = typer.Option("24:30:0.5", "--powers", help="P_T values in dBm (-50 to 80): a "
                               "comma-separated list or lo:hi:step."),
    threshold: o.Threshold = o.DEFAULTS["threshold"], quiet: o.Quiet = False,
) -> None:
    """Scan P_T and tilt against the calibration targets: one map build per tilt and altitude.

    Coverage is the share of grid points whose best RSRP >= T_th; ok means: highest at 40 m,
    lower at 20 m, lowest at 120 m, all in [50 %, 95 %], holes on the shortest path everywhere.
    """
    set_quiet(quiet)
    tilt_values = _values(tilts, "--tilts", -90.0, 90.0, "degrees")
    power_values = _values(powers, "--powers", -50.0, 80.0, "dBm")
    t_th = check_threshold(threshold, "--threshold")
    sc = load_scenario(scenario)
    own = cal.overridden_sites(sc)
    if own:
        warn(f"{len(own)} of the {len(sc.sites)} sites "
             f"{'gives its' if len(own) == 1 else 'give their'} own tilt_deg or tx_power_dbm "
             f"({', '.join(own[:5])}{', ...' if len(own) > 5 else ''}): the scan gives every "
             "cell each tilt and P_T, so a row holds for the scenario without those overrides")
    with progress_bar("map builds") as update:
        rows = cal.scan(sc, tilt_values, power_values, t_th, progress=lambda d, n: update(d, n))
    out.print(_scan_table(sc.name, t_th, rows))


def _values(text: str, option: str, lo: float, hi: float, unit: str) -> list[float]:
    """A comma-separated list or ``lo:hi:step`` (hi included) of numbers in [lo, hi]."""
    vals = _range(text, option) if ":" in text else parse_floats(text, option)
    if len(vals) > MAX_VALUES:
        raise ConfigError(f"{option} gives {len(vals)} values; allowed are at most {MAX_VALUES}")
    bad = [v for v in vals if not lo <= v <= hi]
    if bad:
        raise ConfigError(f"{option}: {bad[0]:g} is out of range: allowed is [{lo:g}, {hi:g}] "
                          f"{unit}")
    return vals


def _range(text: str, option: str) -> list[float]:
    usage = (f"{option} {text!r} is not allowed: a range is lo:hi:step of finite numbers with "
             "lo <= hi and step > 0, e.g. 24:30:0.5")
    try:
        start, stop, step = (float(p) for p in text.split(":"))
    except ValueError:
        raise ConfigError(usage) from None
    if not all(math.isfinite(v) for v in (start, stop, step)) or not (step > 0 and start <= stop):
        raise ConfigError(usage)
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_VALUES:
        raise ConfigError(f"{option} {text!r} gives {count} values; allowed are at most "
                          f"{MAX_VALUES} (use a larger step)")
    return [float(v) for v in np.round(start + step * np.arange(count), 6)]


def _scan_table(name: str, threshold: float, rows: list) -> Table:
    alts = list(rows[0].coverage)
    table = Table(title=f"{name}: coverage at T_th = {threshold:g} dBm",
                  caption="holes: waypoints of the shortest path below T_th, per altitude")
    for col in ("tilt (deg)", "P_T (dBm)", *(f"{h:g} m" for h in alts), "holes", "ok"):
        table.add_column(col, justify="left" if col == "ok" else "right")
    for r in rows:
        table.add_row(f"{r.tilt_deg:g}", f"{r.tx_power_dbm:g}",
                      *(f"{100 * r.coverage[h]:.1f}%" for h in alts),
                      ",".join(str(r.holes_on_shortest[h]) for h in alts),
                      "yes" if r.ok else "no")
    return table
