"""Slow, obvious reference versions of uavho's kernels, for the tests to compare against.

Each function is written straight from the formula it implements (SPEC, models.md), in plain
Python, without any of the kernels' shortcuts.
"""

from __future__ import annotations

import math

# =========================================================================== radio (models.md §1)


def element_gain(zenith, az, g_max=8.0, th3=65.0, ph3=65.0, sla=30.0, amax=30.0):
    """TR 38.901 Table 7.3-1."""
    a_v = -min(12 * ((zenith - 90) / th3) ** 2, sla)
    a_h = -min(12 * (az / ph3) ** 2, amax)
    return g_max - min(-(a_v + a_h), amax)


def array_factor(elev_rad, tilt_deg, n, spacing):
    """|Σ_m w_m v_m|² in dB, summed explicitly over the elements (TR 36.873 §7.1)."""
    theta = math.pi / 2 - elev_rad  # zenith angle
    theta_tilt = math.pi / 2 + math.radians(tilt_deg)
    total = 0j
    for m in range(n):
        v = complex(math.cos(2 * math.pi * m * spacing * math.cos(theta)),
                    math.sin(2 * math.pi * m * spacing * math.cos(theta)))
        w = complex(math.cos(-2 * math.pi * m * spacing * math.cos(theta_tilt)),
                    math.sin(-2 * math.pi * m * spacing * math.cos(theta_tilt))) / math.sqrt(n)
        total += w * v
    return 10 * math.log10(max(abs(total) ** 2, 1e-6))


def bs_gain(dx, dy, dz, azimuth, tilt, n=8, spacing=0.5, **element):
    d2 = math.hypot(dx, dy)
    elev = math.atan2(dz, d2)
    az = math.degrees(math.atan2(dy, dx)) - azimuth
    while az > 180:
        az -= 360
    while az < -180:
        az += 360
    zen = 90 - math.degrees(elev)
    return element_gain(zen, az, **element) + array_factor(elev, tilt, n, spacing)


def p_los(d2, h):
    """TR 36.777 Table B-1, UMa-AV; TR 38.901 UMa for h <= 22.5 m."""
    if h <= 22.5:
        if d2 <= 18:
            return 1.0
        c = 0.0 if h <= 13 else ((h - 13) / 10) ** 1.5
        return (18 / d2 + math.exp(-d2 / 63) * (1 - 18 / d2)) * (
            1 + c * 5 / 4 * (d2 / 100) ** 3 * math.exp(-d2 / 150))
    if h > 100:
        return 1.0
    d1 = max(460 * math.log10(h) - 700, 18)
    p1 = 4300 * math.log10(h) - 3800
    return 1.0 if d2 <= d1 else d1 / d2 + math.exp(-d2 / p1) * (1 - d1 / d2)


def pathloss(d2, d3, h, h_bs, fc_ghz, los):
    """TR 36.777 Table B-2 UMa-AV (h > 22.5 m), TR 38.901 UMa otherwise; NLoS >= LoS."""
    if h > 22.5:
        pl_l = 28 + 22 * math.log10(d3) + 20 * math.log10(fc_ghz)
        pl_n = -17.5 + (46 - 7 * math.log10(h)) * math.log10(d3) + 20 * math.log10(
            40 * math.pi * fc_ghz / 3)
    else:
        bp = 4 * (h_bs - 1) * (h - 1) * fc_ghz * 1e9 / 3e8
        if d2 <= bp:
            pl_l = 28 + 22 * math.log10(d3) + 20 * math.log10(fc_ghz)
        else:
            pl_l = (28 + 40 * math.log10(d3) + 20 * math.log10(fc_ghz)
                    - 9 * math.log10(bp ** 2 + (h_bs - h) ** 2))
        pl_n = 13.54 + 39.08 * math.log10(d3) + 20 * math.log10(fc_ghz) - 0.6 * (h - 1.5)
    return pl_l if los else max(pl_l, pl_n)


def blocked(p0, p1, raster, res):
    """Walk the segment p0→p1 in small steps; blocked if a roof is at or above it (skipping the
    pixels of both ends)."""
    (x0, y0, z0), (x1, y1, z1) = p0, p1
    d = math.hypot(x1 - x0, y1 - y0)
    n = int(d / (0.5 * res)) + 1
    if n < 2:
        return False
    end_a = (int(x0 / res), int(y0 / res))
    end_b = (int(x1 / res), int(y1 / res))
    for s in range(1, n):
        t = s / n
        x, y, z = x0 + t * (x1 - x0), y0 + t * (y1 - y0), z0 + t * (z1 - z0)
        pix = (int(x / res), int(y / res))
        if pix in (end_a, end_b):
            continue
        if 0 <= pix[0] < raster.shape[0] and 0 <= pix[1] < raster.shape[1]:
            if raster[pix] >= z:
                return True
    return False
