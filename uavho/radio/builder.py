"""The precompute stage: the per-altitude RSRP tensor H[i, j, c] of a scenario (docs/radio.md).

Public layer of the radio kernels: it validates and prepares the inputs (sites, cells, building
raster, shadowing fields), calls the jitted kernels in row blocks (so that progress can be
reported), and wraps the result in a :class:`Heatmap`.
"""

from __future__ import annotations

import hashlib
import json
import time
import typing
from collections.abc import Callable

import numpy as np

from .. import interrupts, raytrace
from .._version import __version__
from ..config import (
    AntennaConfig,
    CityConfig,
    RadioConfig,
    RayTracingConfig,
    Scenario,
    ShadowingConfig,
    Site,
    check_altitude,
    check_los_mode,
)
from ..errors import DataError
from ..heatmap import FORMAT, FORMAT_VERSION, Heatmap, heatmap_key
from ..inputs import check_regular, path_text
from ..resources import check_memory
from . import _kernels as K
from .city import city_raster

Progress = Callable[[int, int], None]

_MODE_CODE = {"geometric": K.LOS_GEOMETRIC, "expected": K.LOS_EXPECTED, "sampled": K.LOS_SAMPLED}
_ROW_BLOCK = 10  # rows per kernel call: progress granularity


# --------------------------------------------------------------------------- inputs


def cell_table(scenario: Scenario, raster: np.ndarray | None = None) -> dict:
    """Per-cell arrays (M,) of the scenario: position, effective antenna height, azimuth, tilt,
    site index and transmit power. A mast lower than the roof under it is raised to roof + 3 m
    (docs/radio.md#city)."""
    res = scenario.city.resolution_m
    xs, ys, hs, az, tilt, site, ptx = [], [], [], [], [], [], []
    for s_idx, s in enumerate(scenario.sites):
        h = s.height_m
        if raster is not None:
            pi = min(int(s.x_m / res), raster.shape[0] - 1)
            pj = min(int(s.y_m / res), raster.shape[1] - 1)
            h = max(h, float(raster[pi, pj]) + 3.0)
        for a in s.azimuths_deg:
            xs.append(s.x_m)
            ys.append(s.y_m)
            hs.append(h)
            az.append(a)
            tilt.append(scenario.radio.antenna.tilt_deg if s.tilt_deg is None else s.tilt_deg)
            site.append(s_idx)
            ptx.append(scenario.radio.tx_power_dbm if s.tx_power_dbm is None else s.tx_power_dbm)
    return {"x": np.array(xs, np.float64), "y": np.array(ys, np.float64),
            "height_m": np.array(hs, np.float64), "azimuth_deg": np.array(az, np.float64),
            "tilt_deg": np.array(tilt, np.float64), "site": np.array(site, np.int32),
            "tx_power_dbm": np.array(ptx, np.float64)}


def gaussian_field(n: int, step_m: float, corr_m: float, rng: np.random.Generator) -> np.ndarray:
    """A unit-variance Gaussian field on an n × n grid with ACF exp(-r / corr_m) (Gudmundson).

    Circulant embedding on a 2n × 2n torus: white noise filtered by the square root of the
    exponential ACF's spectrum (docs/radio.md#shadowing). Returns ndarray(float64, (n, n)).
    """
    m = 2 * n
    k = np.arange(m)
    k = np.minimum(k, m - k) * step_m
    r = np.sqrt(k[:, None] ** 2 + k[None, :] ** 2)
    spectrum = np.maximum(np.fft.fft2(np.exp(-r / corr_m)).real, 0.0)
    noise = rng.standard_normal((m, m))
    return np.fft.ifft2(np.sqrt(spectrum) * np.fft.fft2(noise)).real[:n, :n]


#: Salts of the per-site random fields, so that shadowing and the sampled LoS field of one site
#: are independent draws.
SHADOW_SALT = 0
LOS_FIELD_SALT = 1


def _site_field(scenario: Scenario, site: int, altitude_m: float, salt: int, corr_m: float):
    """The unit field of one site, seeded by (shadowing seed, site, altitude, salt): (J, J) f64."""
    seq = np.random.SeedSequence([scenario.radio.shadowing.seed, site,
                                  int(round(altitude_m * 1000)), salt])
    return gaussian_field(scenario.grid_size, scenario.step_m, corr_m, np.random.default_rng(seq))


#: Fields of the scenario's settings that hold whole numbers (seeds, counts); every other number
#: is a float in the key, so that ``tx_power_dbm = 27`` and ``27.0`` are one map.
_WHOLE_FIELDS = frozenset(name for cls in (AntennaConfig, ShadowingConfig, RadioConfig,
                                           RayTracingConfig, CityConfig, Site)
                          for name, hint in typing.get_type_hints(cls).items() if hint is int)


def _as_floats(value, name: str = ""):
    """``value`` with every whole number of a float setting written as a float (recursively)."""
    if isinstance(value, dict):
        return {k: _as_floats(v, k) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_as_floats(v, name) for v in value]
    if isinstance(value, int) and not isinstance(value, bool) and name not in _WHOLE_FIELDS:
        return float(value)
    return value


def tensor_config(scenario: Scenario, altitude_m: float, los_mode: str) -> dict:
    """Every input that changes the tensor, and nothing else: the canonical config behind the
    cache key. Settings a map of this kind does not read are left out (shadowing when it is off
    — but for its seed in ``sampled`` mode, whose LoS field it seeds —, and for a ray-traced map,
    whose RSRP has no shadowing term; the LoS field's correlation
    outside ``sampled`` mode; the city generator's statistics when the buildings come from a
    raster file or a scene), a site's tilt or power equal to the scenario's is the scenario's,
    and every number of a float setting is a float."""
    d = scenario.to_dict()
    for k in ("name", "description", "uav", "warehouse_m", "dropoff_m"):
        d.pop(k)
    radio, city = d["radio"], d["city"]
    sionna = scenario.city.source == "sionna"
    if sionna or not scenario.radio.shadowing.enabled:
        radio["shadowing"] = {"enabled": False}
        if not sionna and los_mode == "sampled":  # its LoS field is drawn from the same seed
            radio["shadowing"]["seed"] = scenario.radio.shadowing.seed
    if sionna or los_mode != "sampled":
        radio.pop("los_corr_m")
    if sionna or scenario.city.raster:
        for k in ("environment", "alpha", "beta_per_km2", "gamma_m", "seed"):
            city.pop(k)
    if sionna:
        city.pop("resolution_m")
    for site in d["sites"]:
        if site["tilt_deg"] == scenario.radio.antenna.tilt_deg:
            site["tilt_deg"] = None
        if site["tx_power_dbm"] == scenario.radio.tx_power_dbm:
            site["tx_power_dbm"] = None
    d = _as_floats(d)
    if sionna:  # the scene's content and how it is ray-traced
        d["sionna"] = {"version": raytrace.sionna_version(), "tx_batch": raytrace.TX_BATCH,
                       "scene": raytrace.scene_digest(scenario.city.scene)}
        d["city"].pop("scene")  # by its content above, not by where it lies
    else:  # a model city's key is that of uavho before ray tracing
        for k in CityConfig.SCENE_FIELDS:
            d["city"].pop(k)
    if scenario.city.raster:
        where = f"building raster {path_text(scenario.city.raster)}"
        check_regular(scenario.city.raster, where)
        try:
            with open(scenario.city.raster, "rb") as f:
                d["city"]["raster"] = "sha256:" + hashlib.file_digest(f, "sha256").hexdigest()
        except OSError as exc:
            raise DataError(f"{where} cannot be read ({exc.strerror or exc})") from None
    d["altitude_m"] = float(altitude_m)
    d["los_mode"] = los_mode
    if los_mode != "geometric" and scenario.city.source != "sionna":
        # 2: the masts raised onto roofs and P_LoS at most 1 in these modes too (revision 1 —
        # no field — kept masts inside buildings and could store P_LoS > 1 as 0)
        d["revision"] = 2
    return d


def map_bytes(grid_size: int, n_cells: int, n_sites: int, los_mode: str = "geometric",
              fields: bool = False, raster_pixels: int = 0) -> int:
    """Bytes a build allocates: rsrp + shadow (float32) and los (uint8) per (point, cell), the
    per-site LoS table (uint8); in ``sampled`` mode the per-site uniform field (float32); with
    random ``fields`` (shadowing, or the sampled LoS), the circulant embedding of one field at a
    time (about six complex (2J)² arrays); and the building raster (float32 pixels)."""
    per_point = n_cells * 9 + n_sites + (4 * n_sites if los_mode == "sampled" else 0)
    scratch = 6 * 16 * 4 if fields or los_mode == "sampled" else 0
    return grid_size * grid_size * (per_point + scratch) + 4 * raster_pixels


def check_fits(scenario: Scenario, available: int | None = None,
               los_mode: str = "geometric") -> None:
    """Refuse, before any allocation, a map that would not fit in the available memory."""
    side = round(scenario.area_m / scenario.city.resolution_m)
    pixels = side ** 2 if scenario.city.source == "model" else 0
    raster = (f", with a building raster of {side}x{side} pixels of "
              f"{scenario.city.resolution_m:g} m" if pixels else "")
    check_memory(map_bytes(scenario.grid_size, scenario.n_cells, len(scenario.sites), los_mode,
                           scenario.radio.shadowing.enabled, pixels),
                 f"the radio map of scenario {scenario.name!r} ({scenario.grid_size}x"
                 f"{scenario.grid_size} points x {scenario.n_cells} cells{raster})",
                 "use a coarser step_m (and city.resolution_m, the building raster's pixel), a "
                 "smaller area or fewer cells", available)


def heatmap_identity(scenario: Scenario, altitude_m: float, los_mode: str) -> tuple[str, str]:
    """(canonical config JSON, cache key): the one place that maps a map's inputs to its key."""
    config_json = json.dumps(tensor_config(scenario, altitude_m, los_mode), sort_keys=True,
                             separators=(",", ":"))
    return config_json, heatmap_key(config_json)


# --------------------------------------------------------------------------- the builder


def root_attrs(scenario: Scenario, h: float, step: float, los_mode: str,
               identity: tuple[str, str] | None = None) -> dict:
    """The root attributes every built heatmap carries (docs/formats.md#heatmap): format and
    version, altitude, step, carrier, scenario, LoS mode, the identity (canonical config JSON and
    key; computed unless given), the uavho version, the UE gain and the build time."""
    config_json, key = identity or heatmap_identity(scenario, h, los_mode)
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "altitude_m": h,
            "step_m": float(step), "fc_hz": float(scenario.radio.fc_hz),
            "scenario": scenario.name, "los_mode": los_mode, "config_json": config_json,
            "key": key, "uavho_version": __version__,
            "ue_gain_dbi": float(scenario.radio.ue_gain_dbi),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def build_heatmap(scenario: Scenario, altitude_m: float, los_mode: str = "geometric",
                  progress: Progress | None = None, raster: np.ndarray | None = None,
                  parallel: bool = True, identity: tuple[str, str] | None = None) -> Heatmap:
    """Compute the RSRP tensor of ``scenario`` at ``altitude_m`` (docs/radio.md).

    RSRP_c(x, y, h) = P_T,c + G_UE + G_c(θ, φ) - PL_c - SF_c [dBm], with the TR 38.901 element ×
    vertical-ULA gain, TR 36.777 UMa-AV (h > 22.5 m) / TR 38.901 UMa pathloss, the LoS state from
    ``los_mode`` and per-site correlated shadowing.

    Parameters
    ----------
    scenario : the city and its network.
    altitude_m : h, 1.5 < h <= 300 m.
    los_mode : 'geometric' (segment vs. building raster), 'expected' (P_LoS-weighted pathloss) or
        'sampled' (spatially consistent LoS draw).
    progress : called as ``progress(done, total)`` after each block of rows.
    raster : the building raster, if already computed (shared across altitudes).
    parallel : use the prange kernels (the serial twins give identical numbers).
    identity : :func:`heatmap_identity` of these inputs, if the caller already has it.
    """
    h = check_altitude(altitude_m)
    mode = _MODE_CODE[check_los_mode(los_mode)]
    check_fits(scenario, los_mode=los_mode)
    n = scenario.grid_size
    step = scenario.step_m
    xs = (np.arange(n) + 0.5) * step
    ys = xs.copy()
    if raster is None:  # the LoS of a geometric map, and in every mode the masts' roofs
        raster = city_raster(scenario.area_m, scenario.city)
    cells = cell_table(scenario, raster)
    n_sites = len(scenario.sites)
    site_xyz = np.zeros((n_sites, 3), np.float64)
    for c in range(len(cells["site"])):
        s = cells["site"][c]
        site_xyz[s] = (cells["x"][c], cells["y"][c], cells["height_m"][c])
    ant_cfg = scenario.radio.antenna
    ant = np.array([ant_cfg.n_elements, ant_cfg.spacing_wavelengths, ant_cfg.g_max_dbi,
                    ant_cfg.theta_3db_deg, ant_cfg.phi_3db_deg, ant_cfg.sla_v_db,
                    ant_cfg.a_max_db], np.float64)
    m = len(cells["site"])
    sh = scenario.radio.shadowing
    shadow = np.zeros((n, n, m), np.float32)  # unit fields in, shadowing [dB] out (see kernel)
    if sh.enabled:
        for s in range(n_sites):
            if interrupts.pending():  # a signal held around the build: stop before the next
                raise KeyboardInterrupt
            field = _site_field(scenario, s, h, SHADOW_SALT, sh.corr_m)
            shadow[:, :, cells["site"] == s] = field[:, :, None]
    u_site = np.zeros((n_sites, 1, 1), np.float32)
    if mode == K.LOS_SAMPLED:  # one float64 field at a time (as map_bytes counts)
        u_site = np.empty((n_sites, n, n), np.float32)
        for s in range(n_sites):
            u_site[s] = _site_field(scenario, s, h, LOS_FIELD_SALT, scenario.radio.los_corr_m)

    rsrp = np.empty((n, n, m), np.float32)
    los = np.empty((n, n, m), np.uint8)
    blocks = [(lo, min(lo + _ROW_BLOCK, n)) for lo in range(0, n, _ROW_BLOCK)]
    geometric = mode == K.LOS_GEOMETRIC
    total = len(blocks) * (2 if geometric else 1)
    done = 0
    # Ctrl-C and SIGTERM are held during the jitted calls (a KeyboardInterrupt raised inside
    # one is lost in Numba's or Python's callbacks, and the build went on) and acted on after
    # the block in progress
    with interrupts.held() as held:
        if geometric:
            los_site = np.empty((n, n, n_sites), np.uint8)
            los_fn = K.los_geometric if parallel else K.los_geometric_serial
            h_top = float(raster.max()) if raster.size else 0.0
            for lo, hi in blocks:
                los_fn(xs, ys, h, site_xyz, raster, scenario.city.resolution_m, h_top, lo, hi,
                       los_site)
                done += 1
                if progress:
                    progress(done, total)
                if held.caught or interrupts.pending():  # (or held around the whole build)
                    break
        else:
            los_site = np.zeros((1, 1, 1), np.uint8)
        rsrp_fn = K.rsrp_map if parallel else K.rsrp_map_serial
        fc_ghz = scenario.radio.fc_hz / 1e9
        for lo, hi in blocks:
            if held.caught or interrupts.pending():
                break
            rsrp_fn(xs, ys, h, site_xyz, cells["site"], cells["azimuth_deg"], cells["tilt_deg"],
                    cells["tx_power_dbm"], ant, fc_ghz, scenario.radio.ue_gain_dbi, mode,
                    los_site, u_site, lo, hi, rsrp, los, shadow)
            done += 1
            if progress:
                progress(done, total)
    held.replay()  # KeyboardInterrupt if a signal came
    if interrupts.pending():  # one held around the whole build: the map is not finished
        raise KeyboardInterrupt

    attrs = root_attrs(scenario, h, step, los_mode, identity)
    if mode == K.LOS_EXPECTED:
        attrs["los_encoding"] = ("round(255 * P_LoS); the pathloss used P_LoS = los / 255 exactly: "
                                 "PL = P PL_LoS + (1 - P) PL_NLoS")
    else:
        attrs["los_encoding"] = "1 = LoS, 0 = NLoS"
    return Heatmap(rsrp=rsrp, los=los, shadow_db=shadow, x=xs, y=ys, cells=cells, attrs=attrs)
