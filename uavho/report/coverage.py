"""Fig. 1: the best-RSRP map of every altitude."""

from __future__ import annotations

import math

import numpy as np

from .common import _figure, _grid, _mpl, _rc, _x_labels

#: A grid point whose scene surface stands this high above ground is drawn as a building.
BUILDING_M = 3.0


#: the colour of the points no cell reaches (NaN: a ray-traced map's "no signal"), apart from
#: the white threshold contour
NO_SIGNAL_COLOR = "#8c8c8c"


def no_signal_cmap():
    """viridis with the points of no signal drawn in :data:`NO_SIGNAL_COLOR`."""
    matplotlib, _ = _mpl()
    return matplotlib.colormaps["viridis"].with_extremes(bad=NO_SIGNAL_COLOR)


def share_text(pct: float) -> str:
    """A percentage in whole units, except that a map with holes never reads "100" and one with
    covered points never "0": 99.6 -> "99.6", 99.96 -> "99.9", 0.3 -> "0.3", 42.4 -> "42"."""
    text = f"{pct:.0f}"
    if text == "100" and pct < 100:
        return f"{math.floor(pct * 10) / 10:.1f}"
    if text == "0" and pct > 0:
        return f"{math.ceil(pct * 10) / 10:.1f}"
    return text


def coverage_figure(heatmaps: dict[float, object], threshold_dbm: float):
    """Best-RSRP map per altitude (the paper's Fig. 1).

    Parameters
    ----------
    heatmaps : {altitude_m: Heatmap}; each map's ``rsrp`` is ndarray(float32, (J, J, M)), dBm,
        indexed [i, j] = [x, y] (drawn transposed, origin lower left).
    threshold_dbm : T_th, drawn as a white contour.

    The colour scale (dBm) is shared by all panels; sites are white triangles; a ray-traced map's
    building footprints (its ``buildings`` raster) are black outlines; each panel's title gives
    the altitude and the share of grid points with best RSRP >= T_th.
    """
    hs = sorted(heatmaps)
    best = {h: heatmaps[h].best_rsrp().astype(np.float64) for h in hs}
    allv = np.concatenate([b.ravel() for b in best.values()])
    vmin = math.floor(np.nanpercentile(allv, 1) / 5) * 5
    vmax = math.ceil(np.nanpercentile(allv, 99.5) / 5) * 5
    nr, nc = _grid(len(hs))
    # a row as tall as its square panels are wide (the column less the colour bar and the y
    # labels) plus its title and ticks; three or more columns put the covered share on a
    # second title line, where it fits
    height = (3.0 if nc == 1 else 0.55 + 1.35 * nr if nc == 2
              else 0.4 + (0.42 + 2.45 / nc) * nr)
    with _rc():
        fig = _figure(height_in=height)
        axes = fig.subplots(nr, nc, squeeze=False, sharex=True, sharey=True)
        im = None
        for ax, h in zip(axes.flat, hs):
            hm, b = heatmaps[h], best[h]
            half = hm.step_m / 2
            extent = (hm.x[0] - half, hm.x[-1] + half, hm.y[0] - half, hm.y[-1] + half)
            im = ax.imshow(b.T, origin="lower", extent=extent, cmap=no_signal_cmap(), vmin=vmin,
                           vmax=vmax, interpolation="nearest")
            if np.nanmin(b) < threshold_dbm < np.nanmax(b):  # (NaN: a point with no signal)
                cs = ax.contour(hm.x, hm.y, b.T, levels=[threshold_dbm], colors="white",
                                linewidths=0.35, linestyles="solid")
                cs.set_gid("threshold")
            if getattr(hm, "buildings", None) is not None:  # a ray-traced map: its scene
                ax.contour(hm.x, hm.y, (hm.buildings.T >= BUILDING_M).astype(float),
                           levels=[0.5], colors="black", linewidths=0.3).set_gid("buildings")
            sx, sy = _site_positions(hm)
            ax.plot(sx, sy, linestyle="none", marker="^", markersize=3.2, markerfacecolor="white",
                    markeredgecolor="black", markeredgewidth=0.4, gid="sites",
                    clip_on=False)  # a mast on the area's edge whole, not its half
            cov = 100 * float((b >= threshold_dbm).mean())
            sep = "\n" if nc >= 3 else ": "
            ax.set_title(f"{h:g} m{sep}{share_text(cov)} % covered", pad=2)
            ax.set_aspect("equal")
            ax.tick_params(length=2)
        _x_labels(axes, len(hs), "x [m]")
        for ax in axes[:, 0]:
            ax.set_ylabel("y [m]")
        cb = fig.colorbar(im, ax=axes, shrink=0.95, pad=0.02, aspect=35)
        # two lines: one row of panels (one or two altitudes) leaves a short colour bar
        cb.set_label(f"best RSRP [dBm]\n(white: $T_\\mathrm{{th}}$ = {threshold_dbm:g} dBm)",
                     linespacing=1.0)
        cb.ax.axhline(threshold_dbm, color="white", linewidth=1.0)
    return fig


def _site_positions(hm) -> tuple[np.ndarray, np.ndarray]:
    """x, y (m) of each site: the distinct known positions of the cells (the cells of a site
    share a mast; an imported map may give positions without sites, or neither: NaN)."""
    xy = np.column_stack([np.asarray(hm.cells["x"], np.float64),
                          np.asarray(hm.cells["y"], np.float64)])
    xy = np.unique(xy[np.isfinite(xy).all(axis=1)], axis=0)
    return xy[:, 0], xy[:, 1]
