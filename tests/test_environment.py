"""The command line in hostile environments (found by a tester of the environment): a closed
stdout, a deleted current folder, an ASCII-only stdout or file-name encoding, an unusable
``COLUMNS``, NUMBA_* settings Numba refuses, a full disk behind stdout. Each either works or is
one line and a non-zero exit, never a traceback. Run in subprocesses: the environment is the
process's."""

from __future__ import annotations

import os
import shlex
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho.files import atomic_path, write_text

ROOT = Path(__file__).resolve().parent.parent
UAVHO = f"{shlex.quote(sys.executable)} -m uavho"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny scenario whose 40 m map is in a cache (built once)."""
    base = tmp_path_factory.mktemp("env")
    toml = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    env = {**os.environ, "UAVHO_CACHE_DIR": str(base / "cache")}
    r = subprocess.run([sys.executable, "-m", "uavho", "build-heatmap", "--scenario", str(toml),
                        "--h", "40", "-q"], env=env, capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return {"base": base, "toml": str(toml), "env": env}


def _sh(world, script: str, cwd: Path, **env):
    return subprocess.run(["sh", "-c", script], cwd=cwd, capture_output=True, text=True,
                          env={**world["env"], **env}, timeout=300)


def _one_line(r, *needles):
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, (
        r.returncode, r.stderr)
    for n in needles:
        assert n in r.stderr, (n, r.stderr)


def _plan(world, out: str = "") -> str:
    return (f"{UAVHO} plan --scenario {shlex.quote(world['toml'])} --h 40 --algorithm optimal"
            + (f" --out {out}" if out else ""))


def test_a_closed_stdout_still_writes_the_record(world, tmp_path):
    r = _sh(world, f"{_plan(world, 'p.json')} >&-", tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert (tmp_path / "p.json").stat().st_size > 0


def test_a_deleted_current_folder_is_one_line(world, tmp_path):
    r = _sh(world, f"mkdir gone && cd gone && rmdir ../gone && {_plan(world, 'p.json')}",
            tmp_path)
    _one_line(r, "the current folder no longer exists")


def test_an_ascii_stdout_gets_the_tables_in_ascii(world, tmp_path):
    r = _sh(world, f"{UAVHO} sweep --scenario {shlex.quote(world['toml'])} --altitudes 40 "
                   "--algorithms shortest --no-report --jobs 1 --out s", tmp_path,
            PYTHONIOENCODING="ascii")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "mean +/- 95 % interval" in r.stdout, r.stdout


def test_a_name_outside_an_ascii_file_name_encoding_is_written_as_given(world, tmp_path):
    r = _sh(world, _plan(world, shlex.quote("ünï ✈.json")), tmp_path, LC_ALL="C",
            PYTHONCOERCECLOCALE="0", PYTHONUTF8="0")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert os.listdir(tmp_path) == ["ünï ✈.json"]


@pytest.mark.parametrize("columns", ["0", "1", "abc", "²"])
def test_an_unusable_columns_still_prints_the_result(world, tmp_path, columns):
    r = _sh(world, _plan(world), tmp_path, COLUMNS=columns)
    assert r.returncode == 0, r.stderr
    assert "handoffs" in r.stdout and max(map(len, r.stdout.splitlines())) >= 20, r.stdout


@pytest.mark.parametrize("var, value, said", [
    ("NUMBA_DISABLE_JIT", "1", "NUMBA_DISABLE_JIT is set: uavho's kernels need Numba's compiler"),
    ("NUMBA_NUM_THREADS", "0", "Numba cannot start with this environment (Number of threads"),
])
def test_numba_settings_it_refuses_are_one_line(world, tmp_path, var, value, said):
    _one_line(_sh(world, _plan(world), tmp_path, **{var: value}), said)


def test_an_unknown_threading_layer_is_one_line(world, tmp_path):
    """Numba refuses it only when a parallel kernel first runs: building a map."""
    r = _sh(world, f"{UAVHO} build-heatmap --scenario {shlex.quote(world['toml'])} --h 40 "
                   "--force -q", tmp_path, NUMBA_THREADING_LAYER="bogus")
    _one_line(r, "Numba cannot run with this environment (The threading layer requested "
                 "'bogus' is unknown", "NUMBA_THREADING_LAYER")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_behind_stdout_is_named(world, tmp_path):
    _one_line(_sh(world, f"{_plan(world)} > /dev/full", tmp_path),
              "cannot write or read standard output: No space left on device")


def test_replacing_an_output_keeps_its_permissions(tmp_path):
    path = tmp_path / "private.json"
    write_text(path, "{}")
    path.chmod(0o600)
    write_text(path, "{\"a\": 1}")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and path.read_text() == "{\"a\": 1}"


def test_a_report_piped_into_head_exits_as_it_would(world, tmp_path):
    """Rich exited 1 without a word when stdout's reader went away after the first line."""
    r = subprocess.run(["bash", "-c", f"{UAVHO} sweep --scenario {shlex.quote(world['toml'])} "
                        "--altitudes 40 --algorithms shortest --no-report -q --jobs 1 --out s && "
                        f"{UAVHO} report s | head -1; echo rc=${{PIPESTATUS[0]}}"],
                       cwd=tmp_path, capture_output=True, text=True, env=world["env"],
                       timeout=300)
    *_, first, code = r.stdout.splitlines()  # (after the sweep's table)
    assert code == "rc=0" and first.startswith("coverage "), (r.stdout, r.stderr)
    assert (tmp_path / "s" / "report.md").exists()


def test_a_numba_cache_dir_that_is_a_file_is_a_warning(tmp_path):
    """Numba then keeps no kernel and compiles all of them again in every run, silently."""
    (tmp_path / "file").write_text("")
    r = subprocess.run([sys.executable, "-c", "import uavho._jit"], capture_output=True,
                       text=True, env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "file")},
                       timeout=120)
    assert r.returncode == 0
    assert r.stderr == (f"uavho: warning: NUMBA_CACHE_DIR '{tmp_path / 'file'}' is not a folder: "
                        "Numba keeps no compiled kernels, so every run compiles them again; set "
                        "it to a writable folder or unset it\n")


def test_json_into_a_pipe_that_closes_or_a_full_disk(world, tmp_path):
    """JSON went past the tables' handling: | head -c0 exited 1 without a word (a sweep's report
    was then not drawn), > /dev/full did not say it was stdout."""
    r = subprocess.run(["bash", "-c", f"{_plan(world)} --json | head -c0; "
                        "echo rc=${PIPESTATUS[0]}"], cwd=tmp_path, capture_output=True,
                       text=True, env=world["env"], timeout=300)
    assert r.stdout.strip() == "rc=0" and r.stderr == "", (r.stdout, r.stderr)
    if os.path.exists("/dev/full"):
        _one_line(_sh(world, f"{_plan(world)} --json > /dev/full", tmp_path),
                  "cannot write or read standard output: No space left on device")


def test_a_temporary_name_never_splits_a_character(tmp_path):
    name = "✈" * 80 + ".json"  # 240 bytes: its temporary name is cut inside the characters
    with atomic_path(tmp_path / name) as tmp:
        tmp.write_text("{}")
        tmp.name.encode("utf-8")  # (a cut character would be a surrogate: UnicodeEncodeError)
    assert (tmp_path / name).read_text() == "{}"


@pytest.mark.parametrize("link", ["loop", "dangling"])
def test_a_cache_folder_that_is_a_broken_link_is_said_so(world, tmp_path, link):
    """It read "is not writable (File exists)"."""
    if link == "loop":
        (tmp_path / "a").symlink_to(tmp_path / "b")
        (tmp_path / "b").symlink_to(tmp_path / "a")
    else:
        (tmp_path / "a").symlink_to(tmp_path / "gone")
    r = _sh(world, f"{UAVHO} build-heatmap --scenario {shlex.quote(world['toml'])} --h 40",
            tmp_path, UAVHO_CACHE_DIR=str(tmp_path / "a"))
    _one_line(r, f"cache folder '{tmp_path / 'a'}' is a symbolic link that leads nowhere")


def test_a_sigterm_that_a_finaliser_swallows_still_ends_the_command(capsys):
    """A SIGTERM landing in a finaliser (a weakref callback while the report is drawn) was
    printed as "Exception ignored ... Traceback" and lost: the command ran on and exited 0."""
    import signal

    import typer

    from uavho.cli._common import sigterm_as_ctrl_c

    class Dying:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10_000):  # the handler runs here, inside the finaliser
                pass

    with pytest.raises(typer.Exit) as stop:
        with sigterm_as_ctrl_c():
            Dying()  # (collected at once)
    assert stop.value.exit_code == 143
    assert "Exception ignored" not in capsys.readouterr().err
