"""The `default` preset on the full default scenario: at the paper's four altitudes for both weight
sets (seed 0) the greedy rollout settles on the exact optimum, a training episode reaches that
return by episode 3 500 and the run takes at most 2 M environment steps; off the calibrated case
the rollout is within 1 % of the optimum; and the `paper` preset runs."""

from __future__ import annotations

import pytest

from uavho.config import PAPER_ALTITUDES_M, PAPER_WEIGHTS, load_scenario
from uavho.mission import mission_from_heatmap
from uavho.planners import optimal_objective
from uavho.rl.train import DEFAULT, PAPER, train
from uavho.store import load_or_build

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def heatmaps(shared_cache):
    sc = load_scenario("leuven")
    return sc, {h: load_or_build(sc, h, cache_dir=shared_cache)[0] for h in PAPER_ALTITUDES_M}


@pytest.mark.parametrize("h", PAPER_ALTITUDES_M)
@pytest.mark.parametrize("label", list(PAPER_WEIGHTS))
def test_default_preset_reaches_the_optimum(heatmaps, h, label):
    sc, hms = heatmaps
    mission = mission_from_heatmap(hms[h], sc, weights=PAPER_WEIGHTS[label])
    j_opt = optimal_objective(mission)
    res = train(mission, DEFAULT, seed=0, optimum=j_opt)
    m = res.greedy.evaluation.metrics
    assert res.greedy.status == "reached" and m.feasible
    assert m.objective >= j_opt - 1e-9  # nothing beats the optimum
    assert m.optimality_gap_pct <= 1e-4 and res.settled and res.converged_episode is not None
    assert res.best is not None and res.best.metrics.objective >= j_opt - 1e-9
    # the sample-efficiency targets (docs/benchmarks.md): the paper's "from episode 3 500"
    assert res.first_final_episode is not None and res.first_final_episode <= 3500
    assert res.total_steps <= 2_000_000


#: Off the calibrated case: the cells where the agent of the first round looped on every seed
#: (20 m at -70 dBm; 120 m at -60 dBm, where most of the map is below the threshold), and other
#: weights and K. The whole grid (160 runs) is a documented benchmark command (docs/qlearning.md).
HARD = [(20.0, -70.0, PAPER_WEIGHTS["Prop. 1"].as_tuple(), 3, 1),
        (120.0, -60.0, PAPER_WEIGHTS["Prop. 2"].as_tuple(), 3, 2),
        (120.0, -75.0, PAPER_WEIGHTS["Prop. 2"].as_tuple(), 3, 3),
        (60.0, -70.0, (0.1, 0.5, 0.4), 5, 4),
        (100.0, -65.0, (0.5, 0.4, 0.1), 1, 5)]


@pytest.mark.parametrize("h, threshold, weights, k, seed", HARD)
def test_default_preset_holds_off_the_calibrated_case(shared_cache, h, threshold, weights, k,
                                                      seed):
    from uavho import app
    problem = app.prepare("leuven", h, threshold_dbm=threshold, weights=weights, top_k=k,
                          cache_dir=shared_cache)
    j_opt = optimal_objective(problem.mission)
    res = train(problem.mission, DEFAULT.replace(top_k=k), seed=seed, optimum=j_opt)
    m = res.greedy.evaluation.metrics
    assert res.greedy.status == "reached" and m.optimality_gap_pct <= 1.0


def test_paper_preset_runs_end_to_end(heatmaps):
    sc, hms = heatmaps
    mission = mission_from_heatmap(hms[80.0], sc, weights=PAPER_WEIGHTS["Prop. 1"])
    res = train(mission, PAPER, seed=0, optimum=optimal_objective(mission))
    assert res.episodes_done == PAPER.episodes
    # whatever it gives is reported honestly: a loop or step limit is "not reached"
    assert res.greedy.evaluation.metrics.reached == (res.greedy.status == "reached")


def test_a_3d_stack_with_k_5_settles_within_its_scaled_cap(shared_cache):
    """Four layers at K = 5 (6.7 times the default problem's states): the default preset did not
    settle in 30 000 episodes (a loop on every seed; +48 % on another mission), and settles
    within the cap scaled to the states (docs/qlearning.md#presets)."""
    from uavho import app
    from uavho.planners import plan_stack
    from uavho.rl.train import REFERENCE_STATES, episode_cap
    problem = app.prepare_stack("leuven", (20.0, 40.0, 80.0, 120.0), start_h=120.0, goal_h=20.0,
                                threshold_dbm=-75.0, weights=(0.3, 0.3, 0.4), top_k=5,
                                cache_dir=shared_cache)
    j_opt = plan_stack(problem.stack).metrics.objective
    cfg = DEFAULT.replace(top_k=5)
    res = train(problem.stack, cfg, seed=0, optimum=j_opt)
    assert res.episodes_allowed == episode_cap(cfg, 4 * 150 * 150 * 5) == 200_000
    assert res.episodes_allowed == round(30_000 * 4 * 150 * 150 * 5 / REFERENCE_STATES)
    assert res.settled and res.greedy.status == "reached" and 30_000 < res.episodes_done
    assert res.greedy.evaluation.metrics.optimality_gap_pct <= 1e-9
