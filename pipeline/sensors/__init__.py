"""Depth sensor simulation: the pluggable step that turns ground-truth depth into the
depth a sensor would measure.

Masks and visibility always come from ground truth; a depth model only produces the
*measured* depth, written separately. Models register in :data:`DEPTH_MODELS` and are
built with :func:`get_depth_model`.

Interface of a model (``DepthModel``)::

    model.simulate(frame, spec, rng) -> (h, w) float32 metres, 0 = invalid

``frame`` is a :class:`pipeline.raw_frame.RawFrame` (ground-truth depth, IR pair when
the spec asked for one), ``spec`` its :class:`pipeline.scene_spec.SceneSpec`, ``rng`` a
``numpy.random.Generator`` seeded by the caller. ``model.needs_passes`` lists raw passes
it needs beyond ``depth`` (``"ir"`` for active stereo); ``model.ir_spec(spec)`` may
return the IR section a planner should add to a spec.
"""
from __future__ import annotations

import importlib

import numpy as np

from ..errors import InputError


class IdealDepth:
    """Ground-truth depth quantized to the output unit (``unit_m``, default 1 mm)."""

    name = "ideal"
    needs_passes: tuple = ()

    def __init__(self, unit_m: float = 0.001, **_):
        self.unit_m = float(unit_m)

    def ir_spec(self, spec):
        return None

    def simulate(self, frame, spec, rng: np.random.Generator) -> np.ndarray:
        depth = np.asarray(frame.depth, dtype=np.float64)
        return (np.rint(depth / self.unit_m) * self.unit_m).astype(np.float32)


#: name → "module:Class" (modules under pipeline.sensors), or the class itself.
DEPTH_MODELS = {
    "ideal": IdealDepth,
    "parametric": "pipeline.sensors.parametric:ParametricStereoDepth",
    "active-stereo": "pipeline.sensors.active_stereo:ActiveStereoDepth",
}


def get_depth_model(name: str, profile: str | dict | None = None, **options):
    """Build a depth model by name with a sensor profile (a path to a YAML profile, a
    profile dict, or ``None`` for the default D415 profile)."""
    try:
        target = DEPTH_MODELS[name]
    except KeyError:
        raise InputError(f"unknown depth model {name!r} (known: {', '.join(DEPTH_MODELS)})") from None
    if isinstance(target, str):
        mod, _, cls = target.partition(":")
        target = getattr(importlib.import_module(mod), cls)
    if target is IdealDepth:
        return IdealDepth(**options)
    return target(profile=profile, **options)
