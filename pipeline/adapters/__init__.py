"""Adapters that run pose methods on a BOP dataset and write the result files that
``poseforge eval`` reads.

Every method is a :class:`~pipeline.adapters.base.MethodEntry` in :data:`REGISTRY`
(a :class:`pipeline.core.registry.EntryRegistry`; one :func:`register` line each), run in one of the query modes of :mod:`.queries` (model-based,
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

from ..core.errors import InputError
from ..core.registry import EntryRegistry
from .base import MethodEntry, PoseMethod, RelativeRotationMethod, run_method
from .queries import QUERY_MODES, ImageQuery, PairQuery, iter_pair_queries, iter_queries

__all__ = [
    "PoseMethod", "RelativeRotationMethod", "run_method", "QUERY_MODES", "ImageQuery", "PairQuery", "iter_queries",
    "iter_pair_queries", "REGISTRY", "MethodEntry", "make_method", "method_entry", "register", "resolve_mode", "METHODS",
]

#: Pose methods by name (targets load lazily: listing them imports no method).
REGISTRY: EntryRegistry[MethodEntry] = EntryRegistry("method adapter")


def register(entry: MethodEntry) -> MethodEntry:
    """Add a method; its modes must be known query modes and its name new."""
    bad = [m for m in entry.modes if m not in QUERY_MODES]
    if bad or not entry.modes:
        raise ValueError(f"method {entry.name!r}: unknown query modes {bad}")
    return REGISTRY.add(entry)


def method_entry(name: str) -> MethodEntry:
    """The registry entry of method ``name`` (``InputError`` naming the known ones)."""
    return REGISTRY.entry(name)


def make_method(method: str, **options):
    """Build a method adapter by name (options as documented by each adapter)."""
    return method_entry(method).load()(**options)


def resolve_mode(name: str, mode: str | None) -> str:
    """The query mode a method runs in: ``mode`` if the method supports it (else an
    :class:`InputError` listing the ones it does), or its default."""
    entry = method_entry(name)
    if mode is None:
        return entry.modes[0]
    if mode not in entry.modes:
        raise InputError(f"method {name!r} does not run in query mode {mode!r} (it runs in: {', '.join(entry.modes)})")
    return mode


register(MethodEntry(
    "command", "pipeline.adapters.command:CommandMethod",
    "an external method over the JSON-lines protocol (--cmd; --mode says what it is given)",
    modes=("category-level", "model-based", "reference-based", "generated-model", "relative-rotation"),
))
register(MethodEntry(
    "depth-box", "pipeline.adapters.depth_box:DepthBox",
    "support plane by RANSAC + upright min-area box of the masked depth (category-agnostic IoU floor)",
    modes=("category-level",),
))
register(MethodEntry(
    "model-icp", "pipeline.adapters.model_icp:ModelICP",
    "ray-cast model templates + point-to-plane ICP (scale re-estimated on generated models)",
    modes=("model-based", "generated-model"),
))
register(MethodEntry(
    "depth-icp-relative", "pipeline.adapters.depth_icp_relative:DepthICPRelative",
    "registers two views' partial clouds (relative rotation; one-shot pose from the anchor)",
    modes=("relative-rotation", "reference-based"),
))
register(MethodEntry(
    "noisy-oracle", "pipeline.adapters.oracle:NoisyOracle",
    "ground truth with seeded noise (a sanity check, not a method)",
    modes=("category-level", "model-based", "reference-based", "generated-model"),
))

METHODS = tuple(REGISTRY)
