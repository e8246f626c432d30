"""A full, read-only or oddly named disk: every write ends in one line naming the path, the
temporary file is gone, nothing already written is lost, and the process never crashes (libhdf5
can segfault when a flush fails on a full disk; uavho builds HDF5 files in memory)."""

from __future__ import annotations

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
def full_disk(tmp_path):
    """A 2 MB tmpfs, filled up to its last few kilobytes."""
    disk = tmp_path / "disk"
    if not _mount(disk, "-t", "tmpfs", "-o", "size=2m", "tmpfs"):
        pytest.skip("cannot mount a tmpfs here (needs root and mount rights)")
    try:
        with open(disk / "filler", "wb", buffering=0) as f:
            try:
                while True:
                    f.write(b"\0" * 4096)
            except OSError:
                pass
        yield disk
    finally:
        _umount(disk)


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
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert needle in r.stderr, r.stderr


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
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]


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
