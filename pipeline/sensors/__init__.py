"""Depth sensor simulation: the pluggable step that turns ground-truth depth into the
depth a sensor would measure.

Masks and visibility always come from ground truth; a depth model only produces the
*measured* depth, written separately. Models follow
:class:`~pipeline.sensors.base.DepthModel`::

    model.simulate(frame, spec, rng) -> (h, w) float32 metres, 0 = invalid

``frame`` is a :class:`pipeline.scene.raw_frame.RawFrame` (ground-truth depth, IR pair when
the spec asked for one), ``spec`` its :class:`pipeline.scene.scene_spec.SceneSpec`, ``rng`` a
``numpy.random.Generator`` seeded by the caller. ``model.needs_passes`` lists raw passes
it needs beyond ``depth`` (``"ir"`` for active stereo); ``model.ir_spec(spec)`` may
return the IR section a planner should add to a spec.

Models register in :data:`DEPTH_MODELS` (a :class:`pipeline.core.registry.Registry`) and are
built with :func:`get_depth_model`. Adding one is a module with a class whose
constructor follows :class:`~pipeline.sensors.base.DepthModelFactory` and one
``DEPTH_MODELS.register`` line below.
"""
from __future__ import annotations

from ..core.registry import Registry
from .base import DepthModel, DepthModelFactory
from .ideal import IdealDepth

__all__ = ["DEPTH_MODELS", "DepthModel", "DepthModelFactory", "IdealDepth", "get_depth_model"]

#: Depth models by name (targets load lazily: listing them imports no model).
DEPTH_MODELS: Registry[DepthModelFactory] = Registry("depth model")
DEPTH_MODELS.register("ideal", "pipeline.sensors.ideal:IdealDepth", "ground truth quantized to 1 mm")
DEPTH_MODELS.register("parametric", "pipeline.sensors.parametric:ParametricStereoDepth",
                      "numpy model of a D4xx-like stereo camera (noise, shadows, edges; no extra render)")
DEPTH_MODELS.register("active-stereo", "pipeline.sensors.active_stereo:ActiveStereoDepth",
                      "rendered IR pair with a dot pattern, matched by SGBM")


def get_depth_model(name: str, profile: str | dict | None = None, **options) -> DepthModel:
    """Build a depth model by name (a key of :data:`DEPTH_MODELS`; unknown names are an
    :class:`~pipeline.core.errors.InputError`) with a sensor profile (a path to a YAML
    profile, a profile dict, or ``None`` for the default D415 profile; ``ideal`` ignores
    it) and model-specific ``options``."""
    return DEPTH_MODELS.load(name)(profile=profile, **options)
