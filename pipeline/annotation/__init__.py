"""Ground truth: raw frames (:mod:`pipeline.scene.raw_frame`) → BOP ground truth.

(The package keeps its name; elsewhere "annotate" means a manual catalog edit:
``poseforge annotate``, :func:`pipeline.assets.edits.annotate_record`.)

* :func:`frame_ground_truth` — per target instance: pose, amodal / visible masks, BOP
  pixel counts, visib_fract, boxes (:mod:`.gt`).
* :func:`full_silhouette` — the uncut silhouette (BOP's ``px_count_all``).
* :func:`raycast_ground_truth` — depth, ids and amodal depths by ray casting (the
  executor's ``--ground-truth raycast``).
* :func:`sample_shape_points` / :func:`cached_shape_points` — the 2048-point complete
  shape per model, canonical frame, metres.

The dataset writer that uses them is :func:`pipeline.bop.writer.write_benchmark_dataset`.
"""
from ..geometry.silhouette import Silhouette, bbox_of_mask, full_silhouette
from .gt import InstanceGT, frame_ground_truth
from .raycast_gt import raycast_ground_truth
from .shape_points import (
    N_SHAPE_POINTS,
    cached_shape_points,
    farthest_point_sampling,
    sample_shape_points,
)

__all__ = [
    "InstanceGT", "frame_ground_truth", "N_SHAPE_POINTS", "cached_shape_points", "farthest_point_sampling",
    "sample_shape_points", "Silhouette", "bbox_of_mask", "full_silhouette", "raycast_ground_truth",
]
