"""Messages that say what is true of the case at hand (from a hostile trial, 2026-12-23): a
file's field keeps its name, a damaged map that cannot be rebuilt says both, an interrupted
report says what it left, the lists of a sweep say why a value is twice."""

from __future__ import annotations

import pytest
from conftest import small_scenario_dict

import uavho.store as store
from uavho.config import scenario_from_dict
from uavho.errors import CacheError, DataError
from uavho.sweep import SweepConfig


def test_a_files_field_is_not_renamed_to_an_option(tmp_path):
    """A heatmap's attribute is named as the file's (attrs.altitude_m), which the CLI does not
    turn into --h; a setting still is, in any error that names it."""
    import shutil

    import h5py

    from uavho.cli.app import user_message
    from uavho.errors import CacheError, ConfigError
    sc = scenario_from_dict(small_scenario_dict())
    hm, _ = store.load_or_build(sc, 40.0, cache_dir=tmp_path / "c")
    bad = tmp_path / "bad.h5"
    shutil.copy(hm.path, bad)
    with h5py.File(bad, "r+") as f:
        f.attrs["altitude_m"] = float("nan")
    with pytest.raises(DataError) as err:
        store.read_heatmap(bad)
    assert "attribute attrs.altitude_m = nan is not allowed" in user_message(err.value)
    assert user_message(ConfigError("altitude_m = 900 is not allowed")).startswith("--h = 900")
    assert "--cache-dir" in user_message(CacheError("choose another with cache_dir"))
    # a resume's list of differences names every option alike, plain words as well
    diff = user_message(ConfigError("--out 's' holds another sweep (altitudes_m: [40.0] vs "
                                    "[80.0]; seeds: [0] vs [1]; episodes: auto vs 5): recorded "
                                    "vs given"))
    assert "(--altitudes: [40.0] vs [80.0]; --seeds: [0] vs [1]; --episodes: auto vs 5)" in diff
    assert user_message(ConfigError("the run (seed 3) failed")) == "the run (seed 3) failed"


def test_a_damaged_map_in_a_read_only_cache_says_both(tmp_path, monkeypatch):
    sc = scenario_from_dict(small_scenario_dict())
    hm, _ = store.load_or_build(sc, 40.0, cache_dir=tmp_path)
    with open(hm.path, "r+b") as f:  # damage it: cut it short
        f.truncate(2048)

    def read_only(folder):
        raise CacheError(f"cache folder {str(folder)!r} is not writable")

    monkeypatch.setattr(store, "ensure_writable", read_only)
    with pytest.raises(CacheError) as err:
        store.load_or_build(sc, 40.0, cache_dir=tmp_path)
    text = str(err.value)
    assert text.startswith(f"heatmap file {str(hm.path)!r}") or hm.path in text.split(",")[0]
    assert "and it cannot be rebuilt there: cache folder" in text and "not writable" in text


def test_text_lists_given_twice_do_not_speak_of_numbers():
    from uavho.errors import ConfigError
    with pytest.raises(ConfigError) as err:
        SweepConfig(algorithms=("shortest", "shortest"))
    assert "1e-9" not in str(err.value) and "give each value once" in str(err.value)
    with pytest.raises(ConfigError, match="within 1e-9"):
        SweepConfig(altitudes_m=(40.0, 40.0 + 1e-12))


@pytest.mark.parametrize("kw, words", [
    ({"name": ""}, "name '' is not allowed"),
    ({"name": "a\nb"}, "printable characters"),
    ({"fc_hz": 1e30}, "1e8 to 1e11"),
])
def test_an_imported_maps_name_and_carrier_are_checked(tmp_path, kw, words):
    import numpy as np

    from uavho import interop
    from uavho.errors import ConfigError
    src = tmp_path / "m.npy"
    np.save(src, np.full((4, 4, 2), -70.0, np.float32))
    with pytest.raises(ConfigError, match=words):
        interop.import_heatmap(src, altitude_m=40.0, step_m=20.0, **kw)


def test_figure_details_off_the_default_case():
    """A dark box gets its median in white (the missions figure's black 'Optimal'); the Pareto
    plot's whole-number handoff ticks are checked in tests/test_report.py."""
    from uavho.report.missions import _dark
    assert _dark("black") and _dark("#333333") and not _dark("#E69F00") and not _dark("white")


def test_usage_mistakes_point_at_the_commands_own_help(cli):
    code, _, err = cli("plan", "--algorithm")
    assert code == 2 and "requires an argument" in err and "(see uavho plan --help)" in err
    code, _, err = cli("sweep", "--missions", "3", "--min-separation", "-5")
    assert code == 1 and err.startswith("uavho: error: --min-separation = -5.0 is not allowed")


def test_the_sweeps_unreached_advice_follows_the_runs_preset(capsys):
    from uavho.cli.sweep import _say_unreached
    summary = [{"reached_runs": 0, "runs": 2, "label": "Prop. 1", "altitude_m": 40.0,
                "threshold_dbm": -65.0}]
    rows = [{"algorithm": "qlearning", "reached": False, "preset": p} for p in ("paper",) * 2]
    _say_unreached(summary, rows)
    err = capsys.readouterr().err
    assert "--preset default" in err and "more --episodes" not in err
    _say_unreached(summary, [{**r, "preset": "default"} for r in rows])
    assert "give more --episodes" in capsys.readouterr().err
    _say_unreached(summary, [{"algorithm": "rsrp", "reached": False, "preset": None}])
    assert "Q-learning" not in capsys.readouterr().err  # only baselines: no learner advice
