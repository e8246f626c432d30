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

import dataclasses
import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import platformdirs

from .config import check_altitude, check_los_mode
from .errors import CacheError, DataError
from .files import atomic_path, json_safe, probe_folder, write_json, write_text
from .heatmap import CELL_FIELDS, FORMAT, FORMAT_VERSION, Heatmap, heatmap_filename, heatmap_key
from .radio.builder import build_heatmap, heatmap_identity

__all__ = ["resolve_cache_dir", "ensure_writable", "find_heatmap", "read_heatmap",
           "write_heatmap", "load_or_build", "atomic_path", "json_safe", "write_json",
           "write_text", "heatmap_key", "heatmap_filename", "FORMAT", "FORMAT_VERSION"]


def resolve_cache_dir(explicit: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``explicit``, else ``$UAVHO_CACHE_DIR``, else the user cache folder."""
    if explicit:
        return Path(explicit)
    env = os.environ.get("UAVHO_CACHE_DIR")
    if env:
        return Path(env)
    return Path(platformdirs.user_cache_dir("uavho")) / "heatmaps"


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and check that files can be written there."""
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


def write_heatmap(hm, path: Path) -> Path:
    """Write heatmap ``hm`` to ``path`` atomically (docs/formats.md layout)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("rsrp", data=hm.rsrp, chunks=True, compression="lzf")
            f.create_dataset("los", data=hm.los, chunks=True, compression="lzf")
            f.create_dataset("shadow_db", data=hm.shadow_db, chunks=True, compression="lzf")
            f.create_dataset("x", data=hm.x)
            f.create_dataset("y", data=hm.y)
            g = f.create_group("cells")
            for name in CELL_FIELDS:
                g.create_dataset(name, data=hm.cells[name])
            for k, v in hm.attrs.items():
                f.attrs[k] = v
            f.attrs["rsrp_sha256"] = _digest(hm.rsrp)
            f["rsrp"].attrs["units"] = "dBm"
            f["shadow_db"].attrs["units"] = "dB"
            f["los"].attrs["encoding"] = hm.attrs.get("los_encoding", "")
    return path


def read_heatmap(path: str | os.PathLike, expect_key: str | None = None):
    """Read and validate a heatmap file; raise :class:`DataError` saying what is wrong."""
    path = Path(path)
    where = f"heatmap file {str(path)!r}"
    if not path.is_file():
        raise DataError(f"{where} does not exist" if not path.exists()
                        else f"{where} is not a file")
    if not h5py.is_hdf5(path):
        raise DataError(f"{where} is not an HDF5 file; to use your own RSRP data, convert it with "
                        "uavho import-heatmap")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT:
                raise DataError(f"{where} is not a uavho heatmap (format={attrs.get('format')!r})")
            if attrs.get("format_version") != FORMAT_VERSION:
                raise DataError(f"{where} has format version {attrs.get('format_version')!r}; "
                                f"this uavho reads version {FORMAT_VERSION}")
            cfg = attrs.get("config_json", "")
            if attrs.get("key") != heatmap_key(cfg):
                raise DataError(f"{where} is damaged: its key does not match its configuration")
            if expect_key is not None and attrs["key"] != expect_key:
                raise DataError(f"{where} holds another configuration (key {attrs['key'][:16]}, "
                                f"expected {expect_key[:16]})")
            rsrp = f["rsrp"][()]
            los = f["los"][()]
            shadow = f["shadow_db"][()]
            x = f["x"][()]
            y = f["y"][()]
            cells = {name: f["cells"][name][()] for name in CELL_FIELDS}
    except DataError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        raise DataError(f"{where} cannot be read (truncated or damaged?): {exc}") from None
    n = len(x)
    m = len(cells["site"])
    if (rsrp.shape != (n, n, m) or los.shape != rsrp.shape or shadow.shape != rsrp.shape
            or rsrp.dtype != np.float32 or los.dtype != np.uint8 or len(y) != n):
        raise DataError(f"{where} has inconsistent shapes or dtypes (rsrp {rsrp.shape} "
                        f"{rsrp.dtype}, {n} grid points, {m} cells)")
    if attrs.get("rsrp_sha256") != _digest(rsrp):
        raise DataError(f"{where} is damaged: the RSRP tensor does not match its checksum")
    attrs.pop("rsrp_sha256", None)
    return Heatmap(rsrp=rsrp, los=los, shadow_db=shadow, x=x, y=y, cells=cells, attrs=attrs,
                   path=str(path))


def load_or_build(scenario, altitude_m: float, los_mode: str = "geometric",
                  cache_dir: str | os.PathLike | None = None, force: bool = False,
                  progress: Callable[[int, int], None] | None = None,
                  on_warning: Callable[[str], None] | None = None, raster=None):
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
    if path.exists() and not force:
        try:
            return read_heatmap(path, expect_key=key), False
        except DataError as exc:
            if on_warning:
                on_warning(f"{exc}; rebuilding it")
    ensure_writable(folder)
    hm = build_heatmap(scenario, altitude_m, los_mode, progress=progress, raster=raster,
                       identity=identity)
    try:
        write_heatmap(hm, path)
    except OSError as exc:
        raise CacheError(f"cannot write {str(path)!r}: {exc}") from None
    return dataclasses.replace(hm, path=str(path)), True
