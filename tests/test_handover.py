"""Association along a trajectory (strongest, the A3 event) and the ping-pong count, on hand-made
cases (docs/metrics.md#handover)."""

from __future__ import annotations

import numpy as np
import pytest

from uavho.config import Weights
from uavho.errors import ConfigError
from uavho.handover import A3, a3_cells, ping_pongs, strongest_cells
from uavho.mission import build_mission, evaluate
from uavho.planners import plan


def _corridor(n=12):
    """Along i cell 0 fades by 2 dB and cell 1 rises by 1 dB per point (cell 1 minus cell 0:
    3 i - 15 dB, positive from i = 6, above 3 dB from i = 7); cell 2 is off (-100 dBm)."""
    rsrp = np.full((n, n, 3), -100.0, np.float32)
    i = np.arange(n, dtype=np.float32)[:, None]
    rsrp[:, :, 0] = -60.0 - 2.0 * i
    rsrp[:, :, 1] = -75.0 + i
    return rsrp


def test_a3_hands_over_later_than_strongest_by_its_margin_and_ttt():
    rsrp = _corridor()
    path = np.stack([np.arange(12), np.zeros(12, int)], axis=1)
    strong = strongest_cells(rsrp, path)
    gap = rsrp[path[:, 0], 0, 1] - rsrp[path[:, 0], 0, 0]  # cell 1 minus cell 0: rises 3 dB/step
    first_better = int(np.argmax(gap > 0))
    assert strong.tolist() == [0] * first_better + [1] * (12 - first_better)
    fast = np.full(11, 0.5)  # half a second per step
    # Off = 3 dB, no TTT: the first waypoint where cell 1 is more than 3 dB better
    no_ttt = a3_cells(rsrp, path, fast, A3(offset_db=3.0, hysteresis_db=0.0, ttt_s=0.0))
    entered = int(np.argmax(gap > 3.0))
    assert entered > first_better and no_ttt.tolist() == [0] * entered + [1] * (12 - entered)
    # TTT 0.8 s at 0.5 s per step: the condition must hold over two more steps
    ttt = a3_cells(rsrp, path, fast, A3(offset_db=3.0, hysteresis_db=0.0, ttt_s=0.8))
    assert ttt.tolist() == [0] * (entered + 2) + [1] * (10 - entered)
    # the hysteresis adds to the margin
    hys = a3_cells(rsrp, path, fast, A3(offset_db=1.0, hysteresis_db=2.0, ttt_s=0.0))
    assert hys.tolist() == no_ttt.tolist()


def test_a3_without_margins_is_the_strongest_cell():
    rng = np.random.default_rng(0)
    rsrp = rng.normal(-70, 8, (10, 10, 6)).astype(np.float32)
    path = np.array([[i, min(i + 1, 9)] for i in range(10)])
    cells = a3_cells(rsrp, path, np.full(9, 1.0), A3(offset_db=0.0, hysteresis_db=0.0, ttt_s=0))
    assert cells.tolist() == strongest_cells(rsrp, path).tolist()


@pytest.mark.parametrize("cells, times, expected", [
    ([0, 1, 0, 0], [0.0, 0.5, 1.0, 1.5], 1),    # back to 0 after 0.5 s in 1
    ([0, 1, 0, 0], [0.0, 2.0, 4.0, 6.0], 0),    # after 2 s: a handoff, not a ping-pong
    ([0, 1, 2, 1], [0.0, 0.3, 0.6, 0.9], 1),    # 2 -> 1 returns to the cell before 2
    ([0, 1, 2, 3], [0.0, 0.1, 0.2, 0.3], 0),    # never back
    ([0, 1, 0, 1, 0], [0.0, 0.2, 0.4, 0.6, 0.8], 3),
])
def test_ping_pongs(cells, times, expected):
    assert ping_pongs(np.array(cells), np.array(times), 1.0) == expected


def _mission(rsrp):
    n = rsrp.shape[0]
    return build_mission(rsrp, step_m=20.0, altitude_m=80.0, top_k_cells=1,
                         weights=Weights(0.025, 0.9, 0.075), start_m=(10.0, 10.0),
                         goal_m=((n - 0.5) * 20.0, 10.0))


def test_plan_evaluates_a_baseline_under_a3_and_counts_its_ping_pongs():
    rsrp = _corridor()
    rsrp[3, :, 2] = -40.0  # a strong cell at one point only
    m = _mission(rsrp)
    strong = plan(m, "shortest")
    a3 = plan(m, "shortest", association="a3", rsrp=rsrp)
    assert strong.extra["association"] == "strongest" and a3.extra["association"] == "a3"
    # strongest: 0 -> 2 at i = 3, back to 0 at i = 4 (0.67 s later at 30 m/s: a ping-pong),
    # 0 -> 1 at i = 6
    assert strong.cells.tolist() == [0, 0, 0, 2, 0, 0] + [1] * 6
    assert strong.metrics.handoffs == 3 and strong.metrics.ping_pongs == 1
    # A3 (3 dB, 160 ms): cell 2 is gone before its time-to-trigger; cell 1 enters at i = 7 and
    # has held for one step (0.67 s >= 160 ms) at i = 8
    assert a3.cells.tolist() == [0] * 8 + [1] * 4
    assert a3.metrics.handoffs == 1 and a3.metrics.ping_pongs == 0
    # the RSRP samples are the serving cells' own
    np.testing.assert_array_equal(
        a3.rsrp_dbm, rsrp[a3.trajectory[:, 0], a3.trajectory[:, 1], a3.cells].astype(np.float64))
    with pytest.raises(ConfigError, match="baselines"):
        plan(m, "optimal", association="a3", rsrp=rsrp)
    with pytest.raises(ConfigError, match="every cell's RSRP"):
        plan(m, "shortest", association="a3")


def test_evaluate_with_cells_outside_the_top_k_has_rank_minus_one():
    rsrp = _corridor()
    m = _mission(rsrp)  # K = 1: only the strongest cell is in the top K
    path = np.stack([np.arange(12), np.zeros(12, int)], axis=1)
    cells = np.zeros(12, np.int64)  # stay on cell 0 all the way
    ev = evaluate(m, path, None, cells=cells, rsrp_dbm=rsrp[path[:, 0], 0, 0])
    assert ev.metrics.handoffs == 0
    top = m.top_ids[path[:, 0], path[:, 1], 0]
    assert ev.ranks.tolist() == [0 if t == 0 else -1 for t in top]
    below = rsrp[path[:, 0], 0, 0] < m.threshold_dbm
    assert ev.metrics.outage_waypoints_pct == pytest.approx(100 * below.mean())


def test_a_cell_not_heard_is_never_the_strongest_nor_served_under_a3():
    """NaN (no signal: imported and ray-traced maps) loses to every cell that is heard; where
    no cell is heard the lowest id stands (the point is a hole whichever it is)."""
    rsrp = _corridor()
    rsrp[:6, :, 0] = np.nan  # cell 0 unheard on the first six points, where it was strongest
    rsrp[3, :, :] = np.nan  # and one point where nothing is heard
    path = np.stack([np.arange(12), np.zeros(12, int)], axis=1)
    strong = strongest_cells(rsrp, path)
    assert list(strong[:3]) == [1, 1, 1] and strong[3] == 0 and list(strong[4:6]) == [1, 1]
    a3 = a3_cells(rsrp, path, np.full(11, 1.0), A3(offset_db=3.0, hysteresis_db=1.0, ttt_s=0.0))
    assert a3[0] == 1  # starts on the cell it hears, not on the NaN one
    served = rsrp[path[:, 0], path[:, 1], a3]
    assert np.isnan(served).nonzero()[0].tolist() == [3]  # only where nothing is heard
    from types import SimpleNamespace

    from uavho.report.trajectories import best_server
    bs = best_server(SimpleNamespace(rsrp=rsrp))
    assert (bs[:3] == 1).all() and (bs[3] == 0).all() and (bs[4:6] == 1).all()
