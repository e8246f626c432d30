"""Files uavho did not write: they read nothing but themselves, are bounded before they are read,
never echo their content in an error, and no output destroys an input or a non-regular file."""

from __future__ import annotations

import os
import re
import stat
import zipfile

import h5py
import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho import interop, store
from uavho.config import load_scenario, scenario_from_dict
from uavho.errors import ConfigError, DataError
from uavho.files import atomic_path, write_text
from uavho.inputs import MAX_MAP_VALUES, brief, shown
from uavho.radio.builder import build_heatmap
from uavho.radio.city import load_raster
from uavho.rl import qfile
from uavho.sweep.missions import read_missions

SECRET = "root:$6$s3cr3t-hash-of-the-password:19000:0:99999:7:::"


@pytest.fixture(scope="module")
def built():
    return build_heatmap(scenario_from_dict(small_scenario_dict()), 80.0)


@pytest.fixture
def secret(tmp_path):
    """A file standing for /etc/passwd or /etc/shadow: its content must never surface."""
    p = tmp_path / "shadow"
    p.write_text(SECRET * 40 + "\n")
    return p


@pytest.fixture
def heatmap_file(tmp_path, built):
    return store.write_heatmap(built, tmp_path / "m.h5")


# =========================================================================== other files


def _external_storage(path, name, secret, shape=(20, 20, 5)):
    with h5py.File(path, "a") as f:
        if name in f:
            del f[name]
        n = int(np.prod(shape)) * 4
        f.create_dataset(name, shape=shape, dtype="f4", external=[(str(secret), 0, n)])


def _external_link(path, name, target, target_name="data"):
    with h5py.File(target, "a") as t:
        if target_name not in t:
            t[target_name] = np.full((20, 20, 5), -70.0, np.float32)
    with h5py.File(path, "a") as f:
        if name in f:
            del f[name]
        f[name] = h5py.ExternalLink(str(target), "/" + target_name)


def _virtual(path, name, target, target_name="data"):
    with h5py.File(target, "a") as t:
        if target_name not in t:
            t[target_name] = np.full((20, 20, 5), -70.0, np.float32)
    lay = h5py.VirtualLayout(shape=(20, 20, 5), dtype="f4")
    lay[:] = h5py.VirtualSource(str(target), target_name, shape=(20, 20, 5))
    with h5py.File(path, "a") as f:
        if name in f:
            del f[name]
        f.create_virtual_dataset(name, lay)


KINDS = {"external storage": (_external_storage, "external files"),
         "external link": (_external_link, "external link"),
         "virtual dataset": (_virtual, "virtual dataset")}


def _plant(kind, path, name, secret, tmp_path):
    make, _ = KINDS[kind]
    if kind == "external storage":
        make(path, name, secret)
    else:
        make(path, name, tmp_path / "other.h5")


@pytest.mark.parametrize("kind", list(KINDS))
def test_an_imported_hdf5_file_reads_nothing_else(tmp_path, secret, kind):
    src = tmp_path / "in.h5"
    _plant(kind, src, "rsrp", secret, tmp_path)
    with pytest.raises(DataError, match=KINDS[kind][1]) as exc:
        interop.import_heatmap(src, altitude_m=80.0, step_m=20.0, dataset="rsrp")
    assert "s3cr3t" not in str(exc.value)


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("where", ["rsrp", "cells/x", "unused"])
def test_a_heatmap_file_reads_nothing_else(tmp_path, heatmap_file, secret, kind, where):
    """Wherever it sits in the tree, used or not, before any other check."""
    _plant(kind, heatmap_file, where, secret, tmp_path)
    with pytest.raises(DataError, match=KINDS[kind][1]):
        store.read_heatmap(heatmap_file)


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_q_table_and_a_raster_read_nothing_else(tmp_path, secret, kind):
    q = qfile.save_q(tmp_path / "q.h5", np.zeros((800, 16), np.float32),
                     {"agent": {"top_k": 2}})
    _plant(kind, q, "q", secret, tmp_path)
    with pytest.raises(DataError, match=KINDS[kind][1]):
        qfile.load_q(q)
    r = tmp_path / "city.h5"
    _plant(kind, r, "buildings", secret, tmp_path)
    with pytest.raises(DataError, match=KINDS[kind][1]):
        load_raster(r, 400.0, 20.0)


def test_the_cli_refuses_them_with_one_line(cli, tmp_path, heatmap_file, secret):
    src = tmp_path / "in.h5"
    _external_storage(src, "rsrp", secret)
    code, out, err = cli("import-heatmap", src, "--h", "80", "--step", "20", "--out",
                         tmp_path / "out.h5")
    assert code == 1 and err.count("\n") == 1 and "external files" in err
    assert not (tmp_path / "out.h5").exists()
    _external_link(heatmap_file, "rsrp", tmp_path / "other.h5")
    code, out, err = cli("plan", "--algorithm", "shortest", "--heatmap", heatmap_file)
    assert code == 1 and err.count("\n") == 1 and "external link" in err


# =========================================================================== messages


def test_an_error_never_echoes_the_refused_file(tmp_path, secret):
    link = tmp_path / "data.csv"
    link.symlink_to(secret)
    with pytest.raises(DataError) as exc:
        interop.import_heatmap(link, altitude_m=80.0)
    assert "s3cr3t" not in str(exc.value) and "99999" not in str(exc.value)
    assert "(not shown)" in str(exc.value)
    (tmp_path / "bad.csv").write_text(f"x_m,y_m,cell,rsrp_dbm\n{SECRET},5,0,-70\n")
    with pytest.raises(DataError) as exc:
        interop.import_heatmap(tmp_path / "bad.csv", altitude_m=80.0)
    assert "s3cr3t" not in str(exc.value) and "line 2" in str(exc.value)
    # an ordinary header and value are still shown, to help
    (tmp_path / "typo.csv").write_text("x_m,y_m,cel,rsrp_dbm\n5,5,0,-70\n")
    with pytest.raises(DataError, match="'cel'"):
        interop.import_heatmap(tmp_path / "typo.csv", altitude_m=80.0)


def test_a_file_of_many_arrays_gives_a_short_message(tmp_path):
    with zipfile.ZipFile(tmp_path / "many.npz", "w") as z:
        for n in range(20_000):
            z.writestr(f"{'a' * 40}{n}.npy", b"")
    with pytest.raises(Exception) as exc:
        interop.import_heatmap(tmp_path / "many.npz", altitude_m=80.0, step_m=20.0)
    assert "20000 arrays" in str(exc.value) and len(str(exc.value)) < 600


def test_shown_and_brief():
    assert shown("x_m") == "'x_m'" and shown("-70.5") == "'-70.5'"
    assert shown(SECRET) == "(not shown)" and shown("a" * 33) == "(not shown)"
    assert shown("") == "(not shown)" and shown("a\x00b") == "(not shown)"
    assert brief("a\nb\tc") == "a b c" and len(brief("x" * 1000)) == 160


# =========================================================================== not regular files


@pytest.mark.parametrize("reader", ["import", "heatmap", "qtable", "missions", "raster",
                                    "scenario"])
def test_a_fifo_or_a_device_is_refused_without_reading(tmp_path, reader):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    calls = {"import": lambda p: interop.import_heatmap(p, altitude_m=80.0, step_m=20.0),
             "heatmap": store.read_heatmap, "qtable": qfile.load_q, "missions": read_missions,
             "raster": lambda p: load_raster(p, 400.0, 20.0),
             "scenario": lambda p: load_scenario(str(p))}
    suffix = {"import": ".npy", "heatmap": ".h5", "qtable": ".h5", "missions": ".csv",
              "raster": ".npy", "scenario": ".toml"}[reader]
    for target, kind in ((fifo, "FIFO"), ("/dev/zero", "device")):
        link = tmp_path / f"in{suffix}"
        link.unlink(missing_ok=True)
        link.symlink_to(target)
        with pytest.raises(Exception, match=kind) as exc:  # a hang would never get here
            calls[reader](link)
        assert "regular" in str(exc.value)


# =========================================================================== bounded


def test_a_fill_value_file_declaring_gigabytes_is_refused_before_reading(tmp_path):
    with h5py.File(tmp_path / "fill.h5", "w") as f:
        f.create_dataset("rsrp", shape=(20_000, 20_000, 3), dtype="f4", chunks=(100, 100, 1),
                         fillvalue=-70.0)
    assert (tmp_path / "fill.h5").stat().st_size < 10_000
    with pytest.raises(DataError, match="at most 4096 grid points"):
        interop.import_heatmap(tmp_path / "fill.h5", altitude_m=80.0, step_m=20.0)
    with h5py.File(tmp_path / "cube.h5", "w") as f:  # within the per-side bound, over the total
        f.create_dataset("rsrp", shape=(4096, 4096, 64), dtype="f4", chunks=(64, 64, 1))
    with pytest.raises(DataError, match="at most"):
        interop.import_heatmap(tmp_path / "cube.h5", altitude_m=80.0, step_m=20.0)


def test_an_npz_whose_header_declares_gigabytes_is_refused_before_unpacking(tmp_path):
    import io
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, {"descr": "<f4", "fortran_order": False,
                                                "shape": (3000, 3000, 100)})
    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("rsrp.npy", "w", force_zip64=True) as f:
            f.write(head.getvalue())
            for _ in range(64):
                f.write(b"\0" * (1 << 20))
    assert (tmp_path / "bomb.npz").stat().st_size < 1 << 20
    with pytest.raises(DataError, match=re.escape(f"at most {MAX_MAP_VALUES:.3g}")):
        interop.import_heatmap(tmp_path / "bomb.npz", altitude_m=80.0, step_m=20.0)
    np.lib.format.write_array_header_1_0(open(tmp_path / "big.npy", "wb"), {  # noqa: SIM115
        "descr": "<f8", "fortran_order": False, "shape": (100_000, 100_000, 3)})
    with pytest.raises(DataError, match="at most 4096 grid points"):
        interop.import_heatmap(tmp_path / "big.npy", altitude_m=80.0, step_m=20.0)


def test_a_three_row_csv_implying_a_huge_grid_is_refused(tmp_path):
    (tmp_path / "long.csv").write_text("x_m,y_m,cell,rsrp_dbm\n10,10,0,-70\n926790,10,0,-70\n"
                                       "10,926790,0,-70\n")
    with pytest.raises(DataError, match="46340 points per side"):
        interop.import_heatmap(tmp_path / "long.csv", altitude_m=80.0, step_m=20.0)


def test_a_q_table_of_the_wrong_size_is_refused_before_it_is_read(tmp_path, monkeypatch):
    q = qfile.save_q(tmp_path / "q.h5", np.zeros((10, 16), np.float32), {"agent": {"top_k": 2}})
    with pytest.raises(DataError, match="holds 10 states; its mission has 800"):
        qfile.load_q(q, expect_rows=800)
    with h5py.File(tmp_path / "huge.h5", "w") as f:
        f.create_dataset("q", shape=(2**40, 16), dtype="f4", chunks=(1024, 16))
        f.attrs["format"] = qfile.FORMAT
        f.attrs["format_version"] = qfile.FORMAT_VERSION
        f.attrs["config_json"] = '{"agent": {"top_k": 2}}'
    with pytest.raises(DataError, match="GiB"):
        qfile.load_q(tmp_path / "huge.h5")
    for bad in ('{"agent": []}', '[1, 2]', '{"agent": {"top_k": "2"}}', "[" * 100_000,
                '{"agent": {"alpha": 7}}'):
        with h5py.File(tmp_path / "huge.h5", "a") as f:
            f.attrs["config_json"] = bad
        with pytest.raises(DataError):
            qfile.read_q_config(tmp_path / "huge.h5")


def test_a_heatmap_declaring_a_huge_grid_is_refused_before_its_tensors_are_read(
        tmp_path, heatmap_file):
    with h5py.File(heatmap_file, "a") as f:
        for name in ("x", "y"):
            del f[name]
            f[name] = np.arange(5000) * 20.0 + 10.0
    with pytest.raises(DataError, match="5000 grid points per side"):
        store.read_heatmap(heatmap_file)


# =========================================================================== whole validation


def _mutate(path, change):
    with h5py.File(path, "a") as f:
        change(f)


def _set_attr(name, value):
    return lambda f: f.attrs.__setitem__(name, value)


def _replace(name, fn):
    def change(f):
        a = fn(f[name][()])
        del f[name]
        f[name] = a
    return change


def _flip_x0(x):
    x = x.copy()
    x[0] = x[1] + 5
    return x


@pytest.mark.parametrize("change, needle", [
    (_set_attr("altitude_m", float("nan")), "altitude_m"),
    (_set_attr("altitude_m", 1e9), "altitude_m"),
    (_set_attr("altitude_m", "80"), "altitude_m"),
    (_set_attr("step_m", 0.0), "step_m"),
    (_set_attr("step_m", 25.0), "increasing by step_m"),
    (_set_attr("los_mode", "magic"), "los_mode"),
    (_replace("x", _flip_x0), "increasing by step_m"),
    (_replace("y", lambda y: y * np.nan), "increasing by step_m"),
    (_replace("shadow_db", lambda s: s * np.nan), "shadow_db"),
    (_replace("cells/x", lambda c: c + np.inf), "cells/x"),
    (_replace("cells/site", lambda c: c - 5), "cells/site"),
    (_replace("los", lambda a: a.astype(np.float32)), "los"),
    (_replace("x", lambda x: x.astype("S8")), "x"),
    # in range, but not the configuration's that the key is the digest of
    (_set_attr("altitude_m", 300.0), "attrs.altitude_m = 300.0 is not the 80.0 of its conf"),
    (_set_attr("los_mode", "expected"), "attrs.los_mode = expected is not the geometric"),
])
def test_every_field_a_computation_uses_is_checked(heatmap_file, change, needle):
    _mutate(heatmap_file, change)
    with pytest.raises(DataError, match=needle):
        store.read_heatmap(heatmap_file)


def test_an_imported_map_shifted_off_its_recorded_origin_is_refused(cli, tmp_path):
    np.save(tmp_path / "m.npy", np.full((4, 4, 2), -70.0, np.float32))
    out = tmp_path / "imp.h5"
    assert cli("import-heatmap", tmp_path / "m.npy", "--h", "80", "--step", "20", "--origin",
               "100,-40", "--out", out)[0] == 0
    assert store.read_heatmap(out).x[0] == 110.0
    _mutate(out, _replace("x", lambda x: x + 20.0))
    _mutate(out, _replace("y", lambda y: y + 20.0))
    with pytest.raises(DataError, match="do not start half a step from the origin"):
        store.read_heatmap(out)


def test_an_infinite_rsrp_is_refused_through_heatmap_as_on_import(tmp_path, built):
    bad = built.rsrp.copy()
    bad[0, 0, 0] = np.inf
    hm = built.__class__(**{**built.__dict__, "rsrp": bad})
    p = store.write_heatmap(hm, tmp_path / "inf.h5")
    with pytest.raises(DataError, match="infinite"):
        store.read_heatmap(p)
    np.save(tmp_path / "inf.npy", bad)
    with pytest.raises(DataError, match=r"\+inf"):
        interop.import_heatmap(tmp_path / "inf.npy", altitude_m=80.0, step_m=20.0)


def test_a_valid_file_still_reads(heatmap_file, built):
    hm = store.read_heatmap(heatmap_file)
    np.testing.assert_array_equal(hm.rsrp, built.rsrp)
    imported = interop.import_heatmap(_npy(heatmap_file.parent, built.rsrp), altitude_m=80.0,
                                      step_m=20.0)
    p = store.write_heatmap(imported, heatmap_file.parent / "imp.h5")
    assert store.read_heatmap(p).key == imported.key


def _npy(folder, a):
    np.save(folder / "a.npy", a)
    return folder / "a.npy"


# =========================================================================== outputs


def test_an_output_never_replaces_a_fifo_a_device_or_a_folder(cli, tmp_path, heatmap_file):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for target in (fifo, tmp_path):
        with pytest.raises(FileExistsError), atomic_path(target):
            pass
        code, _, err = cli("plan", "--algorithm", "shortest", "--heatmap", heatmap_file,
                           "--out", target)
        assert code == 1 and err.count("\n") == 1
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    # a symlink is replaced itself; its target stays as it was
    (tmp_path / "keep.txt").write_text("keep")
    (tmp_path / "ln.json").symlink_to(tmp_path / "keep.txt")
    write_text(tmp_path / "ln.json", "new")
    assert (tmp_path / "keep.txt").read_text() == "keep"
    assert not (tmp_path / "ln.json").is_symlink()


@pytest.mark.parametrize("case", ["plan heatmap", "plan scenario", "train save-q",
                                  "train out", "rollout", "hard link", "import"])
def test_an_output_that_is_an_input_is_refused_before_anything_runs(cli, tmp_path, heatmap_file,
                                                                     case):
    toml = write_scenario_toml(tmp_path / "s.toml", small_scenario_dict())
    q = qfile.save_q(tmp_path / "q.h5", np.zeros((10, 16), np.float32), {"agent": {"top_k": 2}})
    os.link(heatmap_file, tmp_path / "hard.h5")
    args = {"plan heatmap": ("plan", "--algorithm", "shortest", "--heatmap", heatmap_file,
                             "--out", heatmap_file),
            "plan scenario": ("plan", "--algorithm", "shortest", "--scenario", toml, "--h", "80",
                              "--out", toml),
            "train save-q": ("train", "--heatmap", heatmap_file, "--save-q", heatmap_file),
            "train out": ("train", "--scenario", toml, "--h", "80", "--out", toml),
            "rollout": ("rollout", q, "--out", q),
            "hard link": ("plan", "--algorithm", "shortest", "--heatmap", heatmap_file,
                          "--out", tmp_path / "hard.h5"),
            "import": ("import-heatmap", tmp_path / "hard.h5", "--h", "80", "--step", "20",
                       "--out", heatmap_file)}[case]
    before = {p: p.read_bytes() for p in (heatmap_file, toml, q)}
    code, _, err = cli(*args)
    assert code == 1 and err.count("\n") == 1 and "input" in err, err
    assert all(p.read_bytes() == b for p, b in before.items())


# =========================================================================== fuzz

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from uavho.errors import UavhoError  # noqa: E402

_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**62, 2**62),
                    st.text(st.characters(blacklist_characters="\x00"), max_size=12),
                    st.binary(max_size=12).filter(lambda b: b"\x00" not in b),
                    st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=4).map(np.array))
_NAMES = ["rsrp", "los", "shadow_db", "x", "y", "cells/x", "cells/site", "cells/tilt_deg"]
_DTYPES = ["f4", "f8", "i8", "u1", "S4", "?", "c8"]
FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(data=st.data())
def test_fuzzed_heatmap_files_fail_with_one_clear_error(tmp_path, built, data):
    path = tmp_path / "fuzz.h5"
    store.write_heatmap(built, path)
    with h5py.File(path, "a") as f:
        for _ in range(data.draw(st.integers(1, 3))):
            op = data.draw(st.sampled_from(["attr", "dataset", "delete", "link"]))
            name = data.draw(st.sampled_from(_NAMES))
            if op == "attr":
                key = data.draw(st.sampled_from(["altitude_m", "step_m", "los_mode", "key",
                                                 "format_version", "config_json", "scenario"]))
                f.attrs[key] = data.draw(_VALUES)
            elif op == "dataset" or op == "delete":
                if name in f:
                    del f[name]
                if op == "dataset":
                    shape = tuple(data.draw(st.lists(st.integers(0, 21), max_size=3)))
                    f.create_dataset(name, shape=shape, dtype=data.draw(st.sampled_from(_DTYPES)))
            else:
                kind = data.draw(st.sampled_from(["soft", "soft-dangling", "hard", "external"]))
                if name in f:
                    del f[name]
                if kind == "soft":
                    f[name] = h5py.SoftLink("/rsrp" if name != "rsrp" else "/los")
                elif kind == "soft-dangling":
                    f[name] = h5py.SoftLink("/nowhere")
                elif kind == "hard":
                    f[name] = f["cells"] if "cells" in f and name != "cells/x" else np.zeros(3)
                else:
                    f[name] = h5py.ExternalLink(str(path), "/x")
    try:
        hm = store.read_heatmap(path)
    except DataError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600
    else:  # what is accepted is a whole, valid map
        store.check_heatmap_fields(hm, "accepted")
        assert hm.rsrp.shape == (len(hm.x), len(hm.y), len(hm.cells["site"]))


@FUZZ
@given(descr=st.sampled_from(["<f4", "<f8", "<i8", "|u1", "|b1", "<c8", "<U3", "|V8", "|S2"]),
       shape=st.lists(st.one_of(st.integers(0, 12), st.integers(2**20, 2**40)), max_size=4),
       fortran=st.booleans(), tail=st.binary(max_size=4000))
def test_fuzzed_npy_headers_fail_with_one_clear_error(tmp_path, descr, shape, fortran, tail):
    path = tmp_path / "fuzz.npy"
    with open(path, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": fortran,
                                                 "shape": tuple(shape)})
        f.write(tail)
    try:
        hm = interop.import_heatmap(path, altitude_m=80.0, step_m=20.0)
    except UavhoError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600
    else:
        assert hm.rsrp.dtype == np.float32 and hm.rsrp.ndim == 3


@FUZZ
@given(body=st.text(alphabet="0123456789.,-+e\n\"xy_mcelrsdbn ", max_size=300),
       header=st.sampled_from(["x_m,y_m,cell,rsrp_dbm\n", "x_m,y_m,cell\n", ""]))
def test_fuzzed_csv_files_fail_with_one_clear_error(tmp_path, body, header):
    path = tmp_path / "fuzz.csv"
    path.write_text(header + body)
    try:
        hm = interop.import_heatmap(path, altitude_m=80.0)
    except UavhoError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600
    else:
        assert hm.rsrp.shape[0] == hm.rsrp.shape[1] >= 2


@pytest.mark.parametrize("change", [
    {"scenario": ["leuven"]}, {"scenario": {"a": 1}}, {"step_m": "20"}, {"start": "1,1"},
    {"start": [1]}, {"goal": None}, {"top_k": "2"}, {"altitude_m": [80]}, {"w_en": "x"},
])
def test_a_q_table_whose_stored_settings_have_the_wrong_types_is_one_line(tmp_path, change):
    toml = write_scenario_toml(tmp_path / "s.toml", small_scenario_dict())
    config = {"agent": {"top_k": 2}, "scenario": str(toml), "scenario_file": str(toml),
              "los_mode": "geometric", "altitude_m": 80.0, "threshold_dbm": -65.0,
              "w_en": 0.025, "w_sig": 0.9, "w_ho": 0.075, "top_k": 2, "start": [1, 1],
              "goal": [18, 17], "step_m": 20.0}
    hm, _ = store.load_or_build(load_scenario(str(toml)), 80.0, cache_dir=tmp_path / "cache")
    config["heatmap_key"] = hm.key  # the right map: only the changed setting is wrong
    qfile.problem_of(dict(config), tmp_path / "q.h5", cache_dir=tmp_path / "cache")  # valid
    config.update(change)
    if "scenario" in change:
        config.pop("scenario_file")
    with pytest.raises((DataError, ConfigError)) as exc:
        qfile.problem_of(config, tmp_path / "q.h5", cache_dir=tmp_path / "cache")
    assert "\n" not in str(exc.value)
