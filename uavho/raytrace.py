"""Sionna RT behind a small array interface: the backend check, scenes, their extent and
building heights, line-of-sight tests and the radio-map solve (docs/raytracing.md).

A leaf module: uavho imports without Sionna; ``sionna.rt`` (and Dr.Jit / Mitsuba under it) is
imported only when a ray-traced map is asked for, after :func:`configure_backend` has checked
that it can run. Coordinates here are the scene's own (metres, z up).
"""

from __future__ import annotations

import ctypes.util
import hashlib
import importlib.metadata
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from .errors import BackendError, DataError
from .inputs import brief, check_regular, path_text

#: The scenes that ship with Sionna RT (``sionna.rt.scene.<name>``), by name.
BUILTIN_SCENES = ("munich", "etoile", "florence", "san_francisco", "simple_street_canyon",
                  "simple_street_canyon_with_cars", "box", "floor_wall", "simple_wedge")
#: Dr.Jit's CPU (LLVM) backend needs this LLVM version or newer (LLVM 15 aborts the process
#: with "Cannot select: fminimum").
MIN_LLVM = 17
#: Where a distribution installs libLLVM (Debian's ``libllvm19``: ``libLLVM.so.19.1``).
LLVM_DIRS = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
             "/usr/local/lib")
INSTALL_LLVM = ("on Debian/Ubuntu: apt-get install libllvm19 (or point DRJIT_LIBLLVM_PATH at a "
                f"libLLVM.so of version {MIN_LLVM} or newer)")
#: Transmitters per radio-map solve: the progress granularity (fixed: each batch has its own
#: seed, so the batch size is part of what the map is).
TX_BATCH = 8
Progress = Callable[[int, int], None]


def sionna_version() -> str | None:
    """The installed ``sionna-rt`` version, or None (without importing it)."""
    try:
        return importlib.metadata.version("sionna-rt")
    except importlib.metadata.PackageNotFoundError:
        return None


def llvm_version(path: str | os.PathLike) -> int | None:
    """The major version in a libLLVM file name (``libLLVM.so.19.1``, ``libLLVM-17.so``)."""
    m = re.search(r"libLLVM(?:-(\d+)|\.so\.(\d+))", Path(path).name)
    return int(m.group(1) or m.group(2)) if m else None


def find_llvm(dirs=LLVM_DIRS) -> tuple[Path | None, int | None]:
    """(the newest libLLVM of version >= MIN_LLVM in ``dirs`` or None, the newest version seen)."""
    best, best_v, seen = None, -1, None
    for d in dirs:
        for p in sorted(Path(d).glob("libLLVM*.so*")) if Path(d).is_dir() else ():
            v = llvm_version(p)
            if v is None or not p.is_file():
                continue
            seen = v if seen is None else max(seen, v)
            if v >= MIN_LLVM and v > best_v:
                best, best_v = p, v
    return best, seen


def configure_backend(environ=None, dirs=LLVM_DIRS, has_cuda: bool | None = None) -> None:
    """Check that Sionna RT can run here, before anything imports Dr.Jit; raise
    :class:`BackendError` (one line saying what to install) if not.

    With a CUDA driver the maps are computed on the GPU (:func:`choose_variant`); on the CPU,
    Dr.Jit needs libLLVM >= 17: when ``DRJIT_LIBLLVM_PATH`` is unset, the newest such library
    in the distribution's folders is put there; when it is set, it must name an existing
    library of a recent enough version."""
    environ = os.environ if environ is None else environ
    if sionna_version() is None:
        raise BackendError("ray-traced maps need Sionna RT, which is not installed: "
                           "pip install 'uavho[sionna]'")
    cuda = cuda_driver() if has_cuda is None else has_cuda
    given = environ.get("DRJIT_LIBLLVM_PATH")
    if given:
        v = llvm_version(given)
        if not Path(given).is_file():
            raise BackendError(f"DRJIT_LIBLLVM_PATH = {path_text(given)} is no file; Sionna RT's "
                               f"CPU backend needs libLLVM >= {MIN_LLVM}: {INSTALL_LLVM}")
        if v is not None and v < MIN_LLVM:
            raise BackendError(f"DRJIT_LIBLLVM_PATH names LLVM {v}; Sionna RT's CPU backend needs "
                               f"libLLVM >= {MIN_LLVM}: {INSTALL_LLVM}")
        return
    found, seen = find_llvm(dirs)
    if cuda:  # the GPU needs no LLVM; point Dr.Jit at one anyway for a CPU fallback
        if found is not None:
            environ["DRJIT_LIBLLVM_PATH"] = str(found)
        return
    if found is None:
        what = "no libLLVM" if seen is None else f"only LLVM {seen}"
        raise BackendError(f"Sionna RT's CPU backend needs libLLVM >= {MIN_LLVM} and {what} was "
                           f"found: {INSTALL_LLVM}")
    environ["DRJIT_LIBLLVM_PATH"] = str(found)


#: The Mitsuba variants uavho runs Sionna RT on: the GPU's (CUDA) and the CPU's (LLVM).
CUDA_VARIANT = "cuda_ad_mono_polarized"
LLVM_VARIANT = "llvm_ad_mono_polarized"


def cuda_driver() -> bool:
    """True when a CUDA driver (``libcuda``) is installed."""
    return ctypes.util.find_library("cuda") is not None


def choose_variant(cuda: bool | None = None) -> str:
    """The Mitsuba variant to run on: :data:`CUDA_VARIANT` when a CUDA driver is present (as
    Sionna RT itself would choose), else :data:`LLVM_VARIANT`."""
    return CUDA_VARIANT if (cuda_driver() if cuda is None else cuda) else LLVM_VARIANT


def _set_variant(mi, cuda: bool | None = None) -> str:
    """Set Mitsuba's variant (once per process, before ``sionna.rt`` is imported): the GPU's
    when a CUDA driver is present and it starts, else the CPU's. Returns the variant."""
    if mi.variant() is not None:
        return mi.variant()
    want = choose_variant(cuda)
    try:
        mi.set_variant(want)
    except (ImportError, RuntimeError, AttributeError) as exc:
        if want == LLVM_VARIANT:
            raise BackendError(f"Sionna RT's CPU backend does not start ({brief(exc, 120)}): "
                               f"{INSTALL_LLVM}") from None
        configure_backend(has_cuda=False)  # no usable GPU: the CPU needs its LLVM
        mi.set_variant(LLVM_VARIANT)
    return mi.variant()


def _rt():
    """(drjit, mitsuba, sionna.rt), after :func:`configure_backend` and with the variant of
    :func:`choose_variant`."""
    configure_backend()
    try:
        import drjit as dr
        import mitsuba as mi
        _set_variant(mi)
        import sionna.rt as rt
    except ImportError as exc:  # a broken install
        raise BackendError(f"Sionna RT cannot be imported ({brief(exc, 120)}): reinstall it "
                           "with pip install --force-reinstall 'uavho[sionna]'") from None
    return dr, mi, rt


def active_variant() -> str:
    """The Mitsuba variant ray-traced maps are computed on here (sets it if not yet set)."""
    return _rt()[1].variant()


# --------------------------------------------------------------------------- scenes


def scene_path(ref: str) -> Path | None:
    """The XML file of a scene given as a path (None for a built-in scene name); checked."""
    if ref in BUILTIN_SCENES:
        return None
    path = Path(ref)
    if path.suffix.lower() != ".xml":
        raise DataError(f"scene {brief(ref, 80)!r} is neither a Sionna scene "
                        f"({', '.join(BUILTIN_SCENES[:5])}, ...) nor a Mitsuba .xml file")
    if not path.exists():
        raise DataError(f"scene file {path_text(path)} does not exist")
    check_regular(path, f"scene file {path_text(path)}")
    return path.resolve()


def scene_files(text: bytes) -> tuple[list[str], list[str]]:
    """(files, folders) a Mitsuba scene's XML names, each sorted: the meshes, textures and
    included XML — ``<string name="filename" value="..."/>`` (Mitsuba 3, Sionna's scenes) or a
    ``filename="..."`` attribute (``<include>``, older files) —, with ``$name`` replaced by its
    ``<default name=... value=...>``; and the ``<path value="..."/>`` folders Mitsuba searches
    them in. Unparsable XML is searched as text (Mitsuba refuses it when the scene loads)."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError:
        return sorted({m.decode("utf-8", "replace") for m in re.findall(
            rb'(?:filename\s*=\s*|name\s*=\s*"filename"\s+value\s*=\s*)"([^"]+)"', text)}), []
    defaults = {el.get("name"): el.get("value", "") for el in root.iter("default")
                if el.get("name")}

    def expand(value: str) -> str:
        return re.sub(r"\$(\w+)", lambda m: defaults.get(m.group(1), m.group(0)), value)

    names, folders = set(), set()
    for el in root.iter():
        if el.get("filename"):
            names.add(expand(el.get("filename")))
        if el.get("name") == "filename" and el.get("value"):
            names.add(expand(el.get("value")))
        if el.tag == "path" and el.get("value"):
            folders.add(expand(el.get("value")))
    return sorted(names), sorted(folders)


def scene_digest(ref: str) -> str:
    """What identifies a scene's content: ``builtin:<name>`` (the Sionna version pins it), or the
    sha256 of the XML file and every file it references (:func:`scene_files`), by their names:
    a copy of the scene's folder elsewhere has the same digest. A name is looked up as Mitsuba's
    file resolver does — in the ``<path>`` folders (relative to the scene's folder), then the
    scene's folder — and, failing those, beside the file that names it."""
    path = scene_path(ref)
    if path is None:
        return f"builtin:{ref}"
    h = hashlib.sha256()
    main = path.parent
    try:
        text = path.read_bytes()
        h.update(text)
        seen, todo, search = {path.resolve()}, [(main, text)], []
        while todo:  # an included XML's own files too
            folder, text = todo.pop()
            names, folders = scene_files(text)
            search = [*(main / f for f in reversed(folders)), *search]
            for name in names:
                dep = next((d for d in (base / name for base in (*search, main, folder))
                            if d.is_file()), folder / name).resolve()
                h.update(name.encode("utf-8", "replace"))
                if dep in seen or not dep.is_file():
                    h.update(b"<seen>" if dep in seen else b"<missing>")
                    continue
                seen.add(dep)
                if dep.suffix.lower() == ".xml":
                    data = dep.read_bytes()
                    h.update(data)
                    todo.append((dep.parent, data))
                else:  # a mesh may be large: streamed
                    with open(dep, "rb") as f:
                        h.update(hashlib.file_digest(f, "sha256").digest())
    except OSError as exc:
        raise DataError(f"scene file {path_text(path)} cannot be read "
                        f"({exc.strerror or exc})") from None
    return "sha256:" + h.hexdigest()


_SCENES: dict[str, object] = {}


def load_scene(ref: str):
    """The Sionna scene ``ref`` (a built-in name or a Mitsuba XML path), loaded once per process
    and reset (no transmitters, no receivers) on every call."""
    path = scene_path(ref)
    dr, mi, rt = _rt()
    key = ref if path is None else str(path)
    scene = _SCENES.get(key)
    if scene is None:
        source = getattr(rt.scene, ref) if path is None else str(path)
        try:
            scene = rt.load_scene(source)
        except Exception as exc:  # Mitsuba's parser raises RuntimeError with the XML position
            raise DataError(f"scene file {path_text(source)} is not a valid Mitsuba scene: "
                            f"{brief(exc, 160)}") from None
        if not len(scene.objects):
            raise DataError(f"scene {path_text(source)} holds no objects to ray-trace")
        _SCENES[key] = scene
    for name in list(scene.transmitters) + list(scene.receivers):
        scene.remove(name)
    return scene


@dataclass(frozen=True)
class Extent:
    """The scene's bounding box in its own coordinates (m)."""

    x0: float
    y0: float
    x1: float
    y1: float
    z0: float
    z1: float


def scene_extent(ref: str) -> Extent:
    bb = load_scene(ref).mi_scene.bbox()
    lo, hi = [float(v) for v in bb.min], [float(v) for v in bb.max]
    return Extent(lo[0], lo[1], hi[0], hi[1], lo[2], hi[2])


def surface_heights(ref: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The height (scene z) of the topmost surface above every (xs[i], ys[j]): a downward ray
    per point; the scene's lowest z where nothing is hit. ndarray(float64, (len(xs), len(ys)))."""
    scene = load_scene(ref)
    dr, mi, rt = _rt()
    ext = scene_extent(ref)
    gx, gy = np.meshgrid(np.asarray(xs, np.float64), np.asarray(ys, np.float64), indexing="ij")
    n = gx.size
    o = mi.Point3f(gx.ravel().astype(np.float32), gy.ravel().astype(np.float32),
                   np.full(n, ext.z1 + 10.0, np.float32))
    d = mi.Vector3f(np.zeros(n, np.float32), np.zeros(n, np.float32), -np.ones(n, np.float32))
    si = scene.mi_scene.ray_intersect(mi.Ray3f(o, d))
    z = dr.select(si.is_valid(), si.p.z, ext.z0)
    return np.asarray(z.numpy(), np.float64).reshape(gx.shape)


def ground_level(surface: np.ndarray) -> float:
    """The scene z of the ground: the 5th percentile of the surface heights over the grid."""
    return float(np.percentile(surface, 5))


def grid_buildings(ref: str, origin_m: tuple[float, float], n: int, step_m: float
                   ) -> tuple[np.ndarray, float]:
    """(the scene's surface height above the ground at the centre of every point of the n × n
    grid of ``step_m`` from ``origin_m``, ndarray(float64, (n, n)) [i (x), j (y)]; the ground's
    scene z)."""
    c = (np.arange(n) + 0.5) * step_m
    surface = surface_heights(ref, origin_m[0] + c, origin_m[1] + c)
    ground = ground_level(surface)
    return np.maximum(surface - ground, 0.0), ground


def line_of_sight(ref: str, tx: np.ndarray, points: np.ndarray) -> np.ndarray:
    """True where the segment from ``tx`` (3,) to each of ``points`` (N, 3) crosses no surface
    of the scene (an exact visibility ray per point, no sampling). ndarray(bool, (N,))."""
    scene = load_scene(ref)
    dr, mi, rt = _rt()
    p = np.asarray(points, np.float64)
    v = p - np.asarray(tx, np.float64)[None, :]
    dist = np.linalg.norm(v, axis=1)
    u = v / np.maximum(dist, 1e-9)[:, None]
    o = mi.Point3f(*[np.full(len(p), tx[k], np.float32) for k in range(3)])
    d = mi.Vector3f(*[u[:, k].astype(np.float32) for k in range(3)])
    maxt = mi.Float(np.maximum(dist - 1e-2, 0.0).astype(np.float32))
    ray = mi.Ray3f(o, d, maxt, mi.Float(0.0), mi.Color0f())
    blocked = scene.mi_scene.ray_test(ray)
    return ~np.asarray(blocked.numpy(), bool)


@dataclass(frozen=True)
class Tx:
    """One cell's transmitter in scene coordinates: position (m), yaw = azimuth counter-clockwise
    from +x and downtilt (both degrees), power (dBm)."""

    x: float
    y: float
    z: float
    azimuth_deg: float
    tilt_deg: float
    power_dbm: float


def path_gain(ref: str, txs: list[Tx], *, fc_hz: float, n_elements: int, spacing_wl: float,
              center: tuple[float, float, float], size_m: float, step_m: float,
              samples_per_tx: int, max_depth: int, reflection: bool, diffraction: bool,
              scattering: bool, refraction: bool, seed: int,
              progress: Progress | None = None) -> np.ndarray:
    """The path gain (linear, arrays included) of every transmitter on a horizontal square of
    side ``size_m`` centred at ``center``, cells of ``step_m``: ndarray(float64, (M, J, J)),
    indexed [cell, i (x), j (y)]; 0 where no ray reached a cell.

    Transmitters carry a vertical ``n_elements`` x 1 TR 38.901 array (mechanical tilt); the
    receiver is one isotropic element. Solved in batches of :data:`TX_BATCH` transmitters, batch
    b with seed ``seed + b``, on one CPU thread (Dr.Jit's multi-threaded accumulation is not
    bit-reproducible; docs/raytracing.md#determinism)."""
    scene = load_scene(ref)
    dr, mi, rt = _rt()
    scene.frequency = float(fc_hz)
    scene.tx_array = rt.PlanarArray(num_rows=int(n_elements), num_cols=1,
                                    vertical_spacing=float(spacing_wl),
                                    horizontal_spacing=float(spacing_wl), pattern="tr38901",
                                    polarization="V")
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    n = int(round(size_m / step_m))
    out = np.zeros((len(txs), n, n), np.float64)
    batches = [list(range(lo, min(lo + TX_BATCH, len(txs)))) for lo in range(0, len(txs), TX_BATCH)]
    solver = rt.RadioMapSolver()
    threads = dr.thread_count()
    llvm = "llvm" in mi.variant()
    try:
        if llvm:
            dr.set_thread_count(1)
        for b, idx in enumerate(batches):
            names = []
            for c in idx:
                t = txs[c]
                name = f"tx{c}"
                pos = mi.Point3f(float(t.x), float(t.y), float(t.z))
                scene.add(rt.Transmitter(name, position=pos,
                                         orientation=mi.Point3f(math.radians(t.azimuth_deg),
                                                                math.radians(t.tilt_deg), 0.0),
                                         power_dbm=t.power_dbm))
                names.append(name)
            try:
                rm = solver(scene, center=mi.Point3f(*(float(v) for v in center)),
                            orientation=mi.Point3f(0.0, 0.0, 0.0),
                            size=mi.Point2f(float(size_m), float(size_m)),
                            cell_size=mi.Point2f(float(step_m), float(step_m)),
                            samples_per_tx=int(samples_per_tx), max_depth=int(max_depth),
                            los=True, specular_reflection=bool(reflection),
                            diffuse_reflection=bool(scattering), refraction=bool(refraction),
                            diffraction=bool(diffraction), seed=int(seed) + b)
                pg = np.asarray(rm.path_gain.numpy(), np.float64)  # [tx, y, x]
            finally:
                for name in names:
                    scene.remove(name)
            out[idx] = np.transpose(pg, (0, 2, 1))[:, :n, :n]
            if progress:
                progress(b + 1, len(batches))
    finally:
        if llvm:
            dr.set_thread_count(threads)
    return out
