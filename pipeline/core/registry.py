"""One small registry pattern for poseforge's extension points (depth models, job
backends, pose methods): a name maps to a factory, named as ``"module:attr"`` so that
listing the names imports none of the implementations (or given as the object itself).

Each kind defines a ``typing.Protocol`` its factories follow (e.g.
:class:`pipeline.sensors.base.DepthModel`, :class:`pipeline.jobs.backends.Backend`,
:class:`pipeline.adapters.base.PoseMethod`) and one :class:`Registry`; adding an
implementation is one new module and one :meth:`Registry.register` call where the kind
registers its built-ins. A kind whose entries carry more than a summary (the pose
methods' query modes) subclasses :class:`Entry` and keeps them in an
:class:`EntryRegistry` of that subclass, filled with :meth:`EntryRegistry.add`.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from .errors import InputError

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """``name``: what a user types; ``target``: ``"package.module:attr"`` or the factory
    itself; ``summary``: one line for ``--help`` and listings."""

    name: str
    target: str | T
    summary: str = ""

    def load(self) -> T:
        """The factory (imports its module the first time a string target is loaded)."""
        if not isinstance(self.target, str):
            return self.target
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


E = TypeVar("E", bound=Entry[Any])


class EntryRegistry(Mapping[str, E]):
    """Name → entry (an :class:`Entry` or a subclass ``E``) of one kind of extension
    (``kind``: the words error messages use, e.g. ``"depth model"``). A read-only
    mapping: ``name in registry``, ``list(registry)`` (names in registration order),
    ``registry[name]``."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, E] = {}

    def add(self, entry: E) -> E:
        """Add an implementation; a name registered twice, or a string target that is not
        ``"module:attr"``, is a ``ValueError`` (a programming error, not user input)."""
        if entry.name in self._entries:
            raise ValueError(f"{self.kind} {entry.name!r} registered twice")
        if isinstance(entry.target, str) and ":" not in entry.target:
            raise ValueError(f"{self.kind} {entry.name!r}: target {entry.target!r} is not 'module:attr'")
        self._entries[entry.name] = entry
        return entry

    def entry(self, name: str) -> E:
        """The entry of ``name``; an unknown name is an :class:`InputError` listing the known ones."""
        try:
            return self._entries[name]
        except KeyError:
            raise InputError(f"unknown {self.kind} {name!r} (known: {', '.join(self._entries)})") from None

    def names(self) -> tuple[str, ...]:
        """Registered names, in registration order (e.g. for argparse ``choices``)."""
        return tuple(self._entries)

    def __getitem__(self, name: str) -> E:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.kind!r}, {list(self._entries)})"


class Registry(EntryRegistry[Entry[T]], Generic[T]):
    """An :class:`EntryRegistry` of plain :class:`Entry` s whose targets are factories ``T``."""

    def register(self, name: str, target: str | T, summary: str = "") -> Entry[T]:
        """Add an implementation (see :meth:`EntryRegistry.add`)."""
        return self.add(Entry(name, target, summary))

    def load(self, name: str) -> T:
        """The factory registered as ``name`` (see :meth:`entry` for unknown names)."""
        return self.entry(name).load()
