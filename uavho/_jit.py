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

jit = numba.njit(cache=True, nogil=True)
#: ``jit`` for the small helpers of the hot loops, inlined into their callers at Numba-IR level:
#: a call that is not inlined passes every array as a 7-field struct. Only for small functions:
#: each inlined call site is typed and compiled again (``row_argmax`` inlined into its seven
#: callers made the first compile 2.5x slower for a 10 % faster step, so it is not).
jit_inline = numba.njit(cache=True, nogil=True, inline="always")
jit_radio = numba.njit(cache=True, nogil=True, fastmath=set(RADIO_FASTMATH))
jit_radio_parallel = numba.njit(cache=True, nogil=True, parallel=True, fastmath=set(RADIO_FASTMATH))
jit_parallel = numba.njit(cache=True, nogil=True, parallel=True)

prange = numba.prange
