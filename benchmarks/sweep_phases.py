"""When each phase of a ``uavho sweep`` command ends, in seconds from the process's start.

The sweep's wall time on this 2-core VM drifts by seconds between runs; its phases say where
the time goes (reading the maps, the kernels' warm-up on the workers, the runs, the tables)::

    NUMBA_CACHE_DIR=$(mktemp -d) python -m benchmarks.sweep_phases --out DIR --no-report

takes the arguments of ``uavho sweep`` and prints, on stderr, a line per phase; with an empty
``NUMBA_CACHE_DIR`` (as above) the warm-up compiles every kernel: the cold sweep of
docs/benchmarks.md.
"""

from __future__ import annotations

import functools
import sys
import time

T0 = time.perf_counter()


def _say(what: str) -> None:
    print(f"{time.perf_counter() - T0:7.2f} s  {what}", file=sys.stderr, flush=True)


def _timed(owner, name: str, label: str) -> None:
    """Wrap ``owner.name`` to report when it ends."""
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        finally:
            _say(label if name != "ready" or not kwargs.get("planners_only")
                 else "warm-up: the exact planner's kernels loaded (the optima may start)")

    setattr(owner, name, wrapped)


def main(argv: list[str]) -> None:
    from uavho.cli.entry import run
    from uavho.sweep import runner
    _say("imported the sweep")
    _timed(runner, "_heatmaps", "maps read (or built) and checked")
    _timed(runner, "_tasks", "optima computed, tasks built")
    _timed(runner.LocalPool, "ready", "warm-up: every kernel loaded (the runs may start)")
    _timed(runner, "_wind_up", "runs done, tables written")
    sys.argv = ["uavho", "sweep", *argv]
    try:
        run()
    finally:
        _say("command done")


if __name__ == "__main__":
    main(sys.argv[1:])
