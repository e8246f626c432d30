"""Shared fixtures: tiny scenarios, an isolated heatmap cache, an in-process CLI runner."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from uavho.config import UavConfig, Weights, scenario_from_dict
from uavho.mission import build_mission


def small_scenario_dict(**radio_overrides) -> dict:
    """A 400 m × 400 m city (J = 20) with one three-sector and one two-sector site."""
    radio = {"fc_hz": 1.8e9, "tx_power_dbm": 27.0,
             "antenna": {"n_elements": 8, "tilt_deg": 8.0},
             "shadowing": {"enabled": True, "corr_m": 50.0, "seed": 3}}
    radio.update(radio_overrides)
    return {
        "scenario": {"name": "tiny", "area_m": 400.0, "step_m": 20.0,
                     "warehouse_m": [30.0, 30.0], "dropoff_m": [370.0, 350.0]},
        "radio": radio,
        "city": {"environment": "urban", "seed": 5, "resolution_m": 5.0},
        "sites": [
            {"name": "A", "x_m": 110.0, "y_m": 130.0, "height_m": 25.0,
             "azimuths_deg": [10.0, 130.0, 250.0]},
            {"name": "B", "x_m": 300.0, "y_m": 280.0, "height_m": 25.0,
             "azimuths_deg": [45.0, 225.0]},
        ],
    }


def write_scenario_toml(path, d):
    """Write scenario dict ``d`` as a TOML file (the layout load_scenario reads)."""
    lines = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}", v)

    for section in ("scenario", "radio", "city", "uav"):
        if section in d:
            emit(section, d[section])
    for site in d["sites"]:
        lines.append("[[sites]]")
        lines += [f"{k} = {_toml(v)}" for k, v in site.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def dead_pid() -> int:
    """The pid of a process that has exited (a writer that was killed, for the clean-up tests)."""
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture
def small_scenario():
    return scenario_from_dict(small_scenario_dict())


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty heatmap cache folder, also exported as UAVHO_CACHE_DIR."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("UAVHO_CACHE_DIR", str(folder))
    return folder


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory):
    """A heatmap cache shared by the tests that need the full default scenario: $UAVHO_CACHE_DIR
    when set (CI keeps it between steps), else a session temporary folder."""
    import os
    env = os.environ.get("UAVHO_CACHE_DIR")
    return env if env else str(tmp_path_factory.mktemp("heatmaps"))


@pytest.fixture
def cli(capsys):
    """Run the CLI in-process: ``code, out, err = cli("build-heatmap", "--h", "40")``."""
    from uavho.cli.app import main

    def run(*args):
        term = signal.getsignal(signal.SIGTERM)
        try:
            code = main([str(a) for a in args])
        finally:  # a command that heard SIGTERM keeps ignoring more until its process exits
            signal.signal(signal.SIGTERM, term)
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


# =========================================================== synthetic missions (planners, metrics)

STEP_M = 20.0


def synthetic_rsrp(n: int, m: int, seed: int, mean_dbm: float = -66.0,
                   spread_db: float = 8.0) -> np.ndarray:
    """A seeded random RSRP tensor (n, n, m), float32 dBm, about half the points below -65 dBm."""
    rng = np.random.default_rng(seed)
    return (mean_dbm + spread_db * rng.standard_normal((n, n, m))).astype(np.float32)


def centre_m(p: tuple[int, int]) -> tuple[float, float]:
    """Centre (x, y) in metres of grid point p."""
    return ((p[0] + 0.5) * STEP_M, (p[1] + 0.5) * STEP_M)


def make_mission(rsrp: np.ndarray, start=(0, 0), goal=None, *, k: int = 2,
                 weights=Weights(0.025, 0.9, 0.075), threshold_dbm: float = -65.0,
                 altitude_m: float = 80.0, uav: UavConfig = UavConfig()):
    n = rsrp.shape[0]
    goal = (n - 1, n - 1) if goal is None else goal
    return build_mission(rsrp, step_m=STEP_M, altitude_m=altitude_m, top_k_cells=k,
                         threshold_dbm=threshold_dbm, weights=weights, start_m=centre_m(start),
                         goal_m=centre_m(goal), uav=uav)


def assert_laid_out(fig, name: str = "") -> None:
    """The figure's drawn content stays inside its nominal size (the saved, tight box may only add
    a margin: a legend running off an edge or a colour-bar label longer than its bar widens it)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    w, h = fig.get_size_inches()
    tight = fig.get_tightbbox(canvas.get_renderer())
    assert tight.width <= 1.1 * w and tight.height <= 1.15 * h, (name, tight, (w, h))
    assert tight.x0 >= -0.06 and tight.y0 >= -0.06, (name, tight)  # inches
