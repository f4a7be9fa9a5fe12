"""Which records a review walks through, in which order, and how far it has got.

:func:`is_reviewed` (a person confirmed the frame or the symmetry), :func:`review_confidence`
(how sure the automatic frame is), :class:`RecordFilter` (unreviewed / category / warning,
least confident first) and :class:`Progress`. Pure functions of catalog records.
"""
from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..assets.catalog import CatalogRecord


def is_reviewed(record: CatalogRecord) -> bool:
    """A record counts as reviewed once a person has confirmed its frame or symmetry:
    ``provenance["pose"]`` or ``provenance["symmetry"]`` is ``"manual"``. A save from the
    review UI confirms the frame and the symmetry shown (so "accept as is" counts), and
    ``poseforge annotate`` marks what it edits (``--confirm``: the frame as it is)."""
    prov = record.provenance or {}
    return prov.get("pose") == "manual" or prov.get("symmetry") == "manual"


def warning_kind(warning) -> str:
    """Short kind of one record warning: a dict's ``code``/``kind``, or a string's text
    before the first ``:`` (``"missing-texture: wood.png"`` → ``"missing-texture"``)."""
    if isinstance(warning, dict):
        return str(warning.get("code") or warning.get("kind") or warning.get("message") or "warning")
    text = str(warning)
    return text.split(":", 1)[0].strip() or text


def warning_text(warning) -> str:
    """One record warning as one line: a dict as sorted JSON, anything else as ``str``."""
    return json.dumps(warning, sort_keys=True) if isinstance(warning, dict) else str(warning)


def categories(records: Iterable[CatalogRecord]) -> list[str]:
    """Distinct categories, sorted (records without one are left out)."""
    return sorted({r.category for r in records if r.category})


def warning_kinds(records: Iterable[CatalogRecord]) -> list[str]:
    """Distinct warning kinds (:func:`warning_kind`) over the records, sorted."""
    return sorted({warning_kind(w) for r in records for w in (r.warnings or [])})


def review_confidence(record: CatalogRecord) -> float:
    """How sure the automatic frame of ``record`` is, 0-1: the lower of its
    ``orientation`` ``up_confidence`` and ``forward_confidence`` (written by ingest);
    1 once :func:`is_reviewed`; 0 for records without these figures (catalogs written
    before them), so they are not skipped."""
    if is_reviewed(record):
        return 1.0
    o = record.orientation or {}
    raw = [o.get(k) for k in ("up_confidence", "forward_confidence")]
    values = [float(v) for v in raw if isinstance(v, (int, float)) and np.isfinite(v)]
    return min(values) if values else 0.0


@dataclass(frozen=True)
class RecordFilter:
    """Which records a review session walks through, and in which order; all set
    criteria must hold.

    ``unreviewed``: only records not yet :func:`is_reviewed`; ``category``: exact category
    (case-insensitive); ``warning``: records with a warning whose kind or text contains this
    (case-insensitive), ``"*"`` for any warning at all; ``least_confident_first``: walk in
    order of :func:`review_confidence`, least first (ties in catalog order), so a reviewer
    spends time where the proposer is unsure; ``False``: catalog (``obj_id``) order.
    """

    unreviewed: bool = False
    category: str | None = None
    warning: str | None = None
    least_confident_first: bool = True

    def order(self, records: Iterable[CatalogRecord]) -> list[str]:
        """Ids of the matching ``records`` (in catalog order) in walk order."""
        shown = [r for r in records if self.matches(r)]
        if self.least_confident_first:
            shown = sorted(shown, key=review_confidence)  # stable: ties keep catalog order
        return [r.id for r in shown]

    def matches(self, record: CatalogRecord) -> bool:
        if self.unreviewed and is_reviewed(record):
            return False
        if self.category and (record.category or "").lower() != self.category.lower():
            return False
        if self.warning:
            warnings = record.warnings or []
            if self.warning == "*":
                return bool(warnings)
            needle = self.warning.lower()
            if not any(needle in warning_kind(w).lower() or needle in warning_text(w).lower() for w in warnings):
                return False
        return True

    def describe(self) -> str:
        parts = (["unreviewed"] if self.unreviewed else []) + (
            [f"category {self.category}"] if self.category else []) + (
            ["any warning" if self.warning == "*" else f"warning {self.warning}"] if self.warning else [])
        return ", ".join(parts) or "all models"


@dataclass(frozen=True)
class Progress:
    """Review progress: ``reviewed`` of ``total`` records in the catalog, and the same
    counted over the ``in_filter`` records of the current filter."""

    reviewed: int
    total: int
    in_filter: int
    reviewed_in_filter: int

    @property
    def fraction(self) -> float:
        return self.reviewed / self.total if self.total else 1.0

    def __str__(self) -> str:
        return f"{self.reviewed} / {self.total} reviewed ({self.reviewed_in_filter} / {self.in_filter} in filter)"


def progress(records: Sequence[CatalogRecord], record_filter: RecordFilter = RecordFilter()) -> Progress:
    """:class:`Progress` of ``records`` under ``record_filter``."""
    shown = [r for r in records if record_filter.matches(r)]
    return Progress(
        reviewed=sum(is_reviewed(r) for r in records), total=len(records),
        in_filter=len(shown), reviewed_in_filter=sum(is_reviewed(r) for r in shown),
    )
