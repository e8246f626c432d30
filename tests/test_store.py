"""The HDF5 heatmap cache: hits, misses, damaged files, interrupted writes, concurrent builders."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import dead_pid, small_scenario_dict

from uavho.config import scenario_from_dict
from uavho.errors import CacheError, ConfigError, DataError
from uavho.files import _host, write_text
from uavho.radio.builder import heatmap_identity
from uavho.store import (
    FORMAT_VERSION,
    heatmap_filename,
    load_or_build,
    read_heatmap,
    resolve_cache_dir,
    sharing,
    write_heatmap,
)

ROOT = Path(__file__).resolve().parent.parent


def _files(folder):
    return sorted(p.name for p in Path(folder).iterdir()) if Path(folder).exists() else []


def test_a_relative_cache_folder_is_the_one_it_names_when_read(small_scenario, tmp_path,
                                                               monkeypatch):
    """A map's path goes into records, JSON outputs and Dask runs (which start in other
    folders): a relative UAVHO_CACHE_DIR or cache_dir is made absolute, symbolic links kept."""
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("UAVHO_CACHE_DIR", "link/cache")
    assert resolve_cache_dir() == tmp_path / "link" / "cache"
    assert resolve_cache_dir("other") == tmp_path / "other"
    hm, built = load_or_build(small_scenario, 40.0)
    assert built and Path(hm.path).is_absolute()
    assert Path(hm.path).parent == tmp_path / "link" / "cache"


def test_hit_returns_the_same_map(small_scenario, cache):
    a, built_a = load_or_build(small_scenario, 40.0)
    b, built_b = load_or_build(small_scenario, 40.0)
    assert built_a and not built_b
    np.testing.assert_array_equal(a.rsrp, b.rsrp)
    assert a.key == b.key and a.path == b.path
    assert b.attrs["format"] == "uavho.heatmap" and b.attrs["format_version"] == FORMAT_VERSION
    with h5py.File(b.path) as f:
        for name in ("rsrp", "los", "shadow_db", "x", "y", "cells/x", "cells/y", "cells/height_m",
                     "cells/azimuth_deg", "cells/tilt_deg", "cells/site", "cells/tx_power_dbm"):
            assert name in f
        for attr in ("altitude_m", "step_m", "fc_hz", "scenario", "los_mode", "config_json", "key",
                     "uavho_version", "created"):
            assert attr in f.attrs


def test_a_lent_map_is_returned_for_its_unchanged_file_only_within_the_block(
        small_scenario, cache, tmp_path):
    """What a sweep lends its report and forked workers (:func:`uavho.store.sharing`): the very
    map for the very file, by another spelling of its path too; not outside the block, not for
    a file touched since, not under another key (read, and refused as usual)."""
    hm, _ = load_or_build(small_scenario, 40.0)
    link = tmp_path / "link.h5"
    link.symlink_to(hm.path)
    assert read_heatmap(hm.path) is not hm
    with sharing([hm]):
        assert read_heatmap(hm.path) is hm and read_heatmap(hm.path, hm.key) is hm
        other = read_heatmap(link)
        assert other.path == str(link) and other.rsrp is hm.rsrp
        with pytest.raises(DataError, match="holds another configuration"):
            read_heatmap(hm.path, expect_key="0" * 64)
        with sharing([]):  # blocks nest
            assert read_heatmap(hm.path) is hm
        assert read_heatmap(hm.path) is hm
    assert read_heatmap(hm.path) is not hm
    with sharing({40.0: hm}), sharing(None):  # a sweep's maps by altitude; nothing
        assert read_heatmap(hm.path) is hm
    outer, inner = sharing([hm]), sharing([hm])  # blocks closed out of order (threads)
    outer.__enter__()
    inner.__enter__()
    outer.__exit__(None, None, None)
    assert read_heatmap(hm.path) is not hm
    inner.__exit__(None, None, None)
    assert read_heatmap(hm.path) is not hm
    st = os.stat(hm.path)
    os.utime(hm.path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    with sharing([hm]):  # its file is no longer the one it was read from
        again = read_heatmap(hm.path)
        assert again is not hm
        np.testing.assert_array_equal(again.rsrp, hm.rsrp)
    # another file put in its place with the same size and modification time (cp -p): its
    # checksum is checked, not the map lent for the file it replaced
    copy = tmp_path / "copy.h5"
    copy.write_bytes(Path(again.path).read_bytes())
    with h5py.File(copy, "r+") as f:
        f["rsrp"][0, 0, 0] += 1.0
    st = os.stat(again.path)
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(copy, again.path)
    with sharing([again]), pytest.raises(DataError, match="does not match its checksum"):
        read_heatmap(again.path)


@pytest.mark.parametrize("change", [
    lambda d: d["radio"].update(tx_power_dbm=30.0),
    lambda d: d["radio"]["antenna"].update(tilt_deg=6.0),
    lambda d: d["city"].update(seed=6),
    lambda d: d["sites"][0].update(x_m=120.0),
    lambda d: d["radio"]["shadowing"].update(seed=4),
])
def test_any_changed_input_is_a_miss(cache, change):
    base = scenario_from_dict(small_scenario_dict())
    d = small_scenario_dict()
    change(d)
    other = scenario_from_dict(d)
    a, _ = load_or_build(base, 40.0)
    b, built = load_or_build(other, 40.0)
    assert built and a.key != b.key and a.path != b.path


def test_altitude_and_los_mode_are_part_of_the_key(small_scenario, cache):
    keys = {load_or_build(small_scenario, h, m)[0].key
            for h in (40.0, 80.0) for m in ("geometric", "expected")}
    assert len(keys) == 4


def test_inputs_that_do_not_change_the_tensor_share_the_key(cache):
    d = small_scenario_dict()
    d["scenario"]["warehouse_m"] = [50.0, 50.0]
    d["uav"] = {"speed_mps": 20.0}
    a, _ = load_or_build(scenario_from_dict(small_scenario_dict()), 40.0)
    b, built = load_or_build(scenario_from_dict(d), 40.0)
    assert not built and a.key == b.key

    # nor do the settings a map of its kind does not read, or how a number is written
    def key(mode="geometric", **radio):
        d = small_scenario_dict(**radio)
        for name, change in _site_changes.items():
            d["sites"][0][name] = change
        return heatmap_identity(scenario_from_dict(d), 40.0, mode)[1]

    _site_changes = {}
    base = key()
    assert key(tx_power_dbm=27) == base  # 27 and 27.0
    assert key(los_corr_m=80.0) == base and key("sampled", los_corr_m=80.0) != key("sampled")
    off = {"enabled": False, "corr_m": 50.0, "seed": 3}
    assert key(shadowing={**off, "seed": 4, "corr_m": 90.0}) == key(shadowing=off) != base
    # ... but for the seed of a sampled map: its LoS field is drawn from it
    assert key("sampled", shadowing={**off, "seed": 4}) != key("sampled", shadowing=off) == \
        key("sampled", shadowing={**off, "corr_m": 90.0})
    assert key(shadowing={"enabled": True, "corr_m": 50.0, "seed": 4}) != base  # when on, it is
    _site_changes.update(tilt_deg=8, tx_power_dbm=27.0)  # the scenario's own values
    assert key() == base
    _site_changes.update(azimuths_deg=[-350.0, 130.0, -110.0])  # 10, 130, 250 degrees
    assert key() == base
    _site_changes.update(tilt_deg=9.0)
    assert key() != base


@pytest.mark.parametrize("damage", ["truncate", "flip", "version", "foreign"])
def test_damaged_file_is_reported_and_rebuilt(small_scenario, cache, damage):
    good, _ = load_or_build(small_scenario, 40.0)
    path = Path(good.path)
    if damage == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
        with h5py.File(path, "r+") as f:
            f["rsrp"][0, 0, 0] = f["rsrp"][0, 0, 0] + 1.0
    elif damage == "version":
        with h5py.File(path, "r+") as f:
            f.attrs["format_version"] = FORMAT_VERSION + 1
    else:  # another configuration's file under this name
        other, _ = load_or_build(dataclasses.replace(
            small_scenario, radio=dataclasses.replace(small_scenario.radio, tx_power_dbm=10.0)),
            40.0)
        os.replace(other.path, path)
    with pytest.raises(DataError):
        read_heatmap(path, expect_key=good.key)
    warnings = []
    again, built = load_or_build(small_scenario, 40.0, on_warning=warnings.append)
    assert built and len(warnings) == 1 and "rebuilding" in warnings[0]
    np.testing.assert_array_equal(again.rsrp, good.rsrp)
    read_heatmap(path, expect_key=good.key)  # the rebuilt file is valid


def test_interrupted_write_leaves_no_file(small_scenario, cache, monkeypatch):
    hm, _ = load_or_build(small_scenario, 40.0)
    target = cache / "interrupted.h5"
    orig = h5py.Group.create_dataset
    calls = {"n": 0}

    def interrupted(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # Ctrl-C in the middle of writing
        return orig(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_heatmap(hm, target)
    assert calls["n"] == 2
    assert not target.exists()
    assert not [n for n in _files(cache) if n.endswith(".tmp")]


def test_ctrl_c_during_a_build_stops_it_after_the_block_and_is_never_lost(small_scenario, cache):
    """A SIGINT while the builder's blocks run stops the build after the block in progress, with
    the handler restored; nothing is cached, and the next build is whole. (Held until a safe
    point, it can no longer land in a weak reference's callback, where Python dropped it.)"""
    blocks = []

    def progress(done, total):
        blocks.append(done)
        if done == 1:
            signal.raise_signal(signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        load_or_build(small_scenario, 40.0, progress=progress)
    assert blocks == [1]  # stopped after the block the signal came in
    assert signal.getsignal(signal.SIGINT) is before
    assert not [n for n in _files(cache) if n.endswith(".h5") or n.endswith(".tmp")]
    hm, built = load_or_build(small_scenario, 40.0)
    assert built and read_heatmap(hm.path, expect_key=hm.key).key == hm.key


def test_sigterm_during_a_build_reaches_its_handler_as_sigterm(small_scenario, cache):
    """Held twice (the builder's blocks inside the build-and-write), SIGTERM is still handed to
    the handler it was held from, so that the CLI exits 143 rather than 130."""
    came = []

    def on_term(signum, frame):
        came.append(signum)
        raise KeyboardInterrupt

    def progress(done, total):
        if done == 1:
            signal.raise_signal(signal.SIGTERM)

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        with pytest.raises(KeyboardInterrupt):
            load_or_build(small_scenario, 40.0, progress=progress)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert came == [signal.SIGTERM]
    assert not [n for n in _files(cache) if n.endswith(".h5")]


def _write_in_a_new_process(path, text):
    subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
                    f"from uavho.files import write_text; write_text({str(path)!r}, {text!r})"],
                   check=True)


def test_the_temporary_file_of_a_killed_writer_is_removed_by_the_next_writer(tmp_path):
    """A writer SIGKILLed inside atomic_path leaves its temporary file; the next process that
    writes into the folder removes it, but never the file of a writer that still runs."""
    target = tmp_path / "out.txt"
    writer = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            sys.path.insert(0, {str(ROOT)!r})
            from uavho.files import atomic_path
            with atomic_path({str(target)!r}) as tmp:
                tmp.write_bytes(b"x" * 100_000)
                print(tmp.name, flush=True)
                time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        name = writer.stdout.readline().strip()
        assert name.startswith(f".out.txt.{_host()}-{writer.pid}.") and name.endswith(".tmp")
        _write_in_a_new_process(target, "first\n")  # the writer runs: its file stays
        assert (tmp_path / name).exists()
    finally:
        writer.send_signal(signal.SIGKILL)
        writer.wait()
    _write_in_a_new_process(target, "second\n")
    assert _files(tmp_path) == ["out.txt"] and target.read_text() == "second\n"


def test_only_temporary_files_of_writers_gone_from_this_host_are_removed(tmp_path):
    dead, alive = dead_pid(), os.getpid()
    host = _host()
    keep = [f".out.txt.{host}-{alive}.abcd1234.tmp",  # a running writer
            f".out.txt.otherhost-{dead}.abcd1234.tmp",  # a writer on another host (shared folder)
            ".out.txt.abcd1234.tmp",  # not named after its writer (older uavho)
            f".out.txt.{host}-{dead}.x.y.tmp"]  # not a name atomic_path gives
    gone = [f".out.txt.{host}-{dead}.abcd1234.tmp", f".other.h5.{host}-{dead}.x_9.tmp"]
    for name in keep + gone:
        (tmp_path / name).write_text("partial")
    write_text(tmp_path / "out.txt", "whole\n")  # this process's first write into the folder
    assert _files(tmp_path) == sorted(keep + ["out.txt"])


def test_a_heatmap_build_removes_what_a_killed_build_left(small_scenario, cache):
    name = heatmap_filename(small_scenario.name, 40.0, "geometric",
                            heatmap_identity(small_scenario, 40.0, "geometric")[1])
    cache.mkdir()
    stale = cache / f".{name}.{_host()}-{dead_pid()}.abcd1234.tmp"
    stale.write_bytes(b"\x89HDF partial")
    hm, built = load_or_build(small_scenario, 40.0)
    assert built and Path(hm.path).name == name
    assert _files(cache) == [name]


def test_unwritable_cache_folder_is_one_clear_error(small_scenario, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(CacheError, match="not writable"):
        load_or_build(small_scenario, 40.0, cache_dir=blocker / "sub")


def test_concurrent_builders_both_end_with_a_valid_file(tmp_path):
    """Two processes build the same map at once: both succeed, and the file is whole."""
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / 'tests')!r}]
        from conftest import small_scenario_dict
        from uavho.config import scenario_from_dict
        from uavho.store import load_or_build
        hm, built = load_or_build(scenario_from_dict(small_scenario_dict()), 80.0,
                                  cache_dir={str(tmp_path)!r}, force=True)
        print(hm.key)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    keys = {o[0].strip() for o in outs}
    assert len(keys) == 1
    files = [p for p in tmp_path.iterdir() if p.suffix == ".h5"]
    assert len(files) == 1 and not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]
    read_heatmap(files[0], expect_key=keys.pop())


def test_written_files_get_the_usual_permissions(small_scenario, cache):
    import stat
    hm, _ = load_or_build(small_scenario, 40.0)
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(hm.path).st_mode) == 0o666 & ~mask


def test_a_read_only_cache_still_serves_its_hits(small_scenario, cache):
    hm, _ = load_or_build(small_scenario, 40.0)
    os.chmod(cache, 0o555)
    try:
        again, built = load_or_build(small_scenario, 40.0)
        assert not built and again.key == hm.key
        if os.geteuid() != 0:  # root may write anywhere
            with pytest.raises(CacheError, match="not writable"):
                load_or_build(small_scenario, 80.0)
    finally:
        os.chmod(cache, 0o755)


def test_run_files_are_strict_json(tmp_path):
    import json

    from uavho.store import write_json
    p = write_json(tmp_path / "run.json", {"rsrp_dbm": [-60.0, float("-inf")], "gap": float("inf"),
                                           "nested": [{"x": float("nan")}], "n": 3})
    text = p.read_text()
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text) == {"rsrp_dbm": [-60.0, None], "gap": None, "nested": [{"x": None}],
                                "n": 3}
    # a finite document takes the encoder's path alone, and reads back as written
    finite = {"curve": [0.5, -1.25, 3], "t": (1, 2), "s": "x"}
    text = write_json(tmp_path / "finite.json", finite).read_text()
    assert text == json.dumps(finite, indent=1) + "\n"
    assert json.loads(text) == {"curve": [0.5, -1.25, 3], "t": [1, 2], "s": "x"}


def test_a_ray_traced_altitude_at_mast_height_is_warned_about():
    import types

    from uavho.store import mast_heights_near
    hm = types.SimpleNamespace(cells={"height_m": np.array([25.0, 25.0, 28.5], np.float32)})
    assert mast_heights_near(hm, 40.0) is None and mast_heights_near(hm, 22.9) is None
    msg = mast_heights_near(hm, 26.0)
    assert "h = 26 m" in msg and "(25 m)" in msg and "28.5" not in msg
    assert "(25, 28.5 m)" in mast_heights_near(hm, 26.6)


def test_a_cache_folder_that_is_a_file_is_named_so(tmp_path):
    from uavho.errors import CacheError
    from uavho.store import ensure_writable
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(CacheError, match="is a file, not a folder"):
        ensure_writable(f)


def test_a_map_the_reader_would_refuse_is_refused_before_it_is_cached(cache):
    """P_T + gains the scenario allows can give RSRP above the 50 dBm the reader accepts: one
    ConfigError naming the settings, no file (not a map rebuilt on every read)."""
    d = small_scenario_dict(tx_power_dbm=80.0, ue_gain_dbi=30.0)
    d["radio"]["antenna"]["g_max_dbi"] = 20.0
    with pytest.raises(ConfigError, match=r"at h = 40 m cannot be used: rsrp reaches \d+\.\d dBm; "
                                          r"at most 50 dBm .*: lower radio\.tx_power_dbm"):
        load_or_build(scenario_from_dict(d), 40.0)
    assert not list(Path(cache).glob("*.h5"))
    # a map no cell is heard on (a ray-traced scene no ray leaves) is refused as well
    from uavho.store import _cache
    hm, _ = load_or_build(scenario_from_dict(small_scenario_dict()), 40.0)
    deaf = dataclasses.replace(hm, rsrp=np.full_like(hm.rsrp, np.nan))
    with pytest.raises(ConfigError, match="rsrp holds no finite value .*no cell is heard"):
        _cache(deaf, Path(cache) / "deaf.h5")
    assert not (Path(cache) / "deaf.h5").exists()


def test_expected_and_sampled_keys_carry_their_model_revision(small_scenario):
    for mode in ("expected", "sampled"):
        assert json.loads(heatmap_identity(small_scenario, 40.0, mode)[0])["revision"] == 2
    assert "revision" not in json.loads(heatmap_identity(small_scenario, 40.0, "geometric")[0])


def _scene(folder: Path, mesh: bytes = b"ply 1", included: bytes = b"ply 2") -> Path:
    folder.mkdir(parents=True)
    (folder / "meshes").mkdir()
    (folder / "meshes" / "a.ply").write_bytes(mesh)
    (folder / "meshes" / "b.ply").write_bytes(included)
    (folder / "part.xml").write_text('<scene version="2.1.0"><shape type="ply"><string '
                                     'name="filename" value="meshes/b.ply"/></shape></scene>')
    (folder / "city.xml").write_text(
        '<scene version="2.1.0"><include filename="part.xml"/><shape type="ply">'
        '<string name="filename" value="meshes/a.ply"/></shape></scene>')
    return folder / "city.xml"


def test_a_scene_is_identified_by_its_meshes_and_not_by_where_it_lies(tmp_path):
    """Mitsuba names meshes as <string name="filename" value=...>: editing one (or one of an
    included file) changes the digest; a copy of the folder elsewhere does not."""
    from uavho.raytrace import scene_digest
    base = scene_digest(str(_scene(tmp_path / "a")))
    assert scene_digest(str(_scene(tmp_path / "copy"))) == base
    assert scene_digest(str(_scene(tmp_path / "mesh", mesh=b"ply 1 moved"))) != base
    assert scene_digest(str(_scene(tmp_path / "incl", included=b"ply 2 moved"))) != base


def test_a_scene_s_files_are_found_as_mitsuba_finds_them(tmp_path):
    """<path> folders, names relative to the scene's folder from an included file, and $name
    defaults: an edit of any mesh so named changes the digest (each was hashed as missing)."""
    from uavho.raytrace import scene_digest

    def make(folder, c=b"ply c", b=b"ply b", d=b"ply d"):
        (folder / "meshes").mkdir(parents=True)
        (folder / "parts").mkdir()
        (folder / "meshes" / "c.ply").write_bytes(c)
        (folder / "meshes" / "b.ply").write_bytes(b)
        (folder / "meshes" / "d.ply").write_bytes(d)
        (folder / "parts" / "part.xml").write_text(
            '<scene version="3.0.0"><shape type="ply"><string name="filename" '
            'value="meshes/b.ply"/></shape></scene>')
        (folder / "city.xml").write_text(
            '<scene version="3.0.0"><default name="mesh" value="d"/><path value="meshes"/>'
            '<include filename="parts/part.xml"/>'
            '<shape type="ply"><string name="filename" value="c.ply"/></shape>'
            '<shape type="ply"><string name="filename" value="meshes/$mesh.ply"/></shape>'
            '</scene>')
        return str(folder / "city.xml")

    base = scene_digest(make(tmp_path / "a"))
    assert scene_digest(make(tmp_path / "copy")) == base
    for edit in ({"c": b"moved"}, {"b": b"moved"}, {"d": b"moved"}):
        assert scene_digest(make(tmp_path / next(iter(edit)), **edit)) != base, edit


def test_a_signal_held_around_a_build_stops_its_raster_and_its_blocks(small_scenario):
    """A Ctrl-C held by an enclosing hold (load_or_build defers the whole build) is heard by the
    city raster's lots and the builder's blocks: the build stops instead of finishing a map the
    user stopped (a 400 km city ran 3 minutes on after the signal)."""
    import signal as sig

    from uavho import interrupts
    from uavho.config import CityConfig
    from uavho.radio import build_heatmap, p1410_city
    with interrupts.held() as outer:
        assert not interrupts.pending()
        outer.caught.append(sig.SIGINT)  # as its handler notes a Ctrl-C
        assert interrupts.pending()
        with pytest.raises(KeyboardInterrupt):
            p1410_city(2000.0, CityConfig(seed=1))
        with pytest.raises(KeyboardInterrupt):
            build_heatmap(small_scenario, 40.0, "expected")
        outer.caught.clear()
    assert not interrupts.pending()

