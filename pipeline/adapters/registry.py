"""The method registry: one :class:`MethodEntry` per pose method poseforge can run.

Adding a method is one module (a class following
:class:`~pipeline.adapters.base.PoseMethod` or
:class:`~pipeline.adapters.base.RelativeRotationMethod`) and one :func:`register` call
in :mod:`pipeline.adapters`. Entries name their class as ``"module:Class"`` so that
listing methods imports none of them.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import InputError
from .queries import QUERY_MODES


@dataclass(frozen=True)
class MethodEntry:
    """``name``: what ``--method`` takes; ``target``: ``"pipeline.adapters.x:Class"``;
    ``modes``: the query modes it runs in (first = default); ``summary``: one line for
    ``--help``; ``cli_options``: ``argparse.Namespace → constructor keyword arguments``
    for the options ``poseforge predict`` has for it."""

    name: str
    target: str
    modes: tuple[str, ...]
    summary: str
    cli_options: Callable = field(default=lambda args: {})

    def load(self) -> type:
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


REGISTRY: dict[str, MethodEntry] = {}


def register(entry: MethodEntry) -> MethodEntry:
    """Add a method; its modes must be known query modes and its name new."""
    bad = [m for m in entry.modes if m not in QUERY_MODES]
    if bad or not entry.modes:
        raise ValueError(f"method {entry.name!r}: unknown query modes {bad}")
    if entry.name in REGISTRY:
        raise ValueError(f"method {entry.name!r} registered twice")
    REGISTRY[entry.name] = entry
    return entry


def method_entry(name: str) -> MethodEntry:
    """The registry entry of method ``name`` (``InputError`` naming the known ones)."""
    entry = REGISTRY.get(name)
    if entry is None:
        raise InputError(f"unknown method adapter {name!r} (known: {', '.join(REGISTRY)})")
    return entry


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
