"""Files uavho writes, read by tools nobody here wrote: h5dump (HDF5's own), xarray through
h5netcdf; and the older layout still read."""

from __future__ import annotations

import json
import shutil
import subprocess

import h5py
import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho import store
from uavho.config import scenario_from_dict
from uavho.errors import DataError
from uavho.heatmap import CELL_FIELDS, DATASET_INFO, FORMAT_VERSION
from uavho.radio.builder import build_heatmap
from uavho.rl import qfile
from uavho.sweep import SweepConfig, run_sweep


@pytest.fixture(scope="module")
def built():
    return build_heatmap(scenario_from_dict(small_scenario_dict()), 80.0)


@pytest.fixture
def path(tmp_path, built):
    return store.write_heatmap(built, tmp_path / "m.h5")


def test_tensors_use_a_filter_every_hdf5_build_has(path):
    with h5py.File(path) as f:
        assert f.attrs["format_version"] == FORMAT_VERSION == 2
        for name in ("rsrp", "los", "shadow_db"):
            assert f[name].compression == "gzip", name
        for name, (units, text) in DATASET_INFO.items():
            assert f[name].attrs["units"] == units and f[name].attrs["description"] == text


def test_the_azimuth_is_counter_clockwise_from_east_as_its_description_says():
    """A sector at azimuth 90 degrees points north (+y): its RSRP 100 m north of the site beats
    that 100 m east, south and west; the file's description says the same."""
    d = small_scenario_dict(shadowing={"enabled": False})
    d["sites"] = [{"name": "A", "x_m": 210.0, "y_m": 210.0, "height_m": 25.0,
                   "azimuths_deg": [90.0]}]
    hm = build_heatmap(scenario_from_dict(d), 40.0, los_mode="expected")  # no buildings' luck
    i0 = j0 = 10  # the grid point at the site (centres at 10 + 20 k m)
    north, east = hm.rsrp[i0, j0 + 5, 0], hm.rsrp[i0 + 5, j0, 0]
    south, west = hm.rsrp[i0, j0 - 5, 0], hm.rsrp[i0 - 5, j0, 0]
    assert north > max(east, south, west) + 3.0
    assert "counter-clockwise from east" in DATASET_INFO["cells/azimuth_deg"][1]


def test_xarray_sees_rsrp_over_x_y_cell_with_coordinates_and_units(path, built):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds["rsrp"].dims == ("x", "y", "cell")
        assert ds["los"].dims == ds["shadow_db"].dims == ("x", "y", "cell")
        np.testing.assert_array_equal(ds["x"].values, built.x)
        np.testing.assert_array_equal(ds["y"].values, built.y)
        np.testing.assert_array_equal(ds["cell"].values, np.arange(built.n_cells))
        assert ds["x"].attrs["units"] == "m" and ds["rsrp"].attrs["units"] == "dBm"
        np.testing.assert_array_equal(ds["rsrp"].values, built.rsrp)
        # a point by its coordinates, as a data scientist would pick it
        v = ds["rsrp"].sel(x=built.x[3], y=built.y[5], cell=2).item()
        assert v == built.rsrp[3, 5, 2]
    with xr.open_dataset(path, engine="h5netcdf", group="cells") as cells:
        assert set(cells.data_vars) == set(CELL_FIELDS)
        np.testing.assert_array_equal(cells["tilt_deg"].values, built.cells["tilt_deg"])
        assert cells["tilt_deg"].attrs["units"] == "degree"


@pytest.mark.skipif(shutil.which("h5dump") is None, reason="h5dump (Debian: hdf5-tools) is not "
                    "installed")
def test_h5dump_prints_the_tensor(path, built):
    out = subprocess.run(["h5dump", "-d", "/rsrp", "-s", "0,0,0", "-c", "1,1,3", str(path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    data = out.stdout.split("DATA {", 1)[1].split("}", 1)[0]
    values = [float(v) for v in data.split(":", 1)[1].replace(",", " ").split()]
    np.testing.assert_allclose(values, built.rsrp[0, 0, :3], rtol=1e-5)
    out = subprocess.run(["h5dump", "-A", "-d", "/x", str(path)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and '"units"' in out.stdout and '"m"' in out.stdout


def _write_v1(hm, path):
    """The layout version 1 wrote: LZF, no dimension scales, no units but rsrp's."""
    with h5py.File(path, "w") as f:
        for name in ("rsrp", "los", "shadow_db"):
            f.create_dataset(name, data=getattr(hm, name), chunks=True, compression="lzf")
        f["x"], f["y"] = hm.x, hm.y
        for name in CELL_FIELDS:
            f[f"cells/{name}"] = hm.cells[name]
        for k, v in hm.attrs.items():
            f.attrs[k] = v
        f.attrs["format_version"] = 1
        f.attrs["rsrp_sha256"] = store._digest(hm.rsrp)
        f["rsrp"].attrs["units"] = "dBm"


def test_version_1_files_are_still_read_with_the_same_key(tmp_path, built):
    _write_v1(built, tmp_path / "v1.h5")
    old = store.read_heatmap(tmp_path / "v1.h5", expect_key=built.key)
    np.testing.assert_array_equal(old.rsrp, built.rsrp)
    assert old.key == built.key  # a new layout keeps every key: caches and sweeps stay valid
    with h5py.File(tmp_path / "v1.h5", "a") as f:
        f.attrs["format_version"] = 3
    with pytest.raises(DataError, match="reads versions 1, 2"):
        store.read_heatmap(tmp_path / "v1.h5")


def test_q_tables_use_gzip_and_version_1_still_reads(tmp_path):
    q = np.arange(32, dtype=np.float32).reshape(2, 16)
    p = qfile.save_q(tmp_path / "q.h5", q, {"agent": {"top_k": 2}})
    with h5py.File(p) as f:
        assert f["q"].compression == "gzip" and f.attrs["format_version"] == 2
    with h5py.File(tmp_path / "q1.h5", "w") as f:
        f.create_dataset("q", data=q, compression="lzf", chunks=True)
        f.attrs["format"], f.attrs["format_version"] = qfile.FORMAT, 1
        f.attrs["config_json"] = json.dumps({"agent": {"top_k": 2}})
    got, agent, _ = qfile.load_q(tmp_path / "q1.h5")
    np.testing.assert_array_equal(got, q)
    assert agent.top_k == 2


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs_h5")
    toml = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    cfg = SweepConfig(scenario=str(toml), altitudes_m=(80.0,), seeds=(0, 1), episodes=300,
                      algorithms=("shortest", "qlearning"))
    run_sweep(cfg, base / "sweep", jobs=1, cache_dir=base / "cache")
    return base / "sweep"


def test_runs_h5_is_three_tables_a_data_scientist_loads_in_one_line(tiny_sweep):
    import csv
    xr = pytest.importorskip("xarray")
    path = tiny_sweep / "runs.h5"
    runs = xr.open_dataset(path, group="runs", engine="h5netcdf").to_dataframe()
    with open(tiny_sweep / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(runs) == len(rows) == 6  # Sh. Path and 2 seeds of Q-learning, 2 weight sets
    by_id = {r["run_id"]: r for r in rows}
    assert set(runs["run_id"]) == set(by_id)
    assert runs["handoffs"].dtype == np.int64 and runs["altitude_m"].dtype == np.float64
    for _, r in runs.iterrows():
        c = by_id[r["run_id"]]
        assert r["handoffs"] == int(c["handoffs"]) and r["label"] == c["label"]
        assert r["reached"] == (c["reached"] == "True")
        assert r["seed"] == (-1 if c["seed"] == "none" else int(c["seed"]))
        assert r["energy_kj"] == pytest.approx(float(c["energy_kj"]))
    assert {r["seed"] for r in rows} == {"none", "0", "1"}  # an integer column, "none" explicit
    wp = xr.open_dataset(path, group="waypoints", engine="h5netcdf").to_dataframe()
    recs = {json.loads(p.read_text())["run_id"]: json.loads(p.read_text())
            for p in (tiny_sweep / "records").glob("*.json")}
    for n, r in runs.iterrows():
        mine = wp[wp["run"] == n].sort_values("t")
        rec = recs[r["run_id"]]
        np.testing.assert_array_equal(mine[["i", "j"]].to_numpy(), rec["trajectory"])
        np.testing.assert_array_equal(mine["cell"].to_numpy(), rec["cells"])
        assert (mine["x_m"].iloc[0], mine["y_m"].iloc[0]) == (r["start_x"], r["start_y"])
    ep = xr.open_dataset(path, group="episodes", engine="h5netcdf").to_dataframe()
    q = runs[runs["algorithm"] == "qlearning"]
    assert set(ep["run"]) == set(q.index)
    for n, r in q.iterrows():
        assert (ep["run"] == n).sum() == r["episodes"]
    with h5py.File(path) as f:
        assert f.attrs["format"] == "uavho.sweep-runs" and f.attrs["format_version"] == 2
        assert f["runs/energy_kj"].attrs["units"] == "kJ"
        assert f["waypoints/x_m"].attrs["units"] == "m"
