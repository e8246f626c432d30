"""``uavho sweep --layers``: a "(3-D)" series of the optimum and of Q-learning over the layer stack
beside each fixed altitude, in the records, the tables, runs.h5, resume and the report."""

from __future__ import annotations

import csv
import json

import h5py
import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho.errors import ConfigError
from uavho.sweep import SweepConfig, load_sweep, run_sweep
from uavho.sweep.spec import RunSpec

LAYERS = (20.0, 40.0, 80.0)


@pytest.fixture
def tiny(tmp_path):
    return str(write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict()))


def test_expansion_adds_a_3d_variant_of_optimal_and_qlearning_per_altitude():
    plain = SweepConfig(altitudes_m=(20.0, 40.0), seeds=(0, 1))
    cfg = SweepConfig(altitudes_m=(20.0, 40.0), seeds=(0, 1), layers_m=(80.0, 20.0, 40.0))
    assert cfg.layers_m == LAYERS  # sorted
    new = [s for s in cfg.expand() if s.layers is not None]
    assert len(cfg.expand()) == len(plain.expand()) + len(new)
    # per altitude and weight set: one optimum and a run per seed over the stack
    assert len(new) == 2 * 2 * (1 + 2)
    assert {s.algorithm for s in new} == {"optimal", "qlearning"}
    assert {s.label for s in new} == {"Optimal (3-D)", "Prop. 1 (3-D)", "Prop. 2 (3-D)"}
    assert all(s.layers == LAYERS and s.layers_text == "20,40,80" for s in new)
    # the fixed-altitude runs keep their ids (old sweep folders resume unchanged)
    assert [s.run_id for s in cfg.expand() if s.layers is None] == \
        [s.run_id for s in plain.expand()]
    assert len({s.run_id for s in cfg.expand()}) == len(cfg.expand())
    assert RunSpec(**{**new[0].__dict__, "layers": None}).run_id != new[0].run_id
    assert SweepConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("kw, needle", [
    ({"layers_m": (40.0,)}, "two or more"),
    ({"layers_m": (20.0, 20.0)}, "twice"),
    ({"layers_m": (40.0, 40.0000001), "altitudes_m": (40.0,)}, "less than 1 cm apart"),
    ({"layers_m": (20.0, 80.0), "altitudes_m": (40.0,)}, "is not one of layers_m"),
    ({"layers_m": (20.0, 40.0), "algorithms": ("shortest", "rsrp")}, "neither"),
    ({"layers_m": (20.0, 900.0)}, "layers_m"),
])
def test_bad_layer_sweeps_are_refused(kw, needle):
    kw.setdefault("altitudes_m", (20.0,))
    with pytest.raises(ConfigError, match=needle):
        SweepConfig(**kw)


def test_sweep_with_layers_end_to_end(tiny, tmp_path, cache, cli):
    out = tmp_path / "sw"
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "20,80", "--layers",
                       "20,40,80", "--seeds", "2", "--weights", "0.04,0.8,0.16", "--out", out,
                       "--jobs", "1")
    assert code == 0, err
    with open(out / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    three = [r for r in rows if r["layers"]]
    assert {r["layers"] for r in three} == {"20,40,80"}
    assert len(three) == 2 * (1 + 2) and all(r["label"].endswith("(3-D)") for r in three)
    fixed = {(r["altitude_m"], r["algorithm"]): r for r in rows if not r["layers"]}
    for r in three:
        assert r["reached"] == "True"
        if r["algorithm"] == "optimal":  # it contains the fixed optimum at its take-off altitude
            assert float(r["objective"]) <= float(fixed[r["altitude_m"], "optimal"][
                "objective"]) + 1e-9
            assert float(r["optimality_gap_pct"]) == 0.0
        else:  # the default preset settles on the 3-D optimum
            assert float(r["optimality_gap_pct"]) == pytest.approx(0.0, abs=1e-9)
    recs = {p.stem: json.loads(p.read_text()) for p in (out / "records").glob("*.json")}
    for r in three:
        rec = recs[r["run_id"]]
        assert rec["config"]["layers_m"] == list(LAYERS)
        assert rec["config"]["start_h"] == rec["config"]["goal_h"] == float(r["altitude_m"])
        assert rec["altitudes_m"][0] == rec["altitudes_m"][-1] == float(r["altitude_m"])
    with h5py.File(out / "runs.h5") as f:
        assert "h_m" in f["waypoints"] and f["waypoints/h_m"].attrs["units"] == "m"
        layers = [v.decode() if isinstance(v, bytes) else v for v in f["runs/layers"][:]]
        assert sorted(set(layers)) == ["", "20,40,80"]
    report = (out / "report.md").read_text()
    assert "best fixed altitude against 3-D" in report and "figures/altitude.png" in report
    assert (out / "figures" / "altitude.png").stat().st_size > 10_000
    # the same command again runs nothing; another stack on the same folder is refused
    code, _, err = cli("sweep", "--scenario", tiny, "--altitudes", "20,80", "--layers",
                       "20,40,80", "--seeds", "2", "--weights", "0.04,0.8,0.16", "--out", out,
                       "--jobs", "1", "--no-report")
    assert code == 0 and "0 runs this time" in err, err
    for other in ("20,80", "20,40"):  # 20,40 leaves out a recorded altitude (80): same message
        code, _, err = cli("sweep", "--out", out, "--resume", "--layers", other)
        assert code != 0 and "holds another sweep (--layers" in err and err.count("\n") == 1, err
    sweep = load_sweep(out)
    assert sweep.complete and len(sweep.records) == len(rows)
    # a climb of two layers at one point shares one marker: the figure says x2
    from uavho.report import load_heatmaps
    from uavho.report.altitude import altitude_figure
    (rec,) = [r for r in sweep.records if r["row"]["algorithm"] == "optimal"
              and r["row"]["layers"] and r["row"]["altitude_m"] == 20.0]
    t = rec["trajectory"]
    rec["trajectory"] = [t[0], t[0], t[0], *t[1:]]
    rec["altitudes_m"] = [20.0, 40.0, 80.0, *[80.0] * (len(t) - 2), 20.0]
    fig = altitude_figure(sweep, load_heatmaps(sweep, cache_dir=cache)[20.0], 20.0)
    counts = [a for a in fig.axes[0].texts if (a.get_gid() or "").startswith("layer-changes-c")]
    assert [c.get_text() for c in counts] == ["×2"]

    def legend(fig):
        return [t.get_text() for leg in fig.legends for t in leg.get_texts()]

    assert "layer change" in legend(fig)
    for r in sweep.records:  # optima that keep their layer: no marker, nor its legend entry
        if r["row"]["layers"] and r["row"]["algorithm"] == "optimal":
            r["altitudes_m"] = [r["altitudes_m"][0]] * len(r["trajectory"])
    fig = altitude_figure(sweep, load_heatmaps(sweep, cache_dir=cache)[20.0], 20.0)
    assert "layer change" not in legend(fig) and "3-D optimum" in legend(fig)


def test_library_sweep_without_layers_has_an_empty_layers_column(tiny, tmp_path, cache):
    cfg = SweepConfig(scenario=tiny, altitudes_m=(40.0,), algorithms=("shortest", "optimal"),
                      weights=((0.04, 0.8, 0.16),), seeds=(0,))
    res = run_sweep(cfg, tmp_path / "plain")
    assert res.ran == 2
    with open(tmp_path / "plain" / "runs.csv") as f:
        assert {r["layers"] for r in csv.DictReader(f)} == {""}


def test_a_3d_sweep_of_missions_off_the_grid_centres_has_its_report(tiny, tmp_path, cache):
    """The missions' points are not grid-square centres: the runs record the grid points flown,
    and the one-mission figures find the first mission's runs by the mission they were given."""
    from uavho.report import write_report
    missions = ((101.0, 105.0, 303.0, 297.0), (61.0, 355.0, 341.0, 95.0))
    cfg = SweepConfig(scenario=str(tiny), altitudes_m=(40.0,), layers_m=(40.0, 80.0),
                      missions=missions, algorithms=("optimal", "qlearning"), seeds=(0,),
                      weights=((0.025, 0.9, 0.075),), episodes=300)
    run_sweep(cfg, tmp_path / "sw", jobs=1, cache_dir=cache)
    rows = load_sweep(tmp_path / "sw").rows
    assert (float(rows[0]["start_x"]), float(rows[0]["start_y"])) != missions[0][:2]  # snapped
    res = write_report(tmp_path / "sw", cache_dir=cache)
    assert res.figures["altitude"].exists() and res.figures["trajectories"].exists()
    text = res.report.read_text()
    assert "Against the shortest path" not in text  # no shortest-path runs to compare with
    assert "the first of the 2 missions, warehouse (101, 105) m, drop-off (303, 297) m" in text
    assert res.notes == [] and res.altitude_m == 40.0  # the paper's 80 m unswept: no note
    asked = write_report(tmp_path / "sw", altitude_m=80.0, cache_dir=cache)
    assert asked.notes == ["altitude 80 m is not in the sweep; Figs. 4 and 5 use the nearest, "
                           "40 m"]


def test_the_3d_comparison_and_figure_keep_presets_apart(tiny, tmp_path, cache):
    """Two presets' 3-D Q-learning runs: one entry each in the report's table (they were pooled
    into one), and the figure draws the default preset's rollout — with × n/r where a rollout
    that does not reach stops."""
    from uavho.report import load_heatmaps
    from uavho.report.altitude import altitude_figure, stack_comparison, stack_markdown
    cfg = SweepConfig(scenario=tiny, altitudes_m=(40.0,), layers_m=(20.0, 40.0),
                      algorithms=("qlearning", "optimal"), presets=("default", "paper"),
                      weights=((0.04, 0.8, 0.16),), seeds=(0, 1), episodes=3)
    run_sweep(cfg, tmp_path / "both")
    sweep = load_sweep(tmp_path / "both")
    (row,) = stack_comparison(sweep)
    assert [(s["label"], s["runs"]) for s in row["q3d"]] == [
        ("Prop. 2 (3-D)", 2), ("Prop. 2 (paper) (3-D)", 2)]
    line = stack_markdown(sweep)[-1]
    assert "Prop. 2 (3-D): " in line and "; Prop. 2 (paper) (3-D): " in line
    drawn = [r for r in sweep.rows if r["layers"] and r["algorithm"] == "qlearning"
             and r["preset"] == "default" and r["seed"] == 0]
    fig = altitude_figure(sweep, load_heatmaps(sweep, cache_dir=cache)[40.0], 40.0)
    marks = [ln for ln in fig.axes[1].lines if (ln.get_gid() or "").startswith("not-reached")]
    assert len(marks) == (0 if drawn[0]["reached"] else 1)
    rl = next(ln for ln in fig.axes[1].lines if (ln.get_gid() or "").startswith(
        "profile:Q-learning"))
    rec = next(r for r in sweep.records if r["run_id"] == drawn[0]["run_id"])
    assert len(rl.get_xdata()) == len(rec["trajectory"])  # the default preset's, not the paper's


def test_layers_without_the_default_altitudes_name_them_as_defaults(cli, tiny, tmp_path):
    code, _, err = cli("sweep", "--scenario", tiny, "--layers", "30,50", "--out", tmp_path / "s")
    assert code == 1 and err.count("\n") == 1 and not (tmp_path / "s").exists()
    assert "the default altitudes 20, 40, 80, 120 m are not layers of --layers 30,50" in \
        " ".join(err.split()) and "give --altitudes among the layers" in " ".join(err.split())


def test_the_3d_comparison_compares_only_paths_within_the_budget(tiny, tmp_path, cache):
    """A 3-D optimum over the energy budget read as beating the best fixed altitude (−7.6 %),
    and the fixed optimum over budget at its altitude as a missing run ("–")."""
    from uavho.report.altitude import stack_comparison, stack_markdown
    cfg = SweepConfig(scenario=tiny, altitudes_m=(20.0, 40.0), layers_m=(20.0, 40.0),
                      algorithms=("optimal",), weights=((0.025, 0.9, 0.075),), seeds=(0,))
    run_sweep(cfg, tmp_path / "s")
    sweep = load_sweep(tmp_path / "s")
    for rec in sweep.records:  # as with a budget that no path from 40 m fits into
        if float(rec["row"]["altitude_m"]) == 40.0:
            rec["row"]["feasible"] = False
    rows = {c["altitude_m"]: c for c in stack_comparison(sweep)}
    assert float(rows[40.0]["best_fixed"]["altitude_m"]) == 20.0
    assert rows[40.0]["fixed_here"] is not None  # the run is there, over budget
    lines = {float(ln.split("|")[2].strip().removesuffix(" m")): ln.split("|")
             for ln in stack_markdown(sweep)[2:]}
    at40 = [c.strip() for c in lines[40.0]]
    assert at40[3].endswith(" (over budget)") and at40[4].endswith(" (over budget)")
    assert at40[5] == "–" and at40[7] == "–"  # no change in J against an unflyable path
    at20 = [c.strip() for c in lines[20.0]]
    assert "over budget" not in "".join(at20) and at20[7].endswith(" %")


def test_the_altitude_figure_keeps_a_long_title_clear_of_the_axis(tiny, tmp_path, cache):
    """A weight set of its own ("w=(…)") is a long title: it ran into the top y tick's label."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from uavho.report import load_heatmaps
    from uavho.report.altitude import altitude_figure
    cfg = SweepConfig(scenario=tiny, altitudes_m=(40.0,), layers_m=(20.0, 40.0),
                      algorithms=("optimal",), weights=((0.02, 0.01, 0.97),), seeds=(0,))
    run_sweep(cfg, tmp_path / "s")
    sweep = load_sweep(tmp_path / "s")
    fig = altitude_figure(sweep, load_heatmaps(sweep, cache_dir=cache)[40.0], 40.0)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    top = fig.axes[0]
    title = top.title.get_window_extent(canvas.get_renderer())
    assert top.get_title().startswith("w=(0.02,0.01,0.97)\n")
    for label in top.get_yticklabels():
        box = label.get_window_extent(canvas.get_renderer())
        if label.get_text():
            assert box.y1 <= title.y0 or box.x1 <= title.x0, (label.get_text(), box, title)
    assert top.get_window_extent().y1 <= title.y0  # the title above the map
