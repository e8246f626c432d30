"""Scenario and mission settings: frozen dataclasses, loaded from TOML and validated once.

A scenario (``data/scenarios/*.toml``) holds everything that is *data* about a city and its network:
the area and grid, the radio settings, the sites and their sectors, the city model, the UAV and
the default warehouse / drop-off. Every wrong field is reported as one :class:`ConfigError` naming
the field, the value given and what is allowed (docs/reliability.md#errors).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import raytrace, settings
from . import sites as site_files
from .errors import ConfigError, DataError, ScenarioError
from .inputs import MAX_MAP_VALUES, parse_toml, path_text, read_text
from .settings import LOS_MODES


def scenario_dir() -> Path:
    """The folder of the shipped scenario presets: ``uavho.scenarios`` when installed (a wheel or
    an editable install), else ``data/scenarios`` of the source tree."""
    try:
        from importlib.resources import files
        folder = Path(str(files("uavho.scenarios")))
        if folder.is_dir():
            return folder
    except ModuleNotFoundError:  # a source tree that is not installed
        pass
    return Path(__file__).resolve().parent.parent / "data" / "scenarios"


def preset_names() -> list[str]:
    """The names of the shipped scenario presets, e.g. ``['leuven']``."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))

#: ITU-R P.1410 built-up parameters (docs/radio.md#city): alpha (built-up ratio), beta
#: (buildings/km²), gamma (Rayleigh height scale, m).
ENVIRONMENTS: dict[str, tuple[float, float, float]] = {
    "suburban": (0.1, 750.0, 8.0),
    "urban": (0.3, 500.0, 15.0),
    "dense-urban": (0.5, 300.0, 20.0),
    "high-rise": (0.5, 300.0, 50.0),
}



# --------------------------------------------------------------------------- validation helpers


def _number(section: str, key: str, value: Any, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, integer: bool = False) -> float | int:
    """Check that ``value`` is a finite number (an int if ``integer``) within [lo, hi]."""
    name = f"{section}.{key}" if section else key
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ScenarioError(f"{name} = {value!r} is not allowed: it must be {kind}")
    if integer and not isinstance(value, int):
        if not float(value).is_integer():
            raise ScenarioError(f"{name} = {value!r} is not allowed: it must be an integer")
        value = int(value)
    if not math.isfinite(value):
        raise ScenarioError(f"{name} = {value!r} is not allowed: it must be finite")
    bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
    bad_hi = hi is not None and value > hi
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        rng = f"{left}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        raise ScenarioError(f"{name} = {value!r} is out of range: allowed is {rng}")
    return value


def _table(section: str, raw: Any) -> dict:
    if not isinstance(raw, dict):
        raise ScenarioError(f"[{section}] must be a table, got {type(raw).__name__}")
    return raw


def _check_keys(section: str, raw: dict, allowed) -> None:
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        raise ScenarioError(
            f"unknown key {unknown[0]!r} in [{section}]; allowed keys: "
            f"{', '.join(sorted(allowed))}")


def _from_table(cls, section: str, raw: Any, **checks):
    """Build dataclass ``cls`` from TOML table ``raw``; ``checks`` maps field -> validator."""
    raw = _table(section, raw)
    names = [f.name for f in dataclasses.fields(cls)]
    _check_keys(section, raw, names)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in raw:
            value = raw[f.name]
            check = checks.get(f.name)
            kwargs[f.name] = check(section, f.name, value) if check else value
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a missing required key
        missing = [f.name for f in dataclasses.fields(cls)
                   if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                   and f.name not in raw]
        raise ScenarioError(f"[{section}] is missing required key {missing[0]!r}") from exc


def _rng(lo=None, hi=None, lo_open=False, integer=False):
    return lambda s, k, v: _number(s, k, v, lo, hi, lo_open, integer)


def _pixel(step: float):
    """The check of a raster's pixel size: 0.5 m to the grid step (a coarser raster would hide
    buildings between grid points)."""
    check = _rng(0.5, step)

    def pixel(section, key, value):
        try:
            return check(section, key, value)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc} (a pixel is at most the grid step, scenario.step_m = "
                                f"{step:g} m: give a finer raster, or a coarser step)") from None
    return pixel


def _bool(section, key, value):
    if not isinstance(value, bool):
        raise ScenarioError(f"{section}.{key} = {value!r} is not allowed: it must be true or false")
    return value


def _str_choice(choices):
    def check(section, key, value):
        if value not in choices:
            raise ScenarioError(f"{section}.{key} = {value!r} is not allowed: choose one of "
                              f"{', '.join(choices)}")
        return value
    return check


def _point(section, key, value):
    if (not isinstance(value, (list, tuple)) or len(value) != 2):
        raise ScenarioError(f"{section}.{key} = {value!r} is not allowed: it must be [x_m, y_m]")
    return (float(_number(section, key, value[0])), float(_number(section, key, value[1])))


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class AntennaConfig:
    """BS antenna: 3GPP TR 38.901 element (Table 7.3-1) times a vertical ULA with electrical
    tilt."""

    n_elements: int = 8
    spacing_wavelengths: float = 0.5
    tilt_deg: float = 8.0
    g_max_dbi: float = 8.0
    theta_3db_deg: float = 65.0
    phi_3db_deg: float = 65.0
    sla_v_db: float = 30.0
    a_max_db: float = 30.0


@dataclass(frozen=True)
class ShadowingConfig:
    """Spatially correlated log-normal shadowing, one Gaussian field per site
    (docs/radio.md#shadowing)."""

    enabled: bool = True
    corr_m: float = 50.0
    seed: int = 0


@dataclass(frozen=True)
class RadioConfig:
    fc_hz: float = 1.8e9
    tx_power_dbm: float = 46.0
    ue_gain_dbi: float = 0.0
    antenna: AntennaConfig = field(default_factory=AntennaConfig)
    shadowing: ShadowingConfig = field(default_factory=ShadowingConfig)
    los_corr_m: float = 50.0  # correlation distance of the 'sampled' LoS field (TR 38.901 7.6.3)


@dataclass(frozen=True)
class RayTracingConfig:
    """Sionna RT settings of a ray-traced map (``[city.raytracing]``, docs/raytracing.md): the
    defaults come from the coverage-stabilisation measurement there."""

    samples_per_tx: int = 300_000
    max_depth: int = 2
    reflection: bool = True
    diffraction: bool = False
    scattering: bool = False
    refraction: bool = True
    seed: int = 42


#: Where a city's radio maps come from: uavho's models over a building raster, or Sionna RT.
CITY_SOURCES = ("model", "sionna")


@dataclass(frozen=True)
class CityConfig:
    """A building-height raster: ITU-R P.1410 statistics, or the user's own raster file; or, with
    ``source = "sionna"``, a Sionna RT scene (a built-in name or a Mitsuba XML path) whose grid
    corner (x, y) = (0, 0) is the scene point ``origin_m``."""

    environment: str = "urban"
    alpha: float | None = None
    beta_per_km2: float | None = None
    gamma_m: float | None = None
    seed: int = 0
    resolution_m: float = 5.0
    raster: str | None = None  # path to .npy or .h5 (dataset 'buildings'), metres; relative to TOML
    source: str = "model"
    scene: str | None = None  # source = "sionna": a built-in scene name or an .xml path
    origin_m: tuple[float, float] | None = None  # scene coordinates of the grid's SW corner
    raytracing: RayTracingConfig = field(default_factory=RayTracingConfig)

    #: The fields only a ray-traced city has (left out of a model city's cache key).
    SCENE_FIELDS = ("source", "scene", "origin_m", "raytracing")

    @property
    def params(self) -> tuple[float, float, float]:
        a, b, g = ENVIRONMENTS[self.environment]
        return (a if self.alpha is None else self.alpha,
                b if self.beta_per_km2 is None else self.beta_per_km2,
                g if self.gamma_m is None else self.gamma_m)


@dataclass(frozen=True)
class UavConfig:
    """Rotary-wing UAV of Zeng, Xu, Zhang 2019 (Table I), its speed and its energy budget."""

    speed_mps: float = 30.0
    energy_budget_kj: float = 2500.0  # E_C - E_S
    climb_model: str = "level"  # 'level': E(v,h) = P(v) h / v; 'momentum': axial momentum theory
    climb_speed_mps: float = 5.0  # only for climb_model = 'momentum'
    weight_n: float = 20.0
    air_density: float = 1.225
    rotor_radius_m: float = 0.4
    rotor_area_m2: float = 0.503
    blade_angular_velocity: float = 300.0
    tip_speed_mps: float = 120.0
    rotor_solidity: float = 0.05
    fuselage_drag_ratio: float = 0.6
    induced_power_correction: float = 0.1
    profile_drag_coefficient: float = 0.012


@dataclass(frozen=True)
class Site:
    name: str
    x_m: float
    y_m: float
    height_m: float
    azimuths_deg: tuple[float, ...]
    tilt_deg: float | None = None  # None: the scenario's antenna tilt
    tx_power_dbm: float | None = None  # None: the scenario's transmit power

    def __post_init__(self):
        # one spelling of each direction, degrees in [0, 360) from +x: -90 and 360 are 270 and 0
        # (the same map, built from the same number, under the same key)
        turns = (float(a) % 360.0 + 0.0 for a in self.azimuths_deg)  # (+ 0.0: no -0.0)
        object.__setattr__(self, "azimuths_deg",
                           tuple(0.0 if a == 360.0 else a for a in turns))  # (-1e-20 % 360)


@dataclass(frozen=True)
class Scenario:
    """Everything about one city and its network that the radio maps and missions depend on."""

    name: str
    area_m: float = 3000.0
    step_m: float = 20.0
    warehouse_m: tuple[float, float] = (300.0, 500.0)
    dropoff_m: tuple[float, float] = (2700.0, 2500.0)
    description: str = ""
    radio: RadioConfig = field(default_factory=RadioConfig)
    city: CityConfig = field(default_factory=CityConfig)
    uav: UavConfig = field(default_factory=UavConfig)
    sites: tuple[Site, ...] = ()
    source: str = ""  # the file it was loaded from (not part of the map's identity)

    @property
    def grid_size(self) -> int:
        """J, the number of grid points along each axis."""
        return int(round(self.area_m / self.step_m))

    @property
    def n_cells(self) -> int:
        return sum(len(s.azimuths_deg) for s in self.sites)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))


# --------------------------------------------------------------------------- loading


def _site(i: int, raw: Any, area: float, sec: str | None = None) -> Site:
    sec = sec or f"sites[{i}]"
    raw = _table(sec, raw)
    names = [f.name for f in dataclasses.fields(Site)]
    _check_keys(sec, raw, names)
    for key in ("x_m", "y_m", "azimuths_deg"):
        if key not in raw:
            raise ScenarioError(f"[{sec}] is missing required key {key!r}")
    az = raw["azimuths_deg"]
    if not isinstance(az, list) or not 1 <= len(az) <= 12:
        raise ScenarioError(f"{sec}.azimuths_deg = {az!r} is not allowed: it must be a list of "
                          "1 to 12 sector azimuths in degrees")
    site = Site(
        name=str(raw.get("name", f"site{i}")),
        x_m=float(_number(sec, "x_m", raw["x_m"], 0.0, area)),
        y_m=float(_number(sec, "y_m", raw["y_m"], 0.0, area)),
        height_m=float(_number(sec, "height_m", raw.get("height_m", 25.0), 0.0, 300.0,
                               lo_open=True)),
        azimuths_deg=tuple(float(_number(sec, "azimuths_deg", a, -360.0, 360.0)) for a in az),
        tilt_deg=None if raw.get("tilt_deg") is None else float(
            _number(sec, "tilt_deg", raw["tilt_deg"], -90.0, 90.0)),
        tx_power_dbm=None if raw.get("tx_power_dbm") is None else float(
            _number(sec, "tx_power_dbm", raw["tx_power_dbm"], -50.0, 80.0)),
    )
    seen: dict[float, float] = {}
    for given, turned in zip(az, site.azimuths_deg):  # 0 and 360, -90 and 270: one direction
        if turned in seen:
            raise ScenarioError(f"{sec}.azimuths_deg = {az!r} points two sectors the same way "
                                f"({seen[turned]:g} and {float(given):g} degrees: two identical "
                                "cells); give each sector its own azimuth")
        seen[turned] = float(given)
    return site


def scenario_from_dict(raw: dict, source: str = "", base_dir: Path | None = None) -> Scenario:
    """Validate a parsed scenario document (the TOML layout) and build a :class:`Scenario`."""
    allowed = {"scenario", "radio", "city", "uav", "sites", "layout"}
    _check_keys("top level", raw, allowed)
    top = _table("scenario", raw.get("scenario", {}))
    _check_keys("scenario", top, ["name", "description", "area_m", "step_m", "warehouse_m",
                                  "dropoff_m"])
    if "name" not in top or not isinstance(top["name"], str) or not top["name"]:
        raise ScenarioError("[scenario] needs a non-empty string key 'name'")
    if len(top["name"]) > MAX_NAME_CHARS or not top["name"].isprintable():
        raise ScenarioError(f"scenario.name must be at most {MAX_NAME_CHARS} printable characters "
                            "(it names the cache files)")
    scene = _scene_source(_table("city", raw.get("city", {})), base_dir)
    if scene is not None and "area_m" not in top:
        area_default, origin_default = _scene_square(scene, top)
    else:
        area_default, origin_default = 3000.0, None
    area = float(_number("scenario", "area_m", top.get("area_m", area_default), 0.0, 1e6,
                         lo_open=True))
    step = float(_number("scenario", "step_m", top.get("step_m", 20.0), 0.5, area))
    ratio = area / step
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ScenarioError(f"scenario.area_m / scenario.step_m = {ratio:g} must be a whole number")
    if round(ratio) > settings.GRID_SIZE.hi:
        raise ScenarioError(f"scenario.area_m / scenario.step_m = {ratio:g} grid points per side; "
                            f"at most {int(settings.GRID_SIZE.hi)} are allowed (the planners and "
                            "the learner work on J² states per serving cell): use a larger step")
    if round(ratio) < settings.GRID_SIZE.lo:
        raise ScenarioError(f"scenario.area_m / scenario.step_m = {ratio:g} grid point per side; "
                            f"at least {int(settings.GRID_SIZE.lo)} are needed (a mission flies "
                            "between two points): use a smaller step")

    rraw = dict(_table("radio", raw.get("radio", {})))
    antenna = _from_table(AntennaConfig, "radio.antenna", rraw.pop("antenna", {}),
                          n_elements=_rng(1, 64, integer=True),
                          spacing_wavelengths=_rng(0.0, 4.0, lo_open=True),
                          tilt_deg=_rng(-90.0, 90.0), g_max_dbi=_rng(-30.0, 40.0),
                          theta_3db_deg=_rng(1.0, 360.0), phi_3db_deg=_rng(1.0, 360.0),
                          sla_v_db=_rng(0.0, 100.0), a_max_db=_rng(0.0, 100.0))
    shadowing = _from_table(ShadowingConfig, "radio.shadowing", rraw.pop("shadowing", {}),
                            enabled=_bool, corr_m=_rng(0.0, 1e5, lo_open=True),
                            seed=_rng(0, 2**63 - 1, integer=True))
    radio = _from_table(RadioConfig, "radio", rraw, fc_hz=_rng(1e8, 1e11),
                        tx_power_dbm=_rng(-50.0, 80.0), ue_gain_dbi=_rng(-30.0, 30.0),
                        los_corr_m=_rng(0.0, 1e5, lo_open=True))
    radio = dataclasses.replace(radio, antenna=antenna, shadowing=shadowing)

    craw = dict(_table("city", raw.get("city", {})))
    rt_cfg = _from_table(RayTracingConfig, "city.raytracing", craw.pop("raytracing", {}),
                         samples_per_tx=_rng(1000, 10**9, integer=True),
                         max_depth=_rng(0, 10, integer=True), reflection=_bool,
                         diffraction=_bool, scattering=_bool, refraction=_bool,
                         seed=_rng(0, 2**31 - 1, integer=True))
    city = _from_table(CityConfig, "city", craw, source=_str_choice(CITY_SOURCES),
                       origin_m=_point,
                       environment=_str_choice(tuple(ENVIRONMENTS)),
                       alpha=_rng(0.0, 0.95), beta_per_km2=_rng(0.0, 1e5, lo_open=True),
                       gamma_m=_rng(0.0, 500.0, lo_open=True),
                       seed=_rng(0, 2**63 - 1, integer=True),
                       resolution_m=_pixel(step))
    if "resolution_m" not in craw and not craw.get("raster") and city.resolution_m > step:
        # a generated city's raster is never coarser than the grid (a 2 m step: 2 m pixels); a
        # raster file keeps the 5 m of its documented default
        city = dataclasses.replace(city, resolution_m=step)
    if city.raster is not None:
        if not isinstance(city.raster, str):
            raise ScenarioError(f"city.raster = {city.raster!r} must be a path string")
        path = Path(city.raster)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            raise ScenarioError(f"city.raster = {city.raster!r}: no such file ({path})")
        city = dataclasses.replace(city, raster=str(path.resolve()))
    if scene is not None:
        if city.raster is not None:
            raise ScenarioError("city.raster and city.source = 'sionna' exclude each other: a "
                                "ray-traced city's buildings are its scene's")
        origin = city.origin_m if city.origin_m is not None else (
            origin_default or _scene_square(scene, top)[1])
        city = dataclasses.replace(city, scene=scene, origin_m=origin, raytracing=rt_cfg)
    elif craw.get("scene") is not None or craw.get("origin_m") is not None or rt_cfg != \
            RayTracingConfig():
        raise ScenarioError("city.scene, city.origin_m and [city.raytracing] need city.source = "
                            "'sionna'")

    # physical bounds (a 0.1 kg to 10 t craft, air from 0.1 to 2 kg/m³, rotors of 1 cm to 20 m):
    # beyond them the rotary-wing model divides by zero or overflows
    uav = _from_table(UavConfig, "uav", raw.get("uav", {}),
                      speed_mps=_rng(0.0, 200.0, lo_open=True),
                      energy_budget_kj=_rng(0.0, 1e9, lo_open=True),
                      climb_model=_str_choice(("level", "momentum")),
                      climb_speed_mps=_rng(0.0, 100.0, lo_open=True),
                      weight_n=_rng(1.0, 1e5),
                      air_density=_rng(0.1, 2.0),
                      rotor_radius_m=_rng(0.01, 20.0),
                      rotor_area_m2=_rng(1e-3, 1300.0),
                      blade_angular_velocity=_rng(1.0, 1e4),
                      tip_speed_mps=_rng(1.0, 1000.0),
                      rotor_solidity=_rng(1e-3, 1.0),
                      fuselage_drag_ratio=_rng(0.0, 100.0),
                      induced_power_correction=_rng(0.0, 10.0),
                      profile_drag_coefficient=_rng(0.0, 10.0))

    sites_raw = raw.get("sites", [])
    where = None  # the entries' names for messages: sites[i], or a sites file's
    if isinstance(sites_raw, list) and sites_raw and isinstance(sites_raw[0], tuple):
        where, sites_raw = [w for w, _ in sites_raw], [t for _, t in sites_raw]
    if "layout" in raw:
        if scene is None:
            raise ScenarioError("[layout] places sites on a ray-traced scene: it needs "
                                "city.source = 'sionna'")
        if "sites" in raw:
            raise ScenarioError("[layout] and [[sites]] both give the sites; give one of them")
    if scene is not None and "sites" not in raw:
        sites_raw = _layout(_table("layout", raw.get("layout", {})), scene, area, step,
                            city.origin_m)
    if not isinstance(sites_raw, list) or not sites_raw:
        raise ScenarioError("the scenario needs at least one [[sites]] entry")
    if len(sites_raw) > settings.N_SITES.hi:
        raise ScenarioError(f"the scenario has {len(sites_raw)} sites; at most "
                            f"{int(settings.N_SITES.hi)} are allowed (a larger inter-site "
                            "distance, or fewer [[sites]])")
    sites = tuple(_site(i, s, area, where[i] if where else None)
                  for i, s in enumerate(sites_raw))
    n_cells = sum(len(s.azimuths_deg) for s in sites)
    grid = int(round(ratio))
    if n_cells > settings.N_CELLS.hi or grid * grid * n_cells > MAX_MAP_VALUES:
        raise ScenarioError(f"the scenario's map would hold {grid}² points × {n_cells} cells = "
                            f"{grid * grid * n_cells:.3g} values; at most "
                            f"{int(settings.N_CELLS.hi)} cells and {MAX_MAP_VALUES:.3g} values "
                            "are allowed (use a larger step or fewer sites)")
    first: dict[str, int] = {}
    for i, st in enumerate(sites):
        j = first.setdefault(st.name, i)
        if j != i:
            at = (f"{where[i]} and {where[j]}" if where else f"sites[{i}] and sites[{j}]")
            raise ScenarioError(f"{at} are both named {st.name!r}; give each site its own name")

    def inside(key, default):
        p = _point("scenario", key, top.get(key, list(default)))
        if not (0.0 <= p[0] <= area and 0.0 <= p[1] <= area):
            given = "" if key in top else (" (the default, for a 3 km area: give scenario."
                                           f"{key} inside this one)")
            raise ScenarioError(f"scenario.{key} = {list(p)} is outside the area [0, {area:g}] "
                                f"m{given}")
        return p

    # a scene's default endpoints: two points far apart, a tenth of the side in from two corners
    ends = ((300.0, 500.0), (2700.0, 2500.0)) if scene is None else (
        (0.1 * area, 0.1 * area), (0.9 * area, 0.9 * area))
    return Scenario(name=top["name"], description=str(top.get("description", "")), area_m=area,
                    step_m=step, warehouse_m=inside("warehouse_m", ends[0]),
                    dropoff_m=inside("dropoff_m", ends[1]), radio=radio, city=city,
                    uav=uav, sites=sites, source=source)


def _scene_source(craw: dict, base_dir: Path | None) -> str | None:
    """The scene of a ``[city]`` table with ``source = "sionna"`` (a built-in name, or an XML
    path made absolute against the scenario's folder), None for a model city."""
    if craw.get("source", "model") != "sionna":
        return None
    ref = craw.get("scene")
    if not isinstance(ref, str) or not ref:
        raise ScenarioError("city.source = 'sionna' needs city.scene: a Sionna scene name "
                            f"({', '.join(raytrace.BUILTIN_SCENES[:4])}, ...) or a Mitsuba .xml "
                            "path")
    if ref in raytrace.BUILTIN_SCENES:
        return ref
    path = Path(ref)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        return str(raytrace.scene_path(str(path)))
    except DataError as exc:
        raise ScenarioError(f"city.scene: {exc}") from None


def _scene_square(scene: str, top: dict) -> tuple[float, tuple[float, float]]:
    """(side, SW corner) of the square grid over the scene's extent: the longer side of its
    bounding box rounded up to whole steps, centred on the box (loads the scene)."""
    ext = raytrace.scene_extent(scene)
    step = top.get("step_m", 20.0)
    step = float(step) if isinstance(step, (int, float)) and step > 0 else 20.0
    side = max(ext.x1 - ext.x0, ext.y1 - ext.y0)
    area = max(2, math.ceil(side / step - 1e-6)) * step
    cx, cy = (ext.x0 + ext.x1) / 2, (ext.y0 + ext.y1) / 2
    return area, (round(cx - area / 2, 3), round(cy - area / 2, 3))


#: The default network on a scene without [[sites]]: three-sector sites on a hexagonal lattice
#: this far apart (at least one site), 25 m masts (raised above the roof under them at build).
SCENE_ISD_M = site_files.DEFAULT_ISD_M
#: The keys of a scenario's ``[layout]`` table (the sites uavho places on a scene).
LAYOUT_KEYS = ("lattice", "isd_m", "rooftops")


def default_scene_sites(area_m: float) -> list[dict]:
    """[[sites]] tables of the default network of a ray-traced city: a hexagonal lattice of
    spacing :data:`SCENE_ISD_M` inside the square, sectors at 30, 150 and 270 degrees."""
    return site_files.lattice_sites(area_m, SCENE_ISD_M, "hex")


def _layout(raw: dict, scene: str, area: float, step: float,
            origin: tuple[float, float]) -> list[dict]:
    """The [[sites]] tables of a ``[layout]`` (docs/raytracing.md#sites): a ``lattice`` ("hex"
    or "square") of spacing ``isd_m`` over the grid, each site moved onto the nearest roof within
    half a spacing with ``rooftops = true`` (loads the scene to find its roofs)."""
    _check_keys("layout", raw, LAYOUT_KEYS)
    lattice = _str_choice(site_files.LATTICES)("layout", "lattice",
                                                raw.get("lattice", site_files.DEFAULT_LATTICE))
    isd = float(_number("layout", "isd_m", raw.get("isd_m", SCENE_ISD_M), 2 * step, 1e5))
    rooftops = _bool("layout", "rooftops", raw.get("rooftops", False))
    n_est = (area / isd + 1) ** 2 * (2 / math.sqrt(3) if lattice == "hex" else 1.0)
    if n_est > 4 * settings.N_SITES.hi:  # before placing them: a tiny spacing is refused fast
        raise ScenarioError(f"layout.isd_m = {isd:g} m places about {n_est:.3g} sites on the "
                            f"{area:g} m grid; at most {int(settings.N_SITES.hi)} are allowed")
    sites = site_files.lattice_sites(area, isd, lattice)
    if rooftops:
        buildings, _ = raytrace.grid_buildings(scene, origin, int(round(area / step)), step)
        sites = site_files.onto_rooftops(sites, buildings, step, isd / 2)
    return sites


#: ``--scenario sionna:<scene>``: a Sionna RT scene with the default preset's radio and UAV.
SCENE_PREFIX = "sionna:"
#: The preset whose radio, UAV and grid step a bare scene takes.
SCENE_BASE = "leuven"


def _toml(path: Path, where: str) -> dict:
    try:
        body = read_text(path, where, MAX_SCENARIO_BYTES)
    except DataError as exc:
        raise ScenarioError(str(exc)) from None
    return parse_toml(body, where, ScenarioError)


#: What may be given about a bare scene besides its name (``scene_scenario``'s keywords, a
#: sweep's ``scene`` settings): a sites file, a layout, an area.
SCENE_OPTIONS = ("sites", "lattice", "isd_m", "rooftops", "area")


def scene_scenario(scene: str, sites: str | Path | None = None, *, lattice: str | None = None,
                   isd_m: float | None = None, rooftops: bool | None = None,
                   area: tuple[float, float, float, float] | None = None) -> Scenario:
    """The scenario of a Sionna RT scene (a built-in name or a Mitsuba .xml path): the radio,
    UAV and grid step of the ``leuven`` preset; the grid over the scene's extent, or over the
    rectangle ``area`` = (x0, y0, x1, y1) inside it (scene coordinates; the square of its longer
    side in whole steps, centred on it); the sites of the file ``sites`` (TOML ``[[sites]]`` or
    CSV, in the grid's frame), else the layout of ``lattice``, ``isd_m`` and ``rooftops``
    (default: a 400 m hexagonal lattice, :func:`default_scene_sites`). Its name is
    ``sionna-<scene>``; ``--scenario sionna:<scene>`` names the same scenario (defaults only)."""
    if not scene:
        raise ScenarioError("give a scene: sionna:<name> with a Sionna scene name "
                            f"({', '.join(raytrace.BUILTIN_SCENES[:4])}, ...) or a .xml path")
    base = _toml(scenario_dir() / f"{SCENE_BASE}.toml", f"preset {SCENE_BASE!r}")
    stem = scene if scene in raytrace.BUILTIN_SCENES else Path(scene).stem
    ref = scene if scene in raytrace.BUILTIN_SCENES else str(raytrace.scene_path(scene))
    top = {"name": f"sionna-{stem}"[:MAX_NAME_CHARS], "description": f"Sionna RT scene {scene}",
           "step_m": base["scenario"]["step_m"]}
    city = {"source": "sionna", "scene": ref}
    if area is not None:
        top["area_m"], city["origin_m"] = area_square(ref, area, float(top["step_m"]))
    raw = {"scenario": top, "radio": base["radio"], "uav": base["uav"], "city": city}
    layout = {k: v for k, v in (("lattice", lattice), ("isd_m", isd_m), ("rooftops", rooftops))
              if v is not None}
    if sites is not None:
        if layout:
            raise ConfigError(f"--sites and --{next(iter(layout)).replace('_m', '')} both give "
                              "the sites; give one of them")
        raw["sites"] = site_files.read_sites(sites)
    elif layout:
        raw["layout"] = layout
    return scenario_from_dict(raw, source="")


def area_square(scene: str, area, step_m: float) -> tuple[float, list[float]]:
    """(side, SW corner) of the grid over the rectangle ``area`` = (x0, y0, x1, y1) of the scene
    (its coordinates, m): the square of the longer side rounded up to whole steps (at least two),
    centred on the rectangle. The rectangle must lie inside the scene's bounding box."""
    vals = tuple(area) if isinstance(area, (list, tuple)) else ()
    if len(vals) != 4 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 and math.isfinite(v) for v in vals):
        raise ConfigError("--area is x0,y0,x1,y1: four finite numbers in the scene's "
                          "coordinates (m)")
    x0, y0, x1, y1 = (float(v) for v in vals)
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(f"--area {x0:g},{y0:g},{x1:g},{y1:g} is empty: give x0 < x1 and "
                          "y0 < y1")
    ext = raytrace.scene_extent(scene)
    tol = 1e-3
    if x0 < ext.x0 - tol or y0 < ext.y0 - tol or x1 > ext.x1 + tol or y1 > ext.y1 + tol:
        raise ConfigError(f"--area {x0:g},{y0:g},{x1:g},{y1:g} is not inside the scene, whose "
                          f"extent is {ext.x0:.1f},{ext.y0:.1f},{ext.x1:.1f},{ext.y1:.1f}")
    side = max(2, math.ceil(max(x1 - x0, y1 - y0) / step_m - 1e-6)) * step_m
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return side, [round(cx - side / 2, 3), round(cy - side / 2, 3)]


#: The option of each ray-tracing setting, for messages.
RT_OPTIONS = {"samples_per_tx": "--samples", "max_depth": "--max-depth",
              "reflection": "--reflection", "diffraction": "--diffraction",
              "scattering": "--scattering", "refraction": "--refraction"}


def check_raytracing(given: dict) -> dict:
    """The ray-tracing settings ``given`` (names of :data:`RT_OPTIONS`), checked as their options
    are: ``samples_per_tx`` an integer in [1000, 10^9], ``max_depth`` in [0, 10], the others
    true or false. Raises ConfigError (an unknown name) or ScenarioError (a bad value), naming
    the option."""
    for k, v in given.items():
        if k not in RT_OPTIONS:
            raise ConfigError(f"unknown ray-tracing setting {k!r}; allowed: "
                              f"{', '.join(RT_OPTIONS)}")
        if k == "samples_per_tx":
            _number("", RT_OPTIONS[k], v, 1000, 10**9, integer=True)
        elif k == "max_depth":
            _number("", RT_OPTIONS[k], v, 0, 10, integer=True)
        elif not isinstance(v, bool):
            raise ScenarioError(f"{RT_OPTIONS[k]} = {v!r} is not allowed: it must be true or false")
    return dict(given)


def with_raytracing(scenario: Scenario, **settings_) -> Scenario:
    """``scenario`` (a ray-traced city) with the ray-tracing settings given (None: keep)."""
    given = {k: v for k, v in settings_.items() if v is not None}
    if not given:
        return scenario
    if scenario.city.source != "sionna":
        raise ConfigError(f"{RT_OPTIONS.get(next(iter(given)), next(iter(given)))} needs a "
                          "ray-traced city (--source sionna, or city.source = 'sionna')")
    rt = dataclasses.replace(scenario.city.raytracing, **check_raytracing(given))
    return dataclasses.replace(scenario, city=dataclasses.replace(scenario.city, raytracing=rt))


def load_scenario(name_or_path: str | Path, scene=()) -> Scenario:
    """Load a scenario by preset name (``leuven``), from a TOML file, or ``sionna:<scene>``
    (:func:`scene_scenario`, whose keywords :data:`SCENE_OPTIONS` ``scene`` may give as
    (name, value) pairs)."""
    text = str(name_or_path)
    options = dict(scene or ())
    if text.startswith(SCENE_PREFIX):
        unknown = sorted(set(options) - set(SCENE_OPTIONS))
        if unknown:
            raise ConfigError(f"unknown scene setting {unknown[0]!r}; allowed: "
                              f"{', '.join(SCENE_OPTIONS)}")
        return scene_scenario(text[len(SCENE_PREFIX):], **options)
    if options:
        raise ConfigError(f"{', '.join(sorted(options))}: scene settings need a bare scene "
                          "(sionna:<scene>, or --source sionna --scene ...)")
    path = Path(text)
    if not text.endswith(".toml"):
        known = preset_names()
        if text not in known:
            raise ScenarioError(f"unknown scenario {text!r}: give a preset "
                              f"({', '.join(known) or 'none installed'}) or a path to a .toml "
                              "file")
        preset = scenario_dir() / f"{text}.toml"
        path = preset
    raw = _toml(path, f"scenario file {path_text(text)}")
    return scenario_from_dict(raw, source=str(path), base_dir=path.parent)


# --------------------------------------------------------------------------- mission settings


#: The longest scenario name (it is part of every cache file's name).
MAX_NAME_CHARS = 100
#: The largest scenario file read (a scenario with thousands of sites is a few hundred KB).
MAX_SCENARIO_BYTES = 4 << 20
#: How far from 1 the three weights may sum (0.333333 three times is fine).
WEIGHT_SUM_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Weights:
    """The reward weights (w_en, w_sig, w_ho) of eq. (6): non-negative, summing to 1."""

    w_en: float
    w_sig: float
    w_ho: float

    def __post_init__(self):
        vals = (self.w_en, self.w_sig, self.w_ho)
        for name, v in zip(("w_en", "w_sig", "w_ho"), vals):
            if (isinstance(v, bool) or not isinstance(v, (int, float))
                    or not 0 <= v <= 1e300):  # NaN, infinities and huge integers fail too
                raise ConfigError(f"weights: {name} = {settings.shown_value(v)} is not allowed: "
                                  "weights must be non-negative finite numbers")
        if abs(sum(vals) - 1.0) > WEIGHT_SUM_TOLERANCE:
            raise ConfigError(f"weights {self.text} sum to {sum(vals):g}; they must sum to 1 "
                              "(e.g. 0.025,0.9,0.075)")

    @property
    def text(self) -> str:
        return f"{self.w_en:g},{self.w_sig:g},{self.w_ho:g}"

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.w_en), float(self.w_sig), float(self.w_ho))

    @classmethod
    def parse(cls, text: str) -> Weights:
        """Parse ``'w_en,w_sig,w_ho'``, e.g. ``'0.025,0.9,0.075'``."""
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) != 3:
            raise ConfigError(f"weights {text!r} is not allowed: give three numbers "
                              "w_en,w_sig,w_ho summing to 1, e.g. 0.025,0.9,0.075")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ConfigError(f"weights {text!r} is not allowed: give three numbers "
                              "w_en,w_sig,w_ho summing to 1, e.g. 0.025,0.9,0.075") from None
        return cls(*vals)


#: The paper's two weight sets (Sec. V): Prop. 1 and Prop. 2.
PAPER_WEIGHTS = {"Prop. 1": Weights(0.025, 0.9, 0.075), "Prop. 2": Weights(0.04, 0.8, 0.16)}
PAPER_ALTITUDES_M = (20.0, 40.0, 80.0, 120.0)
DEFAULT_THRESHOLD_DBM = -65.0


def check_altitude(h: float, name: str = "altitude_m") -> float:
    """Validate an altitude against the 3GPP model range 1.5 m < h <= 300 m."""
    return float(settings.ALTITUDE_M.check(name, h))


#: Layers closer than this are one altitude (refused): a stack of 40 and 40.0000001 m built two
#: maps and read as '40,40 m' in every table.
MIN_LAYER_GAP_M = 0.01


def check_layers(layers_m) -> tuple[float, ...]:
    """The layer altitudes [m], ascending: each 1.5 < h <= 300, none twice (nor two less than
    :data:`MIN_LAYER_GAP_M` apart)."""
    try:
        values = [float(h) for h in layers_m]
    except (TypeError, ValueError):
        raise ConfigError(f"layers_m = {layers_m!r} is not allowed: give altitudes in m, e.g. "
                          "20,40,80,120") from None
    if not values:
        raise ConfigError("layers_m is empty: give one or more altitudes in m, e.g. 20,40,80,120")
    if len(values) > settings.MAX_LAYERS:
        raise ConfigError(f"layers_m lists {len(values)} altitudes; a stack has at most "
                          f"{settings.MAX_LAYERS} layers (each is one radio map in memory)")
    values = sorted(check_altitude(h, "layers_m") for h in values)
    for a, b in zip(values[:-1], values[1:]):
        if abs(a - b) <= 1e-9:
            raise ConfigError(f"layers_m lists {a:g} m twice; give each altitude once")
        if b - a < MIN_LAYER_GAP_M:  # (two maps that would read as one: '40,40 m')
            raise ConfigError(f"layers_m lists {a!r} m and {b!r} m, less than "
                              f"{MIN_LAYER_GAP_M * 100:g} cm apart: one altitude; give each "
                              "altitude once")
    return tuple(values)


def check_los_mode(los_mode: str, name: str = "los_mode") -> str:
    """Validate a LoS mode (one of :data:`LOS_MODES`)."""
    return settings.check_choice(name, los_mode, LOS_MODES)


def check_threshold(t: float, name: str = "threshold_dbm") -> float:
    """Validate an RSRP threshold in dBm."""
    return float(settings.THRESHOLD_DBM.check(name, t))
