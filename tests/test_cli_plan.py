"""``uavho plan`` as a user runs it: a synthetic map behind the cache API, and bad input."""

from __future__ import annotations

import json
import types

import pytest
from conftest import synthetic_rsrp

from uavho import store
from uavho.config import Weights, load_scenario
from uavho.mission import build_mission
from uavho.planners import optimal_objective, plan, plan_stack
from uavho.stack import stack_mission

TOML = """
[scenario]
name = "grid20"
area_m = 400.0
step_m = 20.0
warehouse_m = [30.0, 30.0]
dropoff_m = [370.0, 350.0]

[[sites]]
name = "A"
x_m = 110.0
y_m = 130.0
azimuths_deg = [10.0, 130.0, 250.0]

[[sites]]
name = "B"
x_m = 300.0
y_m = 280.0
azimuths_deg = [45.0, 225.0]
"""


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "grid20.toml"
    path.write_text(TOML)
    return path


@pytest.fixture
def fake_maps(monkeypatch):
    """Replace the radio stage by a seeded synthetic 20 x 20 x 5 map; record every call."""
    calls = []

    def load_or_build(scenario, altitude_m, los_mode="geometric", cache_dir=None, force=False,
                      progress=None, on_warning=None, raster=None, parallel=True):
        calls.append((scenario.name, altitude_m, los_mode))
        if progress:
            progress(1, 1)
        hm = types.SimpleNamespace(rsrp=synthetic_rsrp(scenario.grid_size, scenario.n_cells, 7),
                                   key="synthetic-key", altitude_m=altitude_m,
                                   step_m=scenario.step_m, n_cells=scenario.n_cells,
                                   attrs={"los_mode": los_mode}, path=None)
        return hm, True

    monkeypatch.setattr(store, "load_or_build", load_or_build)
    return calls


@pytest.mark.parametrize("algorithm", ["shortest", "rsrp", "optimal"])
def test_plan_prints_metrics_and_writes_the_run(cli, tmp_path, scenario_file, fake_maps,
                                                algorithm):
    out_file = tmp_path / "run.json"
    code, out, err = cli("plan", "--algorithm", algorithm, "--h", "40", "--scenario",
                         scenario_file, "--weights", "0.04,0.8,0.16", "--top-k", "2",
                         "--cache-dir", tmp_path / "cache", "--out", out_file)
    assert code == 0, err
    assert fake_maps == [("grid20", 40.0, "geometric")]
    for needle in ("handoffs", "disconnectivity", "path length [m]", "energy [kJ]",
                   "optimality gap [%]", "objective J"):
        assert needle in out
    run = json.loads(out_file.read_text())
    assert not list(tmp_path.glob(".run.json.*"))  # no temporary file left behind
    assert set(run) >= {"algorithm", "config", "metrics", "trajectory", "cells", "rsrp_dbm"}
    assert run["algorithm"] == algorithm
    cfg = run["config"]
    assert cfg["heatmap_key"] == "synthetic-key" and cfg["uavho_version"]
    assert (cfg["w_en"], cfg["w_sig"], cfg["w_ho"]) == (0.04, 0.8, 0.16)
    assert cfg["top_k"] == 2 and cfg["altitude_m"] == 40.0 and cfg["threshold_dbm"] == -65.0
    assert cfg["start"] == [1, 1] and cfg["goal"] == [18, 17]
    # the same numbers as the library on the same map
    sc = load_scenario(scenario_file)
    mission = build_mission(synthetic_rsrp(20, 5, 7), step_m=20.0, altitude_m=40.0,
                            top_k_cells=2, weights=Weights(0.04, 0.8, 0.16),
                            start_m=sc.warehouse_m, goal_m=sc.dropoff_m, uav=sc.uav)
    j_opt = optimal_objective(mission)
    ev = plan(mission, algorithm, optimum=j_opt)
    assert run["trajectory"] == ev.trajectory.tolist()
    assert run["cells"] == ev.cells.tolist()
    assert run["rsrp_dbm"] == pytest.approx(ev.rsrp_dbm.tolist())
    assert run["metrics"]["objective"] == pytest.approx(ev.metrics.objective)
    assert run["metrics"]["optimal_objective"] == pytest.approx(j_opt)
    assert run["metrics"]["optimality_gap_pct"] == pytest.approx(ev.metrics.optimality_gap_pct)
    if algorithm == "optimal":
        assert run["metrics"]["optimality_gap_pct"] == 0.0 and "budget" in run["extra"]
    else:
        assert run["metrics"]["optimality_gap_pct"] > 0.0


@pytest.mark.parametrize("args, needle", [
    (["--weights", "0.5,0.5"], "--weights"),
    (["--weights", "0.5,0.6,-0.1"], "non-negative"),
    (["--weights", "0.3,0.3,0.3"], "sum to"),
    (["--weights", "a,b,c"], "--weights"),
    (["--start", "500,10"], "outside the area"),
    (["--goal", "-1,10"], "outside the area"),
    (["--start", "30,30", "--goal", "35,39"], "same grid point"),
    (["--start", "30"], "--start"),
    (["--algorithm", "dijkstra"], "'shortest', 'rsrp', 'rsrp-distance', 'optimal'"),
    (["--h", "0"], "--h"),
    (["--h", "400"], "--h"),
    (["--top-k", "0"], "--top-k"),
    (["--top-k", "6"], "only 5 cells"),
    (["--los", "magic"], "--los"),
    (["--threshold", "nan"], "--threshold"),
    (["--out", "/nonexistent-folder/run.json"], "does not exist"),
])
def test_bad_input_is_one_line_and_writes_nothing(cli, tmp_path, scenario_file, fake_maps,
                                                  args, needle):
    base = {"--algorithm": "optimal", "--h": "80", "--scenario": str(scenario_file),
            "--out": str(tmp_path / "run.json")}
    given = dict(zip(args[::2], args[1::2]))
    argv = ["plan"] + [x for k, v in {**base, **given}.items() for x in (k, v)]
    code, out, err = cli(*argv)
    assert code != 0
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "run.json").exists()
    assert fake_maps == []  # rejected before any map was loaded or built


def test_missing_algorithm_is_a_usage_error(cli, scenario_file, fake_maps):
    code, _, err = cli("plan", "--h", "80", "--scenario", scenario_file)
    assert code == 2 and "--algorithm" in err and err.count("\n") == 1
    assert fake_maps == []


def test_unknown_scenario(cli, fake_maps):
    code, _, err = cli("plan", "--algorithm", "rsrp", "--h", "80", "--scenario", "atlantis")
    assert code == 1 and "unknown scenario" in err and fake_maps == []


# --------------------------------------------------------------- altitude as a decision (--layers)


@pytest.fixture
def fake_layer_maps(monkeypatch):
    """A seeded synthetic 20 x 20 x 5 map per altitude (seed = the altitude); record every call."""
    calls = []

    def load_or_build(scenario, altitude_m, los_mode="geometric", cache_dir=None, force=False,
                      progress=None, on_warning=None, raster=None, parallel=True):
        calls.append(altitude_m)
        rsrp = synthetic_rsrp(scenario.grid_size, scenario.n_cells, int(altitude_m))
        hm = types.SimpleNamespace(rsrp=rsrp, key=f"key-{altitude_m:g}", altitude_m=altitude_m,
                                   step_m=scenario.step_m, n_cells=scenario.n_cells,
                                   attrs={"los_mode": los_mode}, path=None)
        return hm, False

    monkeypatch.setattr(store, "load_or_build", load_or_build)
    return calls


def test_plan_over_layers_prints_and_records_the_3d_optimum(cli, tmp_path, scenario_file,
                                                            fake_layer_maps):
    out_file = tmp_path / "run.json"
    code, out, err = cli("plan", "--algorithm", "optimal", "--layers", "40,20,80",
                         "--start-h", "any", "--goal-h", "40", "--scenario", scenario_file,
                         "--top-k", "2", "--out", out_file)
    assert code == 0, err
    assert fake_layer_maps == [20.0, 40.0, 80.0]
    for needle in ("layer changes", "best fixed-altitude J", "fixed altitude", "battery [%]",
                   "h [m]", "objective J"):
        assert needle in out
    run = json.loads(out_file.read_text())
    cfg = run["config"]
    assert cfg["layers_m"] == [20.0, 40.0, 80.0] and cfg["start_h"] == "any"
    assert cfg["goal_h"] == 40.0 and cfg["altitude_m"] is None
    assert cfg["heatmap_keys"] == ["key-20", "key-40", "key-80"]
    # the same numbers as the library on the same maps
    sc = load_scenario(scenario_file)
    missions = [build_mission(synthetic_rsrp(20, 5, h), step_m=20.0, altitude_m=h,
                              top_k_cells=2, start_m=sc.warehouse_m, goal_m=sc.dropoff_m,
                              uav=sc.uav) for h in (20, 40, 80)]
    ev = plan_stack(stack_mission(missions, "any", 40.0))
    assert run["trajectory"] == ev.trajectory.tolist() and run["ranks"] == ev.ranks.tolist()
    assert run["layers"] == ev.layers.tolist() and run["layers"][-1] == 1
    assert run["altitudes_m"] == [[20.0, 40.0, 80.0][x] for x in run["layers"]]
    assert run["metrics"]["objective"] == ev.metrics.objective
    assert run["metrics"]["optimal_objective"] == ev.metrics.objective
    fixed = [f["objective"] for f in run["extra"]["fixed_altitude"]]
    assert fixed == [plan(m, "optimal").metrics.objective for m in missions]
    assert ev.metrics.objective <= fixed[1] + 1e-12  # it contains the 40 m path


@pytest.mark.parametrize("args, needle", [
    (["--h", "40"], "--layers and --h are exclusive"),
    (["--heatmap", "map.h5"], "--layers and --heatmap are exclusive"),
    (["--algorithm", "rsrp"], "--layers applies to --algorithm optimal"),
    (["--layers", "20,20"], "twice"),
    (["--layers", "40,40.0000001"], "--layers lists 40.0 m and 40.0000001 m, less than 1 cm"),
    (["--layers", "20,abc"], "--layers"),
    (["--layers", "0,40"], "--layers"),
    (["--start-h", "30"], "--start-h = 30"),
    (["--goal-h", "top"], "--goal-h = top"),
    (["--layers", None, "--start-h", "40"], "--start-h applies to a layer stack"),
])
def test_bad_layer_options_are_one_line(cli, tmp_path, scenario_file, fake_layer_maps, args,
                                        needle):
    base = {"--algorithm": "optimal", "--layers": "20,40", "--scenario": str(scenario_file),
            "--out": str(tmp_path / "run.json")}
    given = dict(zip(args[::2], args[1::2]))
    merged = {k: v for k, v in {**base, **given}.items() if v is not None}
    code, out, err = cli("plan", *[x for k, v in merged.items() for x in (k, v)])
    assert code != 0
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "run.json").exists()
    assert fake_layer_maps == []


@pytest.mark.parametrize("start_h, goal_h", [("20", "80"), ("40", "40"), ("any", "any")])
def test_plan_over_layers_says_why_a_fixed_altitude_can_beat_the_3d_optimum(
        cli, tmp_path, scenario_file, fake_layer_maps, start_h, goal_h):
    """Bound to take off and land elsewhere, the 3-D optimum can lie above a layer's own optimum
    (which flies no layer change to reach it): the table says so exactly then."""
    out_file = tmp_path / "run.json"
    code, out, err = cli("plan", "--algorithm", "optimal", "--layers", "20,40,80",
                         "--start-h", start_h, "--goal-h", goal_h, "--scenario", scenario_file,
                         "--top-k", "2", "--out", out_file)
    assert code == 0, err
    run = json.loads(out_file.read_text())
    best = min(f["objective"] for f in run["extra"]["fixed_altitude"] if f["feasible"])
    below = best < run["metrics"]["objective"]
    if start_h == "any":  # free take-off and landing: every layer's own path is a 3-D path
        assert not below
    if start_h == "20":  # on these maps the climb from 20 m and the descent to 80 m cost more
        assert below
    assert ("the best fixed altitude's J is below this J" in out) == below


def test_plan_over_layers_marks_the_fixed_altitudes_over_the_budget(cli, tmp_path,
                                                                   fake_layer_maps):
    """A budget between the least energy of a 20 m flight and of an 80 m one (its take-off and
    landing cost more): the 80 m row says NO, and (best) is among the rows within it."""
    sc = load_scenario(_write(tmp_path / "free.toml", TOML))
    least = {h: plan(build_mission(synthetic_rsrp(20, 5, h), step_m=20.0, altitude_m=h,
                                   top_k_cells=2, start_m=sc.warehouse_m, goal_m=sc.dropoff_m,
                                   uav=sc.uav), "shortest").metrics.energy_kj for h in (20, 80)}
    assert least[20] < least[80]
    budget = (least[20] + least[80]) / 2
    toml = _write(tmp_path / "tight.toml", TOML + f"\n[uav]\nenergy_budget_kj = {budget}\n")
    out_file = tmp_path / "run.json"
    code, out, err = cli("plan", "--algorithm", "optimal", "--layers", "20,40,80",
                         "--start-h", "20", "--goal-h", "20", "--scenario", toml, "--top-k", "2",
                         "--out", out_file)
    assert code == 0, err
    rows = {r["altitude_m"]: r for r in json.loads(out_file.read_text())["extra"]["fixed_altitude"]}
    assert rows[20.0]["feasible"] and not rows[80.0]["feasible"]
    table = out[out.index("fixed altitude ("):]
    line80 = next(ln for ln in table.splitlines() if ln.strip("│ ").startswith("80"))
    assert line80.rstrip("│ ").endswith("NO") and "(best)" not in line80
    assert "within E_A" in table and "no path of that layer alone is within the energy" in \
        " ".join(table.split())


@pytest.mark.parametrize("command, extra", [
    ("plan", ["--algorithm", "optimal", "--layers", "20,40,80"]),
    ("train", ["--episodes", "5", "--layers", "20,40,80"]),
    ("plan", ["--algorithm", "shortest", "--h", "40"]),
])
def test_an_interrupt_while_the_maps_open_says_which_are_cached(cli, tmp_path, scenario_file,
                                                                cache, monkeypatch, command,
                                                                extra):
    """Ctrl-C during the second map's build: one line saying the first is cached (it was an
    exit without a word)."""
    real = store.load_or_build
    opened = []

    def load_or_build(scenario, altitude_m, *args, **kwargs):
        opened.append(altitude_m)
        if len(opened) == 2 or "--h" in extra:
            raise KeyboardInterrupt
        return real(scenario, altitude_m, *args, **kwargs)

    monkeypatch.setattr(store, "load_or_build", load_or_build)
    code, out, err = cli(command, *extra, "--scenario", scenario_file, "--top-k", "2", "--quiet",
                         "--out", tmp_path / "run.json")
    assert code == 130 and not (tmp_path / "run.json").exists()
    if "--h" in extra:
        assert err == "interrupted while opening the radio map: none was cached yet\n"
    else:
        assert err == ("interrupted while opening the 3 radio maps: 1 of 3 cached (h = 20 m); "
                       "the same command reads them and builds the rest\n"), err
    # where no command says what the interrupt kept (Typer alone would exit 130 silently): the
    # CLI's one line
    from uavho import app

    def run_record(*a, **k):  # after the maps, while the result is put together
        raise KeyboardInterrupt

    monkeypatch.setattr(store, "load_or_build", real)
    monkeypatch.setattr(app, "run_record", run_record)
    code, out, err = cli(command, *extra, "--scenario", scenario_file, "--top-k", "2",
                         "--quiet")
    assert code == 130 and err.endswith("\nuavho: interrupted\n" if command == "train" else
                                        "uavho: interrupted\n"), err  # (train: its warning)


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("args", [
    ("plan", "--algorithm", "shortest", "--out", "{cache}/leuven_h80m_geometric.h5"),
    ("train", "--episodes", "5", "--save-q", "{cache}/sub/q.h5"),
    ("import-heatmap", "/dev/null", "--h", "80", "--step", "20", "--out", "{cache}/mine.h5"),
])
def test_no_output_goes_into_the_heatmap_cache(cli, tmp_path, monkeypatch, args):
    """The cache holds the maps uavho builds and reads: an output there could replace one (a
    run record written over a cached map was accepted before)."""
    cache = tmp_path / "cache"
    (cache / "sub").mkdir(parents=True)
    monkeypatch.setenv("UAVHO_CACHE_DIR", str(cache))
    code, out, err = cli(*[a.format(cache=cache) for a in args])
    assert code == 1 and err.count("\n") == 1, err
    assert "is inside the heatmap cache" in err and "give a file elsewhere" in err
    assert [p.name for p in cache.rglob("*")] == ["sub"]  # refused before any work


@pytest.mark.parametrize("command", ["plan", "train"])
def test_one_layer_is_not_a_stack_on_the_command_line(cli, command):
    """As sweep --layers: one altitude is --h (the library still takes a stack of one)."""
    extra = ["--algorithm", "optimal"] if command == "plan" else []
    code, out, err = cli(command, *extra, "--layers", "40")
    assert code == 1 and err.count("\n") == 1
    assert "--layers needs two or more altitudes" in err and "--h" in err


def test_an_a3_baseline_below_the_top_k_optimum_says_why(cli, cache, tmp_path, capsys):
    """A3 may serve any cell; the optimum chooses among the top K: J can lie below J_opt."""
    toml = tmp_path / "c20.toml"
    assert cli("layout", "--sites", "20", "--isd", "200", "--area", "1000", "--step", "50",
               "--out", toml)[0] == 0
    code, out, err = cli("plan", "--algorithm", "rsrp", "--association", "a3", "--scenario",
                         toml, "--h", "250", "--threshold", "-50", "--json")
    assert code == 0, err
    import json
    gap = json.loads(out)["metrics"]["optimality_gap_pct"]
    assert gap < 0 and "J lies below the optimum's" in err and "top K = 3" in err
    from uavho.cli.sweep import _say_below_optimum
    _say_below_optimum([{"label": "RSRP (A3)", "altitude_m": 250.0, "optimality_gap_pct": gap},
                        {"label": "RSRP", "altitude_m": 250.0, "optimality_gap_pct": 1.0}])
    said = capsys.readouterr().err
    assert "1 A3 run(s) lie below the optimum (RSRP (A3) at h = 250 m)" in said
    # a sweep of the same: the warning, and the report's note
    code, _, err = cli("sweep", "--scenario", toml, "--altitudes", "250", "--thresholds", "-50",
                       "--algorithms", "rsrp,optimal", "--associations", "a3", "--weights",
                       "0.025,0.9,0.075", "--jobs", "1", "--out", tmp_path / "s")
    assert code == 0, err
    assert "1 A3 run(s) lie below the optimum" in " ".join(err.split())
    report = " ".join((tmp_path / "s" / "report.md").read_text().split())
    assert "1 A3 run(s) lie below the optimum (RSRP (A3) at h = 250 m)" in report
