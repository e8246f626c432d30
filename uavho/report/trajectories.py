"""Fig. 4: every algorithm's trajectory at one altitude over the best-server map."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..handover import heard
from ..mission import grid_centre_m, heatmap_origin, snap_endpoints
from ..sweep import Sweep
from .common import (
    FIGURE_ALTITUDE_M,
    _figure,
    _groups,
    _legend_below,
    _pick_altitude,
    _pick_threshold,
    _rc,
    _style,
    series_colors,
)


def best_server(hm) -> np.ndarray:
    """ndarray(int64, (J, J)): the id of the strongest cell at every grid point (of the cells
    heard there: NaN is no signal)."""
    return np.argmax(heard(hm.rsrp), axis=2)


def best_server_borders(bs: np.ndarray, x: np.ndarray, y: np.ndarray, step_m: float) -> np.ndarray:
    """ndarray(float64, (n, 2, 2)), m: the grid-cell edges that separate two best-server regions
    (vertical segments where bs[i, j] != bs[i + 1, j], horizontal where bs[i, j] != bs[i, j + 1]),
    collinear neighbours merged."""
    half = step_m / 2
    segs = []
    vi, vj = np.nonzero(bs[:-1, :] != bs[1:, :])  # edge between columns i and i+1 at row j
    for i in np.unique(vi):
        segs += [((x[i] + half, y[a] - half), (x[i] + half, y[b] + half))
                 for a, b in _runs(np.sort(vj[vi == i]))]
    hi, hj = np.nonzero(bs[:, :-1] != bs[:, 1:])
    for j in np.unique(hj):
        segs += [((x[a] - half, y[j] + half), (x[b] + half, y[j] + half))
                 for a, b in _runs(np.sort(hi[hj == j]))]
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 2)


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive runs [(first, last), ...] of sorted integers."""
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [idx.size - 1]])
    return [(int(idx[a]), int(idx[b])) for a, b in zip(starts, ends)]


def _representative(rows: list[dict]) -> dict | None:
    """The run drawn for a series: the lowest seed (deterministic algorithms have one run)."""
    if not rows:
        return None
    return min(rows, key=lambda r: (r["seed"] is not None, r["seed"] or 0))


def handoff_indices(cells) -> np.ndarray:
    """Indices t with c_t != c_{t-1}: the waypoints where a handoff takes effect."""
    c = np.asarray(cells)
    return np.flatnonzero(c[1:] != c[:-1]) + 1


#: distance between the lines of paths that share a stretch, points
SIDE_BY_SIDE_PT = 1.1


def side_by_side(paths: list[np.ndarray], spacing: float) -> list[np.ndarray]:
    """Each path (ndarray (n, 2)) with its shared stretches moved apart: a segment that k paths
    fly is drawn k times, ``spacing`` apart and centred on the true segment (in the order of
    ``paths``); a segment only one path flies stays where it is. Vertices are moved to where the
    offset segments on either side meet (mitre, at most twice the larger offset)."""
    def key(a, b):
        return (a, b) if a <= b else (b, a)

    users: dict[tuple, list[int]] = {}
    pts = [[tuple(map(float, p)) for p in np.asarray(path, dtype=np.float64)] for path in paths]
    for k, path in enumerate(pts):
        for a, b in zip(path[:-1], path[1:]):
            u = users.setdefault(key(a, b), [])
            if a != b and k not in u:
                u.append(k)
    out = []
    for k, path in enumerate(pts):
        segs = []  # (unit normal of the canonical direction, signed offset) per segment
        for a, b in zip(path[:-1], path[1:]):
            (ax_, ay), (bx, by) = key(a, b)
            length = float(np.hypot(bx - ax_, by - ay))
            u = users[key(a, b)]
            if length == 0 or len(u) < 2:
                segs.append((np.zeros(2), 0.0))
                continue
            n = np.array([-(by - ay), bx - ax_]) / length
            segs.append((n, (u.index(k) - (len(u) - 1) / 2) * spacing))
        moved = np.asarray(path, dtype=np.float64).reshape(-1, 2).copy()
        for i in range(len(path)):
            near = [segs[j] for j in (i - 1, i) if 0 <= j < len(segs) and segs[j][1] != 0]
            if not near:
                continue
            if len(near) == 1:
                moved[i] += near[0][0] * near[0][1]
                continue
            (n1, d1), (n2, d2) = near
            m = np.array([n1, n2])
            if abs(np.linalg.det(m)) > 1e-9:
                q = np.linalg.solve(m, np.array([d1, d2]))
                cap = 2 * max(abs(d1), abs(d2))
                q *= min(1.0, cap / max(float(np.hypot(*q)), 1e-300))
            else:  # straight on (or back): the mean of the two offsets
                q = (n1 * d1 + n2 * d2) / 2
            moved[i] += q
        out.append(moved)
    return out


def trajectories_figure(sweep: Sweep, heatmap, altitude_m: float = FIGURE_ALTITUDE_M,
                        threshold_dbm: float | None = None):
    """Every algorithm's trajectory at one altitude (the paper's Fig. 4) over the best-server map.

    Background: the best RSRP in grey (dark where below T_th), with white lines at the borders of
    the best-server regions, both in the legend; each path in its series colour with its handoff
    points marked by dots, stretches that several paths share drawn side by side
    (``side_by_side``, SIDE_BY_SIDE_PT apart); warehouse (W, square) and drop-off (D, star)
    labelled. For Q-learning the lowest seed's
    greedy rollout is drawn; a sweep of many missions shows its first.
    """
    th = _pick_threshold(sweep, threshold_dbm)
    h = _pick_altitude(sweep, altitude_m)
    g = _groups(sweep, th, one_mission=True)
    colors = series_colors(g.series)
    recs = {r["run_id"]: r for r in sweep.records}
    hm = heatmap
    best = hm.best_rsrp().astype(np.float64)
    bs = best_server(hm)
    half = hm.step_m / 2
    extent = (hm.x[0] - half, hm.x[-1] + half, hm.y[0] - half, hm.y[-1] + half)
    with _rc():
        fig = _figure(height_in=3.9)
        ax = fig.subplots()
        shade = np.where(best >= th, 0.86, 0.5)
        ax.imshow(shade.T, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1,
                  interpolation="nearest", gid="background")
        from matplotlib.collections import LineCollection
        ax.add_collection(LineCollection(best_server_borders(bs, hm.x, hm.y, hm.step_m),
                                         colors="white", linewidths=0.45, gid="best-server"))
        start = goal = None
        drawn = []  # (series, positions, handoff indices, path line, handoff line)
        for s in g.series:
            rec_row = _representative(g.rows.get((s, h), []))
            if rec_row is None:
                continue
            rec = recs[rec_row["run_id"]]
            traj = np.asarray(rec["trajectory"], dtype=np.int64)
            if traj.size == 0:
                continue
            px, py = hm.x[traj[:, 0]], hm.y[traj[:, 1]]
            st = _style(s)
            n_ho = int(rec_row["handoffs"])
            reached = rec_row["reached"] in (True, "True")
            line, = ax.plot(px, py, color=colors[s],
                            label=f"{s} ({n_ho} HO)" if reached else f"{s} (n/r)", gid=f"path:{s}",
                            solid_capstyle="round", **st)
            ho = handoff_indices(rec["cells"])
            dots, = ax.plot(px[ho], py[ho], linestyle="none", marker="o", markersize=2.2,
                            markerfacecolor=colors[s], markeredgecolor="white",
                            markeredgewidth=0.3, zorder=st["zorder"] + 0.5, gid=f"handoffs:{s}")
            drawn.append((np.column_stack([px, py]), ho, line, dots))
            start = (px[0], py[0])
            if rec_row["reached"]:
                goal = (px[-1], py[-1])
        sc = _scenario_points(sweep, hm)
        start = sc[0] if sc else start
        goal = sc[1] if sc else goal
        for pt, mk, txt in ((start, "s", "W"), (goal, "*", "D")):
            if pt is None:
                continue
            ax.plot(*pt, marker=mk, markersize=6 if mk == "*" else 4.5, color="white",
                    markeredgecolor="black", markeredgewidth=0.6, zorder=6, linestyle="none",
                    gid="warehouse" if txt == "W" else "dropoff")
            # right of and below the point, unless that leaves the map (a mission at its edge)
            right = (pt[0] - extent[0]) < 0.7 * (extent[1] - extent[0])
            below = (pt[1] - extent[2]) > 0.12 * (extent[3] - extent[2])
            ax.annotate({"W": "warehouse", "D": "drop-off"}[txt], pt,
                        xytext=(4 if right else -4, -8 if below else 4),
                        ha="left" if right else "right",
                        textcoords="offset points", fontsize=6.5, zorder=7,
                        bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                              "edgecolor": "none", "alpha": 0.8})
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"h = {h:g} m, $T_\\mathrm{{th}}$ = {th:g} dBm", pad=2)
        ax.tick_params(length=2)
        from matplotlib.patches import Patch
        from matplotlib.patheffects import Normal, Stroke
        _legend_below(fig, [ax], ncols=2, extra=[
            ("best RSRP $\\geq T_\\mathrm{th}$", Patch(facecolor="0.86", edgecolor="0.6",
                                                   linewidth=0.4)),
            ("best RSRP $< T_\\mathrm{th}$", Patch(facecolor="0.5", edgecolor="0.6",
                                                linewidth=0.4)),
            ("best-server border", {"color": "white", "linewidth": 1.0, "path_effects": [
                Stroke(linewidth=1.8, foreground="0.45"), Normal()]})])
        # shared stretches side by side, a fixed number of points apart at the laid-out size
        fig.draw_without_rendering()
        width_pt = ax.get_window_extent().width * 72 / fig.dpi
        m_per_pt = (extent[1] - extent[0]) / max(width_pt, 1e-9)
        moved = side_by_side([d[0] for d in drawn], SIDE_BY_SIDE_PT * m_per_pt)
        for (_, ho, line, dots), xy in zip(drawn, moved):
            line.set_data(xy[:, 0], xy[:, 1])
            dots.set_data(xy[ho, 0], xy[ho, 1])
    return fig


def _scenario_points(sweep: Sweep, hm):
    """Warehouse and drop-off in metres snapped to the grid (sweep overrides, else scenario's)."""
    cfg = sweep.config
    pts = [cfg.start_m, cfg.goal_m]
    if cfg.missions:  # many missions: the first one's, as drawn
        pts = [cfg.missions[0][:2], cfg.missions[0][2:]]
    if pts[0] is None or pts[1] is None:
        try:
            sc = cfg.load_scenario()  # with the sweep's scene settings (--sites, --area)
        except ConfigError:
            return None
        pts = [pts[0] or sc.warehouse_m, pts[1] or sc.dropoff_m]

    try:  # the grid points the runs flew from and to (a point on a cell border: the planners')
        start, goal = snap_endpoints(pts[0], pts[1], hm.step_m, len(hm.x), heatmap_origin(hm))
    except ConfigError:
        return None
    return tuple(tuple(grid_centre_m(p, hm.step_m, heatmap_origin(hm))) for p in (start, goal))
