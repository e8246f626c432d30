"""Bring-your-own radio maps (uavho import-heatmap, --heatmap) and the Gymnasium environment."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho import interop, store
from uavho.config import UavConfig, Weights, scenario_from_dict
from uavho.energy import EnergyModel
from uavho.errors import ConfigError, DataError
from uavho.mission import build_mission, mission_from_heatmap, top_k
from uavho.radio.builder import build_heatmap

ROOT = Path(__file__).resolve().parent.parent


# =========================================================================== fixtures


@pytest.fixture(scope="module")
def built():
    """A real (tiny) built map: the 400 m scenario of conftest at 80 m, J = 20, 5 cells."""
    return build_heatmap(scenario_from_dict(small_scenario_dict()), 80.0)


@pytest.fixture
def tiny_toml(tmp_path):
    return write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict())


def holey(seed=0, n=6, m=3) -> np.ndarray:
    """A seeded (n, n, m) dBm tensor with NaN holes (no signal) and one all-NaN point."""
    rng = np.random.default_rng(seed)
    a = (-68.0 + 8.0 * rng.standard_normal((n, n, m))).astype(np.float32)
    a[rng.random(a.shape) < 0.2] = np.nan
    a[1, 2, :] = np.nan
    return a


def write_csv(path, rows, header="x_m,y_m,cell,rsrp_dbm"):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def grid_rows(n=3, step=20.0, cells=(0, 1), origin=(0.0, 0.0)):
    return [(origin[0] + (i + 0.5) * step, origin[1] + (j + 0.5) * step, c,
             -60.0 - i - j - c) for i in range(n) for j in range(n) for c in cells]


def run_import(cli, src, out, *extra):
    return cli("import-heatmap", src, "--h", "80", "--out", out, *extra)


# =========================================================================== round trips


def test_npy_and_csv_round_trips_give_the_built_tensor(cli, tmp_path, built):
    np.save(tmp_path / "m.npy", built.rsrp)
    interop.export_long_csv(built, tmp_path / "m.csv")
    code, out, err = run_import(cli, tmp_path / "m.npy", tmp_path / "a.h5", "--step", "20")
    assert code == 0, err
    assert "20x20" in out and store.read_heatmap(tmp_path / "a.h5").key[:16] in out
    code, _, err = run_import(cli, tmp_path / "m.csv", tmp_path / "b.h5")  # step, origin inferred
    assert code == 0, err
    a, b = store.read_heatmap(tmp_path / "a.h5"), store.read_heatmap(tmp_path / "b.h5")
    for hm in (a, b):
        assert hm.rsrp.dtype == np.float32
        np.testing.assert_array_equal(hm.rsrp, built.rsrp)
        np.testing.assert_array_equal(hm.x, built.x)
        np.testing.assert_array_equal(hm.y, built.y)
        assert hm.altitude_m == 80.0 and hm.step_m == 20.0 and hm.attrs["source"] == "imported"
    assert a.key == b.key != built.key  # the key is the content's, not the input format's
    assert a.attrs["source_format"] == "npy" and b.attrs["source_format"] == "csv"


def test_nan_survives_csv_with_empty_fields_or_missing_rows(cli, tmp_path):
    a = holey()
    hm = interop._wrap(a, interop._cell_metadata(None, ["0", "1", "2"])[0], ["0", "1", "2"],
                       altitude_m=40.0, step_m=25.0, origin_m=(1000.0, 2000.0), name="x",
                       fc_hz=None, source_file="x", source_format="npy", meta_note="")
    interop.export_long_csv(hm, tmp_path / "full.csv")  # NaN as empty rsrp_dbm
    lines = (tmp_path / "full.csv").read_text().splitlines()
    kept = [ln for ln in lines if not ln.endswith(",")]  # NaN as absent rows
    (tmp_path / "sparse.csv").write_text("\n".join(kept) + "\n")
    for name in ("full", "sparse"):
        code, _, err = cli("import-heatmap", tmp_path / f"{name}.csv", "--h", "40", "--step", "25",
                           "--origin", "1000,2000", "--out", tmp_path / f"{name}.h5")
        assert code == 0, err
        got = store.read_heatmap(tmp_path / f"{name}.h5")
        np.testing.assert_array_equal(got.rsrp, a)  # NaN positions included
        assert got.key == hm.key


def test_npz_and_hdf5_inputs(cli, tmp_path):
    a = holey(1)
    np.savez(tmp_path / "one.npz", rsrp=a)
    np.savez(tmp_path / "two.npz", rsrp=a, other=np.zeros(3))
    with h5py.File(tmp_path / "d.h5", "w") as f:
        f.create_dataset("maps/rsrp_h80", data=a.astype(np.float64))
        f.create_dataset("x", data=np.arange(6.0))
    cases = [("one.npz", []), ("two.npz", ["--dataset", "rsrp"]), ("d.h5", []),
             ("d.h5", ["--dataset", "maps/rsrp_h80"])]
    for n, (src, extra) in enumerate(cases):
        code, _, err = run_import(cli, tmp_path / src, tmp_path / f"o{n}.h5", "--step", "20",
                                  *extra)
        assert code == 0, (src, err)
        np.testing.assert_array_equal(store.read_heatmap(tmp_path / f"o{n}.h5").rsrp, a)


@pytest.mark.parametrize("cells", [("1", "01"), ("7", "7.0"), ("2", "+2")])
def test_two_labels_of_one_number_are_refused_not_two_cells(tmp_path, cells):
    def rows(labels):
        return [(x, y, label, rsrp) for (x, y, c, rsrp) in grid_rows(cells=range(len(labels)))
                for label in [labels[c]]]
    src = write_csv(tmp_path / "m.csv", rows(cells))
    with pytest.raises(DataError, match="are the same number"):
        interop.import_heatmap(src, altitude_m=80)
    ok = write_csv(tmp_path / "ok.csv", rows(("1", "10", "2")))
    assert interop.import_heatmap(ok, altitude_m=80).rsrp.shape[2] == 3


def test_nested_hdf5_datasets_are_named_by_their_paths(cli, tmp_path):
    """The choice --dataset asks for names what to give it: HDF5 paths, not '(not shown)'."""
    with h5py.File(tmp_path / "two.h5", "w") as f:
        f.create_dataset("measurements/rsrp", data=holey(1))
        f.create_dataset("sim/rsrp", data=holey(2))
        f.create_dataset("../odd\nname", data=holey(2))  # (no path a message may show)
    code, _, err = run_import(cli, tmp_path / "two.h5", tmp_path / "o.h5", "--step", "20")
    assert code != 0 and err.count("\n") == 1, err
    assert "'measurements/rsrp', " in err and "'sim/rsrp'" in err and "(not shown)" in err, err
    code, _, err = run_import(cli, tmp_path / "two.h5", tmp_path / "o.h5", "--step", "20",
                              "--dataset", "sim/nope")
    assert code != 0 and "'sim/nope'" in err, err


def test_imported_file_is_a_standard_heatmap_with_honest_placeholders(tmp_path):
    np.save(tmp_path / "m.npy", holey(2))
    (tmp_path / "cells.csv").write_text("cell,x_m,y_m,site\n1,10.5,20.5,0\n")
    hm = interop.import_heatmap(tmp_path / "m.npy", altitude_m=120, step_m=20,
                                cells=tmp_path / "cells.csv")
    store.write_heatmap(hm, tmp_path / "m.h5")
    got = store.read_heatmap(tmp_path / "m.h5", expect_key=hm.key)  # full validation passes
    assert got.attrs["format"] == store.FORMAT and got.attrs["los_mode"] == "unknown"
    assert (got.los == interop.LOS_UNKNOWN).all() and not got.shadow_db.any()
    assert got.cells["site"].tolist() == [-1, 0, -1] and got.cells["x"][1] == 10.5
    assert np.isnan(got.cells["x"][0]) and np.isnan(got.cells["tilt_deg"]).all()
    assert "1 of 3 cells" in got.attrs["cells_metadata"]
    # other cell metadata -> another key (the metadata is part of the file's content)
    assert interop.import_heatmap(tmp_path / "m.npy", altitude_m=120, step_m=20).key != hm.key


def test_nan_is_no_signal_for_top_k_coverage_and_planning(cli, tmp_path, tiny_toml):
    a = np.full((4, 4, 3), np.nan, np.float32)
    a[..., 0] = -80.0
    a[0, 0] = [np.nan, -60.0, -90.0]
    ids, vals = top_k(a, 3)
    assert ids[0, 0].tolist() == [1, 2, 0] and vals[0, 0, 2] == -np.inf
    assert ids[3, 3, 0] == 0 and np.isneginf(vals[3, 3, 1:]).all()
    hm = interop._wrap(a, interop._cell_metadata(None, ["0", "1", "2"])[0], ["0", "1", "2"],
                       altitude_m=80.0, step_m=100.0, origin_m=(0.0, 0.0), name="x",
                       fc_hz=None, source_file="x", source_format="npy", meta_note="")
    assert hm.coverage(-65.0) == interop.coverage_share(a, -65.0) == 1 / 16
    store.write_heatmap(hm, tmp_path / "h.h5")
    code, _, err = cli("plan", "--algorithm", "optimal", "--heatmap", tmp_path / "h.h5",
                       "--scenario", tiny_toml, "--out", tmp_path / "run.json")
    assert code == 0, err
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["metrics"]["reached"] and run["config"]["heatmap_key"] == hm.key
    assert run["config"]["altitude_m"] == 80.0 and run["config"]["los_mode"] == "unknown"


def test_csv_origin_is_the_frame_of_start_and_goal(tmp_path):
    write_csv(tmp_path / "o.csv", grid_rows(n=4, step=50.0, origin=(5000.0, 7000.0)))
    hm = interop.import_heatmap(tmp_path / "o.csv", altitude_m=80)
    assert hm.step_m == 50.0 and hm.attrs["origin_m"].tolist() == [5000.0, 7000.0]
    sc = scenario_from_dict(small_scenario_dict())
    m = mission_from_heatmap(hm, sc, top_k_cells=2, start_m=(5010.0, 7010.0),
                             goal_m=(5199.0, 7120.0))
    assert m.start == (0, 0) and m.goal == (3, 2)
    from uavho.errors import ConfigError
    with pytest.raises(ConfigError, match="start_m.*default of scenario 'tiny'"):
        mission_from_heatmap(hm, sc, top_k_cells=2)  # the scenario's q_w is off this map


# =========================================================================== malformed input


def _obj_npy(p):
    np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)


BAD_INPUTS = [
    ("2d.npy", lambda p: np.save(p, np.zeros((5, 5)) - 70), ["--step", "20"], "3"),
    ("rect.npy", lambda p: np.save(p, np.zeros((5, 4, 2)) - 70), ["--step", "20"], "not square"),
    ("mw.npy", lambda p: np.save(p, 10 ** (holey() / 10)), ["--step", "20"], "mW"),
    ("big.npy", lambda p: np.save(p, np.where(holey() < -70, 2000.0, -70.0)), ["--step", "20"],
     "plausible"),
    ("nan.npy", lambda p: np.save(p, np.full((3, 3, 1), np.nan)), ["--step", "20"], "no finite"),
    ("inf.npy", lambda p: np.save(p, np.full((3, 3, 1), np.inf)), ["--step", "20"], "+inf"),
    ("obj.npy", _obj_npy, ["--step", "20"], "Python objects"),
    ("nostep.npy", lambda p: np.save(p, holey()), [], "--step is required"),
    ("two.npz", lambda p: np.savez(p, a=holey(), b=holey()), ["--step", "20"], "--dataset"),
    ("one.npz", lambda p: np.savez(p, a=holey()), ["--step", "20", "--dataset", "zz"], "'zz'"),
    ("m.txt", lambda p: p.write_text("x"), ["--step", "20"], "unknown file type"),
    ("cols.csv", lambda p: write_csv(p, [(10, 10, 0)], "x_m,y_m,cell"), [], "rsrp_dbm"),
    ("dup.csv", lambda p: write_csv(p, grid_rows() + [(10.0, 30.0, 1, -70)]), [], "lines"),
    ("irreg.csv", lambda p: write_csv(p, [r for r in grid_rows() if r[0] < 50]
                                      + [(55.0, 10.0, 0, -70)]), [], "irregular"),
    ("xy.csv", lambda p: write_csv(p, [(10, 10, 0, -70), (30, 10, 0, -70), (10, 35, 0, -70),
                                       (30, 35, 0, -70)]), [], "not regular"),
    ("nsq.csv", lambda p: write_csv(p, [r for r in grid_rows() if r[0] < 50]), [], "not square"),
    ("point.csv", lambda p: write_csv(p, [(10, 10, 0, -70), (10, 10, 1, -72)]), [],
     "all rows are at one point; a map needs at least 2 x 2 grid points"),
    ("nanxy.csv", lambda p: write_csv(p, grid_rows() + [("nan", 10, 0, -70)]), [], "finite"),
    ("infxy.csv", lambda p: write_csv(p, grid_rows() + [(10, "inf", 0, -70)]), [], "finite"),
    ("text.csv", lambda p: write_csv(p, grid_rows() + [(10, 10, 3, "strong")]), [], "number"),
    ("mw.csv", lambda p: write_csv(p, [(x, y, c, 1e-9) for x, y, c, _ in grid_rows()]), [],
     "mW"),
    ("latin1.csv", lambda p: p.write_bytes(b"x_m,y_m,cell,rsrp_dbm\n10,10,\xe9,-60\n"), [],
     "is not a text CSV file (UTF-8)"),
    ("fine.csv", lambda p: write_csv(p, grid_rows()), ["--step", "10"],
     "--step = 10 is finer than the points' spacing of 20 m: grid points between them would be "
     "missing (NaN, read as no signal); give 20 as --step"),
    ("fine3.csv", lambda p: write_csv(p, grid_rows(n=4, step=30.0)), ["--step", "10"],
     "give 30 as --step"),
    ("fine-x.csv", lambda p: write_csv(p, [(10 + 20 * i, 5 + 10 * j, 0, -70) for i in range(3)
                                           for j in range(6)]), ["--step", "10"],
     "spacing of 20 m in x and 10 m in y"),
    ("fine-origin.csv", lambda p: write_csv(p, grid_rows(n=4, step=20.0, origin=(5.0, 5.0))),
     ["--step", "10", "--origin", "0,0"], "give 20 as --step and an --origin on that grid"),
]


@pytest.mark.parametrize("name,make,extra,needle", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_malformed_input_is_one_clear_line_and_writes_nothing(cli, tmp_path, name, make, extra,
                                                              needle):
    src = tmp_path / name
    make(src)
    out = tmp_path / "out.h5"
    code, stdout, err = run_import(cli, src, out, *extra)
    assert code != 0 and stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavho: error:") and needle in lines[0], err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary file left


def test_importing_a_uavho_heatmap_is_refused(cli, tmp_path, built):
    store.write_heatmap(built, tmp_path / "b.h5")
    code, _, err = run_import(cli, tmp_path / "b.h5", tmp_path / "o.h5", "--step", "20")
    assert code == 1 and "already a uavho heatmap" in err and not (tmp_path / "o.h5").exists()


# ======================================================================== --heatmap on plan / sweep


def test_plan_on_an_imported_map_equals_plan_on_the_built_one(cli, tmp_path, built, tiny_toml):
    store.write_heatmap(built, tmp_path / "built.h5")
    np.save(tmp_path / "m.npy", built.rsrp)
    assert run_import(cli, tmp_path / "m.npy", tmp_path / "imp.h5", "--step", "20")[0] == 0
    runs = {}
    for name in ("built", "imp"):
        code, _, err = cli("plan", "--algorithm", "optimal", "--heatmap", tmp_path / f"{name}.h5",
                           "--scenario", tiny_toml, "--out", tmp_path / f"{name}.json")
        assert code == 0, err
        runs[name] = json.loads((tmp_path / f"{name}.json").read_text())
    assert runs["imp"]["trajectory"] == runs["built"]["trajectory"]
    assert runs["imp"]["metrics"] == runs["built"]["metrics"]
    assert runs["imp"]["config"]["heatmap_key"] == store.read_heatmap(tmp_path / "imp.h5").key
    code, _, err = cli("plan", "--algorithm", "optimal", "--heatmap", tmp_path / "imp.h5",
                       "--scenario", tiny_toml, "--h", "40")
    assert code == 1 and "leave it out" in err
    code, out, err = cli("plan", "--algorithm", "optimal", "--scenario", tiny_toml, "--json")
    assert code == 0 and json.loads(out)["config"]["altitude_m"] == 40.0  # no file: the default


def test_sweep_on_a_heatmap_records_its_key_and_resume_compares_it(cli, tmp_path, built,
                                                                    tiny_toml):
    store.write_heatmap(built, tmp_path / "a.h5")
    args = ["sweep", "--scenario", tiny_toml, "--algorithms", "shortest,optimal", "--jobs", "1",
            "--out", tmp_path / "sw"]
    code, _, err = cli(*args, "--heatmap", tmp_path / "a.h5")
    assert code == 0, err
    doc = json.loads((tmp_path / "sw" / "sweep.json").read_text())["config"]
    assert doc["heatmap_key"] == built.key and doc["altitudes_m"] == [80.0]
    (tmp_path / "a.h5").rename(tmp_path / "moved.h5")  # the key matters, not the path
    code, _, err = cli(*args, "--heatmap", tmp_path / "moved.h5", "--resume")
    assert code == 0 and "0 runs this time" in err, err
    other = built.__class__(**{**built.__dict__, "attrs": {**built.attrs, "key": "0" * 64}})
    np.save(tmp_path / "m.npy", other.rsrp)
    assert run_import(cli, tmp_path / "m.npy", tmp_path / "imp.h5", "--step", "20")[0] == 0
    code, _, err = cli(*args, "--heatmap", tmp_path / "imp.h5", "--resume")
    assert code == 1 and "heatmap_key" in err
    code, _, err = cli(*args, "--heatmap", tmp_path / "moved.h5", "--altitudes", "40")
    assert code == 1 and "drop --altitudes" in err


# ======================================================================== the Gymnasium environment


def test_import_uavho_does_not_import_gymnasium():
    code = ("import sys, uavho, uavho.mission, uavho.interop, uavho.rl.train, uavho.sweep; "
            "sys.exit('gymnasium' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def _mission(seed, grid=6, budget_m=None):
    rng = np.random.default_rng(seed)
    rsrp = (-66.0 + 8.0 * rng.standard_normal((grid, grid, 4))).astype(np.float32)
    uav = UavConfig()
    if budget_m is not None:  # an energy budget that allows budget_m metres of flight
        e = EnergyModel(uav, 80.0)
        uav = UavConfig(energy_budget_kj=(2 * e.vertical_j + e.j_per_m * budget_m) / 1e3)
    return build_mission(rsrp, step_m=20.0, altitude_m=80.0, top_k_cells=3,
                         weights=Weights(0.04, 0.8, 0.16), start_m=(30.0, 10.0),
                         goal_m=((grid - 1.5) * 20, (grid - 0.5) * 20), uav=uav)


@pytest.mark.parametrize("state", ["position-cell", "position"])
def test_env_passes_the_gymnasium_checker(state):
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import uavho.gym
    env = gym.make(uavho.gym.ENV_ID, mission=_mission(0), state=state, render_mode="ansi")
    check_env(env.unwrapped)
    assert env.observation_space.n == 36 * (3 if state == "position-cell" else 1)
    assert env.action_space.n == 24
    obs, info = env.reset(seed=3)
    assert obs == env.unwrapped._obs(env.unwrapped.tables.start_p, 0) and info["rank"] == 0
    assert "U" in env.render()


def _core_random_episodes(mission, state, episodes, max_steps, seed):
    """Run the jitted core with ε = 1 (every action drawn from its RNG) and return its learning
    curve, the first RNG state (to replay the same actions) and the best reaching episode."""
    from uavho.rl import _kernels as K_
    from uavho.rl.train import AgentConfig, build_tables, episode_args, model_arrays, seed_rng
    t = build_tables(mission, state)
    rng = seed_rng(seed)
    s0 = int(rng[0])
    q = np.zeros(t.n_states * t.n_actions, np.float32)
    ret, steps = np.zeros(episodes), np.zeros(episodes, np.int64)
    reached = np.zeros(episodes, np.bool_)
    m1 = max_steps + 1
    scratch = [np.zeros(m1, np.int64) for _ in range(4)]
    best = np.array([-np.inf, 0.0, -1.0])
    cfg = AgentConfig(alpha=0.5, discount=1.0, epsilon=1.0, epsilon_min=1.0, epsilon_decay=0.0,
                      max_steps=max_steps, top_k=t.n_ranks, state=state,
                      replay="backward" if state == "position" else "sweep")
    K_.train_episodes(q, *episode_args(t, cfg, np.array([1.0])), episodes, rng, ret, steps,
                      reached, np.zeros(2, np.int64),
                      *scratch, best, False, np.zeros(m1, np.int64), np.zeros(m1), False,
                      *model_arrays(q.reshape(t.n_states, t.n_actions), t, False))
    return ret, steps, reached, s0, (scratch[2], scratch[3], best)


@pytest.mark.parametrize("state,seed,budget_m", [("position-cell", 1, None),
                                                  ("position", 2, None),
                                                  ("position-cell", 3, 300.0)])
def test_env_and_jitted_core_give_the_same_returns_on_the_same_actions(state, seed, budget_m):
    pytest.importorskip("gymnasium")
    from naive import XorShift64Star

    from uavho.gym import CargoUavEnv

    mission = _mission(seed, budget_m=budget_m)
    episodes, max_steps = 60, 40
    ret, steps, reached, s0, (best_p, best_k, best) = _core_random_episodes(
        mission, state, episodes, max_steps, seed)
    env = CargoUavEnv(mission, state=state, max_steps=max_steps)
    rng = XorShift64Star(s0)  # the core's action stream: one uniform, then the action
    paths = []
    for e in range(episodes):
        obs, info = env.reset()
        total, n, path = 0.0, 0, [(info["position"], info["rank"])]
        while True:
            assert rng.uniform() < 1.0
            a = rng.below(env.action_space.n)
            obs, r, terminated, truncated, info = env.step(a)
            total += r
            n += 1
            path.append((info["position"], info["rank"]))
            assert env.observation_space.contains(obs)
            if terminated or truncated:
                break
        assert total == ret[e] and n == steps[e] and terminated == reached[e], e
        assert truncated != terminated
        paths.append(path)
    assert reached.any() and not reached.all()  # both episode ends were exercised
    if budget_m is not None:  # truncated by energy, well before the step limit
        assert (steps[~reached] < max_steps).all()
    else:
        assert (steps[~reached] == max_steps).all()
    nb, eb = int(best[1]), int(best[2])
    grid = mission.grid_size
    core_path = [((int(p) // grid, int(p) % grid), int(k))
                 for p, k in zip(best_p[:nb], best_k[:nb])]
    assert paths[eb] == core_path  # and the very same trajectory


def test_env_info_matches_the_mission_tables():
    pytest.importorskip("gymnasium")
    from uavho.gym import CargoUavEnv
    from uavho.mission import MOVE_COST
    m = _mission(4)
    env = CargoUavEnv(m)
    _, info = env.reset()
    assert info["position"] == m.start and info["cell"] == m.top_ids[m.start + (0,)]
    w = m.weights
    # W (move 1) at i = 1 -> (0, 0); then W again: blocked at the border, pays the move, stays
    for a, pos, blocked in ((1 * 3 + 2, (0, 0), False), (1 * 3 + 2, (0, 0), True)):
        prev = info["cell"]
        _, r, term, trunc, info = env.step(a)
        cell = int(m.top_ids[pos + (2,)])
        rsrp = float(m.top_rsrp[pos + (2,)])
        assert info["position"] == pos and info["blocked"] == blocked and info["rank"] == 2
        assert info["cell"] == cell and info["rsrp_dbm"] == rsrp
        assert info["handoff"] == (cell != prev) and info["move"] == "W"
        expected = -w.w_en * MOVE_COST[1] - w.w_sig * (rsrp < m.threshold_dbm) \
            - w.w_ho * (cell != prev)
        assert r == pytest.approx(expected) and not (term or trunc)
        # flown: one step W (the blocked one flies none); charged to the budget: both
        assert info["path_length_m"] == m.step_m
        assert info["budget_length_m"] == pytest.approx(m.step_m * (2 if blocked else 1))
    env2 = CargoUavEnv(m, max_steps=1)
    env2.reset()
    assert env2.step(0)[3] is True
    with pytest.raises(RuntimeError, match="reset"):
        env2.step(0)
    with pytest.raises(ValueError):
        env.step(24)


def test_env_from_a_heatmap_file_and_the_id(tmp_path, tiny_toml, built):
    gym = pytest.importorskip("gymnasium")
    import uavho.gym  # noqa: F401
    store.write_heatmap(built, tmp_path / "b.h5")
    env = gym.make("uavho/CargoUav-v0", heatmap=str(tmp_path / "b.h5"), scenario=str(tiny_toml),
                   top_k=2)
    mission = env.unwrapped.mission
    assert mission.heatmap_key == built.key and mission.top_k == 2
    assert mission.start == (1, 1) and mission.goal == (18, 17)  # the tiny scenario's q_w, q_d
    for source in (str(tmp_path / "b.h5"), built):  # another altitude than the map's: refused
        with pytest.raises(ConfigError,
                           match=f"differs from the altitude of .*{built.altitude_m:g} m"):
            uavho.gym.CargoUavEnv(heatmap=source, scenario=str(tiny_toml),
                                  altitude_m=built.altitude_m + 40.0)
    assert uavho.gym.CargoUavEnv(heatmap=built, scenario=str(tiny_toml),
                                 altitude_m=built.altitude_m).mission.heatmap_key == built.key


def test_train_and_rollout_on_an_imported_map_with_an_origin(cli, tmp_path, built, tiny_toml):
    shifted = built.__class__(**{**built.__dict__, "x": built.x + 1000.0, "y": built.y + 500.0})
    interop.export_long_csv(shifted, tmp_path / "m.csv")
    assert run_import(cli, tmp_path / "m.csv", tmp_path / "imp.h5")[0] == 0
    args = ["train", "--weights", "0.025,0.9,0.075", "--heatmap", tmp_path / "imp.h5",
            "--scenario", tiny_toml, "--episodes", "300", "--start", "1030,530", "--goal",
            "1370,850"]
    code, _, err = cli(*args, "--out", tmp_path / "run.json", "--save-q", tmp_path / "q.h5")
    assert code == 0, err
    run = json.loads((tmp_path / "run.json").read_text())
    key = store.read_heatmap(tmp_path / "imp.h5").key
    assert run["config"]["heatmap_key"] == key and run["config"]["altitude_m"] == 80.0
    assert run["config"]["start"] == [1, 1] and run["config"]["goal"] == [18, 17]
    code, _, err = cli("rollout", tmp_path / "q.h5", "--out", tmp_path / "ro.json")
    assert code == 0, err
    assert json.loads((tmp_path / "ro.json").read_text())["trajectory"] == run["trajectory"]
    # the map moved: rollout says so, and --heatmap points it at the new place (same key)
    (tmp_path / "imp.h5").rename(tmp_path / "moved.h5")
    code, _, err = cli("rollout", tmp_path / "q.h5")
    assert code == 1 and "no longer there: give it with --heatmap FILE" in err
    code, _, err = cli("rollout", tmp_path / "q.h5", "--heatmap", tmp_path / "moved.h5",
                       "--out", tmp_path / "ro2.json")
    assert code == 0, err
    assert json.loads((tmp_path / "ro2.json").read_text())["trajectory"] == run["trajectory"]
    (tmp_path / "moved.h5").rename(tmp_path / "imp.h5")
    code, _, err = cli(*args, "--h", "40")
    assert code == 1 and "leave it out" in err


def test_a_cells_file_with_a_short_row_is_one_clear_error(tmp_path):
    np.save(tmp_path / "m.npy", holey(2))
    (tmp_path / "cells.csv").write_text("x_m,cell\n5\n")
    from uavho.errors import DataError
    with pytest.raises(DataError, match="line 2: no value in the .cell. column"):
        interop.import_heatmap(tmp_path / "m.npy", altitude_m=120, step_m=20,
                               cells=tmp_path / "cells.csv")


def test_a_semicolon_csv_and_an_off_grid_utm_point_are_named_as_they_are(tmp_path):
    """A CSV saved with ';' (as spreadsheets write it in many locales) is named as such, not as
    one lacking every column; a point off a UTM grid is named with all its digits, so that its
    row can be found; an unknown cell of a --cells file is named against the map's cells."""
    from uavho.errors import DataError
    rows = grid_rows(n=3, step=20.0, origin=(448000.1, 5650000.3))
    write_csv(tmp_path / "semi.csv", [";".join(map(str, r)).split(",") for r in rows],
              header="x_m;y_m;cell;rsrp_dbm")
    with pytest.raises(DataError, match="separated by ';', not by commas"):
        interop.import_heatmap(tmp_path / "semi.csv", altitude_m=80)
    rows[4] = (rows[4][0] + 3.0, *rows[4][1:])
    write_csv(tmp_path / "utm.csv", rows)
    with pytest.raises(DataError, match=r"point \(448013\.1, 5650050\.3\) is not on the"):
        interop.import_heatmap(tmp_path / "utm.csv", altitude_m=80, step_m=20)
    np.save(tmp_path / "m.npy", holey(2))
    (tmp_path / "cells.csv").write_text("cell,x_m\n10,5\n")
    with pytest.raises(DataError, match="cell '10' is not in the map .the map's cells: '0'"):
        interop.import_heatmap(tmp_path / "m.npy", altitude_m=120, step_m=20,
                               cells=tmp_path / "cells.csv")


GYM_FORK_SCRIPT = r"""
import sys, numba
import uavho.gym
from gymnasium.vector import AsyncVectorEnv
toml, cache, context = sys.argv[1:4]
def make():
    return uavho.gym.CargoUavEnv(scenario=toml, altitude_m=80.0, cache_dir=cache, top_k=2)
envs = AsyncVectorEnv([make, make], context=context)  # builds the map in this process first
try:
    numba.threading_layer()
    print("thread pool started")
except ValueError:
    pass
obs, _ = envs.reset(seed=0)
for _ in range(5):
    obs, rew, term, trunc, info = envs.step([1, 9])
envs.close()
print("ok", obs.tolist())
"""


@pytest.mark.parametrize("context", ["fork", "forkserver", "spawn"])
def test_async_vector_envs_work_with_every_start_method(tmp_path, tiny_toml, context):
    """Constructing the env (which builds a missing map) starts no OpenMP pool, so the vector
    env's workers can be forked."""
    out = subprocess.run([sys.executable, "-c", GYM_FORK_SCRIPT, str(tiny_toml),
                          str(tmp_path / "cache"), context], capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("ok"), out.stdout
    assert list((tmp_path / "cache").glob("*.h5")), "the map was built by the constructor"


def test_the_registered_spec_states_the_step_limit():
    gym = pytest.importorskip("gymnasium")
    import uavho.gym
    assert gym.spec(uavho.gym.ENV_ID).max_episode_steps == uavho.gym.DEFAULT_MAX_STEPS == 2000
    env = gym.make(uavho.gym.ENV_ID, mission=_mission(0), max_steps=7, max_episode_steps=7)
    env.reset(seed=0)
    for n in range(1, 8):
        *_, term, trunc, _ = env.step(0)  # east along the bottom row: never the goal
        assert trunc == (n == 7) and not term


@pytest.mark.parametrize("render_mode", ["rgb_array", None])
def test_feature_observations_for_function_approximators(render_mode):
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import uavho.gym
    m = _mission(1)
    env = gym.make(uavho.gym.ENV_ID, mission=m, observation="features", render_mode=render_mode)
    check_env(env.unwrapped, skip_render_check=render_mode is None)
    assert env.observation_space.shape == (5 + 9 * 3,)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    i, j = info["position"]
    span = m.grid_size - 1
    np.testing.assert_allclose(obs[:5], [i / span, j / span, (m.goal[0] - i) / span,
                                         (m.goal[1] - j) / span, 0.0], rtol=1e-6)
    here = np.clip((m.top_rsrp[i, j].astype(np.float64) - m.threshold_dbm) / 20.0, -1, 1)
    np.testing.assert_allclose(obs[5:8], here, rtol=1e-6)
    east = np.clip((m.top_rsrp[i + 1, j].astype(np.float64) - m.threshold_dbm) / 20, -1, 1)
    np.testing.assert_allclose(obs[8:11], east, rtol=1e-6)
    # the same rewards as the tabular env on the same actions
    tab = gym.make(uavho.gym.ENV_ID, mission=m)
    tab.reset(seed=0)
    for a in (12, 4, 0, 7, 23, 12):
        r1 = env.step(a)[1]
        r2 = tab.step(a)[1]
        assert r1 == r2


def test_rgb_array_draws_the_path_as_it_grows():
    gym = pytest.importorskip("gymnasium")
    import uavho.gym
    env = gym.make(uavho.gym.ENV_ID, mission=_mission(2), render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for a in (12, 12, 9):
        env.step(a)
    later = env.render()
    assert later.shape == first.shape and (later != first).any()
    env.close()


def test_human_mode_without_a_display_is_one_clear_error(monkeypatch):
    pytest.importorskip("gymnasium")
    import uavho.gym
    from uavho.errors import ConfigError
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ConfigError, match="needs a display"):
        uavho.gym.CargoUavEnv(mission=_mission(0), render_mode="human")


@pytest.mark.parametrize("action, ok", [(3, True), (np.int64(3), True), (np.array([3]), True),
                                        (np.array(3), True), (3.0, False), (True, False),
                                        ("3", False), (np.array([3.0]), False),
                                        (np.array([1, 2]), False), (24, False), (-1, False)])
def test_actions_are_integers_in_range(action, ok):
    pytest.importorskip("gymnasium")
    import uavho.gym
    env = uavho.gym.CargoUavEnv(mission=_mission(0))
    env.reset(seed=0)
    if ok:
        assert env.step(action)[4]["move"] == "W"  # a = m K + k with K = 3: move 1 (W), rank 0
    else:
        with pytest.raises(ValueError):
            env.step(action)


@pytest.mark.parametrize("case", ["plain", "holes", "labels", "spaces", "blank line", "short row",
                                  "bad number", "duplicate", "off grid", "empty cell"])
def test_the_fast_csv_path_gives_what_the_exact_one_gives(tmp_path, monkeypatch, case):
    """With pandas installed a long CSV is parsed by its C parser; every file either gives the
    very tensor the row-by-row path gives, or falls back to it for the exact message."""
    pytest.importorskip("pandas")
    rows = grid_rows(n=4, cells=(0, 1, 2))
    text = "x_m,y_m,cell,rsrp_dbm\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n"
    lines = text.splitlines()
    if case == "holes":
        lines = [ln if n % 5 else ln.rsplit(",", 1)[0] + "," for n, ln in enumerate(lines)]
        lines[0] = "x_m,y_m,cell,rsrp_dbm"
    elif case == "labels":
        lines = [lines[0]] + [ln.replace(",0,", ",PCI-7,").replace(",2,", ",10,")
                              for ln in lines[1:]]
    elif case == "spaces":
        lines = [" X_m , y_m,cell ,rsrp_dbm"] + [ln.replace(",1,", ", 1 ,") for ln in lines[1:]]
    elif case == "blank line":
        lines.insert(5, "")
    elif case == "short row":
        lines[7] = "10.0,10.0"
    elif case == "bad number":
        lines[9] = "10.0,abc,0,-70"
    elif case == "duplicate":
        lines.append(lines[3])
    elif case == "off grid":
        lines[4] = "13.0,10.0,1,-70"
    elif case == "empty cell":
        lines[6] = "10.0,30.0, ,-70"
    path = tmp_path / "m.csv"
    path.write_text("\n".join(lines) + "\n")

    def read():
        try:
            return interop.read_long_csv(path)
        except DataError as exc:
            return str(exc)
    fast = read()
    monkeypatch.setattr(interop, "_parse_csv_fast", lambda *a: None)
    exact = read()
    if isinstance(exact, str):
        assert fast == exact
    else:
        np.testing.assert_array_equal(fast[0], exact[0])
        assert fast[1:] == exact[1:]
    assert isinstance(exact, str) == (case in ("short row", "bad number", "duplicate",
                                               "off grid", "empty cell"))


def test_a_sweep_and_report_on_an_imported_map_with_unheard_cells(cli, tmp_path, built):
    """An imported map whose strongest cell is missing (NaN) on half the area, and whose cells
    CSV gives positions but no sites: the baselines never serve the unheard cell, Fig. 1 draws
    the threshold contour, one triangle per given position, and names the file."""
    rsrp = built.rsrp.copy()
    strongest = np.argmax(rsrp, axis=2)
    west = np.zeros(rsrp.shape[:2], bool)
    west[: rsrp.shape[0] // 2] = True
    rsrp[west & (strongest == 0), 0] = np.nan  # cell 0 unheard where it was the strongest
    np.save(tmp_path / "m.npy", rsrp)
    m = rsrp.shape[2]
    pos = [(50.0 + 60 * c, 50.0 + 40 * c) for c in range(m)]
    (tmp_path / "cells.csv").write_text("cell,x_m,y_m\n" + "".join(
        f"{c},{x},{y}\n" for c, (x, y) in enumerate(pos)))
    assert run_import(cli, tmp_path / "m.npy", tmp_path / "imp.h5", "--step", "20", "--cells",
                      tmp_path / "cells.csv")[0] == 0
    code, _, err = cli("sweep", "--heatmap", tmp_path / "imp.h5", "--algorithms",
                       "shortest,rsrp,optimal", "--associations", "strongest,a3", "--jobs", "1",
                       "--start", "30,30", "--goal", "370,350", "--out", tmp_path / "sw")
    assert code == 0, err
    for rec in (tmp_path / "sw" / "records").glob("*.json"):
        doc = json.loads(rec.read_text())
        traj, cells = np.asarray(doc["trajectory"]), np.asarray(doc["cells"])
        served = rsrp[traj[:, 0], traj[:, 1], cells]
        heard = ~np.isnan(rsrp[traj[:, 0], traj[:, 1]]).all(axis=1)
        assert not np.isnan(served[heard]).any(), doc["row"]["label"]
    from uavho.report import coverage_figure, load_heatmaps, load_sweep, write_report
    sweep = load_sweep(tmp_path / "sw")
    fig = coverage_figure(load_heatmaps(sweep), -65.0)
    ax = fig.axes[0]
    assert any(c.get_gid() == "threshold" for c in ax.collections)
    (sites,) = [ln for ln in ax.lines if ln.get_gid() == "sites"]
    assert sorted(zip(sites.get_xdata(), sites.get_ydata())) == sorted(pos)
    res = write_report(tmp_path / "sw")
    text = res.report.read_text()
    assert "heatmap file imp.h5" in text and "scenario leuven" not in text


def test_a_sweep_of_missions_on_an_imported_map_far_from_the_scenario_s_area(cli, tmp_path):
    """The missions give the warehouses and drop-offs: the scenario's defaults (outside this
    map) are not asked for (they were, and refused the sweep)."""
    np.save(tmp_path / "m.npy", holey(n=12, m=3))
    assert run_import(cli, tmp_path / "m.npy", tmp_path / "m.h5", "--step", "25", "--origin",
                      "1000,2000")[0] == 0
    code, _, err = cli("sweep", "--heatmap", tmp_path / "m.h5", "--missions", "3", "--algorithms",
                       "shortest,optimal", "--jobs", "1", "--no-report", "--out", tmp_path / "sw")
    assert code == 0, err
    rows = list(csv.DictReader(open(tmp_path / "sw" / "runs.csv")))
    assert len({(r["start_x"], r["start_y"]) for r in rows}) == 3
    assert all(1000 <= float(r["start_x"]) <= 1300 for r in rows)


@pytest.mark.parametrize("step,origin", [(0.3, (0.0, 0.0)), (7.3, (123.4, 0.0)),
                                         (20.0, (612345.0, 5643210.0)),
                                         (0.5, (612345.8372619381, 5643210.837261938)),
                                         (1.0, (612345.8372619381, 5643210.837261938))])
def test_an_imported_map_exported_and_imported_again_keeps_its_key(tmp_path, step, origin):
    """Its cell labels are written back, and the step and origin inferred from written
    coordinates do not take their floating-point rounding into the key."""
    n, labels = 6, [101, 102, 205]
    src = write_csv(tmp_path / "drive.csv", grid_rows(n, step, labels, origin))
    first = interop.import_heatmap(src, altitude_m=40.0)
    assert first.step_m == step
    assert tuple(first.attrs["origin_m"]) == pytest.approx(origin, abs=1e-9 * step)
    assert json.loads(first.attrs["cell_labels_json"]) == ["101", "102", "205"]
    interop.export_long_csv(first, tmp_path / "back.csv")
    again = interop.import_heatmap(tmp_path / "back.csv", altitude_m=40.0)
    assert again.key == first.key and again.step_m == step
    assert tuple(again.attrs["origin_m"]) == tuple(first.attrs["origin_m"])
    np.testing.assert_array_equal(again.x, first.x)
    np.testing.assert_array_equal(again.rsrp, first.rsrp)


def test_an_hdf5_file_that_is_no_map_is_named_for_what_it_is(cli, tmp_path):
    from uavho.rl.qfile import FORMAT as QTABLE
    from uavho.sweep.stats import RUNS_H5_FORMAT
    with h5py.File(tmp_path / "q.h5", "w") as f:
        f.attrs["format"] = QTABLE
        f.create_dataset("q", data=np.zeros((4, 6), np.float32))
    with h5py.File(tmp_path / "runs.h5", "w") as f:
        f.attrs["format"] = RUNS_H5_FORMAT
        f.create_dataset("x", data=np.zeros((4, 4, 4), np.float32))
    with h5py.File(tmp_path / "flat.h5", "w") as f:
        f.create_dataset("rsrp", data=np.zeros((4, 4), np.float32))
    for name, needle in (("q.h5", "is a uavho Q-table (format 'uavho.qtable'), not a radio map"),
                         ("runs.h5", "is a sweep's runs.h5 (format 'uavho.sweep-runs'), not a"),
                         ("flat.h5", "holds no three-dimensional dataset (it holds: 'rsrp'); a "
                                     "radio map is an (x, y, cell) array")):
        code, _, err = run_import(cli, tmp_path / name, tmp_path / "out.h5")
        assert code == 1 and needle in " ".join(err.split()) and err.count("\n") == 1, err
        assert "--dataset" not in err and "choose one" not in err
    assert not (tmp_path / "out.h5").exists()
