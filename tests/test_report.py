"""Figures and report.md from a sweep folder: files are valid images, what is drawn matches the
records it was drawn from, and bad folders give one clear line."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_laid_out, small_scenario_dict, write_scenario_toml
from matplotlib.colors import to_rgba

from uavho.errors import ConfigError
from uavho.report import (
    FIGURES,
    best_server_borders,
    cdf_figure,
    comparison_figure,
    coverage_figure,
    ecdf,
    gap_figure,
    learning_figure,
    load_heatmaps,
    load_sweep,
    moving_mean,
    pareto_figure,
    pareto_front,
    series_colors,
    series_order,
    trajectories_figure,
    write_report,
)
from uavho.report.coverage import NO_SIGNAL_COLOR, share_text
from uavho.sweep import SweepConfig, run_sweep

ROOT = Path(__file__).resolve().parent.parent
ALTITUDES = (40.0, 80.0)
THRESHOLD = -65.0
SERIES = ["Sh. Path", "RSRP", "Prop. 1", "Prop. 2", "Optimal · Prop. 1", "Optimal · Prop. 2"]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """One tiny sweep for the whole module: 2 altitudes, 2 seeds, 2000 episodes."""
    base = tmp_path_factory.mktemp("report")
    scenario = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    cache = base / "cache"
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=ALTITUDES, seeds=(0, 1), episodes=2000)
    res = run_sweep(cfg, base / "sweep", jobs=1, cache_dir=cache)
    assert res.ran == len(cfg.expand()) and not res.interrupted
    return {"dir": base / "sweep", "cache": cache, "scenario": scenario, "base": base,
            "maps": res.heatmaps}


@pytest.fixture(scope="module")
def sweep(made):
    return load_sweep(made["dir"])


@pytest.fixture(scope="module")
def heatmaps(sweep, made):
    return load_heatmaps(sweep, cache_dir=made["cache"])


@pytest.fixture(scope="module")
def csv_rows(made):
    """runs.csv as written by the sweep: an independent view of the same data."""
    with open(made["dir"] / "runs.csv") as f:
        return list(csv.DictReader(f))


def _copy(made, tmp_path, name="copy") -> Path:
    dst = tmp_path / name
    shutil.copytree(made["dir"], dst, ignore=shutil.ignore_patterns("figures", "report.md"))
    return dst


def _csv_mean(rows, label, h, metric, w=(0.025, 0.9, 0.075)):
    sel = [float(r[metric]) for r in rows if r["label"] == label and float(r["altitude_m"]) == h
           and (r["algorithm"] not in ("shortest", "rsrp", "optimal")
                or tuple(float(r[k]) for k in ("w_en", "w_sig", "w_ho")) == w)]
    assert sel, (label, h)
    return sum(sel) / len(sel)


def _by_gid(artists, prefix):
    return [a for a in artists if (a.get_gid() or "").startswith(prefix)]


# --------------------------------------------------------------------------- files


def test_every_figure_is_a_valid_png_and_report_md_embeds_them(made, tmp_path):
    import matplotlib.image
    d = _copy(made, tmp_path)
    res = write_report(d, cache_dir=made["cache"])
    # the distributions need missions, the altitude figure 3-D runs (tests/test_sweep_layers.py)
    one_mission = [f for f in FIGURES if f not in ("missions", "altitude")]
    assert list(res.figures) == one_mission
    md = res.report.read_text()
    assert "| algorithm | h [m] |" in md and "| Prop. 2 | 80 |" in md  # the summary table
    for name in one_mission:
        p = d / "figures" / f"{name}.png"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(p)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600  # 3.5 in at 300 dpi
        assert img.shape[1] < 1300  # still single-column width
        line = f"](figures/{name}.png)"
        assert line in md
        caption = md.split(line, 1)[1].strip().splitlines()[0]
        assert caption.startswith("*") and len(caption) > 40
    assert "h = 80 m" in res.captions["trajectories"] and "-65 dBm" in res.captions["rsrp_cdf"]
    assert not list((d / "figures").glob(".*tmp"))  # atomic writes leave no temporaries
    # Fig. 2's window is the figure's: 1 % of each curve's longest run
    from uavho.rl.train import smoothing_window
    longest = {}
    for r in load_sweep(d).records:
        if r["row"]["algorithm"] == "qlearning":
            key = (r["row"]["label"], r["row"]["altitude_m"])
            longest[key] = max(longest.get(key, 0), len(r["learning_curve"]["episode_return"]))
    ws = sorted({smoothing_window(n) for n in longest.values()})
    shown = f"{ws[0]}" if len(ws) == 1 else f"{ws[0]}–{ws[-1]}"
    assert f"a {shown}-episode moving mean (1 % of the longest run" in res.captions["learning"]


def test_a_report_takes_the_maps_its_sweep_read_instead_of_reading_them_again(
        made, tmp_path, monkeypatch):
    """``uavho sweep`` hands its report the maps it read (``SweepResult.heatmaps``): the same
    figures without a read; a report without them reads the files (which the patch refuses)."""
    import uavho.store as store
    d = _copy(made, tmp_path)
    maps = made["maps"]
    assert sorted(maps) == list(ALTITUDES) and all(hm.path and hm.identity for hm in maps.values())
    reference = write_report(_copy(made, tmp_path, "reference"), cache_dir=made["cache"])

    def refuse(*args, **kwargs):
        raise AssertionError("a map file was read again")

    monkeypatch.setattr(store, "open_hdf5", refuse)
    res = write_report(d, cache_dir=made["cache"], maps=maps)
    assert list(res.figures) == list(reference.figures)
    for name, path in res.figures.items():
        assert path.read_bytes() == reference.figures[name].read_bytes(), name
    assert res.report.read_text() == reference.report.read_text().replace("reference", "copy")
    with pytest.raises(AssertionError, match="read again"):
        write_report(d, cache_dir=made["cache"])


def test_pdf_through_the_cli_and_svg(made, tmp_path, cli):
    d = _copy(made, tmp_path)
    code, out, err = cli("report", d, "--format", "pdf", "--cache-dir", made["cache"])
    assert code == 0, err
    for name in (f for f in FIGURES if f not in ("missions", "altitude")):
        p = d / "figures" / f"{name}.pdf"
        assert p.read_bytes()[:5] == b"%PDF-"
        assert str(p) in out
    assert str(d / "report.md") in out
    assert "[coverage.pdf](figures/coverage.pdf)" in (d / "report.md").read_text()
    res = write_report(d, fmt="svg", cache_dir=made["cache"], altitude_m=45)
    assert res.altitude_m == 40.0  # the nearest altitude of the sweep
    assert any("nearest" in n for n in res.notes)
    text = (d / "figures" / "rsrp_cdf.svg").read_text()
    assert "<svg" in text[:500]
    write_report(d, fmt="svg", altitude_m=40.0, cache_dir=made["cache"])  # again: the same file
    assert (d / "figures" / "rsrp_cdf.svg").read_text() == text


# --------------------------------------------------------------------------- content


def test_the_trajectory_markers_sit_where_the_runs_start_and_end():
    """A --start / --goal on a cell border is drawn at the grid point the planners fly from (the
    trial's simple_street_canyon sweep: (20, 20) m on a 20 m grid flew from (30, 30))."""
    from types import SimpleNamespace

    from uavho.mission import grid_centre_m, snap_endpoints
    from uavho.report.trajectories import _scenario_points

    x = (np.arange(10) + 0.5) * 20.0
    grid = SimpleNamespace(x=x, y=x, step_m=20.0)
    for start, goal in [((20.0, 20.0), (180.0, 180.0)), ((50.0, 41.0), (110.0, 159.9))]:
        cfg = SimpleNamespace(start_m=start, goal_m=goal, missions=())
        flown = snap_endpoints(start, goal, 20.0, 10)
        expected = tuple(tuple(grid_centre_m(p, 20.0)) for p in flown)
        assert _scenario_points(SimpleNamespace(config=cfg), grid) == expected
    assert expected == ((50.0, 50.0), (110.0, 150.0))
    cfg = SimpleNamespace(start_m=(20.0, 20.0), goal_m=(180.0, 180.0), missions=())
    assert _scenario_points(SimpleNamespace(config=cfg), grid) == ((30.0, 30.0), (190.0, 190.0))


@pytest.mark.parametrize("pct, text", [(99.6, "99.6"), (99.96, "99.9"), (100.0, "100"),
                                       (0.0, "0"), (0.3, "0.3"), (0.04, "0.1"), (42.4, "42"),
                                       (99.4, "99")])
def test_a_map_with_holes_never_reads_fully_covered(pct, text):
    assert share_text(pct) == text


def test_coverage_draws_each_altitudes_best_rsrp_with_the_threshold_contour(heatmaps):
    fig = coverage_figure(heatmaps, THRESHOLD)
    panels = [ax for ax in fig.axes if ax.images and ax.get_title()]
    assert len(panels) == len(ALTITUDES)
    clims = set()
    for ax, h in zip(panels, ALTITUDES):
        assert f"{h:g} m" in ax.get_title()
        best = heatmaps[h].best_rsrp()
        cov = 100 * float((best >= THRESHOLD).mean())
        assert f"{share_text(cov)} % covered" in ax.get_title()
        im = ax.images[0]
        np.testing.assert_array_equal(np.asarray(im.get_array()), best.T)  # [i,j] -> image rows y
        # no signal (NaN) is grey, apart from the white threshold contour and the colour scale
        assert im.cmap.get_bad() == pytest.approx(to_rgba(NO_SIGNAL_COLOR))
        assert im.origin == "lower"
        clims.add(im.get_clim())
        contours = _by_gid(ax.collections, "threshold")
        assert len(contours) == 1 and list(contours[0].levels) == [THRESHOLD]
        sites = _by_gid(ax.lines, "sites")[0]
        assert len(sites.get_xdata()) == 2  # the tiny scenario's two sites
        np.testing.assert_allclose(sorted(sites.get_xdata()), [110.0, 300.0])
        assert not sites.get_clip_on()  # a mast on the area's edge is drawn whole
    assert len(clims) == 1  # one shared colour scale
    assert panels[-1].get_xlabel() == "x [m]" and panels[0].get_ylabel() == "y [m]"
    assert "dBm" in fig.axes[-1].get_ylabel()  # the colour bar


@pytest.mark.parametrize("n", [1, 3, 5, 7, 9])
def test_coverage_of_any_number_of_altitudes_is_laid_out(heatmaps, n):
    """Beyond the paper's 2 x 2: no two panel titles overlap, every column has its x axis, the
    figure keeps its width."""
    import dataclasses

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    base = heatmaps[ALTITUDES[0]]
    maps = {20.0 + 10 * i: dataclasses.replace(base, attrs={**base.attrs,
                                                            "altitude_m": 20.0 + 10 * i})
            for i in range(n)}
    fig = coverage_figure(maps, THRESHOLD)
    assert_laid_out(fig, f"coverage of {n}")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    panels = [ax for ax in fig.axes if ax.images and ax.get_title()]
    assert len(panels) == n
    boxes = [ax.title.get_window_extent(canvas.get_renderer()) for ax in panels]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b), (n, a, b)
    columns = {round(ax.get_position().x0, 3) for ax in panels}
    labelled = {round(ax.get_position().x0, 3) for ax in panels if ax.get_xlabel() == "x [m]"}
    assert labelled == columns


def test_comparison_bars_are_the_means_of_runs_csv(sweep, csv_rows):
    fig = comparison_figure(sweep)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["handoffs", "disconnectivity [%]", "battery [%]"]
    assert axes[-1].get_xlabel() == "altitude h [m]"
    assert [t.get_text() for t in axes[-1].get_xticklabels()] == ["40", "80"]
    for ax, metric in zip(axes, ("handoffs", "disconnectivity_pct", "battery_pct")):
        bars = _by_gid(ax.patches, "bar:")
        assert len(bars) == len(SERIES) * len(ALTITUDES)
        for s in SERIES:
            mine = sorted(_by_gid(bars, f"bar:{s}"), key=lambda b: b.get_x())
            assert len(mine) == len(ALTITUDES)
            label = "Optimal" if s.startswith("Optimal") else s
            w = (0.04, 0.8, 0.16) if s.endswith("Prop. 2") else (0.025, 0.9, 0.075)
            for bar, h in zip(mine, ALTITUDES):
                assert bar.get_height() == pytest.approx(_csv_mean(csv_rows, label, h, metric, w))
    # Q-learning has two seeds: its 95 % whiskers are drawn when seeds differ, never for baselines
    assert not _by_gid(axes[0].collections, "ci:Sh. Path")


def test_learning_curves_one_line_per_weight_set_and_the_optimum(sweep):
    fig = learning_figure(sweep)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == len(ALTITUDES)
    recs = [r for r in sweep.records if r["row"]["algorithm"] == "qlearning"]
    for ax, h in zip(panels, ALTITUDES):
        assert ax.get_title() == f"h = {h:g} m"
        lines = _by_gid(ax.lines, "return:")
        assert sorted(ln.get_label() for ln in lines) == ["Prop. 1", "Prop. 2"]
        assert len(_by_gid(ax.collections, "band:")) == 2
        for ln in lines:
            label = ln.get_label()
            curves = [np.asarray(r["learning_curve"]["episode_return"]) for r in recs
                      if r["row"]["label"] == label and r["row"]["altitude_m"] == h]
            assert len(curves) == 2
            w = max(1, len(curves[0]) // 100)
            # naive trailing moving mean of the last episode, averaged over seeds
            last = np.mean([c[-w:].mean() for c in curves])
            assert ln.get_ydata()[-1] == pytest.approx(last)
            assert ln.get_xdata()[-1] == len(curves[0])
            w_ho = 0.075 if label == "Prop. 1" else 0.16
            opt = [r["row"]["objective"] for r in sweep.records
                   if r["row"]["algorithm"] == "optimal" and r["row"]["altitude_m"] == h
                   and r["row"]["w_ho"] == w_ho]
            ref = _by_gid(ax.lines, f"optimum:{label}")[0]
            assert ref.get_ydata()[0] == pytest.approx(-opt[0])
    assert panels[-1].get_xlabel() == "episode" and panels[0].get_ylabel() == "episode return"


def test_learning_curves_of_runs_that_stop_at_different_episodes_run_to_the_longest(sweep):
    """A run that settled early ends early: each episode is the mean over the runs still
    training then, and the line runs to the longest run (it was cut at the shortest)."""
    import copy
    short = copy.deepcopy(sweep)
    recs = [r for r in short.records if r["row"]["algorithm"] == "qlearning"
            and r["row"]["label"] == "Prop. 1" and r["row"]["altitude_m"] == ALTITUDES[0]]
    a, b = (np.asarray(r["learning_curve"]["episode_return"], dtype=float) for r in recs)
    keep = len(b) // 3
    recs[1]["learning_curve"] = {k: v[:keep] for k, v in recs[1]["learning_curve"].items()}
    fig = learning_figure(short)
    ax = [ax for ax in fig.axes if ax.get_visible()][0]
    line = _by_gid(ax.lines, "return:Prop. 1")[0]
    x, y = line.get_xdata(), line.get_ydata()
    assert x[-1] == len(a)
    w = max(1, len(a) // 100)
    assert y[-1] == pytest.approx(a[-w:].mean())  # only the longer run is still training
    early = int(np.searchsorted(x, keep // 2))
    e = int(x[early])  # an episode both runs reached: their mean
    assert y[early] == pytest.approx(np.mean([c[max(0, e - w):e].mean() for c in (a, b)]))


@pytest.mark.parametrize("corner", ["low-left", "up-right", "low-right", "up-left"])
def test_the_mission_labels_stay_on_the_map_at_its_corners(sweep, heatmaps, monkeypatch,
                                                            corner):
    from uavho.report import trajectories
    hm = heatmaps[80.0]
    lo = (float(hm.x[0]), float(hm.y[0]))
    hi = (float(hm.x[-1]), float(hm.y[-1]))
    a, b = {"low-left": (lo, hi), "up-right": (hi, lo), "low-right": ((hi[0], lo[1]), (lo[0],
            hi[1])), "up-left": ((lo[0], hi[1]), (hi[0], lo[1]))}[corner]
    monkeypatch.setattr(trajectories, "_scenario_points", lambda sweep, hm: (a, b))
    fig = trajectories_figure(sweep, hm, 80.0)
    ax = fig.axes[0]
    fig.canvas.draw()
    box = ax.get_window_extent()
    labels = [t for t in ax.texts if t.get_text() in ("warehouse", "drop-off")]
    assert len(labels) == 2
    for t in labels:
        e = t.get_window_extent()
        assert box.x0 <= e.x0 and e.x1 <= box.x1 and box.y0 <= e.y0 and e.y1 <= box.y1, (
            t.get_text(), e, box)


def test_records_of_one_altitude_naming_two_maps_are_refused(made, tmp_path):
    from uavho.errors import DataError
    d = _copy(made, tmp_path)
    rec_path = sorted((d / "records").glob("*.json"))[-1]
    rec = json.loads(rec_path.read_text())
    rec["row"]["heatmap_key"] = "0" * 64
    rec_path.write_text(json.dumps(rec))
    with pytest.raises(DataError, match=r"at h = \d+ m name two radio maps"):
        write_report(d, cache_dir=made["cache"])


def test_trajectories_follow_the_records_and_mark_handoffs(sweep, heatmaps):
    hm = heatmaps[80.0]
    fig = trajectories_figure(sweep, hm, 80.0)
    ax = fig.axes[0]
    paths = _by_gid(ax.lines, "path:")
    assert sorted(p.get_gid()[5:] for p in paths) == sorted(SERIES)
    rows = {(r["row"]["label"], r["row"]["w_ho"], r["row"]["seed"]): r for r in sweep.records
            if r["row"]["altitude_m"] == 80.0}
    for p in paths:
        s = p.get_gid()[5:]
        key = {"Sh. Path": ("Sh. Path", 0.075, None), "RSRP": ("RSRP", 0.075, None),
               "Prop. 1": ("Prop. 1", 0.075, 0), "Prop. 2": ("Prop. 2", 0.16, 0),
               "Optimal · Prop. 1": ("Optimal", 0.075, None),
               "Optimal · Prop. 2": ("Optimal", 0.16, None)}[s]
        rec = rows[key]
        traj = np.asarray(rec["trajectory"])
        # drawn where it flies, up to the side-by-side offset of shared stretches (at most
        # 2.5 line spacings for 6 series, the mitre at most twice that; a spacing is ~1.1 pt,
        # under one 20 m grid cell at this size)
        off = np.hypot(p.get_xdata() - hm.x[traj[:, 0]], p.get_ydata() - hm.y[traj[:, 1]])
        assert off.max() <= 5 * hm.step_m, s
        ho = _by_gid(ax.lines, f"handoffs:{s}")[0]
        assert len(ho.get_xdata()) == rec["row"]["handoffs"]
        assert f"({rec['row']['handoffs']} HO)" in p.get_label()
    w = _by_gid(ax.lines, "warehouse")[0]
    d = _by_gid(ax.lines, "dropoff")[0]
    assert (w.get_xdata()[0], w.get_ydata()[0]) == (30.0, 30.0)
    assert (d.get_xdata()[0], d.get_ydata()[0]) == (370.0, 350.0)
    texts = [t.get_text() for t in ax.texts]
    assert "warehouse" in texts and "drop-off" in texts
    key = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"best RSRP $\\geq T_\\mathrm{th}$", "best RSRP $< T_\\mathrm{th}$",
            "best-server border"} <= set(key)
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"


@pytest.mark.parametrize("n", [2, 8, 16])
def test_a_legend_of_more_rows_makes_the_figure_taller_not_its_axes_smaller(n):
    from uavho.report.common import LEGEND_ROW_IN, LEGEND_ROWS, _figure, _legend_below, _rc
    with _rc():
        fig = _figure(height_in=2.0)
        ax = fig.subplots()
        for k in range(n):
            ax.plot([0, 1], [k, k], label=f"series {k}")
        _legend_below(fig, [ax])
        (leg,) = fig.legends
        rows = -(-n // leg._ncols)
        assert fig.get_figheight() == pytest.approx(2.0 + LEGEND_ROW_IN
                                                    * max(0, rows - LEGEND_ROWS))
        fig.canvas.draw()
        axes_in = ax.get_position().height * fig.get_figheight()
    assert axes_in > 0.9  # the plot keeps its height (a legend of 16 rows squashed it to 0.2 in)


def test_cdf_has_one_line_per_series_and_the_threshold_line(sweep):
    fig = cdf_figure(sweep, 40.0)
    ax = fig.axes[0]
    th = _by_gid(ax.lines, "threshold")
    assert len(th) == 1 and list(th[0].get_xdata()) == [THRESHOLD, THRESHOLD]
    lines = _by_gid(ax.lines, "cdf:")
    assert sorted(ln.get_gid()[4:] for ln in lines) == sorted(SERIES)
    for ln in lines:
        if ln.get_gid() == "cdf:Prop. 1":  # two seeds pooled
            samples = [v for r in sweep.records if r["row"]["label"] == "Prop. 1"
                       and r["row"]["altitude_m"] == 40.0 for v in r["rsrp_dbm"]]
            assert len(ln.get_xdata()) == len(samples) + 1
            np.testing.assert_allclose(ln.get_xdata()[1:], np.sort(samples))
        assert ln.get_ydata()[0] == 0.0 and ln.get_ydata()[-1] == pytest.approx(1.0)
    assert "RSRP [dBm]" in ax.get_xlabel() and ax.get_ylabel() == "CDF"


def test_a_negative_gap_is_drawn_below_zero(sweep):
    """An A3 baseline can lie below the top-K optimum: its bar goes below 0, not off the axis."""
    row = next(r["row"] for r in sweep.records if r["row"]["label"] == "RSRP"
               and r["row"]["w_sig"] == 0.9)  # (sweep.rows are made from the records)
    kept = row["optimality_gap_pct"]
    row["optimality_gap_pct"] = -4.0
    try:
        ax = gap_figure(sweep).axes[0]
    finally:
        row["optimality_gap_pct"] = kept
    assert ax.get_ylim()[0] == -10.0
    assert min(b.get_height() for b in _by_gid(ax.patches, "bar:RSRP")) < 0


def test_gap_panels_per_weight_set_without_the_optimum(sweep, csv_rows):
    fig = gap_figure(sweep)
    assert len(fig.axes) == 2
    for ax, (w, q) in zip(fig.axes, (((0.025, 0.9, 0.075), "Prop. 1"),
                                     ((0.04, 0.8, 0.16), "Prop. 2"))):
        bars = _by_gid(ax.patches, "bar:")
        assert {b.get_gid() for b in bars} == {"bar:Sh. Path", "bar:RSRP", f"bar:{q}"}
        for s in ("Sh. Path", "RSRP", q):
            mine = sorted(_by_gid(bars, f"bar:{s}"), key=lambda b: b.get_x())
            for bar, h in zip(mine, ALTITUDES):
                want = _csv_mean(csv_rows, s, h, "optimality_gap_pct", w)
                assert bar.get_height() == pytest.approx(want)
        assert ax.get_ylabel() == "gap [%]"  # short: two panels' long labels overlapped
        assert ax.get_title() == f"{q}: w = ({w[0]:g}, {w[1]:g}, {w[2]:g})"
        assert ax.get_ylim()[0] == 0.0  # no negative gap in this sweep


def test_pareto_points_and_front(sweep, csv_rows):
    fig = pareto_figure(sweep)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == len(ALTITUDES)
    for ax, h in zip(panels, ALTITUDES):
        pts = {ln.get_gid()[6:]: ln for ln in _by_gid(ax.lines, "point:")}
        assert sorted(pts) == sorted(SERIES)
        for s in ("Sh. Path", "Prop. 2"):
            assert pts[s].get_xdata()[0] == pytest.approx(_csv_mean(csv_rows, s, h, "handoffs"))
            assert pts[s].get_ydata()[0] == pytest.approx(
                _csv_mean(csv_rows, s, h, "disconnectivity_pct"))
        assert _by_gid(ax.lines, "front")
        assert ax.get_xlabel() == "handoffs"
        assert all(float(t).is_integer() for t in ax.get_xticks())  # a count: no 2.5 ticks
    assert panels[0].get_ylabel() == "disconnectivity [%]"
    assert pareto_front([(1, 5), (2, 2), (3, 3), (5, 1), (2, 2.5)]) == [0, 1, 3]


def test_one_colour_per_series_in_every_figure(sweep, heatmaps):
    colors = series_colors(series_order(sweep))
    assert len(set(colors.values())) == len(colors)
    assert colors["Prop. 1"] == "#009E73" and colors["Prop. 2"] == "#CC79A7"  # as in the paper
    from matplotlib.colors import to_hex
    seen: dict[str, set] = {}
    for fig in (comparison_figure(sweep), cdf_figure(sweep),
                trajectories_figure(sweep, heatmaps[80.0])):
        for ax in fig.axes:
            for a in list(ax.patches) + list(ax.lines):
                gid = a.get_gid() or ""
                if ":" in gid and gid.split(":")[0] in ("bar", "cdf", "path"):
                    c = a.get_facecolor() if gid.startswith("bar") else a.get_color()
                    seen.setdefault(gid.split(":", 1)[1], set()).add(to_hex(c))
    assert set(seen) == set(SERIES)
    for s, cs in seen.items():
        assert cs == {colors[s].lower()}, s


def test_helpers_against_naive_versions():
    rng = np.random.default_rng(0)
    v = rng.normal(size=57)
    for w in (1, 4, 57, 100):
        naive = [v[max(0, t - w + 1):t + 1].mean() for t in range(v.size)]
        np.testing.assert_allclose(moving_mean(v, w), naive)
    x, y = ecdf([3.0, 1.0, 2.0, 2.0])
    assert list(x) == [1.0, 2.0, 2.0, 3.0] and list(y) == [0.25, 0.5, 0.75, 1.0]
    # best-server borders: cell 0 on the left column, cell 1 elsewhere, except (2, 2) = cell 2
    bs = np.array([[0, 0, 0], [1, 1, 1], [1, 1, 2]])  # [i, j] = [x, y]
    xy = np.array([10.0, 30.0, 50.0])
    segs = {tuple(map(tuple, s)) for s in best_server_borders(bs, xy, xy, 20.0)}
    assert segs == {((20.0, 0.0), (20.0, 60.0)),   # x = 20 m, the whole height, merged
                    ((40.0, 40.0), (40.0, 60.0)),  # between (1, 2) and (2, 2)
                    ((40.0, 40.0), (60.0, 40.0))}  # between (2, 1) and (2, 2)


# --------------------------------------------------------------------------- the sweep command


def test_sweep_ends_by_writing_the_report_unless_told_not_to(made, tmp_path, cli):
    args = ["sweep", "--scenario", made["scenario"], "--altitudes", "40", "--algorithms",
            "shortest,rsrp", "--jobs", "1", "--cache-dir", made["cache"]]
    code, out, err = cli(*args, "--out", tmp_path / "a")
    assert code == 0, err
    figs = sorted(p.name for p in (tmp_path / "a" / "figures").iterdir())
    # no Q-learning in this sweep: no learning curves; no optimal runs, but the gaps to the
    # optimum every run is measured against are drawn
    assert figs == sorted(f"{n}.png" for n in FIGURES if n not in ("learning", "missions",
                                                                       "altitude"))
    assert "report.md" in err and (tmp_path / "a" / "report.md").exists()
    code, out, err = cli(*args, "--out", tmp_path / "b", "--no-report")
    assert code == 0, err
    assert not (tmp_path / "b" / "figures").exists() and not (tmp_path / "b" / "report.md").exists()
    assert (tmp_path / "b" / "summary.md").exists()
    assert "drawn before" not in err
    sorted((tmp_path / "a" / "records").glob("*.json"))[0].unlink()  # a resume without report:
    code, out, err = cli(*args, "--out", tmp_path / "a", "--resume", "--no-report")  # the old
    assert code == 0 and "report.md was drawn before 1 of its runs; uavho report " in err, err


def test_a_sweep_over_a_heatmap_file_is_drawn_from_that_file(made, tmp_path, cli):
    src = sorted(Path(made["cache"]).glob("*_h80m_*.h5"))[0]
    shutil.copy(src, tmp_path / "map.h5")
    code, out, err = cli("sweep", "--scenario", made["scenario"], "--heatmap", tmp_path / "map.h5",
                         "--algorithms", "shortest,rsrp", "--jobs", "1", "--out", tmp_path / "s",
                         "--cache-dir", tmp_path / "empty-cache")
    assert code == 0, err
    assert (tmp_path / "s" / "figures" / "coverage.png").exists()
    head = (tmp_path / "s" / "report.md").read_text().splitlines()[2]
    assert head.startswith(f"Heatmap file `{tmp_path / 'map.h5'}`")  # not the scenario's map
    (tmp_path / "map.h5").rename(tmp_path / "moved.h5")
    msg = _one_line_error(cli, tmp_path / "s", "--cache-dir", tmp_path / "empty-cache")
    assert "map.h5" in msg and "put it back, or give its new place with --heatmap FILE" in msg
    # its new place, given: drawn from it, the key checked
    code, out, err = cli("report", tmp_path / "s", "--heatmap", tmp_path / "moved.h5",
                         "--cache-dir", tmp_path / "empty-cache")
    assert code == 0, err
    other = sorted(Path(made["cache"]).glob("*_h40m_*.h5"))[0]
    msg = _one_line_error(cli, tmp_path / "s", "--heatmap", other,
                          "--cache-dir", tmp_path / "empty-cache")
    assert "key" in msg, msg
    # the sweep's resume names the option too
    code, out, err = cli("sweep", "--out", tmp_path / "s", "--resume")
    assert code == 1 and err.count("\n") == 1, err
    assert "is no longer there: give its new place with --heatmap FILE" in err
    code, out, err = cli("sweep", "--out", tmp_path / "s", "--resume", "--heatmap",
                         tmp_path / "moved.h5", "--no-report")
    assert code == 0 and "0 runs this time" in err, err


def test_the_header_names_the_learners_settings_only_when_it_ran(made, tmp_path):
    """Seeds, presets and episodes are Q-learning's: a sweep of the planners alone does not
    list them (its header said '5 seed(s)' of runs that have none)."""
    text = write_report(_copy(made, tmp_path), cache_dir=made["cache"]).report.read_text()
    assert "; 2 Q-learning seed(s), preset(s) default, 2000 episodes; K = 3." in text
    cfg = SweepConfig(scenario=str(made["scenario"]), altitudes_m=(40.0,),
                      algorithms=("shortest", "optimal"))
    run_sweep(cfg, tmp_path / "planners", cache_dir=made["cache"])
    text = write_report(tmp_path / "planners", cache_dir=made["cache"]).report.read_text()
    header = next(line for line in text.splitlines() if line.startswith("Scenario"))
    assert "; algorithms shortest, optimal; K = 3. " in header and "seed" not in header


def test_a_partial_sweep_is_drawn_and_says_so(made, tmp_path):
    d = _copy(made, tmp_path)
    victim = sorted((d / "records").glob("*.json"))[0]
    victim.unlink()
    res = write_report(d, cache_dir=made["cache"])
    assert res.runs == res.expected - 1
    assert "partial sweep" in (d / "report.md").read_text()


# --------------------------------------------------------------------------- bad folders


def _one_line_error(cli, *args):
    code, out, err = cli("report", *args)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavho: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_missing_folder(cli, tmp_path):
    msg = _one_line_error(cli, tmp_path / "nope")
    assert "does not exist" in msg


def test_folder_without_sweep_json(cli, tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "runs.csv").write_text("a,b\n")
    msg = _one_line_error(cli, tmp_path / "x")
    assert "sweep.json" in msg
    assert not (tmp_path / "x" / "figures").exists()


def test_damaged_sweep_json(made, tmp_path, cli):
    d = _copy(made, tmp_path)
    (d / "sweep.json").write_text('{"format": "something.else"}')
    msg = _one_line_error(cli, d)
    assert "sweep.json" in msg and "damaged" in msg and "'something.else'" in msg


@pytest.mark.parametrize("damage,needle", [
    (lambda p: p.write_text(p.read_text()[:100]), "not readable JSON"),
    (lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "rsrp_dbm": [1.0]})),
     "different lengths"),
    (lambda p: p.write_text(json.dumps({k: v for k, v in json.loads(p.read_text()).items()
                                        if k != "row"})), "no 'row'"),
])
def test_damaged_record(made, tmp_path, cli, damage, needle):
    d = _copy(made, tmp_path)
    victim = sorted((d / "records").glob("*.json"))[1]
    damage(victim)
    msg = _one_line_error(cli, d, "--cache-dir", made["cache"])
    assert victim.name in msg and needle in msg
    assert not (d / "report.md").exists()


def test_unwritable_figures_folder(made, tmp_path, cli):
    d = _copy(made, tmp_path)
    (d / "figures").write_text("a file where the folder should be")
    msg = _one_line_error(cli, d, "--cache-dir", made["cache"])
    assert "cannot write" in msg


def test_foreign_record(made, tmp_path, cli):
    d = _copy(made, tmp_path)
    (d / "records" / "0123456789abcdef.json").write_text("{}")
    msg = _one_line_error(cli, d, "--cache-dir", made["cache"])
    assert "0123456789abcdef.json" in msg and "no run of this sweep" in msg


def test_maps_that_changed_since_the_sweep_are_refused(made, tmp_path, cli):
    """The heatmaps are not in the given cache and the scenario file now describes another
    network: the rebuilt maps are not the ones the runs saw."""
    d = _copy(made, tmp_path)
    changed = write_scenario_toml(tmp_path / "tiny.toml",
                                  small_scenario_dict(tx_power_dbm=30.0))
    doc = json.loads((d / "sweep.json").read_text())
    doc["config"]["scenario"] = str(changed)
    (d / "sweep.json").write_text(json.dumps(doc))
    msg = _one_line_error(cli, d, "--cache-dir", tmp_path / "empty-cache")
    assert "scenario changed" in msg


def test_import_uavho_does_not_import_matplotlib():
    code = ("import sys, uavho, uavho.report, uavho.sweep; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _all_figures(sweep, heatmaps):
    from uavho.report import gap_figure, pareto_figure
    h = sorted(heatmaps)[-1]
    return {"coverage": coverage_figure(heatmaps, THRESHOLD), "learning": learning_figure(sweep),
            "comparison": comparison_figure(sweep), "trajectories": trajectories_figure(
                sweep, heatmaps[h], h), "rsrp_cdf": cdf_figure(sweep, h),
            "optimality_gap": gap_figure(sweep), "pareto": pareto_figure(sweep)}


def test_figure_text_is_typeset_and_inside_the_figure(sweep, heatmaps):
    """Symbols are typeset as math (no literal T_th), and nothing runs far outside the figure's
    nominal size (the saved, tight box may only add a margin: a legend running off an edge or a
    colour-bar label longer than its bar would widen it)."""
    import re

    from matplotlib.text import Text
    for name, fig in _all_figures(sweep, heatmaps).items():
        for t in fig.findobj(Text):
            s = t.get_text()
            if s and t.get_visible():
                outside_math = re.sub(r"\$[^$]*\$", "", s)
                assert not re.search(r"\b[A-Za-z]_[A-Za-z]", outside_math), (name, s)
        assert_laid_out(fig, name)


@pytest.fixture(scope="module")
def odd_sweep(tmp_path_factory):
    """A layout the default sweep does not have: one altitude, both presets, a custom weight set
    next to Prop. 1, one seed."""
    base = tmp_path_factory.mktemp("odd")
    scenario = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=(80.0,), seeds=(0,), episodes=300,
                      presets=("default", "paper"), thresholds_dbm=(-65.0, -70.0),
                      weights=((0.025, 0.9, 0.075), (0.3, 0.3, 0.4)))
    run_sweep(cfg, base / "sweep", jobs=1, cache_dir=base / "cache")
    sw = load_sweep(base / "sweep")
    return sw, load_heatmaps(sw, cache_dir=base / "cache"), base


def test_figures_hold_in_other_layouts(odd_sweep):
    sweep, heatmaps, _ = odd_sweep
    for name, fig in _all_figures(sweep, heatmaps).items():
        assert_laid_out(fig, name)


@pytest.fixture(scope="module")
def five_sweep(tmp_path_factory):
    """Five altitudes: a 2 x 3 grid of panels whose last row is incomplete."""
    base = tmp_path_factory.mktemp("five")
    scenario = write_scenario_toml(base / "tiny.toml", small_scenario_dict())
    cfg = SweepConfig(scenario=str(scenario), altitudes_m=(20.0, 40.0, 60.0, 80.0, 100.0),
                      seeds=(0,), episodes=150, weights=((0.025, 0.9, 0.075),),
                      algorithms=("qlearning", "optimal", "shortest"))
    run_sweep(cfg, base / "sweep", jobs=1, cache_dir=base / "cache")
    sw = load_sweep(base / "sweep")
    return sw, load_heatmaps(sw, cache_dir=base / "cache")


def test_every_column_of_an_incomplete_grid_has_its_x_axis(five_sweep):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from uavho.report import pareto_figure
    sweep, heatmaps = five_sweep
    for name, fig, label in (("learning", learning_figure(sweep), "episode"),
                             ("pareto", pareto_figure(sweep), "handoffs"),
                             ("coverage", coverage_figure(heatmaps, THRESHOLD), "x [m]")):
        assert_laid_out(fig, name)
        FigureCanvasAgg(fig).draw()
        panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
        assert len(panels) == 5, name
        for x0 in {round(ax.get_position().x0, 3) for ax in panels}:  # each column's lowest
            low = min((ax for ax in panels if round(ax.get_position().x0, 3) == x0),
                      key=lambda ax: ax.get_position().y0)
            ticks = [t for t in low.get_xticklabels() if t.get_visible() and t.get_text()]
            assert low.get_xlabel() == label and ticks, (name, low.get_title())
        hidden = [ax for ax in fig.axes if not ax.get_visible()]
        assert len(hidden) == 1, name


def test_both_presets_share_one_optimum_line_per_weight_set(odd_sweep):
    sweep, _, _ = odd_sweep
    (ax,) = learning_figure(sweep).axes
    gids = {ln.get_gid(): ln for ln in ax.lines if ln.get_gid()}
    opt = sorted(g for g in gids if g.startswith("optimum:"))
    assert opt == ["optimum:Prop. 1", "optimum:Q-learning w=(0.3,0.3,0.4)"]
    for g in opt:  # drawn in the colour of the weight set's default-preset curve
        assert gids[g].get_color() == gids["return:" + g.split(":", 1)[1]].get_color()


def test_a_report_at_another_threshold_does_not_overwrite_the_main_one(odd_sweep, capsys):
    _, _, base = odd_sweep
    main = write_report(base / "sweep", cache_dir=base / "cache")
    other = write_report(base / "sweep", threshold_dbm=-70.0, cache_dir=base / "cache")
    assert main.report.name == "report.md" and other.report.name == "report_T-70dBm.md"
    assert set(main.figures.values()).isdisjoint(other.figures.values())
    for f in list(main.figures.values()) + list(other.figures.values()):
        assert f.exists()
    assert "-70 dBm" in other.report.read_text() and "_T-70dBm.png" in other.report.read_text()
    # the runs it draws are that threshold's, and the summary line says so
    at = [r for r in load_sweep(base / "sweep").rows if float(r["threshold_dbm"]) == -70.0]
    assert other.threshold_runs == len(at) < other.runs
    from uavho.cli.report import render
    capsys.readouterr()
    render(other)
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"from the {len(at)} runs at T_th = -70 dBm ({other.runs} of " in last, last


def test_a_report_threshold_must_be_one_of_the_sweep_s(odd_sweep):
    from uavho.report.common import _pick_threshold
    sweep, _, _ = odd_sweep
    assert _pick_threshold(sweep, -70.0) == -70.0 == _pick_threshold(sweep, -70.0 + 1e-12)
    with pytest.raises(ConfigError, match=r"--threshold -65.0000001 is not in this sweep: "
                                          r"choose from -65, -70"):
        _pick_threshold(sweep, -65.0000001)


def test_learning_figure_marks_where_each_curve_settles(sweep, csv_rows):
    fig = learning_figure(sweep)
    ax = fig.axes[0]
    h = min(ALTITUDES)
    (mark,) = [ln for ln in ax.lines if ln.get_gid() == "stable:Prop. 1"]
    stable = [int(r["stable_episode"]) for r in csv_rows if r["label"] == "Prop. 1"
              and float(r["altitude_m"]) == h]
    assert mark.get_xdata()[0] == pytest.approx(float(np.median(stable)) + 1)


def test_runs_csv_carries_the_best_training_episode(sweep, csv_rows):
    recs = {r["run_id"]: r for r in sweep.records}
    q = [r for r in csv_rows if r["algorithm"] == "qlearning"]
    assert q
    for r in q:
        best = recs[r["run_id"]]["training"]["best_episode"]
        assert int(r["best_episode"]) == best["episode"]
        assert float(r["best_objective"]) == pytest.approx(best["metrics"]["objective"])
        assert int(r["best_handoffs"]) == best["metrics"]["handoffs"]
        assert int(r["stable_episode"]) == recs[r["run_id"]]["training"]["stable_episode"]
    for r in csv_rows:
        if r["algorithm"] != "qlearning":
            assert r["best_objective"] == "" and r["stable_episode"] == ""


def test_shared_stretches_are_drawn_side_by_side():
    from uavho.report.trajectories import side_by_side
    a = np.array([[0, 0], [1, 0], [2, 0], [2, 1]], dtype=float)
    b = np.array([[0, 0], [1, 0], [2, 0], [3, 0]], dtype=float)  # shares (0,0)-(2,0) with a
    c = b[::-1].copy()  # flies b's segments the other way
    ma, mb = side_by_side([a, b], 0.1)
    # the shared stretch: two parallel lines 0.1 apart, centred on the true one
    np.testing.assert_allclose(ma[:2, 1] - mb[:2, 1], [-0.1, -0.1])
    np.testing.assert_allclose((ma[:2] + mb[:2]) / 2, a[:2])
    np.testing.assert_allclose(ma[3], a[3])  # a's own last segment ends where it flies
    np.testing.assert_allclose(mb[3], b[3])
    mb2, mc = side_by_side([b, c], 0.1)
    assert np.all(np.abs(mb2[:, 1] - mc[::-1, 1]) == pytest.approx(0.1))
    (alone,) = side_by_side([a], 0.1)
    np.testing.assert_array_equal(alone, a)
    # a diagonal shared with a turn: the mitre stays within twice the offset
    d = np.array([[0, 0], [1, 1], [2, 1]], dtype=float)
    md, _ = side_by_side([d, d.copy()], 0.2)
    assert np.all(np.hypot(*(md - d).T) <= 2 * 0.1 + 1e-12)


def test_figure_of_coinciding_paths_tells_them_apart(sweep, heatmaps):
    """Prop. 1 and its optimum share stretches in the module's sweep: on those the two lines
    are drawn apart, while each still starts and ends at its true points' neighbourhood."""
    hm = heatmaps[80.0]
    ax = trajectories_figure(sweep, hm, 80.0).axes[0]
    lines = {ln.get_gid()[5:]: np.column_stack([ln.get_xdata(), ln.get_ydata()])
             for ln in _by_gid(ax.lines, "path:")}
    recs = {(r["row"]["label"], r["row"]["w_ho"], r["row"]["seed"]): np.asarray(r["trajectory"])
            for r in sweep.records if r["row"]["altitude_m"] == 80.0}
    true = {"Prop. 1": recs[("Prop. 1", 0.075, 0)], "Optimal · Prop. 1": recs[("Optimal", 0.075,
                                                                                None)]}
    seg = {k: {tuple(map(tuple, t[i:i + 2])) for i in range(len(t) - 1)} for k, t in true.items()}
    shared = seg["Prop. 1"] & seg["Optimal · Prop. 1"]
    assert shared, "the fixture's Prop. 1 should share a stretch with its optimum"
    for (i0, j0), (i1, j1) in shared:
        pos = []
        for k, t in true.items():
            idx = [n for n in range(len(t) - 1) if (tuple(t[n]), tuple(t[n + 1])) ==
                   ((i0, j0), (i1, j1))][0]
            pos.append((lines[k][idx] + lines[k][idx + 1]) / 2)
        assert np.hypot(*(pos[0] - pos[1])) > 0.1 * hm.step_m


def test_pareto_optima_sit_under_the_points_and_nest(sweep):
    from matplotlib.colors import to_rgba
    ax = pareto_figure(sweep).axes[0]
    pts = {ln.get_gid()[6:]: ln for ln in _by_gid(ax.lines, "point:")}
    opt = [pts[s] for s in ("Optimal · Prop. 1", "Optimal · Prop. 2")]
    others = [ln for s, ln in pts.items() if not s.startswith("Optimal")]
    assert max(o.get_zorder() for o in opt) < min(o.get_zorder() for o in others)
    assert all(to_rgba(o.get_markerfacecolor())[3] == 0 for o in opt)  # open
    assert opt[0].get_markersize() < opt[1].get_markersize()  # coinciding optima nest
    assert min(o.get_markersize() for o in opt) > max(o.get_markersize() for o in others)
    assert pts["Prop. 2"].get_markersize() < pts["Prop. 1"].get_markersize()  # nest too


def test_axes_of_counts_and_percentages_never_go_negative():
    from matplotlib.figure import Figure

    from uavho.report.common import _nonnegative_axis
    ax = Figure().subplots()
    ax.bar([0, 1], [0.0, 0.0])
    _nonnegative_axis(ax, bars=True)
    assert ax.get_ylim() == (0.0, 1.0)  # not matplotlib's ±0.055
    ax = Figure().subplots()
    ax.plot([0, 1], [0.0, 0.0], "o")
    _nonnegative_axis(ax, "y")
    assert ax.get_ylim()[0] == pytest.approx(-0.04) and ax.get_ylim()[1] == 1.0
    ax = Figure().subplots()
    ax.bar([0, 1], [2.0, 5.0], yerr=[3.0, 0.0])  # a whisker below 0
    _nonnegative_axis(ax, bars=True)
    assert ax.get_ylim()[0] == 0.0 and ax.get_ylim()[1] >= 5.0
    ax = Figure().subplots()
    ax.plot([0, 1], [5.0, 7.0], "o")
    before = ax.get_ylim()
    _nonnegative_axis(ax, "y")
    assert ax.get_ylim() == before  # data away from 0: left alone


def test_a_custom_weight_set_is_shown_with_its_algorithm(odd_sweep):
    sweep, heatmaps, _ = odd_sweep
    fig = comparison_figure(sweep)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "Q-learning w=(0.3,0.3,0.4)" in labels and "Q-learning w=(0.3,0.3,0.4) (paper)" in labels
    assert not any(lab.startswith("w=") for lab in labels)
    from uavho.sweep import summarize, summary_markdown
    md = summary_markdown(summarize(sweep.rows))
    assert "| Q-learning w=(0.3,0.3,0.4) |" in md
    # the run ids (and runs.csv's label column) keep the label itself
    assert any(r["label"] == "w=(0.3,0.3,0.4)" for r in sweep.rows)


def test_a_symlinked_figures_folder_is_refused(made, tmp_path, cli):
    d = _copy(made, tmp_path)
    shutil.rmtree(d / "figures", ignore_errors=True)
    (tmp_path / "elsewhere").mkdir()
    (d / "figures").symlink_to(tmp_path / "elsewhere")
    code, _, err = cli("report", d, "--cache-dir", made["cache"])
    assert code == 1 and err.count("\n") == 1 and "symbolic link" in err
    assert list((tmp_path / "elsewhere").iterdir()) == []


@pytest.mark.parametrize("n", [1, 5, 12, 30])
def test_every_series_of_a_large_sweep_has_its_own_colour(n):
    names = (["Sh. Path", "RSRP", "Sh. Path (A3)", "Prop. 1", "Prop. 1 (paper)"]
             + [f"Q-learning w=({i})" for i in range(n)]
             + [f"Optimal · w=({i})" for i in range(n)])
    colors = series_colors(names)
    assert len(set(colors.values())) == len(names)
    assert colors["Prop. 1"] == "#009E73" and colors["Optimal · w=(0)"] == "#000000"
    three_d = series_colors(["Sh. Path", "Prop. 1", "Optimal", "Optimal (3-D)"])
    assert three_d["Optimal"] == "#000000" != three_d["Optimal (3-D)"]  # not both black


def test_bars_say_which_runs_they_stand_for(made):
    """A bar of 1 of 2 reached runs was drawn as if both had (no mark); a series not run yet in
    a partial sweep was marked "n/r", as if it had failed."""
    import copy as _copy_module
    sweep = _copy_module.deepcopy(load_sweep(made["dir"]))
    q = sorted((r for r in sweep.records if r["row"]["algorithm"] == "qlearning"
                and r["row"]["altitude_m"] == ALTITUDES[0]), key=lambda r: r["row"]["seed"])
    q[0]["row"]["reached"] = False  # one seed of one series at the first altitude failed
    label = q[0]["row"]["label"]
    sweep.records = [r for r in sweep.records if not (r["row"]["algorithm"] == "shortest"
                                                      and r["row"]["altitude_m"] == ALTITUDES[1])]
    fig = comparison_figure(sweep)
    texts = {(t.get_gid(), t.get_text()) for t in fig.axes[0].texts}
    assert (f"part:{label}", "1/2") in texts
    assert ("norun:Sh. Path", "not run") in texts
    assert not any(g.startswith("nr:") for g, _ in texts)  # nothing is marked as not reached
    assert "not run: no run recorded yet (a partial sweep)" in _captions_of(sweep)["comparison"]


def _captions_of(sweep):
    from uavho.report.document import _captions
    return _captions(sweep, {}, float(sweep.config.thresholds_dbm[0]), ALTITUDES[0])


def test_one_value_has_no_interval_and_reached_is_a_count(sweep):
    from uavho.sweep import mean_ci95, summarize, summary_markdown
    m, ci = mean_ci95([3.0])
    assert m == 3.0 and np.isnan(ci)
    assert mean_ci95([3.0, 5.0])[1] > 0
    rows = [dict(r) for r in sweep.rows if r["algorithm"] == "qlearning"]
    rows[0]["reached"] = False
    text = summary_markdown(summarize(rows))
    assert "| 1/2 |" in text and "| 2/2 |" in text
    assert "± " not in text.split("| 1/2 |")[1].split("\n")[0]  # one reached run: no interval


def test_a_report_of_a_folder_a_sweep_still_writes_says_so(made, tmp_path):
    """It advised a --resume, which the running sweep's lock would refuse."""
    from uavho.sweep import SweepDir
    d = _copy(made, tmp_path)
    sorted((d / "records").glob("*.json"))[0].unlink()
    with SweepDir(d).lock():  # as a sweep in another process holds it
        res = write_report(d, cache_dir=made["cache"])
    (partial,) = [n for n in res.notes if n.startswith("partial sweep")]
    assert f"a sweep, pid {os.getpid()}, is still writing them" in partial
    assert "--resume" not in partial
    assert "--resume" in write_report(d, cache_dir=made["cache"]).notes[0]  # once it has ended
