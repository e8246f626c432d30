"""The one place where Numba options are defined.

Every kernel in uavho is decorated with one of the decorators below, so that caching and the
fastmath policy are decided here and nowhere else (docs/development.md#layout).

- ``jit``: exact IEEE arithmetic; used by the planning and Q-learning kernels, whose results must be
  bit-identical run after run and between serial and parallel builds.
- ``jit_radio`` / ``jit_radio_parallel``: the radio kernels, which may reassociate and contract
  floating-point operations, but never assume away NaN or infinity.
"""

from __future__ import annotations

import numba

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
