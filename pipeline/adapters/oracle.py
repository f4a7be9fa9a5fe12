"""The noisy oracle: ground truth with known, seeded noise.

A sanity baseline for the evaluation stack (its errors are known by construction) and
for the demo's tables. It is not a method: it reads the ground truth.
"""
from __future__ import annotations

import numpy as np

from ..core.symmetry import axis_rotation
from ..evaluation.predictions import Prediction


class NoisyOracle:
    """``rotation_deg``: rotation noise — an axis uniform on the sphere, angle
    |N(0, rotation_deg)| degrees; ``translation_m``: per-axis N(0, σ) metres;
    ``size_rel``: per-axis relative size noise N(0, σ); ``miss_rate``: share of instances
    without a prediction; ``seed``: noise is a function of (seed, scene, image, instance)."""

    name = "noisy-oracle"

    def __init__(self, rotation_deg: float = 5.0, translation_m: float = 0.01, size_rel: float = 0.05,
                 miss_rate: float = 0.0, seed: int = 0, sizes_m: dict | None = None):
        self.rotation_deg = float(rotation_deg)
        self.translation_m = float(translation_m)
        self.size_rel = float(size_rel)
        self.miss_rate = float(miss_rate)
        self.seed = int(seed)
        self.sizes_m = sizes_m or {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def _size(self, gt) -> np.ndarray | None:
        if gt.extra.get("size") is not None:
            return np.asarray(gt.extra["size"], dtype=np.float64)
        return self.sizes_m.get(gt.obj_id)

    def predict(self, query) -> list:
        out = []
        asked = {int(i["inst"]) for i in query.instances}  # anchor modes leave the anchor out
        for gt in query.gt:
            if gt.index not in asked:
                continue
            rng = np.random.default_rng([self.seed, query.scene_id, query.im_id, gt.index])
            if rng.random() < self.miss_rate:
                continue
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            angle = np.deg2rad(abs(rng.normal(0.0, self.rotation_deg))) if self.rotation_deg > 0 else 0.0
            R = axis_rotation(axis, angle) @ gt.R
            t = gt.t / 1000.0 + rng.normal(0.0, self.translation_m, size=3) * (self.translation_m > 0)
            size = self._size(gt)
            if size is not None:
                size = size * (1.0 + rng.normal(0.0, self.size_rel, size=3) * (self.size_rel > 0))
            out.append(Prediction(query.scene_id, query.im_id, gt.obj_id, R, t, size=size,
                                  score=float(1.0 - angle / np.pi), inst=gt.index))
        return out
