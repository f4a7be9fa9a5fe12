"""The benchmark camera ring of one object, as the review overlay previews it.

No copy of the recipe here: :func:`ring_preview` reads the benchmark template through
the planner's own loader (:func:`pipeline.planning.benchmark.benchmark_recipe`, the shipped
``scene_templates/benchmark.yaml`` via :mod:`pipeline.core.resources`) and asks the planner
for the object's views (:func:`pipeline.planning.benchmark.object_views`), the very call
``poseforge render benchmark`` makes for each object.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import PoseforgeError


class RingUnavailable(PoseforgeError):
    """The planner (or its YAML reader) cannot be imported here, e.g. in a Blender
    extension installed without PyYAML."""


def ring_preview(extents: np.ndarray, diameter_m: float, obj_id: int, template: dict | None = None) -> dict:
    """The camera plan ``poseforge render benchmark`` uses for object ``obj_id`` of box
    ``extents (3,)`` m and bounding ``diameter_m``: the dict of
    :func:`pipeline.planning.cameras.benchmark_views` (``T_object_cam (k, 4, 4)`` OpenCV
    camera → canonical frame, ``positions (n, 3)`` m of all candidates, ``kept_indices``,
    ``distance_m`` ...). ``template``: a loaded (and overridden) benchmark template;
    default: the shipped one. Raises :class:`RingUnavailable` when the planner cannot be
    imported."""
    try:
        from ..planning.benchmark import benchmark_recipe, object_views
    except ImportError as e:
        raise RingUnavailable(f"the camera ring preview needs the benchmark planner, which cannot be imported here ({e}); "
                              "install PyYAML into Blender's Python") from None
    return object_views(benchmark_recipe(template), np.asarray(extents, dtype=np.float64), float(diameter_m), int(obj_id))
