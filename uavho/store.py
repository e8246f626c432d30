"""The HDF5 heatmap cache (docs/formats.md): keys, atomic writes, validation on read.

- The key is the sha256 of the canonical JSON of every input that changes the tensor, plus the
  format version (:func:`heatmap_key`); the file name carries the scenario, altitude, LoS mode and
  the key's first 16 hex digits.
- Files are written to a temporary file in the cache folder and ``os.replace``d into place, so a
  reader sees either no file or a whole one; two processes building the same map both end with a
  valid file (the last rename wins, and both renames carry the same content).
- On read the format, version, key, shapes, dtypes and a sha256 of the RSRP tensor are checked; a
  file that fails is reported (through ``on_warning``) and rebuilt.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import h5py
import numpy as np
import platformdirs

from . import interrupts, settings
from .config import check_altitude, check_los_mode
from .errors import CacheError, ConfigError, DataError
from .files import atomic_path, json_safe, probe_folder, write_hdf5, write_json, write_text
from .heatmap import (
    CELL_FIELDS,
    DATASET_INFO,
    FORMAT,
    FORMAT_VERSION,
    MAX_PLAUSIBLE_DBM,
    MIN_PLAUSIBLE_DBM,
    OPTIONAL_INFO,
    READABLE_VERSIONS,
    Heatmap,
    heatmap_filename,
    heatmap_key,
)
from .inputs import (
    brief,
    check_map_shape,
    check_regular,
    open_hdf5,
    path_text,
    read_dataset,
)
from .radio.builder import build_heatmap, heatmap_identity
from .radio.sionna_map import build_sionna_heatmap

__all__ = ["resolve_cache_dir", "ensure_writable", "find_heatmap", "read_heatmap",
           "write_heatmap", "load_or_build", "sharing", "lent_heatmap", "atomic_path",
           "json_safe", "write_json", "write_text", "heatmap_key", "heatmap_filename", "FORMAT",
           "FORMAT_VERSION"]


def resolve_cache_dir(explicit: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``explicit``, else ``$UAVHO_CACHE_DIR``, else the user cache folder —
    as an absolute path (a relative one names the folder it means now: the paths of its maps
    go into records, JSON outputs and runs on Dask workers, which start elsewhere)."""
    env = os.environ.get("UAVHO_CACHE_DIR")
    folder = (Path(explicit) if explicit else Path(env) if env else
              Path(platformdirs.user_cache_dir("uavho")) / "heatmaps")
    try:
        return folder.absolute()
    except OSError:  # the current folder was deleted: the relative path is all there is
        return folder


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and check that files can be written there."""
    if folder.exists() and not folder.is_dir():
        raise CacheError(f"cache folder {str(folder)!r} is a file, not a folder; choose a folder "
                         "with cache_dir or UAVHO_CACHE_DIR")
    if folder.is_symlink() and not folder.exists():  # (mkdir would say "File exists")
        raise CacheError(f"cache folder {str(folder)!r} is a symbolic link that leads nowhere (a "
                         "loop, or its target is gone); choose another with cache_dir or "
                         "UAVHO_CACHE_DIR")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe_folder(folder)
    except OSError as exc:
        raise CacheError(f"cache folder {str(folder)!r} is not writable ({exc.strerror or exc}); "
                         "choose another with cache_dir or UAVHO_CACHE_DIR") from None
    return folder


def find_heatmap(folder: str | os.PathLike, key: str,
                 on_warning: Callable[[str], None] | None = None):
    """The valid heatmap of ``key`` in cache ``folder`` (whatever its scenario name), or None."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    for p in sorted(folder.glob(f"*_{key[:16]}.h5")):  # see heatmap_filename
        try:
            return read_heatmap(p, expect_key=key)
        except DataError as exc:
            if on_warning:
                on_warning(str(exc))
    return None


def _digest(arr: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()


#: The tensors' filter: gzip (deflate), which every HDF5 build has — MATLAB, R, Julia, netCDF-C
#: and h5dump read it without a plugin (LZF, the version-1 filter, is h5py's own). Level 4 without
#: shuffle: 7.1 MB for the default 150 × 150 × 64 map against 9.6 MB with LZF, read in about the
#: same time (docs/formats.md#heatmap).
COMPRESSION = {"compression": "gzip", "compression_opts": 4}


def write_heatmap(hm, path: Path) -> Path:
    """Write heatmap ``hm`` to ``path`` atomically (docs/formats.md layout)."""
    def fill(f):
        for name in ("rsrp", "los", "shadow_db"):
            f.create_dataset(name, data=getattr(hm, name), chunks=True, **COMPRESSION)
        f.create_dataset("x", data=hm.x)
        f.create_dataset("y", data=hm.y)
        f.create_dataset("cell", data=np.arange(hm.rsrp.shape[2], dtype=np.int32))
        if hm.buildings is not None:
            f.create_dataset("buildings", data=hm.buildings, chunks=True, **COMPRESSION)
            f["buildings"].attrs["units"], f["buildings"].attrs["description"] = \
                OPTIONAL_INFO["buildings"]
        g = f.create_group("cells")
        for name in CELL_FIELDS:
            g.create_dataset(name, data=hm.cells[name])
        for k, v in hm.attrs.items():
            f.attrs[k] = v
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["rsrp_sha256"] = _digest(hm.rsrp)
        for name, (units, text) in DATASET_INFO.items():
            f[name].attrs["units"] = units
            f[name].attrs["description"] = text
        f["los"].attrs["encoding"] = hm.attrs.get("los_encoding", "")
        # x, y and cell as dimension scales: xarray / netCDF readers see rsrp(x, y, cell)
        for axis, name in enumerate(("x", "y", "cell")):
            f[name].make_scale(name)
            for tensor in ("rsrp", "los", "shadow_db"):
                f[tensor].dims[axis].attach_scale(f[name])
        for name in CELL_FIELDS:
            f["cells"][name].dims[0].attach_scale(f["cell"])
        if hm.buildings is not None:
            for axis, name in enumerate(("x", "y")):
                f["buildings"].dims[axis].attach_scale(f[name])
    return write_hdf5(Path(path), fill)


#: maps read in this process that their owner lends to the process's later reads (a sweep to
#: its runs and report, and to the workers it forks, which inherit them): :func:`sharing`. Keyed
#: by the identity of the file each was read from, as it was then (:func:`_identity`)
_SHARED: dict[tuple, Heatmap] = {}


def _identity(st: os.stat_result) -> tuple[int, int, int, int]:
    """What :attr:`Heatmap.identity` holds of a file's status: device, inode, mtime, size."""
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)


@contextlib.contextmanager
def sharing(maps: Iterable[Heatmap] | Mapping | None):
    """Within the block, :func:`read_heatmap` (and so every reader of map files) of a file that
    is still the one a map of ``maps`` was read from — the same device, inode, modification time
    and size as :attr:`Heatmap.identity` — returns that map instead of reading and checking it
    again; a file replaced or touched since is read as usual. ``maps``: Heatmaps, or a mapping of
    them (its values); maps not from a file are not lent. Blocks nest, and each takes back only
    what it lent; a process forked inside one keeps the maps lent to it.

    The registry is the process's: every thread's reads see it. The lent maps are the owner's
    very objects, with their arrays as they are: a reader must not change them."""
    if isinstance(maps, Mapping):
        maps = maps.values()
    lent = []
    for hm in maps or ():
        identity = getattr(hm, "identity", None)
        if getattr(hm, "path", None) and identity and identity not in _SHARED:
            _SHARED[identity] = hm
            lent.append(identity)
    try:
        yield
    finally:
        for identity in lent:
            _SHARED.pop(identity, None)


def lent_heatmap(path: str | os.PathLike, expect_key: str | None = None):
    """The map :func:`sharing` lends for the file at ``path`` as it is now (None if none, or one
    of another key than ``expect_key``), without reading the file."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return _lent(Path(path), st, expect_key)


def _lent(path: Path, st, expect_key: str | None):
    hm = _SHARED.get(_identity(st))
    if hm is None or (expect_key is not None and hm.key != expect_key):
        return None  # (a map of another key: read, to say what is wrong)
    return hm if hm.path == str(path) else dataclasses.replace(hm, path=str(path))


def read_heatmap(path: str | os.PathLike, expect_key: str | None = None):
    """Read and validate a heatmap file; raise :class:`DataError` saying what is wrong.

    The same checks for a cached, a built and an imported file, on every read: the file is a
    regular file whose HDF5 tree refers to no other file (:func:`uavho.inputs.open_hdf5`); format,
    version and key; every dataset's dtype and shape before it is read (J and M within
    ``settings.GRID_SIZE`` / ``N_CELLS``, the tensors within free memory); the RSRP checksum; and
    every field a computation uses (:func:`check_heatmap_fields`). Within :func:`sharing`, a map
    lent for the very file is returned as it is."""
    path = Path(path)
    where = f"heatmap file {path_text(path)}"
    st = check_regular(path, where)  # before is_hdf5, which would block on a FIFO
    lent = _lent(path, st, expect_key)
    if lent is not None:
        return lent
    if not h5py.is_hdf5(path):
        raise DataError(f"{where} is not an HDF5 file; to use your own RSRP data, convert it with "
                        "uavho import-heatmap")
    with open_hdf5(path, where) as f:
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        if not _equals(attrs.get("format"), FORMAT):
            raise DataError(f"{where} is not a uavho heatmap (format "
                            f"{brief(attrs.get('format'), 40)!r})")
        version = attrs.get("format_version")
        if not any(_equals(version, v) for v in READABLE_VERSIONS):
            raise DataError(f"{where} has format version {brief(version, 20)}; this uavho reads "
                            f"versions {', '.join(map(str, READABLE_VERSIONS))} (a newer uavho "
                            "wrote it: update uavho, or rebuild the map)")
        cfg = attrs.get("config_json", "")
        if not isinstance(cfg, str) or not _equals(attrs.get("key"), heatmap_key(cfg)):
            raise DataError(f"{where} is damaged: its key does not match its configuration")
        if expect_key is not None and attrs["key"] != expect_key:
            raise DataError(f"{where} holds another configuration (key {attrs['key'][:16]}, "
                            f"expected {expect_key[:16]})")
        for name in ("rsrp", "los", "shadow_db", "x", "y", "cells"):
            if name not in f:
                raise DataError(f"{where} lacks {name!r}")
        x = read_dataset(f["x"], f"{where}: x", kinds="f", shape=(None,), max_bytes=1 << 20)
        y = read_dataset(f["y"], f"{where}: y", kinds="f", shape=(None,), max_bytes=1 << 20)
        n = len(x)
        cells = {}
        for name in CELL_FIELDS:
            if name not in f["cells"]:
                raise DataError(f"{where} lacks 'cells/{name}'")
            cells[name] = read_dataset(f["cells"][name], f"{where}: cells/{name}",
                                       kinds="iu" if name == "site" else "f", shape=(None,),
                                       max_bytes=1 << 20)
        m = len(cells["site"])
        _check_count(settings.GRID_SIZE, "grid points per side", n, where)
        _check_count(settings.N_CELLS, "cells", m, where)
        if len(y) != n or any(len(v) != m for v in cells.values()):
            raise DataError(f"{where} has inconsistent shapes ({n} x, {len(y)} y, cells of "
                            f"{sorted({len(v) for v in cells.values()})} entries)")
        check_map_shape((n, n, m), 9, where)  # rsrp, los and shadow_db together
        rsrp = read_dataset(f["rsrp"], f"{where}: rsrp", kinds="f", shape=(n, n, m))
        los = read_dataset(f["los"], f"{where}: los", kinds="u", shape=(n, n, m))
        shadow = read_dataset(f["shadow_db"], f"{where}: shadow_db", kinds="f", shape=(n, n, m))
        buildings = None
        if "buildings" in f:
            buildings = read_dataset(f["buildings"], f"{where}: buildings", kinds="f",
                                     shape=(n, n)).astype(np.float32)
            if not np.isfinite(buildings).all():
                raise DataError(f"{where}: buildings holds non-finite values")
    if rsrp.dtype != np.float32 or los.dtype != np.uint8 or shadow.dtype != np.float32:
        raise DataError(f"{where} has the wrong dtypes (rsrp {rsrp.dtype}, los {los.dtype}, "
                        f"shadow_db {shadow.dtype}; expected float32, uint8, float32)")
    if attrs.get("rsrp_sha256") != _digest(rsrp):
        raise DataError(f"{where} is damaged: the RSRP tensor does not match its checksum")
    attrs.pop("rsrp_sha256", None)
    hm = Heatmap(rsrp=rsrp, los=los, shadow_db=shadow, x=x.astype(np.float64),
                 y=y.astype(np.float64), cells=cells, attrs=attrs, path=str(path),
                 buildings=buildings, identity=_identity(st))
    check_heatmap_fields(hm, where)
    _check_against_config(attrs, cfg, x, y, where)
    return hm


def _check_against_config(attrs: dict, config_json: str, x, y, where: str) -> None:
    """The attributes a computation reads (altitude, step, LoS mode; an imported map's origin)
    are those of the configuration its key is the digest of: one changed alone (the altitude of
    a cached map, say) would give other energies under the same key."""
    try:
        cfg = json.loads(config_json)
    except ValueError:
        raise DataError(f"{where} is damaged: its configuration is not JSON") from None
    if not isinstance(cfg, dict):
        raise DataError(f"{where} is damaged: its configuration is not a JSON object")
    for name in ("altitude_m", "step_m", "los_mode"):
        want = cfg.get(name)
        if want is None:
            continue
        got = attrs.get(name)
        same = (got == want if isinstance(want, str) else
                isinstance(got, (int, float)) and not isinstance(got, bool)
                and float(got) == float(want))
        if not same:
            raise DataError(f"{where} is damaged: its attribute attrs.{name} = "
                            f"{brief(got, 30)} is not the {brief(want, 30)} of its configuration "
                            "(which its key is the digest of)")
    origin = cfg.get("origin_m")
    if isinstance(origin, list) and len(origin) == 2 and len(x) and len(y):
        half = float(cfg.get("step_m", attrs.get("step_m", 0.0))) / 2
        if not (math.isclose(float(x[0]), float(origin[0]) + half, rel_tol=0, abs_tol=1e-6)
                and math.isclose(float(y[0]), float(origin[1]) + half, rel_tol=0,
                                 abs_tol=1e-6)):
            raise DataError(f"{where} is damaged: its x and y do not start half a step from the "
                            f"origin {origin} of its configuration")


def _equals(value, want) -> bool:
    """``value == want`` for an attribute of any type (an array never compares equal)."""
    return type(value) is type(want) and value == want


def _check_count(rng, what: str, value: int, where: str) -> None:
    if not rng.lo <= value <= rng.hi:
        raise DataError(f"{where} has {value} {what}; uavho works with {int(rng.lo)} to "
                        f"{int(rng.hi)}")


def check_heatmap_fields(hm, where: str) -> None:
    """Every field of a heatmap that a computation uses, checked: the altitude and step in range,
    x and y finite and increasing by exactly the step, the RSRP finite or NaN (no signal) and at
    most MAX_PLAUSIBLE_DBM, shadow_db finite, cell metadata finite or NaN (not ±inf), sites
    integers >= -1, the LoS mode a known one (or ``unknown`` for an imported map)."""
    a = hm.attrs
    for name, rng in (("altitude_m", settings.ALTITUDE_M), ("step_m", settings.STEP_M)):
        v = a.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and (v > rng.lo if rng.lo_open else v >= rng.lo) and v <= rng.hi):
            raise DataError(f"{where}: attribute attrs.{name} = {brief(v, 30)} is not allowed "
                            f"(allowed {rng.text()})")
    step = float(a["step_m"])
    for name, c in (("x", hm.x), ("y", hm.y)):
        d = np.diff(c)
        if not np.all(np.isfinite(c)) or not np.allclose(d, step, rtol=1e-6, atol=0):
            raise DataError(f"{where}: {name} must be finite grid-point centres increasing by "
                            f"step_m = {step:g} m")
    los_mode = a.get("los_mode")
    if not isinstance(los_mode, str) or los_mode not in (*settings.LOS_MODES, "unknown"):
        raise DataError(f"{where}: attribute los_mode = {brief(los_mode, 30)!r} is not one of "
                        f"{', '.join((*settings.LOS_MODES, 'unknown'))}")
    if not isinstance(a.get("scenario", ""), str):
        raise DataError(f"{where}: attribute scenario is not a text")
    problem = rsrp_problem(hm.rsrp)
    if problem:
        raise DataError(f"{where}: {problem}")
    if not np.isfinite(hm.shadow_db).all():
        raise DataError(f"{where}: shadow_db holds non-finite values")
    for name, v in hm.cells.items():
        if name == "site":
            if (v < -1).any():
                raise DataError(f"{where}: cells/site holds values below -1 (-1 = unknown)")
        elif np.isinf(v).any():
            raise DataError(f"{where}: cells/{name} holds infinite values (NaN = unknown)")


#: a ray-traced map at an altitude this close to a mast's height is mostly empty
MAST_MARGIN_M = 2.0


def mast_heights_near(hm, altitude_m: float) -> str | None:
    """A warning when ``altitude_m`` is within :data:`MAST_MARGIN_M` of the height of a mast of a
    ray-traced map (its direct rays run inside the measurement plane and hardly cross it:
    docs/raytracing.md), else None."""
    heights = np.asarray(hm.cells["height_m"], dtype=np.float64)
    close = np.unique(np.round(heights[np.abs(heights - altitude_m) <= MAST_MARGIN_M], 1))
    if close.size == 0:
        return None
    return (f"h = {altitude_m:g} m is within {MAST_MARGIN_M:g} m of the masts' height "
            f"({', '.join(f'{v:g}' for v in close[:4])} m): a ray-traced map there is mostly "
            f"empty (the direct rays run inside its plane); choose an altitude away from the "
            f"masts")


def idle_raytracing(rt) -> str | None:
    """A warning when ray-tracing settings ``rt`` (:class:`uavho.config.RayTracingConfig`) trace
    only the direct rays whatever the interaction flags say (depth 0, or no interaction on): the
    map's provenance would list settings that did nothing. None otherwise."""
    flags = [n for n in ("reflection", "refraction", "diffraction", "scattering")
             if getattr(rt, n)]
    if rt.max_depth == 0 and flags:
        return (f"--max-depth 0 traces the direct rays only: {', '.join(flags)} (on in this "
                "map's settings) change nothing in it")
    if rt.max_depth > 0 and not flags:
        return (f"no interaction is on (reflection, refraction, diffraction, scattering all "
                f"off): only the direct rays are traced, --max-depth {rt.max_depth} changes "
                "nothing")
    return None


def cache_path(scenario, altitude_m: float, los_mode: str = "geometric",
               cache_dir: str | os.PathLike | None = None) -> Path:
    """Where the cache keeps (or would keep) the map of ``scenario`` at ``altitude_m``."""
    key = heatmap_identity(scenario, check_altitude(altitude_m), los_mode)[1]
    return resolve_cache_dir(cache_dir) / heatmap_filename(scenario.name, altitude_m, los_mode,
                                                           key)


def load_or_build(scenario, altitude_m: float, los_mode: str = "geometric",
                  cache_dir: str | os.PathLike | None = None, force: bool = False,
                  progress: Callable[[int, int], None] | None = None,
                  on_warning: Callable[[str], None] | None = None, raster=None,
                  parallel: bool = True):
    """The heatmap of ``scenario`` at ``altitude_m``: from the cache, else built and cached.

    Returns
    -------
    (Heatmap, built): ``built`` is False for a cache hit.
    """
    altitude_m = check_altitude(altitude_m)
    check_los_mode(los_mode)
    folder = resolve_cache_dir(cache_dir)  # a read-only shared cache serves its hits
    config_json, key = identity = heatmap_identity(scenario, altitude_m, los_mode)
    path = folder / heatmap_filename(scenario.name, altitude_m, los_mode, key)
    damaged = None
    if path.exists() and not force:
        try:  # Ctrl-C acts after the read: raised inside h5py, its weak references lose it
            with interrupts.deferred():
                return read_heatmap(path, expect_key=key), False
        except DataError as exc:
            damaged = exc
            if on_warning:
                on_warning(f"{exc}; rebuilding it")
    try:
        ensure_writable(folder)
    except CacheError as exc:
        if damaged is None:
            raise
        raise CacheError(f"{damaged}, and it cannot be rebuilt there: {exc}") from None
    if scenario.city.source == "sionna":  # ray-traced (docs/raytracing.md)
        idle = idle_raytracing(scenario.city.raytracing)
        if idle and on_warning:
            on_warning(idle)
        hm = build_sionna_heatmap(scenario, altitude_m, los_mode, progress=progress,
                                  identity=identity)
        near = mast_heights_near(hm, altitude_m)
        if near and on_warning:
            on_warning(near)
        return _cache(hm, path), True
    # Ctrl-C and SIGTERM act between the builder's blocks of rows (it checks) or after the
    # write: raised anywhere, one could be lost in a weak reference's callback (numpy's, h5py's)
    with interrupts.deferred():
        hm = build_heatmap(scenario, altitude_m, los_mode, progress=progress, raster=raster,
                           identity=identity, parallel=parallel)
        return _cache(hm, path), True


def rsrp_problem(r: np.ndarray) -> str | None:
    """What makes an RSRP tensor one uavho does not read (no finite value, an infinite one, a
    value outside the plausible dBm range), or None: the reader's check, and the cache's before
    it writes a map it would then refuse."""
    if np.isinf(r).any():
        return "rsrp holds infinite values; RSRP must be finite dBm or NaN (no signal)"
    if np.isnan(r).all():
        return "rsrp holds no finite value"
    hi, lo = float(np.nanmax(r)), float(np.nanmin(r))
    if lo < MIN_PLAUSIBLE_DBM:
        return (f"rsrp goes down to {lo:.3g} dBm; at least {MIN_PLAUSIBLE_DBM:g} dBm is a "
                "plausible RSRP (NaN = no signal)")
    if hi > MAX_PLAUSIBLE_DBM:
        return (f"rsrp reaches {hi:.3g} dBm; at most {MAX_PLAUSIBLE_DBM:g} dBm is a plausible "
                "RSRP")
    return None


def _cache(hm, path: Path):
    """``hm`` written to the cache file ``path`` (atomically), as read back: with its path. A map
    the reader would refuse (:func:`rsrp_problem`; its settings allow it) is refused here, before
    it is written and rebuilt on every later read."""
    problem = rsrp_problem(hm.rsrp)
    if problem:
        hi = float(np.nanmax(hm.rsrp)) if not np.isnan(hm.rsrp).all() else math.nan
        advice = (": lower radio.tx_power_dbm (or a site's), radio.ue_gain_dbi or "
                  "radio.antenna.g_max_dbi" if hi > MAX_PLAUSIBLE_DBM else
                  " (no cell is heard anywhere: check the sites and the scene)")
        raise ConfigError(f"the map of scenario {hm.attrs.get('scenario', '')!r} at h = "
                          f"{hm.altitude_m:g} m cannot be used: {problem}{advice}")
    try:
        write_heatmap(hm, path)
        st = os.stat(path)
    except OSError as exc:
        raise CacheError(f"cannot write {str(path)!r}: {exc}") from None
    return dataclasses.replace(hm, path=str(path), identity=_identity(st))
