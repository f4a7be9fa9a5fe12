"""The ``ideal`` depth model: ground truth, quantized to the output unit."""
from __future__ import annotations

import numpy as np


class IdealDepth:
    """Ground-truth depth quantized to the output unit (``unit_m``, default 1 mm).

    ``profile`` and any other keyword are accepted and ignored (an ideal sensor has no
    profile), so every depth model is built the same way."""

    name = "ideal"
    needs_passes: tuple = ()

    def __init__(self, unit_m: float = 0.001, **_):
        self.unit_m = float(unit_m)

    def ir_spec(self, spec):
        """``None``: the ideal model needs no IR pair."""
        return None

    def simulate(self, frame, spec, rng: np.random.Generator) -> np.ndarray:
        """``frame.depth (h, w)`` m rounded to multiples of ``unit_m``, ``(h, w) float32`` m
        (0 stays 0 = invalid); ``spec`` and ``rng`` are unused."""
        depth = np.asarray(frame.depth, dtype=np.float64)
        return (np.rint(depth / self.unit_m) * self.unit_m).astype(np.float32)
