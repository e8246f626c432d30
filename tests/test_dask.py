"""Sweeps on a Dask cluster that never hang (issue 15 part 3, issue 16 part 4): a real
``dask scheduler`` and ``dask worker`` processes on 127.0.0.1; a worker killed mid-sweep changes
nothing in the tables; no workers, a lost scheduler or an address that is no Dask scheduler end in
one line within a stated time, keeping what is recorded."""

from __future__ import annotations

import contextlib
import csv
import http.server
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import small_scenario_dict, write_scenario_toml

from uavho.errors import ClusterError
from uavho.sweep import TIMING_COLUMNS, SweepConfig, run_sweep
from uavho.sweep import cluster as dask_cluster

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def tiny(tmp_path):
    return str(write_scenario_toml(tmp_path / "tiny.toml", small_scenario_dict()))


def _rows(path):
    with open(Path(path) / "runs.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)]


def _recorded(out) -> int:
    return len(list((Path(out) / "records").glob("*.json")))


class Cluster:
    """A ``dask scheduler`` subprocess on 127.0.0.1 and the ``dask worker`` processes started on
    it (no nanny: a killed worker stays dead), all killed by pid at the end of the test."""

    def __init__(self, folder: Path):
        self.folder, self.procs, self.workers = folder, [], []
        file = folder / "scheduler.json"
        self.scheduler = self._start("scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--dashboard-address", "127.0.0.1:0", "--scheduler-file",
                                     file)
        deadline = time.time() + 60
        while not file.exists() and time.time() < deadline and self.scheduler.poll() is None:
            time.sleep(0.05)
        assert file.exists(), "the scheduler should have started"
        time.sleep(0.1)  # written whole
        self.address = json.loads(file.read_text())["address"]

    def _start(self, *args):
        log = open(self.folder / f"{args[0].strip('-')}-{len(self.procs)}.log", "w")
        command = list(map(str, args)) if args[0] == "-c" else ["-m", "dask", *map(str, args)]
        proc = subprocess.Popen([sys.executable, *command], cwd=ROOT, stdout=log,
                                stderr=subprocess.STDOUT)
        log.close()
        self.procs.append(proc)
        return proc

    def n_workers(self) -> int:
        return dask_cluster.probe(self.address, 10)["n_workers"]

    def add_workers(self, n: int, before: str | None = None, wait: bool = True) -> None:
        """``n`` workers; ``before``: Python run in each before it starts (to cripple it)."""
        for _ in range(n):
            args = ["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                    "--no-nanny", "--no-dashboard"]
            if before is not None:
                args = ["-c", f"{before}\nimport sys\nsys.argv = {['dask-worker', *args[1:]]!r}\n"
                        "from distributed.cli.dask_worker import main\nmain()"]
            self.workers.append(self._start(*args))
        if wait:
            self.wait_for(len(self.workers))

    def wait_for(self, n: int) -> None:
        deadline = time.time() + 90
        while self.n_workers() < n and time.time() < deadline:
            time.sleep(0.1)
        assert self.n_workers() == n, "the workers should have joined"

    def kill(self, proc) -> None:
        with contextlib.suppress(OSError):
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()

    def close(self) -> None:
        for proc in self.procs:
            self.kill(proc)


@pytest.fixture
def dask(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


def slow_config(tiny) -> SweepConfig:
    """8 runs; each Q-learning run takes a good part of a second, so that a worker killed after
    the first record dies in the middle of one."""
    return SweepConfig(scenario=tiny, altitudes_m=(40.0, 80.0), seeds=(0, 1, 2), episodes=60_000,
                       algorithms=("shortest", "qlearning"), weights=((0.025, 0.9, 0.075),))


def _kill_at(n, proc, cluster):
    def progress(done, total, info):
        if done >= n and proc.poll() is None:
            cluster.kill(proc)
    return progress


def test_a_worker_killed_mid_sweep_changes_nothing_in_the_tables(dask, tiny, tmp_path, cache):
    cfg = slow_config(tiny)
    local = run_sweep(cfg, tmp_path / "local", jobs=1)
    dask.add_workers(2)
    from distributed import Client
    with Client(dask.address, timeout=10, set_as_default=False) as c:
        worker = next(iter(c.scheduler_info()["workers"]))
    with pytest.raises(ClusterError, match="is a Dask Worker, not the scheduler"):
        dask_cluster.probe(worker, 5)  # a worker's port is refused as no scheduler
    notes = []
    remote = run_sweep(cfg, tmp_path / "dask", scheduler=dask.address, on_note=notes.append,
                       progress=_kill_at(1, dask.workers[0], dask), worker_timeout=30)
    assert dask.workers[0].returncode is not None, "the worker should have been killed"
    assert remote.ran == len(cfg.expand()) and not remote.interrupted
    assert _rows(remote.path) == _rows(local.path)
    assert any("dashboard at http://127.0.0.1:" in n for n in notes), notes


def test_all_workers_lost_stops_after_the_worker_timeout_keeping_the_records(dask, tiny,
                                                                             tmp_path, cache):
    cfg = slow_config(tiny)
    dask.add_workers(1)
    out, warnings = tmp_path / "s", []
    t0 = time.time()
    with pytest.raises(ClusterError, match=r"no Dask workers for 2 s at tcp://127\.0\.0\.1:\d+; "
                                           r"the sweep stopped with (\d+) of 8 runs recorded in "
                                           r".* and their tables written; start Dask workers"
                       ) as err:
        run_sweep(cfg, out, scheduler=dask.address, worker_timeout=2, on_warning=warnings.append,
                  progress=_kill_at(1, dask.workers[0], dask))
    assert time.time() - t0 < 120 and "\n" not in str(err.value)
    n = _recorded(out)
    assert 1 <= n < 8 and len(_rows(out)) == n  # the tables of what is recorded
    assert any("has no workers; waiting up to 2 s" in w for w in warnings), warnings
    again = run_sweep(cfg, out, jobs=1)  # on this machine, with the maps in the cache
    assert again.ran == 8 - n and len(_rows(out)) == 8


def test_a_resume_on_a_cluster_without_workers_is_one_line_after_the_timeout(cli, dask, tiny,
                                                                             tmp_path, cache):
    out = tmp_path / "s"
    args = ["sweep", "--scenario", tiny, "--altitudes", "40", "--algorithms", "shortest,optimal",
            "--no-report", "--out", out]
    assert cli(*args, "--jobs", "1")[0] == 0
    (out / "records").joinpath(sorted(os.listdir(out / "records"))[0]).unlink()
    # --jobs (local workers) and --scheduler (the cluster's) together: one line, nothing run
    code, _, err = cli(*args, "--resume", "--jobs", "2", "--scheduler", dask.address)
    assert code == 1 and err.count("\n") == 1 and "give one of them" in err, err
    t0 = time.time()
    code, _, err = cli(*args, "--resume", "--scheduler", dask.address, "--worker-timeout", "2")
    took = time.time() - t0
    assert code == 1 and "Traceback" not in err, err
    lines = err.splitlines()
    assert [ln for ln in lines if ln.startswith("uavho: error:")] == [lines[-1]], err
    assert "no Dask workers for 2 s" in lines[-1] and "3 of 4 runs recorded" in lines[-1]
    assert "dashboard at http://127.0.0.1:" in err and "has no workers; waiting" in err
    assert took < 30, took
    assert len(_rows(out)) == 3
    code, _, err = cli(*args, "--resume", "--scheduler", dask.address, "--worker-timeout", "1",
                       "--quiet")
    assert code == 1 and err.count("\n") == 1, err


def test_the_scheduler_killed_mid_sweep_is_one_line_with_the_tables(dask, tiny, tmp_path, cache):
    cfg = slow_config(tiny)
    dask.add_workers(1)
    out = tmp_path / "s"
    t0 = time.time()
    with pytest.raises(ClusterError, match=r"lost the Dask scheduler.*; the sweep stopped with "
                                           r"\d+ of 8 runs recorded in .* and their tables "
                                           r"written") as err:
        run_sweep(cfg, out, scheduler=dask.address, connect_timeout=3,
                  progress=_kill_at(1, dask.scheduler, dask))
    assert time.time() - t0 < 120 and "\n" not in str(err.value)
    n = _recorded(out)
    assert n >= 1 and len(_rows(out)) == n


#: a worker that cannot import uavho (as one on a machine where it is not installed)
NO_UAVHO = "import sys\nsys.modules['uavho'] = None"
#: a worker whose uavho names another version
OTHER_UAVHO = "import uavho\nuavho.__version__ = '0.0.1'"


@pytest.mark.parametrize("before, said", [
    (NO_UAVHO, r"cannot import uavho \(ModuleNotFoundError: .*\); install uavho \S+ where the "
               r"workers run"),
    (OTHER_UAVHO, r"runs uavho 0\.0\.1, this sweep uavho \S+ \(one table would mix the runs of "
                  r"two versions\)"),
    ("import os\nos.environ['NUMBA_DISABLE_JIT'] = '1'",  # uavho there refuses its environment
     r"cannot run uavho \(ConfigError: NUMBA_DISABLE_JIT is set: .*\); fix that where the "
     r"worker runs")])
def test_a_worker_that_cannot_run_uavho_is_named_before_any_run(dask, tiny, tmp_path, cache,
                                                                before, said):
    """A worker without uavho died reading its first run; the sweep said only, 60 s later,
    that the cluster had no workers. It is now named at once, and nothing runs."""
    dask.add_workers(1, before=before)
    out = tmp_path / "s"
    t0 = time.time()
    with pytest.raises(ClusterError, match=r"the Dask worker tcp://127\.0\.0\.1:\d+ " + said):
        run_sweep(slow_config(tiny), out, scheduler=dask.address, worker_timeout=30)
    assert time.time() - t0 < 60
    assert _recorded(out) == 0
    assert dask.workers[0].poll() is None, "the worker was only asked, not sent a run"


def test_a_worker_of_another_version_joining_mid_sweep_stops_it(dask, tiny, tmp_path, cache):
    cfg = slow_config(tiny)
    dask.add_workers(1)
    out = tmp_path / "s"

    def progress(done, total, info):  # the stranger joins after the first record, while the
        if done == 1 and len(dask.workers) == 1:  # other worker is held (runs stay pending)
            good = dask.workers[0]
            os.kill(good.pid, signal.SIGSTOP)
            try:
                dask.add_workers(1, before=OTHER_UAVHO)
            finally:
                os.kill(good.pid, signal.SIGCONT)
    with pytest.raises(ClusterError, match=r"the Dask worker \S+ runs uavho 0\.0\.1.*; the sweep "
                                           r"stopped with \d+ of 8 runs recorded") as err:
        run_sweep(cfg, out, scheduler=dask.address, progress=progress)
    assert "\n" not in str(err.value)
    assert str(err.value).endswith("their tables written; then uavho sweep --out "
                                   f"{out} --resume runs the rest"), err.value
    n = _recorded(out)
    assert 1 <= n < 8 and len(_rows(out)) == n


def test_a_worker_swapped_for_one_of_another_version_mid_sweep_stops_it(dask, tiny, tmp_path,
                                                                         cache):
    """A worker that leaves and another that joins between two looks at the cluster: the same
    number of workers, and the newcomer is asked all the same."""
    cfg = slow_config(tiny)
    dask.add_workers(2)
    out = tmp_path / "s"

    def progress(done, total, info):  # (the sweep looks at its cluster only between these)
        if done == 1 and len(dask.workers) == 2:
            dask.kill(dask.workers[1])
            deadline = time.time() + 30
            while dask.n_workers() != 1 and time.time() < deadline:
                time.sleep(0.05)
            dask.add_workers(1, before=OTHER_UAVHO, wait=False)
            dask.wait_for(2)
    with pytest.raises(ClusterError, match=r"the Dask worker \S+ runs uavho 0\.0\.1.*; the sweep "
                                           r"stopped with \d+ of 8 runs recorded") as err:
        run_sweep(cfg, out, scheduler=dask.address, progress=progress)
    assert "\n" not in str(err.value)
    n = _recorded(out)
    assert 1 <= n < 8 and len(_rows(out)) == n


def test_the_version_table_of_distributed_is_one_line():
    table = ("Mismatched versions found\n\n+---------+--------+-----------+---------+\n"
             "| Package | Client | Scheduler | Workers |\n"
             "+---------+--------+-----------+---------+\n"
             "| numpy   | 2.4.6  | 2.4.6     | 2.3.0   |\n"
             "| python  | 3.11.7 | 3.11.7    | {'3.12.1', '3.11.7'} |\n"
             "+---------+--------+-----------+---------+")
    line = dask_cluster.version_mismatch(table)
    assert line == ("the Dask cluster runs other package versions than this machine (numpy: "
                    "client 2.4.6, scheduler 2.4.6, workers 2.3.0; python: client 3.11.7, "
                    "scheduler 3.11.7, workers {'3.12.1', '3.11.7'}); runs may differ from "
                    "local ones")
    assert dask_cluster.version_mismatch("no table") == (
        "the Dask cluster runs other package versions than this machine; runs may differ "
        "from local ones")


# --------------------------------------------------------------------------- bad addresses


@contextlib.contextmanager
def _http_server():
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    finally:
        srv.shutdown()
        srv.server_close()


@contextlib.contextmanager
def _banner_server(banner=b"SSH-2.0-OpenSSH_9.6\r\n"):
    """A TCP service that is not Dask: it greets every client with a line of text."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    s.settimeout(0.2)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            with contextlib.suppress(OSError):
                c, _ = s.accept()
                c.sendall(banner)
                c.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{s.getsockname()[1]}"
    finally:
        stop.set()
        t.join(2)
        s.close()


def _closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return contextlib.nullcontext(f"tcp://127.0.0.1:{port}")


@pytest.mark.parametrize("server, needle", [
    (_http_server, "no Dask scheduler answered within 2 s"),
    (_banner_server, "what answers there is not a Dask scheduler"),
    (_closed_port, "cannot reach a Dask scheduler there (Timed out trying to connect"),
    (lambda: contextlib.nullcontext("not a url"), "is not a scheduler address"),
    (lambda: contextlib.nullcontext("tcp://scheduler-host"), "is not a scheduler address"),
    (lambda: contextlib.nullcontext("tcp://scheduler-host:99999"), "a port in 1-65535"),
    (lambda: contextlib.nullcontext("tcp://:8786"), "'tcp://:8786' names no host"),
    (lambda: contextlib.nullcontext("tls://127.0.0.1:1"), "a tls:// address needs Dask's TLS "
                                                          "settings"),
])
def test_an_address_that_is_no_dask_scheduler_is_one_line_in_bounded_time(cli, tiny, tmp_path,
                                                                           cache, server, needle):
    out = tmp_path / "out"
    with server() as address:
        t0 = time.time()
        code, _, err = cli("sweep", "--scenario", tiny, "--out", out, "--algorithms", "shortest",
                           "--altitudes", "40", "--scheduler", address, "--connect-timeout", "2")
        took = time.time() - t0
    assert code == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert needle in err and "--scheduler" in err, err
    assert took < 10, took  # 2 s, plus building the map
    assert not out.exists()
