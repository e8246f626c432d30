"""Ray-traced radio maps: one altitude of a scenario whose city is a Sionna RT scene
(``[city] source = "sionna"``, docs/raytracing.md), in the same :class:`Heatmap` as the models'.

RSRP_c = P_T,c + G_UE + 10 log10(path gain_c) [dBm], the path gain from Sionna's radio-map solver
(the transmit array's gain included); a point that no ray reaches is NaN ("no signal", as in
docs/formats.md). The LoS state is an exact visibility ray from each antenna to each grid point;
``shadow_db`` is zero.
"""

from __future__ import annotations

import numpy as np

from .. import raytrace
from ..config import Scenario, check_altitude
from ..errors import ConfigError
from ..heatmap import Heatmap
from .builder import Progress, cell_table, check_fits, root_attrs

#: Grid points per ray-casting call for heights and LoS (bounds the memory of one call).
_RAY_CHUNK = 1 << 20


def build_sionna_heatmap(scenario: Scenario, altitude_m: float, los_mode: str = "geometric",
                         progress: Progress | None = None,
                         identity: tuple[str, str] | None = None) -> Heatmap:
    """Ray-trace the RSRP tensor of ``scenario`` (a Sionna city) at ``altitude_m`` above ground.

    ``progress(done, total)`` is called after each batch of transmitters (and once for the LoS
    rays). Nothing is written here: the caller caches the returned map atomically."""
    h = check_altitude(altitude_m)
    if los_mode != "geometric":
        raise ConfigError(f"los_mode = {los_mode!r} is not allowed for a ray-traced map: its LoS "
                          "state is the scene's geometry (give geometric)")
    city, rt = scenario.city, scenario.city.raytracing
    check_fits(scenario)
    n, step, area = scenario.grid_size, scenario.step_m, scenario.area_m
    ox, oy = city.origin_m
    xs = (np.arange(n) + 0.5) * step
    ys = xs.copy()
    surface = raytrace.surface_heights(city.scene, ox + xs, oy + ys)
    ground = raytrace.ground_level(surface)
    buildings = np.maximum(surface - ground, 0.0).astype(np.float32)

    cells = cell_table(scenario)
    m = len(cells["site"])
    roof = raytrace.surface_heights(city.scene, ox + cells["x"], oy + cells["y"]).diagonal()
    cells["height_m"] = np.maximum(cells["height_m"], roof - ground + 3.0)  # docs/radio.md#city
    txs = [raytrace.Tx(x=ox + cells["x"][c], y=oy + cells["y"][c],
                       z=ground + cells["height_m"][c], azimuth_deg=cells["azimuth_deg"][c],
                       tilt_deg=cells["tilt_deg"][c], power_dbm=cells["tx_power_dbm"][c])
               for c in range(m)]
    n_batches = -(-m // raytrace.TX_BATCH)
    total = n_batches + 1

    def report(done, _total):
        if progress:
            progress(done, total)

    ant = scenario.radio.antenna
    gain = raytrace.path_gain(
        city.scene, txs, fc_hz=scenario.radio.fc_hz, n_elements=ant.n_elements,
        spacing_wl=ant.spacing_wavelengths, center=(ox + area / 2, oy + area / 2, ground + h),
        size_m=area, step_m=step, samples_per_tx=rt.samples_per_tx, max_depth=rt.max_depth,
        reflection=rt.reflection, diffraction=rt.diffraction, scattering=rt.scattering,
        refraction=rt.refraction, seed=rt.seed, progress=report)
    with np.errstate(divide="ignore"):
        db = np.where(gain > 0, 10.0 * np.log10(np.where(gain > 0, gain, 1.0)), np.nan)
    rsrp = (cells["tx_power_dbm"][None, None, :] + scenario.radio.ue_gain_dbi
            + np.transpose(db, (1, 2, 0))).astype(np.float32)

    gx, gy = np.meshgrid(ox + xs, oy + ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, ground + h)], axis=1)
    los = np.zeros((n, n, m), np.uint8)
    for s in np.unique(cells["site"]):
        first = int(np.flatnonzero(cells["site"] == s)[0])
        t = txs[first]
        vis = np.concatenate([raytrace.line_of_sight(city.scene, np.array([t.x, t.y, t.z]),
                                                     pts[lo:lo + _RAY_CHUNK])
                              for lo in range(0, len(pts), _RAY_CHUNK)])
        los[:, :, cells["site"] == s] = vis.reshape(n, n)[:, :, None]
    report(total, total)

    attrs = {**root_attrs(scenario, h, step, los_mode, identity),
             "source": "sionna-rt", "sionna_version": raytrace.sionna_version() or "",
             "scene": str(city.scene), "scene_digest": raytrace.scene_digest(city.scene),
             "scene_origin_m": np.array(city.origin_m, np.float64),
             "ground_z_m": ground,
             "rt_samples_per_tx": int(rt.samples_per_tx), "rt_max_depth": int(rt.max_depth),
             "rt_reflection": bool(rt.reflection), "rt_diffraction": bool(rt.diffraction),
             "rt_scattering": bool(rt.scattering), "rt_refraction": bool(rt.refraction),
             "rt_seed": int(rt.seed), "rt_tx_batch": raytrace.TX_BATCH,
             "rt_variant": raytrace.active_variant(),
             "nan_meaning": "NaN in rsrp = no ray of that cell reached the point (no signal)",
             "los_encoding": "1 = LoS, 0 = NLoS (a visibility ray from the antenna to the point "
                             "through the scene)",
             "shadow_encoding": "zeros: a ray-traced map has no shadowing term; rsrp = P_T + G_UE "
                                "+ 10 log10(path gain), and the identity rsrp = P_T + G - PL - "
                                "SF of the model-based maps does not apply"}
    return Heatmap(rsrp=rsrp, los=los, shadow_db=np.zeros((n, n, m), np.float32), x=xs, y=ys,
                   cells=cells, attrs=attrs, buildings=buildings)
