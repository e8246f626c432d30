"""A full, read-only or oddly named disk: every write ends in one line naming the path, the
temporary file is gone, nothing already written is lost, and the process never crashes (libhdf5
can segfault when a flush fails on a full disk; uavho builds HDF5 files in memory)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho.files import write_hdf5

ROOT = Path(__file__).resolve().parent.parent


def _mount(target: Path, *opts: str) -> bool:
    target.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", *opts, str(target)], capture_output=True)
    return r.returncode == 0


def _umount(target: Path) -> None:
    subprocess.run(["umount", "-l", str(target)], capture_output=True)


@pytest.fixture
def full_disk(small_disk):
    """A 2 MB tmpfs filled to its last byte (:func:`_fill`)."""
    _fill(small_disk)
    return small_disk


@pytest.fixture
def read_only(tmp_path):
    src, ro = tmp_path / "src", tmp_path / "ro"
    src.mkdir()
    if not (_mount(ro, "--bind", str(src)) and
            _mount(ro, "-o", "remount,bind,ro")):
        _umount(ro)
        pytest.skip("cannot make a read-only bind mount here")
    yield ro
    _umount(ro)


def _uavho(*args, cwd):
    return subprocess.run([sys.executable, "-m", "uavho", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    base = tmp_path_factory.mktemp("world")
    toml = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    r = _uavho("build-heatmap", "--scenario", toml, "--h", "80", "--cache-dir", base / "cache",
               cwd=base)
    assert r.returncode == 0, r.stderr
    np.save(base / "m.npy", np.full((6, 6, 2), -70.0, np.float32))
    return base, toml


def _one_line(r, needle="No space left"):
    code, err = (r.returncode, r.stderr) if hasattr(r, "returncode") else r
    assert code == 1, (code, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert needle in err, err


def _no_temporaries(folder: Path):
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


def test_a_full_disk_never_crashes_a_writer(full_disk, world):
    base, toml = world
    cache = ["--scenario", toml, "--cache-dir", base / "cache"]
    cases = {
        "build-heatmap": ("build-heatmap", "--scenario", toml, "--h", "40", "--cache-dir",
                          full_disk),
        "train --save-q": ("train", *cache, "--h", "80", "--episodes", "300", "--save-q",
                           full_disk / "q.h5"),
        "import-heatmap": ("import-heatmap", base / "m.npy", "--h", "80", "--step", "20",
                           "--out", full_disk / "x.h5"),
        "plan --out": ("plan", "--algorithm", "shortest", *cache, "--h", "80", "--out",
                       full_disk / "run.json"),
    }
    for name, args in cases.items():
        r = _uavho(*args, cwd=base)
        _one_line(r)
        assert str(full_disk) in r.stderr, (name, r.stderr)
    _no_temporaries(full_disk)
    assert sorted(p.name for p in full_disk.iterdir()) == ["ballast"]


def test_a_read_only_disk_is_one_line(read_only, world):
    base, toml = world
    r = _uavho("import-heatmap", base / "m.npy", "--h", "80", "--step", "20", "--out",
               read_only / "x.h5", cwd=base)
    _one_line(r, "Read-only")
    r = _uavho("build-heatmap", "--scenario", toml, "--h", "40", "--cache-dir", read_only,
               cwd=base)
    _one_line(r, "Read-only")


def test_a_long_output_name_fits_its_temporary_file(tmp_path):
    name = "r" * 245 + ".h5"  # 248 bytes: the temporary name used to exceed 255
    write_hdf5(tmp_path / name, lambda f: f.create_dataset("a", data=np.arange(3)))
    assert (tmp_path / name).exists()
    _no_temporaries(tmp_path)


def test_an_over_long_output_name_is_one_line(world, tmp_path):
    base, toml = world
    r = _uavho("plan", "--algorithm", "shortest", "--scenario", toml, "--h", "80", "--cache-dir",
               base / "cache", "--out", tmp_path / ("r" * 300 + ".json"), cwd=base)
    _one_line(r, "at most 255")


# --------------------------------------------------------------------------- sweeps


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs, empty (to be filled by the test: :func:`_fill`)."""
    disk = tmp_path / "disk"
    if not _mount(disk, "-t", "tmpfs", "-o", "size=2m", "tmpfs"):
        pytest.skip("cannot mount a tmpfs here (needs root and mount rights)")
    try:
        yield disk
    finally:
        _umount(disk)


def _fill(disk: Path) -> Path:
    """Fill ``disk`` to its last byte with a ballast file (remove it to free the space)."""
    ballast = disk / "ballast"
    with open(ballast, "ab", buffering=0) as f:
        for size in (1 << 16, 512, 1):
            try:
                while True:
                    f.write(b"\0" * size)
            except OSError:
                pass
    return ballast


def _sweep(cli, world, out, *extra):
    base, toml = world
    return cli("sweep", "--scenario", toml, "--cache-dir", base / "cache", "--altitudes", "80",
               "--jobs", "1", "--out", out, *extra)


def _runs_csv(out: Path) -> list[str]:
    return (out / "runs.csv").read_text().splitlines()[1:]


def test_a_record_that_does_not_fit_stops_the_sweep_and_resume_finishes(cli, small_disk, world):
    """Q-learning records of ~0.6 MB: the third one does not fit on 2 MB. One line names the
    record and says which runs are kept; with space again, --resume finishes the sweep."""
    out = small_disk / "s"
    args = ("--algorithms", "shortest,qlearning", "--seeds", "4", "--episodes", "20000",
            "--weights", "0.025,0.9,0.075", "--no-report")
    code, _, err = _sweep(cli, world, out, *args)
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    n = len(list((out / "records").glob("*.json")))
    assert 0 < n < 5
    assert re.search(rf"cannot write record {out}/records/[0-9a-f]{{16}}\.json \(No space left on "
                     rf"device\); the sweep stopped with {n} of 5 runs recorded in {out}/records "
                     r"\(the tables were not rewritten: --resume writes them\); with space again "
                     rf"\(or a writable folder\), uavho sweep --out {out} --resume finishes the "
                     "sweep", err), err
    _no_temporaries(out / "records")
    subprocess.run(["mount", "-o", "remount,size=20m", str(small_disk)], check=True)
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--cache-dir",
                       world[0] / "cache")
    assert code == 0, err
    assert f"{5 - n} runs this time, {n} already recorded, 5 in all" in err
    assert len(_runs_csv(out)) == 5


def test_tables_or_a_report_that_do_not_fit_say_what_is_kept(cli, small_disk, world,
                                                             monkeypatch):
    import uavho.cli.sweep as cli_sweep
    import uavho.sweep.runner as runner
    out = small_disk / "s"
    real_tables, real_report = runner.write_tables, cli_sweep.write_report

    def full_then(real):
        def call(*args, **kw):
            _fill(small_disk)
            return real(*args, **kw)
        return call

    monkeypatch.setattr(runner, "write_tables", full_then(real_tables))
    code, _, err = _sweep(cli, world, out, "--algorithms", "shortest,optimal", "--no-report")
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert (f"uavho: error: the tables cannot be written; the sweep stopped with all 4 runs "
            f"recorded in {out}/records but their tables (runs.csv, summary.csv, summary.md, "
            f"runs.h5) not written (No space left on device); with space again (or a writable "
            f"folder), uavho sweep --out {out} --resume writes them\n") == err
    assert len(list((out / "records").glob("*.json"))) == 4
    assert not (out / "runs.csv").exists()
    _no_temporaries(out)
    (small_disk / "ballast").unlink()
    monkeypatch.setattr(runner, "write_tables", real_tables)
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--cache-dir",
                       world[0] / "cache")
    assert code == 0 and "0 runs this time, 4 already recorded" in err, err
    assert len(_runs_csv(out)) == 4
    # the report of a complete sweep does not fit
    monkeypatch.setattr(cli_sweep, "write_report", full_then(real_report))
    code, _, err = cli("sweep", "--out", out, "--resume", "--cache-dir", world[0] / "cache")
    assert code == 1 and err.splitlines()[-1].startswith("uavho: error:"), err
    last = err.splitlines()[-1]
    assert "Traceback" not in err and err.count("uavho: error:") == 1, err
    assert (f"cannot write the report into {out}" in last and "No space left on device" in last
            and f"the sweep itself is complete: all 4 runs are recorded and their tables written "
                f"to {out}" in last), last
    assert len(_runs_csv(out)) == 4


def test_a_sweep_onto_a_read_only_folder_is_one_line(cli, read_only, world, tmp_path):
    base, toml = world
    for out in (read_only, read_only / "new" / "deeper"):
        code, _, err = _sweep(cli, world, out, "--algorithms", "shortest")
        assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, err
        assert f"--out {str(out)!r}: cannot write in folder {str(read_only)!r} (Read-only file " \
               "system)" in err, err
    # a finished sweep on a disk mounted read-only since: resuming it says so
    src = read_only.parent / "src"
    code, _, err = _sweep(cli, world, tmp_path / "done", "--algorithms", "shortest",
                          "--no-report")
    assert code == 0, err
    subprocess.run(["cp", "-a", str(tmp_path / "done"), str(src / "done")], check=True)
    code, _, err = _sweep(cli, world, read_only / "done", "--algorithms", "shortest", "--resume")
    assert code == 1 and err.count("\n") == 1 and "Read-only file system" in err, err


def test_long_sweep_folder_names(cli, world, tmp_path):
    ok = tmp_path / ("s" * 245)  # a long name that fits: every file inside fits too
    code, _, err = _sweep(cli, world, ok, "--algorithms", "shortest", "--no-report")
    assert code == 0 and len(_runs_csv(ok)) == 2, err
    code, _, err = _sweep(cli, world, tmp_path / ("s" * 300), "--algorithms", "shortest")
    _one_line((code, err), "a folder name is 300 bytes long; a file or folder name may have at "
                           "most 255")


def test_a_full_numba_cache_folder_is_a_warning_not_a_failure(world, full_disk):
    """The kernels compile, cannot be saved, and the command does its work (it failed in one
    line naming no path): one warning naming the folder."""
    import os
    base, toml = world
    env = {**os.environ, "NUMBA_CACHE_DIR": str(full_disk)}
    r = subprocess.run([sys.executable, "-m", "uavho", "plan", "--algorithm", "shortest",
                        "--scenario", str(toml), "--h", "80", "--cache-dir", str(base / "cache"),
                        "--json", "-q"], capture_output=True, text=True, cwd=base, timeout=600,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"cannot save compiled kernels to Numba's cache {str(full_disk)!r}" in r.stderr
    assert '"reached": true' in r.stdout
