"""Point-set sampling shared by camera planning and shape annotation.

:func:`farthest_point_indices` thins candidate camera directions
(:mod:`pipeline.planning.cameras`) and surface samples (the 2048-point complete shape,
:mod:`pipeline.annotation.shape_points`); it lives below both packages so neither
imports the other.
"""
from __future__ import annotations

import numpy as np


def farthest_point_indices(points: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices ``(k,)`` of a farthest-point subset of ``points (n, d)`` (greedy, ties to
    the lowest index). Distances in float32 with preallocated buffers: ~20x faster than
    the naive loop, and still deterministic."""
    P = np.asarray(points, dtype=np.float32)
    k = min(int(k), len(P))
    cols = [np.ascontiguousarray(P[:, a]) for a in range(P.shape[1])]
    idx = np.empty(k, dtype=np.int64)
    d2 = np.full(len(P), np.inf, dtype=np.float32)
    acc = np.empty(len(P), dtype=np.float32)
    tmp = np.empty(len(P), dtype=np.float32)
    j = int(start)
    for i in range(k):
        idx[i] = j
        acc.fill(0.0)
        for c in cols:
            np.subtract(c, c[j], out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            acc += tmp
        np.minimum(d2, acc, out=d2)
        j = int(np.argmax(d2))
    return idx
