"""Matching estimates to ground truth.

* :func:`match_bop19` -- BOP19: estimates in descending score order, each matched to
  the not yet matched GT instance with the smallest error among those whose error is
  strictly below the threshold (errors are per-threshold scalars; VSD is run once per
  tau). GT instances below the visibility limit take part (an estimate on them is
  neither a true positive nor steals a valid instance) but never count.
* :func:`assign_nearest` -- category-level: each prediction (by descending score) to the
  nearest unassigned GT instance, no threshold; explicit instance indices win.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def match_bop19(errors: np.ndarray, scores: Sequence[float], threshold: float) -> np.ndarray:
    """GT index matched to each estimate ``(n_est,)`` (-1 = none).

    ``errors: (n_est, n_gt)`` for one image and object (NaN = not computed, never a
    match); ``scores: (n_est,)``; a match needs ``error < threshold``."""
    E = np.asarray(errors, dtype=np.float64)
    n_est = E.shape[0]
    out = np.full(n_est, -1, dtype=np.int64)
    if E.size == 0:
        return out
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    taken = np.zeros(E.shape[1], bool)
    for i in order:
        cand = np.where(~taken & (E[i] < threshold), E[i], np.inf)
        j = int(np.argmin(cand))
        if np.isfinite(cand[j]):
            out[i] = j
            taken[j] = True
    return out


def assign_nearest(dist: np.ndarray, scores: Sequence[float], fixed: Sequence[int | None] | None = None) -> np.ndarray:
    """GT index assigned to each prediction ``(n_pred,)`` (-1 = none).

    ``dist: (n_pred, n_gt)`` (e.g. translation distance); ``fixed``: an explicit GT
    index per prediction or ``None``. Predictions with explicit indices are placed first
    (a second prediction for the same instance stays unassigned), the rest greedily."""
    D = np.asarray(dist, dtype=np.float64)
    n_pred, n_gt = D.shape
    out = np.full(n_pred, -1, dtype=np.int64)
    taken = np.zeros(n_gt, bool)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    if fixed is not None:
        for i in order:
            j = fixed[i]
            if j is not None and 0 <= j < n_gt and not taken[j]:
                out[i] = j
                taken[j] = True
    for i in order:
        if out[i] >= 0 or (fixed is not None and fixed[i] is not None):
            continue
        cand = np.where(taken, np.inf, D[i])
        if n_gt == 0:
            break
        j = int(np.argmin(cand))
        if np.isfinite(cand[j]):
            out[i] = j
            taken[j] = True
    return out
