"""Bring your own radio map: turn measured or ray-traced RSRP into a standard heatmap file.

:func:`import_heatmap` reads an RSRP tensor from

- a NumPy ``.npy`` file, or one array of a ``.npz`` file (``dataset``), shape (J, J, M), dBm;
- a dataset of an HDF5 file (``dataset``; optional when the file holds a single 3-D dataset);
- a long-format CSV with the columns ``x_m, y_m, cell, rsrp_dbm`` (one row per grid point and cell,
  the shape drive tests produce; extra columns are ignored). The grid comes from the coordinates,
  which are grid-point centres; the step and origin are inferred unless given.

and returns a :class:`~uavho.radio.builder.Heatmap` that :func:`uavho.store.write_heatmap` writes as
a file of docs/formats.md, which ``plan``, ``sweep``, ``train`` (``--heatmap FILE``) and
:class:`uavho.gym.CargoUavEnv` then use exactly like a built one.

Files are data, never code: NumPy files are read with ``allow_pickle=False``.

What an imported file holds where a built one holds physics (recorded in its attributes):

- ``rsrp``: the user's values as float32 dBm. **NaN means "no signal from that cell here"** (a
  missing sample, a cell not heard); it is kept as NaN in the file (so the file says what was
  measured), -inf on input is stored as NaN too. The top-K view ranks NaN last (RSRP -inf, always
  below the threshold), and coverage counts a point only if some cell has a finite value there;
- ``los``: 255 everywhere, meaning "unknown" (built maps use 0/1 or round(255 P_LoS)); attribute
  ``los_mode = "unknown"``;
- ``shadow_db``: zeros, meaning "not known", not "no shadowing": the identity
  ``rsrp = P_T + G - PL - SF`` of docs/formats.md does not hold for imported maps
  (``source = "imported"``);
- cell metadata (``cells/...``): from ``cells`` (a CSV with a ``cell`` column and any of ``x_m,
  y_m, height_m, azimuth_deg, tilt_deg, site, tx_power_dbm``) when given, else NaN (``site`` = -1);
  attribute ``cells_metadata`` says which;
- ``key``: sha256 of the canonical JSON of the altitude, the grid (step, origin, J), the cell
  labels and metadata and a sha256 of the RSRP tensor itself, plus the format version. The key does
  not depend on the input format: the same tensor imported from ``.npy`` or CSV has the same key.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
import zipfile
from pathlib import Path

import h5py
import numpy as np

from . import settings
from ._version import __version__
from .config import MAX_NAME_CHARS, check_altitude
from .errors import ConfigError, DataError
from .files import atomic_path
from .heatmap import (
    FORMAT,
    FORMAT_VERSION,
    MAX_PLAUSIBLE_DBM,
    MIN_PLAUSIBLE_DBM,
    Heatmap,
    heatmap_key,
)
from .inputs import (
    brief,
    check_map_shape,
    check_regular,
    npy_header,
    open_hdf5,
    path_text,
    read_npy,
    shown,
)
from .numbers import read_float

#: The largest |x| or |y| of an imported map's origin (m): UTM eastings and northings are below
#: 10⁷ m; beyond it the grid's coordinates lose the precision to tell points apart.
MAX_ORIGIN_M = 1e7
#: The largest CSV read (long format, about 40 bytes a row: 27 M rows).
MAX_CSV_BYTES = 2**30
#: Suffixes of each input kind.
NUMPY_SUFFIXES = (".npy", ".npz")
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf")
CSV_SUFFIXES = (".csv",)
CSV_COLUMNS = ("x_m", "y_m", "cell", "rsrp_dbm")
CELL_COLUMNS = {"x_m": "x", "y_m": "y", "height_m": "height_m", "azimuth_deg": "azimuth_deg",
                "tilt_deg": "tilt_deg", "site": "site", "tx_power_dbm": "tx_power_dbm"}
LOS_UNKNOWN = 255
IMPORT_VERSION = 1


# --------------------------------------------------------------------------- the public function


def import_heatmap(source: str | Path, *, altitude_m: float, step_m: float | None = None,
                   origin_m: tuple[float, float] | None = None, dataset: str | None = None,
                   cells: str | Path | None = None, name: str | None = None,
                   fc_hz: float | None = None):
    """Read a user's RSRP data and wrap it as a standard heatmap (not yet written).

    Parameters
    ----------
    source : path of a ``.npy``, ``.npz``, ``.h5``/``.hdf5`` or ``.csv`` file.
    altitude_m : h of the map, 1.5 < h <= 300 m (it sets the take-off/landing energy).
    step_m : grid step Δ, m; required for arrays, inferred from the coordinates of a CSV.
    origin_m : south-west corner (x, y) of the grid, m: grid point (i, j) is at
        origin + ((i + ½)Δ, (j + ½)Δ). Default (0, 0) for arrays; inferred for a CSV.
    dataset : the array's name in a ``.npz`` or HDF5 file.
    cells : optional CSV of cell metadata (column ``cell`` plus any of :data:`CELL_COLUMNS`).
    name : the map's ``scenario`` attribute (default: the file's stem).
    fc_hz : carrier frequency, Hz, if known (else NaN).

    Returns
    -------
    Heatmap: rsrp ndarray(float32, (J, J, M)) dBm (NaN = no signal), los uint8 255 (unknown),
    shadow_db float32 zeros, x, y ndarray(float64, (J,)) m, cells (M,), attrs of docs/formats.md
    plus ``source = "imported"``.

    Raises
    ------
    DataError for unreadable or malformed data; ConfigError for bad options.
    """

    path = Path(source)
    h = check_altitude(altitude_m)
    if step_m is not None:
        step_m = _check_step(step_m)
    if origin_m is not None:
        origin_m = _check_origin(origin_m)
    if fc_hz is not None and not (isinstance(fc_hz, (int, float)) and 1e8 <= fc_hz <= 1e11):
        raise ConfigError(f"fc_hz {fc_hz!r} is not allowed: give the carrier in Hz, 1e8 to 1e11 "
                          "(as a scenario's radio.fc_hz)")
    if name is not None and not (name.strip() and len(name) <= MAX_NAME_CHARS
                                 and name.isprintable()):
        raise ConfigError(f"name {brief(name, 40)!r} is not allowed: give 1 to {MAX_NAME_CHARS} "
                          "printable characters (it names the map, as a scenario's name)")
    check_regular(path, f"input {path_text(path)}")
    suffix = path.suffix.lower()
    labels = None
    if suffix in CSV_SUFFIXES:
        if dataset is not None:
            raise ConfigError("dataset is for .npz and HDF5 inputs; a CSV has no datasets")
        rsrp, labels, step_m, origin_m = read_long_csv(path, step_m=step_m, origin_m=origin_m)
        fmt = "csv"
    else:
        if suffix in NUMPY_SUFFIXES:
            arr = _read_numpy(path, dataset)
            fmt = suffix[1:]
        elif suffix in HDF5_SUFFIXES:
            arr = _read_hdf5(path, dataset)
            fmt = "hdf5"
        else:
            raise DataError(f"input {path_text(path)}: unknown file type "
                            f"{shown(suffix or '(none)')}; give a .npy, .npz, .h5/.hdf5 or .csv "
                            "file")
        if step_m is None:
            raise ConfigError(f"step_m is required for a {fmt} input: give the grid step in m, "
                              "e.g. step_m 20")
        rsrp = check_rsrp(arr, f"input {path_text(path)}")
        origin_m = origin_m if origin_m is not None else (0.0, 0.0)
    m = rsrp.shape[2]
    if labels is None:
        labels = [str(c) for c in range(m)]
    meta, meta_note = _cell_metadata(cells, labels)
    return _wrap(rsrp, meta, labels, altitude_m=h, step_m=step_m, origin_m=origin_m,
                 name=name or path.stem, fc_hz=fc_hz, source_file=path.name, source_format=fmt,
                 meta_note=meta_note)


def coverage_share(rsrp: np.ndarray, threshold_dbm: float) -> float:
    """Share (0..1) of grid points where some cell's RSRP >= threshold (NaN never counts)."""
    best = np.fmax.reduce(rsrp, axis=2)
    return float((best >= threshold_dbm).mean())


# --------------------------------------------------------------------------- validation


def _xy(x, y, sep: str = ", ") -> str:
    """A point's coordinates with every digit they have (a UTM northing is 7 digits before the
    point: 5.65e+06 would not find its line)."""
    return f"{float(x)!r}{sep}{float(y)!r}"


def _check_step(step_m) -> float:
    try:
        v = float(step_m)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and 0 < v <= settings.STEP_M.hi):
        raise ConfigError(f"step_m {step_m!r} is not allowed: give a grid step in m, "
                          f"{settings.STEP_M.text()}")
    return v


def _check_origin(origin_m) -> tuple[float, float]:
    try:
        ox, oy = (float(v) for v in origin_m)
    except (TypeError, ValueError):
        raise ConfigError(f"origin_m {origin_m!r} is not allowed: give x,y in m") from None
    if not (math.isfinite(ox) and math.isfinite(oy)) or max(abs(ox), abs(oy)) > MAX_ORIGIN_M:
        raise ConfigError(f"origin_m {_xy(ox, oy, ',')} is not allowed: x and y must be finite "
                          f"and within ±{MAX_ORIGIN_M:g} m (a projected coordinate system's range)")
    return ox, oy


def check_rsrp(arr: np.ndarray, where: str) -> np.ndarray:
    """Validate an RSRP tensor and return it as C-contiguous float32 (J, J, M), -inf -> NaN.

    Rejects: a non-numeric dtype, ndim != 3, a non-square grid, fewer than 2 × 2 points, +inf,
    no finite value at all, and values that look like linear power (mW or W) instead of dBm:
    all finite values >= 0, or any above :data:`MAX_PLAUSIBLE_DBM`.
    """
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise DataError(f"{where} holds {arr.dtype} values; give RSRP as numbers in dBm")
    if arr.ndim != 3:
        raise DataError(f"{where} has {arr.ndim} dimension(s) {arr.shape}; an RSRP tensor has 3: "
                        "(J, J, M) = x points, y points, cells (for one cell use shape (J, J, 1))")
    nx, ny, m = arr.shape
    if nx != ny:
        raise DataError(f"{where}: the grid is not square ({nx} x {ny} points); uavho needs a "
                        "J x J grid (crop or pad with NaN)")
    if nx < 2 or m < 1:
        raise DataError(f"{where} has shape {arr.shape}: need at least 2 x 2 points and 1 cell")
    a = np.array(arr, dtype=np.float32, order="C")
    if np.isposinf(a).any():
        raise DataError(f"{where} contains +inf; RSRP must be finite dBm or NaN (no signal)")
    a[np.isneginf(a)] = np.nan
    finite = a[np.isfinite(a)]
    if finite.size == 0:
        raise DataError(f"{where} holds no finite RSRP value (all NaN)")
    lo, hi = float(finite.min()), float(finite.max())
    if lo >= 0.0:
        raise DataError(f"{where}: all values are >= 0 (min {lo:.3g}, max {hi:.3g}); this looks "
                        "like linear power (mW or W), not dBm: convert with 10*log10(P_mW)")
    if hi > MAX_PLAUSIBLE_DBM:
        raise DataError(f"{where}: values up to {hi:.3g} are not a plausible RSRP in dBm (at most "
                        f"{MAX_PLAUSIBLE_DBM:g}); are they in mW, W or another unit?")
    if lo < MIN_PLAUSIBLE_DBM:
        raise DataError(f"{where}: values down to {lo:.3g} are not a plausible RSRP in dBm (at "
                        f"least {MIN_PLAUSIBLE_DBM:g}; use NaN for no signal)")
    return a


# --------------------------------------------------------------------------- readers


def _read_numpy(path: Path, dataset: str | None) -> np.ndarray:
    """One array of a .npy or .npz file; its header (shape, dtype) is checked before its data
    are read or decompressed (check_map_shape)."""
    where = f"input {path_text(path)}"
    check_regular(path, where)
    if zipfile.is_zipfile(path):
        return _read_npz(path, dataset, where)
    if dataset is not None:
        raise ConfigError(f"dataset {shown(dataset)}: a .npy file holds a single array; drop "
                          "dataset")
    return read_npy(path, where, lambda shape, dtype: check_map_shape(shape, dtype.itemsize,
                                                                          where))


def _read_npz(path: Path, dataset: str | None, where: str) -> np.ndarray:
    try:
        with zipfile.ZipFile(path) as z:
            names = [n[:-4] if n.endswith(".npy") else n for n in z.namelist()]
            listed = ", ".join(shown(n) for n in names[:8]) + (" …" if len(names) > 8 else "")
            if dataset is None:
                if len(names) != 1:
                    raise ConfigError(f"dataset: {where} holds {len(names)} arrays "
                                      f"({listed or 'none'}); choose one")
                dataset = names[0]
            if dataset not in names:
                raise ConfigError(f"dataset {shown(dataset)} is not in {where}; it holds: "
                                  f"{listed or 'nothing'}")
            member = z.namelist()[names.index(dataset)]
            with z.open(member) as f:
                shape, dtype = npy_header(f, f"{where}: array {shown(dataset)}")
            check_map_shape(shape, dtype.itemsize, f"{where}: array {shown(dataset)}")
            # what the zip says it holds must be what the header says (no bomb behind a header)
            declared = z.getinfo(member).file_size
            if declared > math.prod(shape) * dtype.itemsize + 65536:
                raise DataError(f"{where}: array {shown(dataset)} unpacks to more than its "
                                "header declares")
            with z.open(member) as f:
                return np.lib.format.read_array(f, allow_pickle=False)
    except (ConfigError, DataError):
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise DataError(f"{where} is not a readable NumPy file ({brief(exc, 80)})") from None


def _read_hdf5(path: Path, dataset: str | None) -> np.ndarray:
    where = f"input {path_text(path)}"
    with open_hdf5(path, where) as f:
        kind = f.attrs.get("format")
        if kind == FORMAT:
            raise ConfigError(f"{where} is already a uavho heatmap; use it directly "
                              "(heatmap_file)")
        if isinstance(kind, str) and kind.startswith("uavho."):  # a Q-table, a sweep's runs
            # (uavho.rl.qfile.FORMAT, uavho.sweep.stats.RUNS_H5_FORMAT: their modules import
            # the kernels; tests/test_interop.py holds the names to them)
            what = {"uavho.qtable": "a uavho Q-table",
                    "uavho.sweep-runs": "a sweep's runs.h5"}.get(kind, f"a uavho {kind[6:]} file")
            raise DataError(f"{where} is {what} (format {kind!r}), not a radio map: give the "
                            "RSRP array of a map to import")
        if dataset is None:
            found: list[tuple[str, int]] = []
            f.visititems(lambda n, o: found.append((n, o.ndim))
                         if isinstance(o, h5py.Dataset) else None)
            three = [n for n, nd in found if nd == 3]
            listed = ", ".join(shown(n, 60, path=True) for n, _ in found[:8]) + (
                " …" if len(found) > 8 else "")
            if not three:
                raise DataError(f"{where} holds no three-dimensional dataset (it holds: "
                                f"{listed or 'nothing'}); a radio map is an (x, y, cell) array")
            if len(three) > 1:
                raise ConfigError(f"dataset: {where} holds {len(three)} three-dimensional "
                                  f"datasets ({listed}); choose one")
            dataset = three[0]
        obj = f.get(dataset)
        if not isinstance(obj, h5py.Dataset):
            raise ConfigError(f"dataset {shown(dataset, 60, path=True)} is not a dataset of "
                              f"{where}")
        named = f"{where}: dataset {shown(dataset, 60, path=True)}"
        if obj.dtype.kind not in "fiu" or obj.dtype == np.bool_:
            raise DataError(f"{named} holds {obj.dtype} values; give RSRP as numbers in dBm")
        check_map_shape(obj.shape, obj.dtype.itemsize, named)
        return obj[()]


def _float(text: str, where: str, column: str) -> float:
    """A CSV field: a number in ASCII (uavho.numbers), NaN when empty; never ±inf."""
    t = text.strip()
    try:
        v = read_float(t) if t else math.nan
    except ValueError:
        raise DataError(f"{where}: {column} = {shown(t)} is not a number (ASCII digits, e.g. "
                        "-65.5 or 1e-7)") from None
    if math.isinf(v):
        raise DataError(f"{where}: {column} = {shown(t)} is not a finite number")
    return v


def _parse_csv_rows(path: Path, where: str):
    """The rows of a long-format CSV, one by one (the exact path: every error names its line).
    Returns (x, y, cell codes, the labels the codes index, rsrp, line numbers)."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise DataError(f"{where} is empty; expected a header {','.join(CSV_COLUMNS)}")
            cols = [c.strip().lower() for c in header]
            missing = [c for c in CSV_COLUMNS if c not in cols]
            if missing:
                if len(cols) == 1 and any(sep in cols[0] for sep in ";\t|"):
                    sep = next(sep for sep in ";\t|" if sep in cols[0])
                    raise DataError(f"{where} is separated by {sep!r}, not by commas: uavho "
                                    f"reads comma-separated CSV with the columns "
                                    f"{','.join(CSV_COLUMNS)}; save it with commas (e.g. "
                                    "pandas.read_csv(path, sep=None).to_csv(...))")
                raise DataError(f"{where} lacks column(s) {', '.join(missing)}; a long-format "
                                f"CSV needs {', '.join(CSV_COLUMNS)} (header found: "
                                f"{', '.join(shown(c) for c in cols[:8])}"
                                f"{' …' if len(cols) > 8 else ''})")
            ix, iy, ic, ir = (cols.index(c) for c in CSV_COLUMNS)
            xs, ys, cs, rs, lines = [], [], [], [], []
            for n, row in enumerate(reader, start=2):
                if not row or all(not v.strip() for v in row):
                    continue
                if len(row) != len(cols):
                    raise DataError(f"{where} line {n}: {len(row)} fields, the header has "
                                    f"{len(cols)}")
                x = _float(row[ix], f"{where} line {n}", "x_m")
                y = _float(row[iy], f"{where} line {n}", "y_m")
                if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > \
                        MAX_ORIGIN_M:
                    raise DataError(f"{where} line {n}: coordinates x_m = {shown(row[ix])}, "
                                    f"y_m = {shown(row[iy])} must be finite numbers within "
                                    f"±{MAX_ORIGIN_M:g} m")
                c = row[ic].strip()
                if not c:
                    raise DataError(f"{where} line {n}: the cell is empty")
                xs.append(x)
                ys.append(y)
                cs.append(c)
                rs.append(_float(row[ir], f"{where} line {n}", "rsrp_dbm"))
                lines.append(n)
    except UnicodeDecodeError:
        raise DataError(f"{where} is not a text CSV file (UTF-8)") from None
    except csv.Error as exc:
        raise DataError(f"{where} line {reader.line_num}: not a valid CSV row "
                        f"({brief(exc, 80)})") from None
    except OSError as exc:
        raise DataError(f"{where} cannot be read ({exc.strerror or brief(exc)})") from None
    index: dict[str, int] = {}
    codes = np.array([index.setdefault(c, len(index)) for c in cs], dtype=np.int64)
    return xs, ys, codes, list(index), rs, lines


def _parse_csv_fast(path: Path, where: str):
    """The same rows through pandas' C parser (when pandas is installed), or None when the file
    needs the exact path: pandas missing, a parse or number error, blank or short rows, bad
    coordinates, an empty cell — the exact path then finds and names the line."""
    try:
        import pandas as pd
    except ImportError:
        return None
    try:  # (the text is decoded in blocks: a bad byte in the first one is seen here)
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = next(csv.reader(f), None)
    except (UnicodeDecodeError, csv.Error):  # the exact path names the line
        return None
    if header is None:
        return None
    cols = [c.strip().lower() for c in header]
    if any(c not in cols for c in CSV_COLUMNS):
        return None
    use = [cols.index(c) for c in CSV_COLUMNS]
    try:
        df = pd.read_csv(path, header=0, usecols=use, encoding="utf-8-sig", engine="c",
                         dtype={header[use[2]]: str}, na_values=[""], keep_default_na=False,
                         skip_blank_lines=False)
    except (ValueError, UnicodeDecodeError, OSError, pd.errors.ParserError):
        return None
    with open(path, "rb") as f:
        data = f.read()
    n_lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
    if len(df) == 0 or len(df) != n_lines - 1:  # blank lines, embedded newlines: exact path
        return None
    raw = np.frombuffer(data, dtype=np.uint8)
    ends = np.append(np.flatnonzero(raw == 0x0A), raw.size)  # each line's end
    per_line = np.diff(np.searchsorted(np.flatnonzero(raw == 0x2C), ends), prepend=0)
    if per_line.size and not (per_line[:n_lines] == len(cols) - 1).all():
        return None  # a row of more or fewer fields (or a quoted comma): the exact path
    names = {u: df.columns[n] for n, u in enumerate(sorted(use))}  # usecols keep file order
    x = df[names[use[0]]].to_numpy()
    y = df[names[use[1]]].to_numpy()
    cells = df[names[use[2]]]
    r = df[names[use[3]]].to_numpy()
    if not all(v.dtype.kind == "f" or v.dtype.kind in "iu" for v in (x, y, r)):
        return None
    x, y, r = (np.asarray(v, dtype=np.float64) for v in (x, y, r))
    if (not np.isfinite(x).all() or not np.isfinite(y).all()
            or np.abs(x).max() > MAX_ORIGIN_M or np.abs(y).max() > MAX_ORIGIN_M
            or cells.isna().any() or np.isinf(r).any()):
        return None
    codes, uniques = pd.factorize(cells, sort=False)  # few labels: strip those, not every row
    index: dict[str, int] = {}
    remap = np.array([index.setdefault(str(u).strip(), len(index)) for u in uniques], np.int64)
    if "" in index:
        return None
    return x, y, remap[codes], list(index), r, np.arange(2, len(df) + 2)


def read_long_csv(path: Path, *, step_m: float | None = None,
                  origin_m: tuple[float, float] | None = None):
    """Read a long-format CSV (``x_m, y_m, cell, rsrp_dbm``) into a (J, J, M) tensor.

    Coordinates are grid-point centres in m. The step, if not given, is the smallest spacing
    between distinct coordinates (x and y must agree); the origin, if not given, is half a step
    below the smallest x and y. Every coordinate must then sit on the lattice
    origin + (n + ½)Δ; the grid spans as many points in x as in y. Grid points or cells without a
    row are NaN. Cells are the distinct labels of ``cell`` (numeric labels in numeric order).

    Returns
    -------
    (rsrp float32 (J, J, M), cell labels list[str], step_m, origin_m)
    """
    where = f"input {path_text(path)}"
    check_regular(path, where, MAX_CSV_BYTES)
    fast = _parse_csv_fast(path, where)
    xs, ys, codes, found, rs, lines = fast if fast is not None else _parse_csv_rows(path, where)
    if len(xs) == 0:
        raise DataError(f"{where} has a header but no data rows")
    x = np.asarray(xs, dtype=np.float64)
    y = np.asarray(ys, dtype=np.float64)
    ux, uy = np.unique(x), np.unique(y)
    if step_m is None:
        diffs = np.concatenate([np.diff(ux), np.diff(uy)])
        if diffs.size == 0:
            raise DataError(f"{where}: all rows are at one point; a map needs at least 2 x 2 "
                            "grid points")
        sx, sy = _spacing(ux), _spacing(uy)
        step_m = min(sx, sy)
        if math.isfinite(sx) and math.isfinite(sy) and not math.isclose(sx, sy, rel_tol=1e-6):
            raise DataError(f"{where}: the grid is not regular: the spacing is {sx:g} m in x "
                            f"and {sy:g} m in y (give step_m if points are missing)")
    given_origin = origin_m is not None
    if origin_m is None:  # (the rounding of a written x - step / 2 is not kept)
        origin_m = tuple(_tidy(v - step_m / 2, NOISE * step_m) for v in (ux[0], uy[0]))
    ox, oy = origin_m
    gi = (x - ox) / step_m - 0.5
    gj = (y - oy) / step_m - 0.5
    ii, jj = np.rint(gi).astype(np.int64), np.rint(gj).astype(np.int64)
    off = (np.abs(gi - ii) > 1e-6 * np.maximum(1.0, np.abs(gi))) | \
          (np.abs(gj - jj) > 1e-6 * np.maximum(1.0, np.abs(gj)))
    if off.any():
        r = int(np.argmax(off))
        raise DataError(f"{where} line {lines[r]}: point ({_xy(xs[r], ys[r])}) is not on "
                        f"the regular grid of step {step_m:g} m and origin ({_xy(ox, oy)}) "
                        "(points are grid-square centres, origin + (n + 1/2) step); the grid is "
                        "irregular")
    if ii.min() < 0 or jj.min() < 0:
        r = int(np.argmax((ii < 0) | (jj < 0)))
        raise DataError(f"{where} line {lines[r]}: point ({_xy(xs[r], ys[r])}) lies west or "
                        f"south of origin_m {_xy(ox, oy, ',')}")
    nx, ny = int(ii.max()) + 1, int(jj.max()) + 1
    if max(nx, ny) > settings.GRID_SIZE.hi:
        r = int(np.argmax(np.maximum(ii, jj)))
        raise DataError(f"{where} line {lines[r]}: point ({_xy(xs[r], ys[r])}) makes the "
                        f"grid {max(nx, ny)} points per side at step {step_m:g} m; at most "
                        f"{int(settings.GRID_SIZE.hi)} are allowed (check step_m and origin_m)")
    gx = math.gcd(*(np.unique(ii) - ii.min()).tolist())
    gy = math.gcd(*(np.unique(jj) - jj.min()).tolist())
    if max(gx, gy) > 1:  # the points lie on every n-th grid point of an axis: n steps apart
        spacing = (f"{gx * step_m:g} m" if gx == gy else
                   f"{gx * step_m:g} m in x and {gy * step_m:g} m in y")
        advice = (f"give {min(gx, gy) * step_m:g} as step_m" if min(gx, gy) > 1 else
                  "give the points every step_m in x and in y")
        if min(gx, gy) > 1 and given_origin:
            advice += " and an origin_m on that grid (or leave origin_m out)"
        raise DataError(f"{where}: step_m = {step_m:g} is finer than the points' spacing of "
                        f"{spacing}: grid points between them would be missing (NaN, read as "
                        f"no signal); {advice}")
    if nx != ny:
        raise DataError(f"{where}: the grid is not square ({nx} x {ny} points of {step_m:g} m); "
                        "uavho needs a J x J grid (add rows with an empty rsrp_dbm to pad)")
    labels = _sorted_labels(set(found))
    _same_number(labels, where)
    where_in = {c: n for n, c in enumerate(labels)}
    kk = np.array([where_in[c] for c in found], dtype=np.int64)[codes]
    flat = (ii * ny + jj) * len(labels) + kk
    order = np.argsort(flat, kind="stable")
    dup = np.nonzero(np.diff(flat[order]) == 0)[0]
    if dup.size:
        a, b = order[dup[0]], order[dup[0] + 1]
        raise DataError(f"{where}: lines {lines[a]} and {lines[b]} both give cell "
                        f"{shown(found[codes[a]])} at ({_xy(xs[a], ys[a])}); keep one row "
                        "per point and cell (average repeated measurements first)")
    check_map_shape((nx, ny, len(labels)), 8, where)
    rsrp = np.full((nx, ny, len(labels)), np.nan, dtype=np.float64)
    rsrp.reshape(-1)[flat] = np.asarray(rs, dtype=np.float64)
    return check_rsrp(rsrp, where), labels, float(step_m), (float(ox), float(oy))


def _same_number(labels: list[str], where: str) -> None:
    """Numeric labels (in numeric order) naming one number twice (1 and 01, 7 and 7.0) would be
    two cells of one: refused, naming both."""
    try:
        numbers = [float(c) for c in labels]
    except ValueError:
        return
    for a, b, x, y in zip(labels, labels[1:], numbers, numbers[1:]):
        if x == y:
            raise DataError(f"{where}: cells {shown(a)} and {shown(b)} are the same number; "
                            "write each cell's label one way")


def _sorted_labels(labels: set[str]) -> list[str]:
    try:
        return sorted(labels, key=lambda c: (float(c), c))
    except ValueError:
        return sorted(labels)


def _cell_metadata(cells: str | Path | None, labels: list[str]) -> tuple[dict, str]:
    m = len(labels)
    meta = {f: np.full(m, np.nan, np.float64) for f in CELL_COLUMNS.values() if f != "site"}
    meta["site"] = np.full(m, -1, np.int32)
    if cells is None:
        return meta, "missing: cells/* are NaN and cells/site is -1"
    path = Path(cells)
    where = f"cells {path_text(path)}"
    check_regular(path, where, MAX_CSV_BYTES)
    index = {c: n for n, c in enumerate(labels)}
    seen: set[int] = set()
    given: set[str] = set()
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = [c.strip().lower() for c in next(reader, [])]
            if "cell" not in header:
                raise DataError(f"{where} lacks a 'cell' column; columns: cell, "
                                f"{', '.join(CELL_COLUMNS)} (any subset)")
            known = {c: header.index(c) for c in CELL_COLUMNS if c in header}
            given = set(known)
            for n, row in enumerate(reader, start=2):
                if not row or all(not v.strip() for v in row):
                    continue
                pos_cell = header.index("cell")
                if pos_cell >= len(row):
                    raise DataError(f"{where} line {n}: no value in the 'cell' column")
                label = row[pos_cell].strip()
                if label not in index:
                    raise DataError(f"{where} line {n}: cell {shown(label)} is not in the map "
                                    f"(the map's cells: {', '.join(shown(c) for c in labels[:8])}"
                                    f"{' ...' if m > 8 else ''})")
                c = index[label]
                if c in seen:
                    raise DataError(f"{where} line {n}: cell {shown(label)} is listed twice")
                seen.add(c)
                for col, pos in known.items():
                    v = _float(row[pos] if pos < len(row) else "", f"{where} line {n}", col)
                    if col == "site":
                        if not (math.isfinite(v) and v.is_integer() and v >= 0):
                            raise DataError(f"{where} line {n}: site = {shown(row[pos])} must "
                                            "be an integer >= 0")
                        meta["site"][c] = int(v)
                    else:
                        meta[CELL_COLUMNS[col]][c] = v
    except UnicodeDecodeError:
        raise DataError(f"{where} is not a text CSV file (UTF-8)") from None
    except csv.Error as exc:
        raise DataError(f"{where}: not a valid CSV ({brief(exc, 80)})") from None
    except OSError as exc:
        raise DataError(f"{where} cannot be read ({exc.strerror or brief(exc)})") from None
    note = (f"given for {len(seen)} of {m} cells ({', '.join(sorted(given)) or 'no columns'}); "
            "missing values are NaN, missing sites -1")
    return meta, note


# --------------------------------------------------------------------------- the heatmap


def _sha(arr: np.ndarray) -> str:
    a = np.ascontiguousarray(arr)
    return hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes()).hexdigest()


def import_config(rsrp: np.ndarray, meta: dict, labels: list[str], *, altitude_m: float,
                  step_m: float, origin_m: tuple[float, float], fc_hz: float | None) -> dict:
    """The canonical config behind an imported map's key: everything in the file that is data."""
    return {"source": "imported", "import_version": IMPORT_VERSION, "altitude_m": float(altitude_m),
            "step_m": float(step_m), "origin_m": [float(origin_m[0]), float(origin_m[1])],
            "grid_size": int(rsrp.shape[0]), "n_cells": int(rsrp.shape[2]),
            "fc_hz": None if fc_hz is None else float(fc_hz), "cell_labels": list(labels),
            "cells_sha256": {k: _sha(v) for k, v in sorted(meta.items())},
            "rsrp_sha256": _sha(rsrp)}


def _wrap(rsrp, meta, labels, *, altitude_m, step_m, origin_m, name, fc_hz, source_file,
          source_format, meta_note):

    n = rsrp.shape[0]
    config_json = json.dumps(import_config(rsrp, meta, labels, altitude_m=altitude_m,
                                           step_m=step_m, origin_m=origin_m, fc_hz=fc_hz),
                             sort_keys=True, separators=(",", ":"))
    attrs = {"format": FORMAT, "format_version": FORMAT_VERSION, "altitude_m": float(altitude_m),
             "step_m": float(step_m), "fc_hz": math.nan if fc_hz is None else float(fc_hz),
             "scenario": str(name), "los_mode": "unknown", "config_json": config_json,
             "key": heatmap_key(config_json), "uavho_version": __version__,
             "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
             "source": "imported", "source_file": str(source_file),
             "source_format": source_format,
             "origin_m": np.array(origin_m, np.float64),
             "cell_labels_json": json.dumps(list(labels)),
             "nan_meaning": "NaN in rsrp = no signal from that cell at that point (ranks last in "
                            "the top-K view, never covers the point)",
             "los_encoding": f"{LOS_UNKNOWN} = unknown (imported map: the LoS state is not known)",
             "shadow_encoding": "zeros = not known (imported map); the identity rsrp = P_T + G - "
                                "PL - SF of docs/formats.md does not hold for imported maps",
             "cells_metadata": meta_note}
    xs = origin_m[0] + (np.arange(n) + 0.5) * step_m
    ys = origin_m[1] + (np.arange(n) + 0.5) * step_m
    return Heatmap(rsrp=rsrp, los=np.full(rsrp.shape, LOS_UNKNOWN, np.uint8),
                   shadow_db=np.zeros(rsrp.shape, np.float32), x=xs, y=ys, cells=meta,
                   attrs=attrs)


# --------------------------------------------------------------------------- export


#: What an inferred step or origin may move by to drop floating-point noise, in steps: far below
#: what the lattice check allows over 4096 points (1e-6 of a step at each point).
NOISE = 1e-10


def _tidy(value: float, tol: float) -> float:
    """The shortest decimal within ``tol`` of ``value`` (``value`` itself if none is): 0.3 for
    0.2999999999999998, 0 for 8e-17, while 612345.8372619381 stays as it is."""
    for digits in range(1, 18):
        short = float(f"{value:.{digits}g}")
        if abs(short - value) <= tol:
            return short
    return value


def _spacing(u: np.ndarray) -> float:
    """The grid step of sorted coordinates ``u`` (inf for one): the least difference, taken as the
    span over its whole number of steps, without floating-point noise (:func:`_tidy`), so that
    the rounding of written coordinates (0.3 m steps read as 0.2999999999999998) does not change
    the map's key."""
    if u.size < 2:
        return math.inf
    least = float(np.diff(u).min())
    span = float(u[-1] - u[0])
    n = round(span / least)
    step = span / n if math.isclose(span / n, least, rel_tol=1e-6) else least
    return _tidy(step, NOISE * step)


def export_long_csv(heatmap, path: str | Path) -> Path:
    """Write a heatmap's RSRP as a long-format CSV (``x_m, y_m, cell, rsrp_dbm``), atomically.

    The inverse of the CSV import: values are written with ``repr`` of float32 (exact round trip),
    NaN as an empty field. Cells are named by an imported map's own labels (so that the map
    imports back under its key), else by their indices 0..M-1.
    """
    path = Path(path)
    rsrp = heatmap.rsrp
    n, _, m = rsrp.shape
    labels = [str(c) for c in range(m)]
    if heatmap.attrs.get("cell_labels_json"):
        given = json.loads(heatmap.attrs["cell_labels_json"])
        if isinstance(given, list) and len(given) == m:
            labels = [str(c) for c in given]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(CSV_COLUMNS)
            for i in range(n):
                x = repr(float(heatmap.x[i]))
                for j in range(n):
                    y = repr(float(heatmap.y[j]))
                    for c in range(m):
                        v = rsrp[i, j, c]
                        w.writerow((x, y, labels[c], "" if np.isnan(v) else repr(float(v))))
    return path
