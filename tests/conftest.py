"""Shared fixtures: tiny scenarios, an isolated heatmap cache, an in-process CLI runner."""

from __future__ import annotations

import pytest

from uavho.config import scenario_from_dict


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
    from cli.app import main

    def run(*args):
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run
