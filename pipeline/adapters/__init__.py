"""Adapters that run pose methods on a BOP dataset and write prediction files that
``poseforge eval`` reads.

* ``command`` — any external method, in any language or environment (a FoundationPose
  or GenPose++ checkout with its own CUDA stack), driven over a JSON-lines protocol
  (:mod:`.command`). This is how poseforge runs methods without importing their code.
* ``noisy-oracle`` — ground truth perturbed by known noise (:mod:`.oracle`): a sanity
  baseline for the evaluation stack and the demo, never a method to compare against.

Methods that already wrote BOP results CSVs or poseforge prediction JSONs need no
adapter: ``poseforge eval --results`` imports them directly.
"""
from __future__ import annotations

from .base import ImageQuery, iter_queries, run_method  # noqa: F401

METHODS = ("noisy-oracle", "command")


def make_method(method: str, **options):
    """Build a method adapter by name (options as documented by each adapter)."""
    if method == "noisy-oracle":
        from .oracle import NoisyOracle

        return NoisyOracle(**options)
    if method == "command":
        from .command import CommandMethod

        return CommandMethod(**options)
    from ..errors import InputError

    raise InputError(f"unknown method adapter {method!r} (known: {', '.join(METHODS)})")
