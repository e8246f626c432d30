"""Jitted top-K selection for :func:`uavho.mission.top_k` (no validation here).

Serial on purpose: one 150 x 150 x 64 map takes a few milliseconds, less than starting Numba's
thread pool, which would also make every mission (a command, a sweep run, a Gymnasium env) start
OpenMP threads in its process."""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def top_k_kernel(rsrp, k, ids, vals):
    """For every (i, j), the k largest rsrp[i, j, :] in descending order (NaN as -inf; ties to the
    lower cell id), written to ids[i, j, :] (int32) and vals[i, j, :] (float32)."""
    n0, n1, m = rsrp.shape
    for i in range(n0):
        for j in range(n1):
            count = 0
            for c in range(m):
                v = rsrp[i, j, c]
                if math.isnan(v):
                    v = -np.inf
                if count == k and not v > vals[i, j, k - 1]:
                    continue
                # first slot holding a strictly smaller value: equal values keep their order
                pos = 0
                while pos < count and vals[i, j, pos] >= v:
                    pos += 1
                last = count if count < k else k - 1
                for q in range(last, pos, -1):
                    vals[i, j, q] = vals[i, j, q - 1]
                    ids[i, j, q] = ids[i, j, q - 1]
                vals[i, j, pos] = v
                ids[i, j, pos] = c
                if count < k:
                    count += 1
