"""From per-instance errors to the numbers papers print: recalls, AR, AUC, accuracies.

Every comparison treats NaN (a missing or failed estimate) as a failure.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: BOP19 correctness thresholds (exact decimals; ``np.arange(0.05, 0.51, 0.05)`` as in
#: bop_toolkit gives 0.30000000000000004 for the sixth, which only matters for errors of
#: exactly 0.3).
MSSD_THRESHOLDS = np.round(np.arange(1, 11) * 0.05, 10)  # × object diameter
MSPD_THRESHOLDS = np.arange(1, 11) * 5.0  # px at 640 px image width
VSD_THRESHOLDS = np.round(np.arange(1, 11) * 0.05, 10)

AUC_CONVENTIONS = ("foundationpose", "voc")
DEFAULT_AUC = "foundationpose"


def recalls(errors, thresholds, n_targets: int | None = None, strict: bool = True) -> np.ndarray:
    """Recall ``(len(thresholds),)``: the fraction of ``n_targets`` (default: the number of
    errors) whose error is ``< threshold`` (``<=`` when ``strict`` is False). ``errors``
    ``(n,)`` of matched or all targets; NaN never counts."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    th = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    n = len(e) if n_targets is None else int(n_targets)
    if n == 0:
        return np.zeros(len(th))
    hits = (e[None, :] < th[:, None]) if strict else (e[None, :] <= th[:, None])
    return hits.sum(axis=1) / n


def average_recall(errors, thresholds, n_targets: int | None = None) -> float:
    """Mean of :func:`recalls` over ``thresholds`` (BOP's AR_MSSD / AR_MSPD; for VSD pass
    the flattened errors of every tau, see :func:`ar_vsd`)."""
    return float(recalls(errors, thresholds, n_targets).mean())


def ar_vsd(errors_per_tau, thresholds=VSD_THRESHOLDS, n_targets: int | None = None) -> float:
    """AR_VSD: mean recall over every (tau, threshold) pair. ``errors_per_tau:
    (n, n_taus)`` VSD errors of ``n`` targets (NaN or 1 for unmatched)."""
    E = np.asarray(errors_per_tau, dtype=np.float64)
    return float(np.mean([recalls(E[:, i], thresholds, n_targets) for i in range(E.shape[1])]))


def ar_bop19(ar_vsd_value: float, ar_mssd_value: float, ar_mspd_value: float) -> float:
    """BOP19 AR = (AR_VSD + AR_MSSD + AR_MSPD) / 3."""
    return float((ar_vsd_value + ar_mssd_value + ar_mspd_value) / 3.0)


def auc(errors, max_value: float = 0.1, convention: str = DEFAULT_AUC) -> float:
    """Area under the accuracy-threshold curve up to ``max_value``, normalized to [0, 1].

    ``errors (n,)`` (e.g. ADD-S in metres; NaN = failure, counted in ``n``). Accuracy at
    ``x`` is the fraction of errors ``<= x``.

    * ``"foundationpose"`` (default; FoundationPose, BundleSDF): trapezoid rule on 101
      equally spaced thresholds ``0 .. max_value``.
    * ``"voc"`` (PoseCNN / DenseFusion YCB-Video toolkit ``VOCap``): exact area of the
      step curve whose value on each interval between sorted errors is the accuracy at
      its right end (first index of a group of ties), errors above ``max_value`` dropped.
    """
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    n = len(e)
    if n == 0:
        return 0.0
    if convention == "foundationpose":
        x = np.linspace(0.0, max_value, 101)
        acc = (np.sort(np.where(np.isnan(e), np.inf, e))[None, :] <= x[:, None]).sum(axis=1) / n
        return float(np.trapz(acc, x) / max_value)
    if convention == "voc":
        kept = np.sort(e[np.isfinite(e) & (e <= max_value)])
        if len(kept) == 0:
            return 0.0
        rec = np.concatenate([[0.0], kept, [max_value]])
        prec = np.concatenate([[0.0], np.arange(1, len(kept) + 1) / n, [len(kept) / n]])
        change = np.nonzero(rec[1:] != rec[:-1])[0] + 1
        return float(np.sum((rec[change] - rec[change - 1]) * prec[change]) / max_value)
    raise ValueError(f"unknown AUC convention {convention!r} (expected one of {', '.join(AUC_CONVENTIONS)})")


def success_rate(values, threshold: float, strict: bool = False) -> float:
    """Fraction of ``values (n,)`` (e.g. IoU) with ``value >= threshold`` (ObjaversePose's
    definition) or ``> threshold`` when ``strict``. NaN never succeeds; NaN (undefined) for ``n = 0``."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(v) == 0:
        return float("nan")
    return float(np.mean(v > threshold if strict else v >= threshold))


def accuracy_below(errors, threshold: float) -> float:
    """Fraction of ``errors (n,)`` strictly below ``threshold`` (Acc@15° / Acc@30°, as
    RelPose++ and 3DAHV report); NaN is a failure."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if len(e) == 0:
        return float("nan")
    return float(np.mean(e < threshold))


def per_category_mean(values: Sequence[float], categories: Sequence[str]) -> tuple[float, dict]:
    """Average of per-category means: ``(mean over categories, {category: mean})``.

    Computing a statistic per category first and then averaging (as RelPose++ / 3DAHV do
    for Acc@15° / 30°) keeps large categories from dominating."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    cats = np.asarray(list(categories))
    out = {}
    for c in sorted(set(cats.tolist())):
        out[c] = float(np.mean(v[cats == c]))
    return (float(np.mean(list(out.values()))) if out else float("nan")), out
