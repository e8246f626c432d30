"""Sweeps: expand a grid of configurations, run every point (local processes or a Dask cluster),
record each finished run durably, and regenerate the result tables (docs/formats.md).

A sweep directory holds:

- ``sweep.json``: the sweep's configuration (what ``--resume`` compares against);
- ``records/<run_id>.json``: one file per finished run, written atomically the moment it finishes;
- ``runs.csv``, ``summary.csv``, ``summary.md``, ``runs.h5``: derived from the records, rebuilt at
  the end of every (also interrupted) sweep;
- ``.lock``: flock-ed by the sweep that is running (the kernel releases it if that process dies).

Results never depend on the executor or the number of workers: every run is a pure function of its
:class:`RunSpec` (seeds included) and the heatmap file.

The package is split by concern:

- :mod:`.spec`: what a sweep runs (:class:`SweepConfig`, :class:`RunSpec`, the record columns);
- :mod:`.runner`: running it (:func:`execute` one run, the executors, :func:`run_sweep`);
- :mod:`.folder`: the sweep folder (:class:`SweepDir`: configuration, records, lock), read and
  checked in one place for both the sweep and the report (:func:`load_sweep`);
- :mod:`.stats`: statistics and tables (:func:`summarize`, :func:`mean_ci95`, :func:`write_tables`).
"""

from .folder import (
    RUN_FORMAT,
    SWEEP_FORMAT,
    SWEEP_FORMAT_VERSION,
    Sweep,
    SweepDir,
    check_record,
    load_sweep,
)
from .runner import SweepResult, Task, execute, make_executor, prepare, run_sweep
from .spec import (
    ALGORITHMS,
    BASELINE_LABELS,
    CONFIG_COLUMNS,
    METRIC_COLUMNS,
    RUN_COLUMNS,
    TAIL_COLUMNS,
    TIMING_COLUMNS,
    RunSpec,
    SweepConfig,
    display_label,
    weights_label,
)
from .stats import (
    SUMMARY_KEYS,
    SUMMARY_METRICS,
    format_mean_ci,
    mean_ci95,
    reached_only,
    samples,
    summarize,
    summary_markdown,
    write_tables,
)

__all__ = [
    "ALGORITHMS", "BASELINE_LABELS", "CONFIG_COLUMNS", "METRIC_COLUMNS", "RUN_COLUMNS",
    "RUN_FORMAT", "SUMMARY_KEYS", "SUMMARY_METRICS", "SWEEP_FORMAT", "SWEEP_FORMAT_VERSION",
    "TAIL_COLUMNS", "TIMING_COLUMNS", "RunSpec", "Sweep", "SweepConfig", "SweepDir",
    "SweepResult", "Task", "check_record", "display_label", "execute", "format_mean_ci",
    "load_sweep", "make_executor", "mean_ci95", "prepare", "reached_only", "run_sweep", "samples",
    "summarize", "summary_markdown", "weights_label", "write_tables",
]
