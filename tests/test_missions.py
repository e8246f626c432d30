"""Sweeps over many missions: drawing and reading the pairs, one row per mission, aggregates
across missions, the report's distributions (docs/sweeps.md#missions)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from conftest import assert_laid_out, small_scenario_dict, write_scenario_toml

from uavho.errors import ConfigError, DataError
from uavho.report import beats_shortest, load_sweep, missions_figure, write_report
from uavho.sweep import SweepConfig, run_sweep
from uavho.sweep.missions import draw_missions, read_missions


def test_drawn_missions_are_seeded_separated_grid_centres_inside_the_area():
    a = draw_missions(40, 3000.0, 20.0, min_separation_m=1500.0, seed=4)
    assert a == draw_missions(40, 3000.0, 20.0, seed=4)  # the default: half the side
    assert a == draw_missions(40, 3000.0, 20.0, min_separation_m=1500.0, seed=4)
    assert a != draw_missions(40, 3000.0, 20.0, min_separation_m=1500.0, seed=5)
    pts = np.array(a)
    assert pts.shape == (40, 4) and pts.min() > 0 and pts.max() < 3000
    assert np.allclose((pts - 10.0) % 20.0, 0.0)  # centres of 20 m grid squares
    assert (np.hypot(pts[:, 2] - pts[:, 0], pts[:, 3] - pts[:, 1]) >= 1500.0).all()
    shifted = draw_missions(3, 400.0, 20.0, min_separation_m=100.0, origin_m=(1000.0, -50.0))
    assert all(1000 < m[0] < 1400 and -50 < m[1] < 350 for m in shifted)
    with pytest.raises(ConfigError, match="that far apart"):
        draw_missions(2, 400.0, 20.0, min_separation_m=600.0)
    with pytest.raises(ConfigError, match="missions"):
        draw_missions(0, 400.0, 20.0)


def test_missions_csv(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("start_x,start_y,goal_x,goal_y\n30,30,370,350\n50,350,350,50\n")
    assert read_missions(f) == ((30.0, 30.0, 370.0, 350.0), (50.0, 350.0, 350.0, 50.0))
    bad = tmp_path / "bad.csv"
    for text, needle in (("x,y\n1,2\n", "lacks the column"), ("", "no missions"),
                         ("start_x,start_y,goal_x,goal_y\n1,2,three,4\n", "line 2"),
                         ("start_x,start_y,goal_x,goal_y\n1,2,nan,4\n", "finite"),
                         ("start_x,start_y,goal_x,goal_y\n1,2,3,4\n25,25,975,975,1\n",
                          "line 3: more fields than the header's 4")):
        bad.write_text(text)
        with pytest.raises(DataError, match=needle):
            read_missions(bad)
    with pytest.raises(DataError, match="does not exist"):
        read_missions(tmp_path / "none.csv")


@pytest.fixture(scope="module")
def many(tmp_path_factory):
    base = tmp_path_factory.mktemp("missions")
    scenario = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    missions = draw_missions(3, 400.0, 20.0, min_separation_m=250.0, seed=1)
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=(40.0,), seeds=(0, 1),
                      weights=((0.025, 0.9, 0.075),), missions=missions, episodes=400)
    res = run_sweep(cfg, base / "sweep", jobs=1, cache_dir=base / "cache")
    return cfg, res, base


def test_a_sweep_runs_every_configuration_on_every_mission(many):
    cfg, res, base = many
    assert res.total == 3 * (3 + 2)  # three missions x (three planners + two seeds)
    rows = list(csv.DictReader(open(base / "sweep" / "runs.csv")))
    got = {(float(r["start_x"]), float(r["start_y"]), float(r["goal_x"]), float(r["goal_y"]))
           for r in rows}
    assert got == set(cfg.missions)
    # the summary aggregates over missions (and seeds): one row per algorithm
    summary = list(csv.DictReader(open(base / "sweep" / "summary.csv")))
    runs = {s["label"]: int(s["runs"]) for s in summary}
    assert runs == {"Sh. Path": 3, "RSRP": 3, "Prop. 1": 6, "Optimal": 3}
    sh = [float(r["handoffs"]) for r in rows if r["label"] == "Sh. Path"]
    mean = [float(s["handoffs_mean"]) for s in summary if s["label"] == "Sh. Path"][0]
    assert mean == pytest.approx(np.mean(sh))
    # nothing beats the exact optimum, mission by mission
    opt = {(r["start_x"], r["goal_x"]): float(r["objective"]) for r in rows
           if r["algorithm"] == "optimal"}
    for r in rows:
        if r["reached"] == "True":
            assert float(r["objective"]) >= opt[(r["start_x"], r["goal_x"])] - 1e-9


def test_the_report_shows_the_distributions_and_the_share_beating_the_shortest_path(many):
    cfg, _, base = many
    sweep = load_sweep(base / "sweep")
    fig = missions_figure(sweep)
    assert_laid_out(fig, "missions")
    boxes = {p.get_gid() for ax in fig.axes for p in ax.patches if p.get_gid()}
    assert "box:Sh. Path:40:handoffs" in boxes and "box:Prop. 1:40:battery_pct" in boxes
    shares = beats_shortest(sweep)
    assert set(shares) >= {("RSRP", 40.0), ("Optimal", 40.0)}
    assert all(0.0 <= v <= 1.0 for v in shares.values())
    def where(r):
        return (r["start_x"], r["start_y"], r["goal_x"], r["goal_y"])
    rows = {(r["label"], where(r)): float(r["objective"]) for r in sweep.rows}
    places = {where(r) for r in sweep.rows}
    assert len(places) == 3
    wins = sum(rows[("Optimal", x)] < rows[("Sh. Path", x)] for x in places)
    assert shares[("Optimal", 40.0)] == pytest.approx(wins / 3)
    res = write_report(base / "sweep", cache_dir=base / "cache")
    assert "missions" in res.figures and res.figures["missions"].exists()
    text = res.report.read_text()
    assert "Against the shortest path" in text and "3 missions" in text
    # Fig. 2's curves run over missions and seeds, its band over those runs
    assert "mean over the 3 missions × 2 seed(s) of a" in text
    assert "band from the lowest to the highest run;" in text
    # Figs. 4 and 5 show the first mission: its warehouse is where the paths start
    from uavho.report import load_heatmaps, trajectories_figure
    traj = trajectories_figure(sweep, load_heatmaps(sweep, cache_dir=base / "cache")[40.0], 40.0)
    (w,) = [ln for ln in traj.axes[0].lines if ln.get_gid() == "warehouse"]
    assert w.get_xdata()[0] == pytest.approx(cfg.missions[0][0])
    assert w.get_ydata()[0] == pytest.approx(cfg.missions[0][1])


def test_a_summary_of_seeds_of_many_missions_has_its_interval_over_the_missions():
    from uavho.sweep import mean_ci95, summarize
    base = {"algorithm": "qlearning", "label": "Prop. 1", "altitude_m": 40.0,
            "threshold_dbm": -65.0, "w_en": 0.025, "w_sig": 0.9, "w_ho": 0.075, "top_k": 3,
            "reached": True}
    rows = [{**base, "start_x": m, "start_y": 0.0, "goal_x": 9.0, "goal_y": 9.0, "seed": s,
             "objective": 10.0 * m + s} for m in (1.0, 2.0, 3.0) for s in (0, 1)]
    (summary,) = summarize(rows)
    per_mission = [10.0 * m + 0.5 for m in (1.0, 2.0, 3.0)]  # each mission's mean over seeds
    assert (summary["objective_mean"], summary["objective_ci95"]) == mean_ci95(per_mission)
    assert summary["runs"] == 6
    one = [r for r in rows if r["start_x"] == 1.0]  # one mission: the seeds are the samples
    assert summarize(one)[0]["objective_ci95"] == mean_ci95([10.0, 11.0])[1]


def test_the_figures_intervals_of_many_missions_are_the_summary_s(many):
    """Fig. 3's whiskers and the Pareto figure's error bars are over the missions (each its mean
    over the seeds), as summary.csv's: pooling the seeds made Q-learning's half as wide."""
    from uavho.report import comparison_figure, pareto_figure
    _, _, base = many
    sweep = load_sweep(base / "sweep")
    summary = {s["label"]: s for s in csv.DictReader(open(base / "sweep" / "summary.csv"))}
    fig = comparison_figure(sweep)
    (ci,) = [c for c in fig.axes[0].collections if c.get_gid() == "ci:Prop. 1"]
    (seg,) = ci.get_segments()
    half = (seg[1][1] - seg[0][1]) / 2
    assert half == pytest.approx(float(summary["Prop. 1"]["handoffs_ci95"]), rel=1e-9)
    fig = pareto_figure(sweep)
    (bars,) = [c for c in fig.axes[0].containers if c.get_label() == "Prop. 1"]
    point, _, (xerr, *_) = bars
    (seg,) = xerr.get_segments()
    mean = point.get_xdata()[0]
    half = float(summary["Prop. 1"]["handoffs_ci95"])
    assert seg[1][0] - mean == pytest.approx(half, rel=1e-9)  # (the lower end stops at 0)
    assert mean - seg[0][0] == pytest.approx(min(half, mean), rel=1e-9)


def test_the_share_against_the_shortest_path_is_over_missions_per_weight_set(tmp_path):
    """A baseline run with two weight sets: one share per weight set, each over the missions
    (pooled, 4 missions gave 88 %: 7 of 8 mission × weight-set pairs)."""
    scenario = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    missions = draw_missions(4, 400.0, 20.0, min_separation_m=200.0, seed=3)
    w1, w2 = (0.025, 0.9, 0.075), (0.3, 0.4, 0.3)
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=(40.0,), seeds=(0,),
                      algorithms=("shortest", "rsrp"), weights=(w1, w2), missions=missions)
    run_sweep(cfg, tmp_path / "s", jobs=1, cache_dir=tmp_path / "cache")
    sweep = load_sweep(tmp_path / "s")
    shares = beats_shortest(sweep)
    assert set(shares) == {("RSRP · Prop. 1", 40.0), ("RSRP · w=(0.3,0.4,0.3)", 40.0)}
    for w, name in ((w1, "RSRP · Prop. 1"), (w2, "RSRP · w=(0.3,0.4,0.3)")):
        def j(label, m, w=w):
            (r,) = [r for r in sweep.rows if r["label"] == label and tuple(
                (r["start_x"], r["start_y"], r["goal_x"], r["goal_y"])) == m
                    and (r["w_en"], r["w_sig"], r["w_ho"]) == w]
            return float(r["objective"])
        wins = sum(j("RSRP", m) < j("Sh. Path", m) for m in missions)
        assert shares[(name, 40.0)] == wins / 4  # a share of the 4 missions


def test_a_series_that_reached_fewer_missions_is_named_in_the_report(tmp_path):
    """Q-learning cut to 3 episodes reaches few missions: its means are over those only (a J
    below Optimal's is no better path), which the report says, and the share against the
    shortest path says over how many missions it is."""
    from uavho.report.document import _beats_markdown, _fewer_missions
    scenario = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    missions = draw_missions(3, 400.0, 20.0, min_separation_m=250.0, seed=1)
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=(40.0,), seeds=(0, 1),
                      weights=((0.025, 0.9, 0.075),), missions=missions, episodes=3)
    run_sweep(cfg, tmp_path / "s", jobs=1, cache_dir=tmp_path / "cache")
    sweep = load_sweep(tmp_path / "s")
    got = {}
    for r in sweep.rows:
        if r["label"] == "Prop. 1" and r["reached"]:
            got[(r["start_x"], r["start_y"], r["goal_x"], r["goal_y"])] = True
    assert len(got) < 3  # 3 episodes do not reach every mission (else the test tests nothing)
    text = " ".join(_fewer_missions(sweep))
    assert f"Prop. 1 at 40 m, -65 dBm: {len(got)} of 3" in text and "compare their gaps" in text
    assert "Optimal at" not in text and "Sh. Path at" not in text  # they reached every mission
    if got:  # the share against the shortest path is over the missions both reached
        assert f"(of {len(got)})" in "\n".join(_beats_markdown(sweep, -65.0))


def test_missions_through_the_cli(cli, tmp_path):
    scenario = write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())
    code, _, err = cli("sweep", "--scenario", scenario, "--missions", "2", "--min-separation",
                       "1500", "--out", tmp_path / "a")
    assert code == 1 and "far apart" in err and err.count("\n") == 1
    assert "--min-separation = 1500" in err
    # by default half the map's side: 200 m on this 400 m map (1 500 m on the default 3 km)
    code, _, err = cli("sweep", "--scenario", scenario, "--missions", "3", "--algorithms",
                       "shortest", "--altitudes", "40", "--no-report", "--out", tmp_path / "e")
    assert code == 0, err
    rows = list(csv.DictReader(open(tmp_path / "e" / "runs.csv")))
    assert len({(r["start_x"], r["goal_x"], r["start_y"], r["goal_y"]) for r in rows}) == 3
    assert min(math.hypot(float(r["goal_x"]) - float(r["start_x"]),
                                             float(r["goal_y"]) - float(r["start_y"]))
                                  for r in rows) >= 200
    code, _, err = cli("sweep", "--scenario", scenario, "--missions", "2", "--start", "30,30",
                       "--out", tmp_path / "b")
    assert code == 1 and "--missions" in err
    (tmp_path / "dup.csv").write_text("start_x,start_y,goal_x,goal_y\n30,30,370,370\n"
                                      "100,100,300,300\n31,32,365,371\n")
    code, _, err = cli("sweep", "--scenario", scenario, "--missions", tmp_path / "dup.csv",
                       "--altitudes", "40", "--algorithms", "shortest", "--out", tmp_path / "f")
    assert code == 1 and err.count("\n") == 1 and not (tmp_path / "f").exists(), err
    assert ("missions 1 and 3 fly between the same grid points (warehouse (30, 30) m, drop-off "
            "(370, 370) m on the 20 m grid); keep one of them") in err
    (tmp_path / "out.csv").write_text("start_x,start_y,goal_x,goal_y\n30,30,370,370\n"
                                      "-1,0,370,370\n")
    code, _, err = cli("sweep", "--scenario", scenario, "--missions", tmp_path / "out.csv",
                       "--altitudes", "40", "--algorithms", "shortest", "--out", tmp_path / "g")
    assert code == 1 and "the warehouse of mission 2 = -1,0 is outside the area" in err, err
    assert "--start" not in err
    code, _, err = cli("sweep", "--scenario", scenario, "--min-separation", "100", "--out",
                       tmp_path / "h")
    assert code == 1 and "--min-separation shapes the missions that --missions N draws" in err
    for given, words in (("no.csv", "'no.csv': the missions file does not exist"),
                         (str(tmp_path), "is a folder: give a count or a CSV file"),
                         ("many", "'many' is neither a count nor a CSV file")):
        code, _, err = cli("sweep", "--scenario", scenario, "--missions", given, "--out",
                           tmp_path / "c")
        assert code == 1 and words in err and err.count("\n") == 1, err
    code, out, err = cli("sweep", "--scenario", scenario, "--missions", "2", "--min-separation",
                         "200", "--algorithms", "shortest,optimal", "--altitudes", "40",
                         "--no-report", "--out", tmp_path / "d")
    assert code == 0, err
    rows = list(csv.DictReader(open(tmp_path / "d" / "runs.csv")))
    assert len(rows) == 2 * 2 * 2  # 2 missions x 2 weight sets x 2 algorithms
    assert all(math.hypot(float(r["goal_x"]) - float(r["start_x"]),
                          float(r["goal_y"]) - float(r["start_y"])) >= 200 for r in rows)


def test_the_learning_curves_of_many_missions_are_drawn_against_each_mission_s_optimum(many):
    """Missions of different optima: each run's return plus its own J_opt, one line at 0."""
    from uavho.report import learning_figure
    from uavho.rl.train import moving_mean, smoothing_window
    cfg, _, base = many
    sweep = load_sweep(base / "sweep")
    fig = learning_figure(sweep, max_points=10**6)
    (ax,) = [a for a in fig.axes if a.get_visible()]
    (curve,) = [ln for ln in ax.lines if ln.get_gid() == "return:Prop. 1"]
    (zero,) = [ln for ln in ax.lines if (ln.get_gid() or "").startswith("optimum:")]
    assert list(zero.get_ydata()) == [0, 0]
    runs = [r for r in sweep.records if r["row"]["algorithm"] == "qlearning"]
    opts = {r["metrics"]["optimal_objective"] for r in runs}
    assert len(runs) == 6 and len(opts) == 3  # three missions, three optima
    n = max(len(r["learning_curve"]["episode_return"]) for r in runs)
    sm = np.full((len(runs), n), np.nan)
    for i, r in enumerate(runs):
        c = np.asarray(r["learning_curve"]["episode_return"], dtype=np.float64)
        sm[i, :c.size] = moving_mean(c, smoothing_window(n)) + r["metrics"]["optimal_objective"]
    np.testing.assert_allclose(curve.get_ydata(), np.nanmean(sm, axis=0))
    assert ax.get_ylabel() == "return + $J_\\mathrm{opt}$"
    legend = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert "each mission's optimum (0)" in legend


