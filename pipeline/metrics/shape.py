"""Chamfer distance between point sets, in the two conventions papers use."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: ``"pytorch3d"``: squared distances, mean per direction, the two directions summed
#: (``pytorch3d.loss.chamfer_distance`` defaults; unit squared).
#: ``"foundationpose"``: plain L2 distances, mean per direction, the two directions
#: averaged (FoundationPose / many shape-completion papers; unit of the points).
CHAMFER_CONVENTIONS = ("pytorch3d", "foundationpose")
DEFAULT_CHAMFER = "foundationpose"


def chamfer(a, b, convention: str = DEFAULT_CHAMFER) -> float:
    """Chamfer distance between ``a: (n, 3)`` and ``b: (m, 3)`` (nearest neighbours by
    KD-tree). ``convention``: one of :data:`CHAMFER_CONVENTIONS`; the default,
    ``"foundationpose"``, is in the unit of the points (metres for poseforge shapes)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if convention not in CHAMFER_CONVENTIONS:
        raise ValueError(f"unknown Chamfer convention {convention!r} (expected one of {', '.join(CHAMFER_CONVENTIONS)})")
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    d_ab, _ = cKDTree(b).query(a, k=1)
    d_ba, _ = cKDTree(a).query(b, k=1)
    if convention == "pytorch3d":
        return float((d_ab**2).mean() + (d_ba**2).mean())
    return float(0.5 * (d_ab.mean() + d_ba.mean()))
