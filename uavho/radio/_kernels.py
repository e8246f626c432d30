"""Jitted radio kernels. No validation here: the public functions in ``uavho.radio`` prepare
everything (dtypes, contiguity, units) and call these.

Units: metres, degrees (converted to radians inside), dB/dBm, f_c in GHz inside 3GPP formulas.
All kernels that touch a whole map are parallel over the grid's x index ``i`` (each ``i`` writes its
own output rows), with a serial twin built from the same ``*_row`` worker for testing.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit_radio, jit_radio_parallel, prange

LOS_GEOMETRIC = 0
LOS_EXPECTED = 1
LOS_SAMPLED = 2

_AF_FLOOR = 1e-6  # |AF|^2 floor (-60 dB) so that exact pattern nulls stay finite


# --------------------------------------------------------------------------- antenna


@jit_radio
def element_gain_db(zenith_deg, az_rel_deg, g_max, theta_3db, phi_3db, sla_v, a_max):
    """3GPP TR 38.901 Table 7.3-1 element pattern A_E(θ'', φ) [dBi]."""
    a_v = -min(12.0 * ((zenith_deg - 90.0) / theta_3db) ** 2, sla_v)
    a_h = -min(12.0 * (az_rel_deg / phi_3db) ** 2, a_max)
    return g_max - min(-(a_v + a_h), a_max)


@jit_radio
def array_factor_db(elev_rad, tilt_rad, n, spacing_wl):
    """10 log10 |AF|² of an n-element vertical ULA with electrical downtilt [dB].

    ψ = 2π (d/λ)(sin e + sin θ_tilt); |AF|² = sin²(nψ/2) / (n sin²(ψ/2)), = n at ψ → 0.
    """
    psi = 2.0 * math.pi * spacing_wl * (math.sin(elev_rad) + math.sin(tilt_rad))
    s = math.sin(0.5 * psi)
    if abs(s) < 1e-9:
        af2 = float(n)
    else:
        af2 = math.sin(0.5 * n * psi) ** 2 / (n * s * s)
    return 10.0 * math.log10(max(af2, _AF_FLOOR))


@jit_radio
def bs_gain_db(dx, dy, dz, azimuth_deg, tilt_deg, n, spacing_wl, g_max, theta_3db, phi_3db,
               sla_v, a_max):
    """Composite BS gain towards a point at offset (dx, dy, dz) from the antenna [dBi]."""
    d2 = math.sqrt(dx * dx + dy * dy)
    elev = math.atan2(dz, d2)
    az = math.degrees(math.atan2(dy, dx)) - azimuth_deg
    az = (az + 180.0) % 360.0 - 180.0
    zenith = 90.0 - math.degrees(elev)
    return (element_gain_db(zenith, az, g_max, theta_3db, phi_3db, sla_v, a_max)
            + array_factor_db(elev, math.radians(tilt_deg), n, spacing_wl))


# --------------------------------------------------------------------------- 3GPP channel


@jit_radio
def los_probability(d2d, h):
    """P_LoS of TR 36.777 Table B-1 (UMa-AV), with TR 38.901 UMa below 22.5 m."""
    if h <= 22.5:
        if d2d <= 18.0:
            return 1.0
        c = 0.0 if h <= 13.0 else ((h - 13.0) / 10.0) ** 1.5
        # TR 38.901's product exceeds 1 (by up to 0.6 %) just beyond 18 m for 13 < h <= 22.5 m
        return min((18.0 / d2d + math.exp(-d2d / 63.0) * (1.0 - 18.0 / d2d))
                   * (1.0 + c * 1.25 * (d2d / 100.0) ** 3 * math.exp(-d2d / 150.0)), 1.0)
    if h > 100.0:
        return 1.0
    lh = math.log10(h)
    d1 = max(460.0 * lh - 700.0, 18.0)
    p1 = 4300.0 * lh - 3800.0
    if d2d <= d1:
        return 1.0
    return d1 / d2d + math.exp(-d2d / p1) * (1.0 - d1 / d2d)


@jit_radio
def pathloss_los_db(d2d, d3d, h, h_bs, fc_ghz):
    """LoS pathloss [dB]: TR 36.777 UMa-AV (h > 22.5 m) or TR 38.901 UMa (h <= 22.5 m)."""
    if h > 22.5:
        return 28.0 + 22.0 * math.log10(d3d) + 20.0 * math.log10(fc_ghz)
    d_bp = 4.0 * (h_bs - 1.0) * (h - 1.0) * fc_ghz * 1e9 / 3e8
    if d2d <= d_bp:
        return 28.0 + 22.0 * math.log10(d3d) + 20.0 * math.log10(fc_ghz)
    return (28.0 + 40.0 * math.log10(d3d) + 20.0 * math.log10(fc_ghz)
            - 9.0 * math.log10(d_bp * d_bp + (h_bs - h) ** 2))


@jit_radio
def pathloss_nlos_db(d2d, d3d, h, h_bs, fc_ghz):
    """NLoS pathloss [dB], never below the LoS value (TR 36.777 Table B-2 / TR 38.901)."""
    pl_los = pathloss_los_db(d2d, d3d, h, h_bs, fc_ghz)
    if h > 22.5:
        pl = (-17.5 + (46.0 - 7.0 * math.log10(h)) * math.log10(d3d)
              + 20.0 * math.log10(40.0 * math.pi * fc_ghz / 3.0))
    else:
        pl = 13.54 + 39.08 * math.log10(d3d) + 20.0 * math.log10(fc_ghz) - 0.6 * (h - 1.5)
    return max(pl_los, pl)


@jit_radio
def shadow_sigma_db(h, los):
    """σ_SF [dB] of TR 36.777 Table B-3 (UMa-AV) / TR 38.901 UMa below 22.5 m."""
    if not los:
        return 6.0
    if h > 22.5:
        return 4.64 * math.exp(-0.0066 * h)
    return 4.0


# --------------------------------------------------------------------------- LoS by geometry


@jit_radio
def segment_blocked(x0, y0, z0, x1, y1, z1, raster, res, h_top):
    """True if the straight segment (x0,y0,z0)→(x1,y1,z1) meets a building of ``raster``.

    The segment is sampled every res/2 in the horizontal plane; it is blocked where a sample's
    height is at or below the roof of the raster pixel under it. Samples where the segment is above
    ``h_top`` (the tallest roof) are skipped. The first and last pixel (the antenna's own lot and
    the UAV's position) are not tested.
    """
    dx = x1 - x0
    dy = y1 - y0
    d = math.sqrt(dx * dx + dy * dy)
    nx = raster.shape[0]
    ny = raster.shape[1]
    n = int(d / (0.5 * res)) + 1
    if n < 2:
        return False
    i0 = int(x0 / res)
    j0 = int(y0 / res)
    i1 = int(x1 / res)
    j1 = int(y1 / res)
    for s in range(1, n):
        t = s / n
        z = z0 + t * (z1 - z0)
        if z > h_top:
            if z1 >= z0:
                return False  # rising segment: it stays above every roof from here on
            continue
        ii = int((x0 + t * dx) / res)
        jj = int((y0 + t * dy) / res)
        if (ii == i0 and jj == j0) or (ii == i1 and jj == j1):
            continue
        if ii < 0 or jj < 0 or ii >= nx or jj >= ny:
            continue
        if raster[ii, jj] >= z:
            return True
    return False


@jit_radio
def _los_geometric_row(i, xs, ys, h, site_xyz, raster, res, h_top, out):
    for j in range(ys.shape[0]):
        for s in range(site_xyz.shape[0]):
            blocked = segment_blocked(site_xyz[s, 0], site_xyz[s, 1], site_xyz[s, 2],
                                      xs[i], ys[j], h, raster, res, h_top)
            out[i, j, s] = 0 if blocked else 1


@jit_radio_parallel
def los_geometric(xs, ys, h, site_xyz, raster, res, h_top, i_lo, i_hi, out):
    """out[i, j, s] = 1 if the UAV at (xs[i], ys[j], h) sees site s, rows i_lo..i_hi-1."""
    for i in prange(i_lo, i_hi):
        _los_geometric_row(i, xs, ys, h, site_xyz, raster, res, h_top, out)


@jit_radio
def los_geometric_serial(xs, ys, h, site_xyz, raster, res, h_top, i_lo, i_hi, out):
    for i in range(i_lo, i_hi):
        _los_geometric_row(i, xs, ys, h, site_xyz, raster, res, h_top, out)


# --------------------------------------------------------------------------- RSRP


@jit_radio
def _rsrp_row(i, xs, ys, h, site_xyz, cell_site, cell_az, cell_tilt, cell_ptx, ant, fc_ghz,
              ue_gain, mode, los_site, u_site, rsrp, los_out, shadow_out):
    # shadow_out holds the unit shadowing field of each cell's site on entry; it is scaled by σ of
    # the link's LoS state in place (saves a (S, J, J) input array)
    n = int(ant[0])
    spacing, g_max, th3, ph3, sla, amax = ant[1], ant[2], ant[3], ant[4], ant[5], ant[6]
    for j in range(ys.shape[0]):
        for c in range(cell_site.shape[0]):
            s = cell_site[c]
            dx = xs[i] - site_xyz[s, 0]
            dy = ys[j] - site_xyz[s, 1]
            dz = h - site_xyz[s, 2]
            d2 = max(math.sqrt(dx * dx + dy * dy), 1.0)
            d3 = math.sqrt(d2 * d2 + dz * dz)
            gain = bs_gain_db(dx, dy, dz, cell_az[c], cell_tilt[c], n, spacing, g_max, th3, ph3,
                              sla, amax)
            pl_l = pathloss_los_db(d2, d3, h, site_xyz[s, 2], fc_ghz)
            pl_n = pathloss_nlos_db(d2, d3, h, site_xyz[s, 2], fc_ghz)
            if mode == LOS_EXPECTED:
                p_q = round(los_probability(d2, h) * 255.0) / 255.0
                pl = p_q * pl_l + (1.0 - p_q) * pl_n
                sig_l = shadow_sigma_db(h, True)
                sig_n = shadow_sigma_db(h, False)
                sigma = math.sqrt(p_q * sig_l * sig_l + (1.0 - p_q) * sig_n * sig_n)
                los_out[i, j, c] = np.uint8(round(p_q * 255.0))
            else:
                if mode == LOS_GEOMETRIC:
                    los = los_site[i, j, s] == 1
                else:
                    u = 0.5 * (1.0 + math.erf(u_site[s, i, j] / math.sqrt(2.0)))  # Φ(G)
                    los = u < los_probability(d2, h)
                pl = pl_l if los else pl_n
                sigma = shadow_sigma_db(h, los)
                los_out[i, j, c] = 1 if los else 0
            sf = np.float32(sigma * shadow_out[i, j, c])
            shadow_out[i, j, c] = sf
            rsrp[i, j, c] = np.float32(cell_ptx[c] + ue_gain + gain - pl - sf)


@jit_radio_parallel
def rsrp_map(xs, ys, h, site_xyz, cell_site, cell_az, cell_tilt, cell_ptx, ant, fc_ghz, ue_gain,
             mode, los_site, u_site, i_lo, i_hi, rsrp, los_out, shadow_out):
    """RSRP_c = P_T,c + G_UE + G_c(θ, φ) - PL_c(LoS state) - SF_c for rows i_lo..i_hi-1 [dBm]."""
    for i in prange(i_lo, i_hi):
        _rsrp_row(i, xs, ys, h, site_xyz, cell_site, cell_az, cell_tilt, cell_ptx, ant, fc_ghz,
                  ue_gain, mode, los_site, u_site, rsrp, los_out, shadow_out)


@jit_radio
def rsrp_map_serial(xs, ys, h, site_xyz, cell_site, cell_az, cell_tilt, cell_ptx, ant, fc_ghz,
                    ue_gain, mode, los_site, u_site, i_lo, i_hi, rsrp, los_out, shadow_out):
    for i in range(i_lo, i_hi):
        _rsrp_row(i, xs, ys, h, site_xyz, cell_site, cell_az, cell_tilt, cell_ptx, ant, fc_ghz,
                  ue_gain, mode, los_site, u_site, rsrp, los_out, shadow_out)
