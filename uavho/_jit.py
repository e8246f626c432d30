"""The one place where Numba options are defined.

Every kernel in uavho is decorated with one of the decorators below, so that caching and the
fastmath policy are decided here and nowhere else (docs/development.md#layout).

- ``jit``: exact IEEE arithmetic; used by the planning and Q-learning kernels, whose results must be
  bit-identical run after run and between serial and parallel builds.
- ``jit_radio`` / ``jit_radio_parallel``: the radio kernels, which may reassociate and contract
  floating-point operations, but never assume away NaN or infinity.
"""

from __future__ import annotations

import errno
import sys

from .errors import ConfigError

try:
    import numba
except ValueError as exc:  # a NUMBA_* variable Numba refuses (NUMBA_NUM_THREADS=0)
    raise ConfigError(f"Numba cannot start with this environment ({exc}); fix or unset the "
                      "NUMBA_* variable") from None
from numba.core import caching

if numba.config.DISABLE_JIT:  # the kernels have no pure-Python version that gives their bits
    raise ConfigError("NUMBA_DISABLE_JIT is set: uavho's kernels need Numba's compiler (the "
                      "Q-learning step has no Python version, and a radio map built without it "
                      "would differ in its last bits under the same cache key); unset it")

# fastmath flags allowed in radio kernels: everything except 'nnan' and 'ninf'.
RADIO_FASTMATH = frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})

#: Also for the small helpers of the hot loops: LLVM inlines them into their callers in the same
#: module. Not ``inline="always"`` (Numba-IR inlining): it types and compiles every call site
#: again (``row_argmax`` inlined into its seven callers made the first compile 2.5x slower) and
#: increfs and decrefs each array argument around every inlined call, for no measurable gain on
#: the queue helper of the model sweeps.
jit = numba.njit(cache=True, nogil=True)
jit_radio = numba.njit(cache=True, nogil=True, fastmath=set(RADIO_FASTMATH))
jit_radio_parallel = numba.njit(cache=True, nogil=True, parallel=True, fastmath=set(RADIO_FASTMATH))
jit_parallel = numba.njit(cache=True, nogil=True, parallel=True)

prange = numba.prange


#: errors of a cache folder that is full, over quota or not writable: the machine's state
_CACHE_FULL = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM})
_warned: set[str] = set()


def _tolerate_unwritable_cache() -> None:
    """A compiled kernel that cannot be saved to Numba's cache (the folder full or over quota)
    is still compiled and in memory: Numba raises the OSError, and with it any command would
    fail (``NUMBA_CACHE_DIR`` on a full disk). Say so and go on; the next run
    compiles again. (Said once per process.)"""
    save = caching.Cache.save_overload
    if getattr(save, "uavho_tolerant", False):
        return

    def save_overload(self, sig, data):
        try:
            save(self, sig, data)
        except OSError as exc:
            if exc.errno not in _CACHE_FULL:
                raise
            folder = numba.config.CACHE_DIR or str(getattr(self, "cache_path", "") or "?")
            if not _warned:  # once per process
                _warned.add(folder)
                sys.stderr.write(f"uavho: warning: cannot save compiled kernels to Numba's cache "
                                 f"{folder!r} ({exc.strerror or exc}): they are compiled again "
                                 "in every run; free space there or set NUMBA_CACHE_DIR to "
                                 "another folder\n")

    save_overload.uavho_tolerant = True
    caching.Cache.save_overload = save_overload


_tolerate_unwritable_cache()


def _check_cache_dir() -> None:
    """Say once when ``NUMBA_CACHE_DIR`` names a folder Numba cannot keep kernels in (a file, a
    folder it cannot write): it then compiles every kernel again in every run (15-20 s), without
    a word of its own."""
    import multiprocessing
    import os
    folder = numba.config.CACHE_DIR
    if not folder or multiprocessing.parent_process() is not None:  # (once: not per worker)
        return
    folder = os.path.abspath(folder)
    probe = folder
    while probe and not os.path.exists(probe):  # (Numba creates a missing folder)
        probe = os.path.dirname(probe.rstrip(os.sep)) or ""
    bad = ("is not a folder" if probe == folder and not os.path.isdir(folder) else
           "cannot be written" if probe and (not os.path.isdir(probe)
                                             or not os.access(probe, os.W_OK | os.X_OK))
           else None)
    if bad is not None:
        sys.stderr.write(f"uavho: warning: NUMBA_CACHE_DIR {folder!r} {bad}: Numba keeps no "
                         "compiled kernels, so every run compiles them again; set it to a "
                         "writable folder or unset it\n")


_check_cache_dir()
