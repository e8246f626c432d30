"""The HDF5 heatmap cache (SPEC §9): keys, atomic writes, validation on read.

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
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import CacheError, DataError

FORMAT = "uavho.heatmap"
FORMAT_VERSION = 1
_CELL_FIELDS = ("x", "y", "height_m", "azimuth_deg", "tilt_deg", "site", "tx_power_dbm")


def heatmap_key(config_json: str) -> str:
    """sha256 of the canonical config JSON and the format version (hex)."""
    return hashlib.sha256(f"{FORMAT}/{FORMAT_VERSION}\n{config_json}".encode()).hexdigest()


def resolve_cache_dir(explicit: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``explicit``, else ``$UAVHO_CACHE_DIR``, else the user cache folder."""
    if explicit:
        return Path(explicit)
    env = os.environ.get("UAVHO_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs
    return Path(platformdirs.user_cache_dir("uavho")) / "heatmaps"


def ensure_writable(folder: Path) -> Path:
    """Create ``folder`` if needed and check that files can be written there."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as exc:
        raise CacheError(f"cache folder {str(folder)!r} is not writable ({exc.strerror or exc}); "
                         "choose another with --cache-dir or UAVHO_CACHE_DIR") from None
    return folder


def heatmap_filename(scenario: str, altitude_m: float, los_mode: str, key: str) -> str:
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scenario)
    return f"{safe}_h{altitude_m:g}m_{los_mode}_{key[:16]}.h5"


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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Path):
    """Yield a temporary path next to ``path``; on success it is renamed over ``path`` with the
    permissions a plain ``open`` would give (mkstemp's are owner-only)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def json_safe(v):
    """``v`` with every non-finite float (a missing sample's -inf RSRP, an infinite gap) as None:
    strict JSON has neither NaN nor infinities."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically and durably (fsync before the rename)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


def write_json(path: str | os.PathLike, doc, indent: int | None = 1) -> Path:
    """Write ``doc`` as strict JSON (non-finite numbers as null), atomically and durably."""
    return write_text(path, json.dumps(json_safe(doc), indent=indent, allow_nan=False) + "\n")


def write_heatmap(hm, path: Path) -> Path:
    """Write heatmap ``hm`` to ``path`` atomically (SPEC §9 layout)."""
    import h5py
    path = Path(path)
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("rsrp", data=hm.rsrp, chunks=True, compression="lzf")
            f.create_dataset("los", data=hm.los, chunks=True, compression="lzf")
            f.create_dataset("shadow_db", data=hm.shadow_db, chunks=True, compression="lzf")
            f.create_dataset("x", data=hm.x)
            f.create_dataset("y", data=hm.y)
            g = f.create_group("cells")
            for name in _CELL_FIELDS:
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
    import h5py

    from .radio.builder import Heatmap
    path = Path(path)
    where = f"heatmap file {str(path)!r}"
    if not path.is_file():
        raise DataError(f"{where} does not exist" if not path.exists() else f"{where} is not a file")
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
            cells = {name: f["cells"][name][()] for name in _CELL_FIELDS}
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
    from .config import check_altitude
    from .radio.builder import build_heatmap, check_los_mode, heatmap_identity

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
    from dataclasses import replace
    return replace(hm, path=str(path)), True
