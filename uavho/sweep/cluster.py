"""A sweep on a Dask cluster (``uavho sweep --scheduler ADDRESS``) that never hangs and survives
lost workers (docs/sweeps.md#dask).

- **Checked before use.** The address must read ``[tcp://]HOST:PORT``; then the scheduler is
  asked who it is, within ``connect_timeout`` seconds, before a ``Client`` is made: nothing
  listening, an HTTP server on the port (it never answers Dask's handshake), another TCP service
  (whose first bytes Dask would read as the length of a message of exabytes) or a worker's port
  are one line each (:class:`ClusterError`).
- **Retried.** Runs are submitted with ``retries=RETRIES``: a run that raises on a worker is tried
  again, on any worker; the runs of a worker that dies are re-run on the others by the scheduler
  itself (up to its ``distributed.scheduler.allowed-failures`` deaths per run). Only a run that
  fails on every try is reported as failed.
- **Watched.** While the sweep waits for results, :meth:`DaskPool.watch` asks the scheduler how
  many workers it has (once a second): none for ``worker_timeout`` seconds, or a scheduler that
  does not answer for ``connect_timeout`` seconds, stops the sweep with one line; the sweep keeps
  every recorded run and writes their tables.
- **Workers that can run uavho.** Every worker is asked, before the first run and whenever the
  number of workers changes, to import uavho and name its version: a worker without uavho (it
  would die reading its first run, and the sweep would only see its workers vanish) or with
  another version (the table would mix two versions' runs) stops the sweep with one line naming
  the worker. distributed's table of package versions that differ between this machine and the
  cluster becomes one warning.

distributed's own log lines (reconnection attempts, tasks of lost workers, cancelled futures) are
silenced while the pool is open: what happens is said in that one line.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
import warnings
from collections.abc import Callable

from .._version import __version__
from ..errors import ClusterError, ConfigError
from ..inputs import brief

#: Seconds to wait for a scheduler to answer: when connecting, and while a sweep runs.
CONNECT_TIMEOUT_S = 10.0
#: Seconds a sweep waits while the scheduler has no worker before it stops.
WORKER_TIMEOUT_S = 60.0
#: Further tries of a run that raises on a worker (so at most 3 tries in all).
RETRIES = 2
#: Seconds between two looks at the cluster while a sweep waits.
WATCH_INTERVAL_S = 1.0
#: Seconds a worker may take to import uavho when asked (:meth:`DaskPool.check_workers`).
IMPORT_TIMEOUT_S = 120.0
#: The placeholder of an address in messages and help texts.
EXAMPLE_ADDRESS = "tcp://scheduler-host:8786"
#: What a worker evaluates to show it can run a sweep: it imports the module a run is unpickled
#: from and names the version (a string for the builtin ``eval``, so that asking needs no
#: uavho on the worker to unpickle)
_WORKER_PROBE = "__import__('uavho.sweep.runner').__version__"
_LOGGERS = ("distributed", "tornado", "asyncio")


class SchedulerLost(ClusterError):
    """The scheduler stopped answering while the sweep ran (or cancelled its runs)."""


class WorkerUnfit(ClusterError):
    """A worker cannot import uavho, or runs another version of it."""


def _shown(address) -> str:
    return repr(brief(address, 80))


def check_address(address) -> str:
    """``address`` if it names a Dask scheduler's endpoint (``tcp://HOST:PORT``, or another
    scheme of distributed's with a host and a port), else :class:`ConfigError`."""
    try:
        from distributed.comm.addressing import get_address_host_port, parse_address
    except ImportError:
        raise ConfigError("--scheduler needs dask's distributed package: pip install "
                          "'uavho[dask]'") from None
    text = str(address).strip()
    try:
        scheme, _ = parse_address(text)  # no scheme: tcp
        host, port = get_address_host_port(text)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {_shown(address)} is not a scheduler address "
                          f"({brief(exc, 80)}); give tcp://HOST:PORT, e.g. {EXAMPLE_ADDRESS}"
                          ) from None
    if not host or any(c.isspace() for c in host):
        what = "names no host" if not host else "has a space in its host name"
        raise ConfigError(f"--scheduler {_shown(address)} {what}; give tcp://HOST:PORT, "
                          f"e.g. {EXAMPLE_ADDRESS}")
    if not 0 < int(port) < 65536:
        raise ConfigError(f"--scheduler {_shown(address)}: the port {port} is out of range; give "
                          f"tcp://HOST:PORT with a port in 1-65535, e.g. {EXAMPLE_ADDRESS}")
    return text if "://" in text else f"{scheme}://{text}"


def silence_logs() -> Callable[[], None]:
    """Make distributed, tornado and asyncio log nothing (their child loggers too: distributed
    gives some their own levels); returns what restores them."""
    names = set(_LOGGERS) | {n for n in list(logging.root.manager.loggerDict)
                             if n.split(".")[0] in _LOGGERS}
    loggers = [logging.getLogger(name) for name in sorted(names)]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)

    def restore() -> None:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)
    return restore


@contextlib.contextmanager
def quiet_logs():
    """distributed, tornado and asyncio log nothing within the block."""
    restore = silence_logs()
    try:
        yield
    finally:
        restore()


def _bounded(fn, timeout: float, what: str):
    """``fn()`` in a daemon thread, waited for at most ``timeout`` s (then TimeoutError naming
    ``what``; the thread is left to end by itself). Its exception is raised here."""
    out: dict = {}

    def run():
        try:
            out["value"] = fn()
        except BaseException as exc:  # handed to the caller
            out["error"] = exc

    t = threading.Thread(target=run, name=f"uavho-{what}", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise TimeoutError(f"{what} took more than {timeout:g} s")
    if "error" in out:
        raise out["error"]
    return out["value"]


def probe(address: str, timeout: float = CONNECT_TIMEOUT_S) -> dict:
    """Ask the Dask server at ``address`` who it is (its ``identity``), within ``timeout`` s.

    Returns the scheduler's identity (``services``, ``n_workers``, …). Raises ClusterError when
    nothing answers, when what answers does not speak Dask's protocol, or when it is not a
    scheduler (a worker, a nanny)."""
    from distributed.comm import connect

    async def ask():  # connecting gives up first, so that it is said as such
        comm = await connect(address, timeout=max(timeout - 0.5, timeout / 2))
        try:
            await comm.write({"op": "identity", "reply": True})  # what any Dask server answers
            return await comm.read()
        finally:
            comm.abort()

    where = f"--scheduler {_shown(address)}"
    try:
        with quiet_logs():
            info = _bounded(lambda: asyncio.run(asyncio.wait_for(ask(), timeout)), timeout + 2,
                            "the scheduler's answer")
    except TimeoutError:  # before OSError: TimeoutError is one
        raise ClusterError(f"{where}: no Dask scheduler answered within {timeout:g} s (something "
                           "else listens there, or nothing does and the connection timed out); "
                           "check the address and the port") from None
    except OSError as exc:
        raise ClusterError(f"{where}: cannot reach a Dask scheduler there "
                           f"({brief(exc, 120)})") from None
    except Exception as exc:  # a foreign service's reply is no Dask message
        if address.startswith("tls://") and "ssl" in str(exc).lower():  # before any reply
            raise ClusterError(f"{where}: a tls:// address needs Dask's TLS settings (the "
                               "certificates, in the Dask configuration's distributed.comm.tls "
                               "keys); give them, or the scheduler's tcp:// address") from None
        raise ClusterError(f"{where}: what answers there is not a Dask scheduler (its reply "
                           f"is no Dask message: {type(exc).__name__}: {brief(exc, 80)})") from None
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        what = f"is a Dask {brief(kind, 20)}" if isinstance(kind, str) else \
            "answers as a Dask server"
        raise ClusterError(f"{where} {what}, not the scheduler; give the scheduler's address "
                           f"(dask scheduler prints it: Scheduler at: tcp://…)")
    return info


def version_mismatch(table: str) -> str:
    """One line of distributed's ``VersionMismatchWarning`` table (``| package | client |
    scheduler | workers |`` rows)."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in table.splitlines() if line.lstrip().startswith("|")]
    head, rows = (rows[0], rows[1:]) if rows else ([], [])
    said = "; ".join(f"{r[0]}: " + ", ".join(f"{h.lower()} {v}" for h, v in zip(head[1:], r[1:]))
                     for r in rows if len(r) == len(head) and len(r) > 1)
    return ("the Dask cluster runs other package versions than this machine"
            + (f" ({brief(said, 300)})" if said else "") + "; runs may differ from local ones")


class DaskPool:
    """A Dask cluster as a sweep uses it: a concurrent.futures executor whose runs are retried,
    :meth:`watch` to call while waiting, :meth:`close`. ``dashboard`` is the scheduler's
    dashboard address, or None when it runs none (bokeh is not installed where it runs)."""

    remote = True

    def __init__(self, address: str, *, connect_timeout: float = CONNECT_TIMEOUT_S,
                 worker_timeout: float = WORKER_TIMEOUT_S,
                 on_warning: Callable[[str], None] | None = None):
        self.address = check_address(address)
        self.connect_timeout, self.worker_timeout = float(connect_timeout), float(worker_timeout)
        self._warn = on_warning or (lambda message: None)
        info = probe(self.address, self.connect_timeout)
        from distributed import Client
        self._restore_logs = silence_logs()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                self.client = _bounded(lambda: Client(self.address, timeout=self.connect_timeout,
                                                      set_as_default=False),
                                       self.connect_timeout + 5, "connecting the Dask client")
        except Exception as exc:  # the cluster's state, not a bug
            self._restore_logs()
            raise ClusterError(f"--scheduler {_shown(self.address)}: the Dask client cannot "
                               f"connect ({type(exc).__name__}: {brief(exc, 100)})") from None
        self._pass_on(caught)
        self.executor = self.client.get_executor(retries=RETRIES, pure=False)
        self.dashboard = None
        if "dashboard" in (info.get("services") or {}):
            with contextlib.suppress(Exception):
                self.dashboard = self.client.dashboard_link
        self._next_look = 0.0
        self._no_workers_since: float | None = None
        self._silent_since: float | None = None
        self._checked: set[str] = set()  # the workers that answered check_workers
        try:
            self.check_workers()
        except BaseException:
            self.close(stop=True)
            raise

    def _pass_on(self, caught) -> None:
        """distributed's warnings while connecting: its table of package versions that differ
        between here, the scheduler and the workers as one warning line, the others as they
        were."""
        for w in caught:
            if type(w.message).__name__ == "VersionMismatchWarning":
                self._warn(version_mismatch(str(w.message)))
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)

    def check_workers(self) -> bool:
        """Ask every worker not asked before to import uavho and name its version; raise
        ClusterError naming a worker that cannot, or that runs another version than this one.
        A cluster that does not answer within IMPORT_TIMEOUT_S, or a worker that cannot be
        reached (it died meanwhile: a lost worker changes nothing), is not held against it: the
        watch asks again at its next look. True when every worker answered."""
        try:
            answers = _bounded(lambda: self.client.run(eval, _WORKER_PROBE, on_error="return"),
                               IMPORT_TIMEOUT_S, "asking the Dask workers for uavho")
        except Exception:  # no answer, or the cluster changed under the question
            return False
        whole = True
        for worker in sorted(set(answers) - self._checked):
            found = answers[worker]
            if isinstance(found, (OSError, TimeoutError)):  # (CommClosedError is an OSError)
                whole = False
                continue
            if isinstance(found, ImportError):  # (ModuleNotFoundError: not installed there)
                raise WorkerUnfit(f"the Dask worker {worker} cannot import uavho "
                                  f"({type(found).__name__}: {brief(found, 80)}); install "
                                  f"uavho {__version__} where the workers run (the same "
                                  f"package or source as here)")
            if isinstance(found, BaseException):  # uavho there refuses its environment
                raise WorkerUnfit(f"the Dask worker {worker} cannot run uavho "
                                  f"({type(found).__name__}: {brief(found, 160)}); fix that "
                                  "where the worker runs")
            if found != __version__:
                raise WorkerUnfit(f"the Dask worker {worker} runs uavho {brief(found, 20)}, "
                                   f"this sweep uavho {__version__} (one table would mix the "
                                   f"runs of two versions); install uavho {__version__} on "
                                   f"every worker")
            self._checked.add(worker)
        return whole

    def lost(self) -> SchedulerLost:
        return SchedulerLost(f"lost the Dask scheduler at {self.address} (no answer for "
                             f"{self.connect_timeout:g} s)")

    def watch(self) -> None:
        """Raise ClusterError when the scheduler has had no worker for ``worker_timeout`` s or
        has not answered for ``connect_timeout`` s; warn once when it has no worker left. A look
        at the cluster at most every WATCH_INTERVAL_S."""
        now = time.monotonic()
        if now < self._next_look:
            return
        self._next_look = now + WATCH_INTERVAL_S
        if self.client.status in ("closing", "closed"):
            raise self.lost()
        try:  # the workers' addresses (and their threads: the lightest question naming them)
            workers = set(self.client.sync(self.client.scheduler.ncores, workers=None,
                                           callback_timeout=min(self.connect_timeout, 5.0)))
        except Exception:  # no answer, whatever the reason
            self._silent_since = self._silent_since or now
            if now - self._silent_since >= self.connect_timeout:
                raise self.lost() from None
            return
        self._silent_since = None
        if workers:
            self._no_workers_since = None
            if workers - self._checked:  # one joined (also in place of one that left): ask it
                self.check_workers()  # (again at the next look if it did not answer)
            return
        if self._no_workers_since is None:
            self._no_workers_since = now
            self._warn(f"the Dask scheduler at {self.address} has no workers; waiting up to "
                       f"{self.worker_timeout:g} s for one (--worker-timeout)")
        elif now - self._no_workers_since >= self.worker_timeout:
            raise ClusterError(f"no Dask workers for {self.worker_timeout:g} s at "
                               f"{self.address}")

    def close(self, stop: bool = False) -> None:
        """Close the client (the runs in flight are dropped), within ``connect_timeout`` s even
        when the scheduler is gone."""
        with contextlib.suppress(Exception):
            _bounded(lambda: self.client.close(timeout=self.connect_timeout),
                     self.connect_timeout + 2, "closing the Dask client")
        self._restore_logs()
