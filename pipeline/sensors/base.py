"""The depth-model protocol (:data:`pipeline.sensors.DEPTH_MODELS` holds factories of it)."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DepthModel(Protocol):
    """Turns ground-truth depth into the depth a sensor would measure.

    ``name``: the registry name; ``needs_passes``: raw passes needed beyond ``depth``
    (``("ir",)`` for active stereo, else ``()``).
    """

    name: str
    needs_passes: tuple

    def ir_spec(self, spec):
        """The :class:`pipeline.scene.scene_spec.IRSpec` a planner should add to ``spec`` (a
        :class:`~pipeline.scene.scene_spec.SceneSpec`), or ``None`` when no IR pair is needed."""

    def simulate(self, frame, spec, rng: np.random.Generator) -> np.ndarray:
        """Measured depth ``(h, w) float32`` metres (planar, RGB camera), 0 = invalid.

        ``frame``: a :class:`pipeline.scene.raw_frame.RawFrame` (ground-truth depth ``(h, w)``
        m, the IR pair when the spec has one); ``spec``: its
        :class:`~pipeline.scene.scene_spec.SceneSpec`; ``rng``: seeded by the caller (the
        model draws every random number from it)."""


class DepthModelFactory(Protocol):
    """What :data:`pipeline.sensors.DEPTH_MODELS` holds (a model class): ``profile`` is a
    sensor profile (YAML path, dict, :class:`~pipeline.sensors.profile.SensorProfile`,
    or ``None`` for the default D415 profile; models without one ignore it);
    ``options``: model-specific keywords."""

    def __call__(self, profile=None, **options) -> DepthModel: ...
