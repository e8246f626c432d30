"""``uavho build-heatmap`` as a user runs it, including every kind of bad input."""

from __future__ import annotations

import pytest
from conftest import small_scenario_dict, write_scenario_toml


@pytest.fixture
def tiny_toml(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


def test_build_then_cache_hit(cli, cache, tiny_toml):
    code, out, err = cli("build-heatmap", "--h", "20,40", "--scenario", tiny_toml,
                         "--threshold", "-65,-70")
    assert code == 0, err
    assert out.count("built") == 2 and "cov@-65" in out and "cov@-70" in out
    assert len(list(cache.glob("*.h5"))) == 2
    code, out, _ = cli("build-heatmap", "--h", "40", "--scenario", tiny_toml)
    assert code == 0 and "cached" in out
    code, out, _ = cli("build-heatmap", "--h", "40", "--scenario", tiny_toml, "--force",
                       "--los", "expected")
    assert code == 0 and "built" in out and len(list(cache.glob("*.h5"))) == 3


@pytest.mark.parametrize("args,needle", [
    (["--h", "0"], "--h"),
    (["--h", "500"], "--h"),
    (["--h", "40,40"], "twice"),
    (["--h", "forty"], "not a number"),
    (["--h", "40", "--scenario", "atlantis"], "unknown scenario"),
    (["--h", "40", "--los", "raytraced"], "--los"),
    (["--h", "40", "--threshold", "inf"], "finite"),
    (["--h", "40", "--no-such-option"], "no-such-option"),
])
def test_bad_input_is_one_line_and_writes_nothing(cli, cache, tiny_toml, args, needle):
    if "--scenario" not in args:
        args = args + ["--scenario", str(tiny_toml)]
    code, out, err = cli("build-heatmap", *args)
    assert code != 0
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not cache.exists() or not any(cache.iterdir())


def test_malformed_toml(cli, cache, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = \n")
    code, _, err = cli("build-heatmap", "--h", "40", "--scenario", bad)
    assert code == 1 and "not valid TOML" in err and err.count("\n") == 1


def test_unwritable_cache_folder(cli, tmp_path, tiny_toml):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    code, _, err = cli("build-heatmap", "--h", "40", "--scenario", tiny_toml,
                       "--cache-dir", blocker / "cache")
    assert code == 1 and "not writable" in err and err.count("\n") == 1


@pytest.mark.parametrize("after", [1, 2])
def test_an_interrupted_build_counts_the_map_cached_as_the_signal_came(cli, cache, tiny_toml,
                                                                       monkeypatch, after):
    """The signal is held to the end of a map's write and raised there: that map is cached
    (whole) although its build did not return, and the line counts it."""
    from uavho import app
    real, calls = app.open_map, []

    def open_map(*args, **kwargs):
        hm = real(*args, **kwargs)  # built and cached
        calls.append(hm)
        if len(calls) == after:
            raise KeyboardInterrupt
        return hm

    monkeypatch.setattr(app, "open_map", open_map)
    code, _, err = cli("build-heatmap", "--scenario", tiny_toml, "--h", "20,40,80")
    assert code == 130, err
    done = ", ".join(("20", "40")[:after])
    assert (f"interrupted: {after} of the 3 maps done and cached (h = {done} m); the same "
            "command builds the rest") in err
    assert len(list(cache.glob("*.h5"))) == after


def test_build_heatmap_interrupted_while_its_raster_is_drawn_says_so(cli, cache, tiny_toml,
                                                                     monkeypatch):
    import uavho.cli.heatmap as h

    def raster(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(h, "city_raster", raster)
    code, _, err = cli("build-heatmap", "--scenario", tiny_toml, "--h", "40")
    assert code == 130 and err == "interrupted before the map was done; the same command " \
        "builds it\n", err
