"""Adapters that run pose methods on a BOP dataset and write the result files that
``poseforge eval`` reads.

Every method is a :class:`~pipeline.adapters.registry.MethodEntry` in
:data:`REGISTRY`, run in one of the query modes of :mod:`.queries` (model-based,
reference-based, generated-model, category-level, relative-rotation):

* ``command`` — any external method, in any language or environment (a FoundationPose
  or GenPose++ checkout with its own CUDA stack), driven over a JSON-lines protocol
  (:mod:`.command`). This is how poseforge runs methods without importing their code.
* ``depth-box``, ``model-icp``, ``depth-icp-relative`` — CPU baselines without weights
  (:mod:`.depth_box`, :mod:`.model_icp`, :mod:`.depth_icp_relative`): the floor a
  learned method must beat.
* ``noisy-oracle`` — ground truth perturbed by known noise (:mod:`.oracle`): a sanity
  check of the evaluation stack and the demo, never a method to compare against.

Methods that already wrote BOP results CSVs or poseforge prediction JSONs need no
adapter: ``poseforge eval --results`` imports them directly.
"""
from __future__ import annotations

from .base import PoseMethod, RelativeRotationMethod, run_method
from .queries import QUERY_MODES, ImageQuery, PairQuery, iter_pair_queries, iter_queries
from .registry import REGISTRY, MethodEntry, make_method, method_entry, register, resolve_mode

__all__ = [
    "PoseMethod", "RelativeRotationMethod", "run_method", "QUERY_MODES", "ImageQuery", "PairQuery", "iter_queries",
    "iter_pair_queries", "REGISTRY", "MethodEntry", "make_method", "method_entry", "register", "resolve_mode", "METHODS",
]

register(MethodEntry(
    "command", "pipeline.adapters.command:CommandMethod",
    ("category-level", "model-based", "reference-based", "generated-model", "relative-rotation"),
    "an external method over the JSON-lines protocol (--cmd; --mode says what it is given)",
    lambda a: {"cmd": a.cmd, "timeout_s": a.timeout, "name": a.name},
))
register(MethodEntry(
    "depth-box", "pipeline.adapters.depth_box:DepthBox", ("category-level",),
    "support plane by RANSAC + upright min-area box of the masked depth (category-agnostic IoU floor)",
))
register(MethodEntry(
    "model-icp", "pipeline.adapters.model_icp:ModelICP", ("model-based", "generated-model"),
    "ray-cast model templates + point-to-plane ICP (scale re-estimated on generated models)",
    lambda a: {"n_views": a.templates, **({} if a.verify is None else {"n_verify": a.verify})},
))
register(MethodEntry(
    "depth-icp-relative", "pipeline.adapters.depth_icp_relative:DepthICPRelative",
    ("relative-rotation", "reference-based"),
    "registers two views' partial clouds (relative rotation; one-shot pose from the anchor)",
    lambda a: {"n_views": a.templates},
))
register(MethodEntry(
    "noisy-oracle", "pipeline.adapters.oracle:NoisyOracle",
    ("category-level", "model-based", "reference-based", "generated-model"),
    "ground truth with seeded noise (a sanity check, not a method)",
    lambda a: {"rotation_deg": a.rotation_noise, "translation_m": a.translation_noise, "size_rel": a.size_noise,
               "seed": a.seed},
))

METHODS = tuple(REGISTRY)
