"""The planners on the full default scenario (leuven, 150 x 150 x 64) at the paper's altitudes."""

from __future__ import annotations

import json

import naive
import pytest

from uavho.config import PAPER_ALTITUDES_M, PAPER_WEIGHTS, load_scenario
from uavho.mission import build_mission
from uavho.planners import optimal_objective, plan
from uavho.store import load_or_build


@pytest.fixture(scope="module")
def missions(shared_cache):
    sc = load_scenario("leuven")
    out = {}
    for h in PAPER_ALTITUDES_M:
        hm, _ = load_or_build(sc, h, cache_dir=shared_cache)
        for label, w in PAPER_WEIGHTS.items():
            out[h, label] = build_mission(hm.rsrp, step_m=hm.step_m, altitude_m=h, weights=w,
                                          start_m=sc.warehouse_m, goal_m=sc.dropoff_m,
                                          uav=sc.uav, heatmap_key=hm.key)
    return out


@pytest.mark.parametrize("h", PAPER_ALTITUDES_M)
@pytest.mark.parametrize("label", list(PAPER_WEIGHTS))
def test_all_reach_and_optimal_is_never_beaten(missions, h, label):
    m = missions[h, label]
    j_opt = optimal_objective(m)
    runs = {a: plan(m, a, optimum=j_opt) for a in ("shortest", "rsrp", "optimal")}
    for ev in runs.values():
        assert ev.metrics.reached and ev.metrics.feasible
    assert runs["optimal"].extra["budget"] == "not binding"
    assert runs["optimal"].metrics.objective == pytest.approx(j_opt)
    for a in ("shortest", "rsrp"):
        assert runs[a].metrics.objective >= j_opt
        assert runs[a].metrics.optimality_gap_pct >= 0.0
    sh, rs = runs["shortest"].metrics, runs["rsrp"].metrics
    assert rs.disconnectivity_pct * rs.path_length_m <= sh.disconnectivity_pct * sh.path_length_m
    # docs/radio.md calibration: the default shortest path crosses at least one hole
    assert sh.disconnectivity_pct > 0.0


def test_optimal_matches_naive_dijkstra_on_the_real_grid(missions):
    m = missions[80.0, "Prop. 1"]
    assert optimal_objective(m) == pytest.approx(naive.dijkstra_optimum(m), abs=1e-9)


def test_cli_end_to_end_on_the_default_scenario(cli, shared_cache, tmp_path):
    out_file = tmp_path / "run.json"
    code, out, err = cli("plan", "--algorithm", "optimal", "--h", "40", "--weights",
                         "0.04,0.8,0.16", "--start", "300,500", "--goal", "2700,2500",
                         "--cache-dir", shared_cache, "--out", out_file)
    assert code == 0, err
    assert "optimality gap" in out
    run = json.loads(out_file.read_text())
    assert run["trajectory"][0] == [15, 25] and run["trajectory"][-1] == [135, 125]
    assert run["metrics"]["reached"] and run["metrics"]["optimality_gap_pct"] == 0.0
    assert len(run["config"]["heatmap_key"]) == 64 and run["config"]["scenario"] == "leuven"


def test_the_planners_page_results_table_is_what_the_planners_give(missions):
    """docs/planners.md#results: J; handoffs; disconnectivity %; path length, per algorithm."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parent.parent / "docs" / "planners.md").read_text()
    section = text[text.index("## Results on the default scenario {#results}"):]
    header = re.search(r"^\| h \|(.*)\|$", section, re.M).group(1)
    algorithms = [a.strip().strip("`") for a in header.split("|")]
    rows = re.findall(r"^\| (\d+) m \|(.*)\|$", section, re.M)
    assert algorithms == ["shortest", "rsrp", "rsrp-distance", "optimal"] and len(rows) == 4
    for h, cells in rows:
        m = missions[float(h), "Prop. 1"]
        for a, cell in zip(algorithms, cells.split("|")):
            r = plan(m, a).metrics
            got = (f"{r.objective:.2f}; {r.handoffs}; {r.disconnectivity_pct:.1f}; "
                   f"{r.path_length_m:.0f}")
            assert cell.strip() == got, (h, a)
