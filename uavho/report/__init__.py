"""Figures and a Markdown report from a sweep directory (docs/sweeps.md#report,
docs/formats.md#sweep; the paper's Figs. 1–5).

``write_report(DIR)`` reads ``DIR/sweep.json`` and ``DIR/records/*.json`` (never re-running
anything), checks them, and writes ``DIR/figures/<name>.<fmt>`` and ``DIR/report.md``:

========================  ==========================================================================
``coverage``              Fig. 1: best-RSRP map per altitude, shared dBm scale, T_th contour, sites
``learning``              Fig. 2: smoothed episode return per weight set, band over seeds, −J_opt
``comparison``            Fig. 3: handoffs, disconnectivity %, battery % per altitude and algorithm
``trajectories``          Fig. 4: every algorithm's path at one altitude over the best-server map
``rsrp_cdf``              Fig. 5: CDF of the serving RSRP along each trajectory, T_th line
``optimality_gap``        beyond the paper: (J − J_opt) / J_opt per altitude, algorithm, weight set
``pareto``                beyond the paper: handoffs against disconnectivity, non-dominated points
========================  ==========================================================================

Each figure has its own function returning a :class:`matplotlib.figure.Figure` (built without
pyplot, so no global state and no display are involved; files are drawn by the Agg renderer), so
that tests can inspect what was drawn before anything is saved. matplotlib is imported only in this
package, and only when a figure is made: ``import uavho`` stays light.

Every algorithm label ("Sh. Path", "RSRP", "Prop. 1", …) keeps one colour of the Okabe–Ito
colour-blind-safe palette across all figures (:func:`series_colors`).

The sweep folder is read and checked by :func:`uavho.sweep.load_sweep` (re-exported here), the
same code that ``uavho sweep --resume`` uses. Modules: :mod:`.loading` (the heatmaps of a sweep),
:mod:`.common` (series, colours, matplotlib setup, legend), one module per kind of figure
(:mod:`.coverage`, :mod:`.learning`, :mod:`.comparison` with the optimality gap,
:mod:`.trajectories`, :mod:`.cdf`, :mod:`.pareto`) and :mod:`.document` (:func:`write_report`,
captions, ``report.md``).
"""

from ..sweep import Sweep, load_sweep
from .cdf import cdf_figure, ecdf
from .common import (
    COLUMN_WIDTH_IN,
    FIGURE_ALTITUDE_M,
    FIXED_COLORS,
    OKABE_ITO,
    series_colors,
    series_name,
    series_order,
)
from .comparison import COMPARISON_METRICS, comparison_figure, gap_figure
from .coverage import coverage_figure
from .document import FIGURES, FORMATS, ReportResult, write_report
from .learning import learning_figure, moving_mean, smoothing_window
from .loading import load_heatmaps
from .missions import beats_shortest, missions_figure
from .pareto import pareto_figure, pareto_front
from .trajectories import (
    best_server,
    best_server_borders,
    handoff_indices,
    trajectories_figure,
)

__all__ = [
    "FIGURE_ALTITUDE_M",
    "COLUMN_WIDTH_IN", "COMPARISON_METRICS", "FIGURES", "FIXED_COLORS", "FORMATS", "OKABE_ITO",
    "ReportResult", "Sweep", "best_server", "best_server_borders", "cdf_figure",
    "comparison_figure", "coverage_figure", "ecdf", "gap_figure", "handoff_indices",
    "learning_figure", "load_heatmaps", "load_sweep", "missions_figure", "beats_shortest",
    "moving_mean", "pareto_figure",
    "pareto_front", "series_colors", "series_name", "series_order", "smoothing_window",
    "trajectories_figure", "write_report",
]
