"""A review session over a catalog, and the on-disk change detection that guards its saves.

:class:`DiskState` fingerprints a record and its model files when the model is loaded;
:meth:`ReviewSession.save` refuses to overwrite a model whose fingerprint changed since
(another ``annotate``, a re-``ingest``, a second Blender). :class:`ReviewSession` walks
the records of a :class:`~.filters.RecordFilter`, keeps one :class:`~.pending.PendingEdit`
per record and saves through :func:`pipeline.assets.edits.apply_edit`.
:func:`panel_summary` is what the sidebar panel shows.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..assets.catalog import CATALOG_FILE, Catalog, CatalogRecord
from ..assets.edits import apply_edit
from ..core.errors import InputError, PoseforgeError
from ..core.io_utils import sha256_file
from ..core.symmetry import parse_symmetry
from .filters import Progress, RecordFilter, is_reviewed, progress, review_confidence, warning_text
from .overlay import size_text
from .pending import PendingEdit, apply_arguments

if TYPE_CHECKING:  # align (and its scipy) is imported when a category is aligned
    from ..assets.align import AlignReport

#: Files of a catalog model whose change on disk blocks an unforced save.
MODEL_FILES = ("model.glb", "model.ply")


def record_digest(record: CatalogRecord) -> str:
    """sha256 of a record's JSON form (sorted keys): equal iff the record is unchanged."""
    text = json.dumps(record.to_dict(), sort_keys=True, default=lambda o: np.asarray(o).tolist())
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class DiskState:
    """Fingerprint of one catalog model on disk: its record and its model files
    (``None`` for a missing file)."""

    record: str | None
    files: tuple  # ((name, sha256 or None), ...)

    def changed(self, other: DiskState) -> list[str]:
        """Names (``catalog.json``, ``model.glb`` ...) that differ between two states."""
        out = [CATALOG_FILE] if self.record != other.record else []
        mine, theirs = dict(self.files), dict(other.files)
        return out + [name for name in MODEL_FILES if mine.get(name) != theirs.get(name)]


#: (path, inode, size, mtime_ns) → sha256: a file is hashed again only when its stat changes
_HASHES: dict = {}


def _file_sha256(path: Path) -> str | None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)  # atomic replaces change the inode
    if key not in _HASHES:
        if len(_HASHES) > 4096:
            _HASHES.clear()
        _HASHES[key] = sha256_file(path)
    return _HASHES[key]


_DIGESTS: dict = {}


def _record_digests(catalog_root: Path) -> dict:
    """record id → :func:`record_digest` for the whole ``catalog.json``, re-parsed only
    when the file's stat changes (the panel checks on redraws)."""
    path = Path(catalog_root) / CATALOG_FILE
    try:
        st = path.stat()
    except FileNotFoundError:
        return {}
    key = (str(path), st.st_ino, st.st_size, st.st_mtime_ns)
    if _DIGESTS.get("key") != key:
        catalog = Catalog.load(catalog_root)
        _DIGESTS.update(key=key, digests={rid: record_digest(r) for rid, r in catalog.records.items()})
    return _DIGESTS["digests"]


def disk_state(catalog_root: str | Path, record_id: str) -> DiskState:
    """Current :class:`DiskState` of ``record_id``; ``catalog.json`` is re-read and the
    model files re-hashed only when their inode, size or modification time changed."""
    model_dir = Catalog(catalog_root).model_dir(record_id)
    files = tuple((name, _file_sha256(model_dir / name)) for name in MODEL_FILES)
    return DiskState(record=_record_digests(Path(catalog_root)).get(record_id), files=files)


class ChangedOnDiskError(PoseforgeError):
    """A save would overwrite a model that changed on disk since it was loaded."""


@dataclass(frozen=True)
class CategoryAccept:
    """What :meth:`ReviewSession.accept_category` did: ids ``saved`` and ids ``skipped``
    (id → why)."""

    saved: list[str]
    skipped: dict[str, str]



class ReviewSession:
    """A walk through the records of one catalog that match a :class:`RecordFilter`.

    The walk order (``order``) is fixed when the filter is set, so saving a record that
    then no longer matches (e.g. under ``unreviewed``) does not shift next/previous;
    :meth:`set_filter` recomputes it. Pending edits are kept per record across
    next/previous and are written only by :meth:`save`.
    """

    def __init__(self, catalog_root: str | Path, record_filter: RecordFilter = RecordFilter()):
        self.root = Path(catalog_root)
        self.catalog = Catalog.load(self.root)
        self.filter = record_filter
        self.pending: dict[str, PendingEdit] = {}
        self.loaded: dict[str, DiskState] = {}
        self.order: list[str] = []
        self.index = 0
        self.set_filter(record_filter)

    # --- walking ------------------------------------------------------------------
    def set_filter(self, record_filter: RecordFilter) -> None:
        """Recompute the walk order; stay on the current record if it still matches."""
        current = self.current_id if self.order else None
        self.filter = record_filter
        self.order = record_filter.order(self.catalog)
        self.index = self.order.index(current) if current in self.order else 0

    @property
    def current_id(self) -> str | None:
        return self.order[self.index] if self.order else None

    @property
    def current(self) -> CatalogRecord | None:
        rid = self.current_id
        return None if rid is None else self.catalog.records.get(rid)

    def step(self, offset: int) -> str | None:
        """Move ``offset`` records along the walk (clamped at both ends); the new id."""
        if self.order:
            self.index = int(np.clip(self.index + offset, 0, len(self.order) - 1))
        return self.current_id

    def goto(self, record_id: str) -> str:
        self.catalog.get(record_id)  # a clear error for an unknown id
        if record_id not in self.order:
            self.order.append(record_id)  # visiting outside the filter keeps it reachable
        self.index = self.order.index(record_id)
        return record_id

    def position(self) -> tuple[int, int]:
        """(1-based index of the current record, number of records in the walk)."""
        return (self.index + 1 if self.order else 0), len(self.order)

    def progress(self) -> Progress:
        return progress(list(self.catalog), self.filter)

    # --- loading and editing --------------------------------------------------------
    def mark_loaded(self, record_id: str) -> DiskState:
        """Remember what is on disk now, when the model is loaded for display. A record
        with pending edits keeps the state of its first load, so a change on disk made
        while it was being edited is still caught."""
        if record_id not in self.loaded or record_id not in self.dirty_ids():
            self.loaded[record_id] = disk_state(self.root, record_id)
        return self.loaded[record_id]

    def edit(self, record_id: str) -> PendingEdit:
        """The pending edit of ``record_id`` (created empty on first use)."""
        return self.pending.setdefault(record_id, PendingEdit())

    def update(self, record_id: str, fn: Callable[[PendingEdit], None]) -> PendingEdit:
        edit = self.edit(record_id)
        fn(edit)
        return edit

    def dirty_ids(self) -> list[str]:
        """Records with unsaved edits, in catalog order."""
        return [r.id for r in self.catalog if r.id in self.pending and not self.pending[r.id].is_empty]

    def is_dirty(self, record_id: str) -> bool:
        return record_id in self.pending and not self.pending[record_id].is_empty

    def discard(self, record_id: str) -> None:
        self.pending.pop(record_id, None)

    def changed_on_disk(self, record_id: str) -> list[str]:
        """Files of ``record_id`` that changed since :meth:`mark_loaded` (empty if none or
        if the model was never loaded)."""
        if record_id not in self.loaded:
            return []
        return self.loaded[record_id].changed(disk_state(self.root, record_id))

    def reload(self, record_id: str) -> CatalogRecord:
        """Drop the pending edit and take the record as it is on disk now."""
        self.discard(record_id)
        self.catalog = Catalog.load(self.root)
        self.loaded[record_id] = disk_state(self.root, record_id)
        return self.catalog.get(record_id)

    # --- saving ---------------------------------------------------------------------
    def save(self, record_id: str, force: bool = False,
             apply: Callable[..., CatalogRecord] | None = None) -> CatalogRecord:
        """Write the pending edit of ``record_id`` through ``apply`` (default
        :func:`pipeline.assets.edits.apply_edit`, the code ``poseforge annotate`` ends in;
        arguments from :func:`~.pending.apply_arguments`) and forget it.

        Raises :class:`ChangedOnDiskError` when the record or its model files changed
        since loading, unless ``force``; :class:`InputError` for an edit that is no
        similarity (mirrored or sheared in the viewport).
        """
        record = self.catalog.get(record_id)
        changed = self.changed_on_disk(record_id)
        if changed and not force:
            raise ChangedOnDiskError(
                f"{', '.join(changed)} changed on disk since the model was loaded; reload it "
                "(losing the unsaved edit) or save anyway (force: the edit is applied on top)",
                self.catalog.model_dir(record_id) if changed != [CATALOG_FILE] else self.root / CATALOG_FILE)
        edit = self.edit(record_id)
        try:
            arguments = apply_arguments(record, edit)
        except ValueError as e:
            raise InputError(f"record {record_id}: {e}", self.root / CATALOG_FILE) from None
        saved = (apply or apply_edit)(self.root, record_id, arguments.delta, symmetry=arguments.symmetry,
                                      provenance=arguments.provenance, confirm_pose=arguments.confirm_pose)
        self.discard(record_id)
        self.catalog = Catalog.load(self.root)
        self.loaded[record_id] = disk_state(self.root, record_id)
        return saved if saved is not None else self.catalog.get(record_id)

    # --- a whole category -------------------------------------------------------------
    def category_ids(self, category: str) -> list[str]:
        """Records of ``category`` (case-insensitive), in catalog order."""
        return [r.id for r in self.catalog if (r.category or "").lower() == category.lower()]

    def align_category(self, category: str) -> AlignReport:
        """``poseforge align`` on the category's records
        (:func:`pipeline.assets.align.align_catalog`), except those with unsaved edits here
        (an edit is relative to the frame it was made on: they are reported ``skipped``);
        then the walk is sorted again by the new confidences and starts again at its
        first (least confident) record."""
        from ..assets.align import AlignResult, align_catalog

        dirty = set(self.dirty_ids())
        ids = [rid for rid in self.category_ids(category) if rid not in dirty]
        report = align_catalog(self.root, ids=ids)
        report.results += [AlignResult(rid, "skipped", category, reason="unsaved edits in the review")
                           for rid in self.category_ids(category) if rid in dirty]
        self.catalog = Catalog.load(self.root)
        for result in report.results:  # our own writes are no change on disk to warn about
            if result.status == "aligned" and result.record_id in self.loaded:
                self.loaded[result.record_id] = disk_state(self.root, result.record_id)
        self.set_filter(self.filter)
        self.index = 0
        return report

    def accept_category(self, category: str, apply: Callable[..., CatalogRecord] | None = None) -> CategoryAccept:
        """Save every unreviewed record of ``category`` as a person's review: its unsaved
        edit if it has one, else its frame and label as they are ("accept"). A record that
        changed on disk since it was loaded, or cannot be saved, is left as it is and
        listed in ``skipped`` with the reason; the rest go on."""
        saved, skipped = [], {}
        for rid in self.category_ids(category):
            if is_reviewed(self.catalog.get(rid)):
                continue
            self.edit(rid).accepted = True
            try:
                self.save(rid, apply=apply)
                saved.append(rid)
            except PoseforgeError as e:
                skipped[rid] = str(e)
        return CategoryAccept(saved=saved, skipped=skipped)

    # --- persistence (the UI autosaves this in the extension's user folder) ----------
    def to_dict(self) -> dict:
        return {
            "catalog": str(self.root),
            "filter": {"unreviewed": self.filter.unreviewed, "category": self.filter.category,
                       "warning": self.filter.warning, "least_confident_first": self.filter.least_confident_first},
            "current": self.current_id,
            "pending": {rid: e.to_dict() for rid, e in self.pending.items() if not e.is_empty},
            "loaded": {rid: {"record": s.record, "files": [list(f) for f in s.files]}
                       for rid, s in self.loaded.items() if rid in self.pending},
        }

    @classmethod
    def from_dict(cls, data: dict) -> ReviewSession:
        session = cls(data["catalog"], RecordFilter(**data.get("filter", {})))
        for rid, e in data.get("pending", {}).items():
            if rid in session.catalog.records:
                session.pending[rid] = PendingEdit.from_dict(e)
        for rid, s in data.get("loaded", {}).items():
            session.loaded[rid] = DiskState(record=s["record"], files=tuple(tuple(f) for f in s["files"]))
        if data.get("current") in session.catalog.records:
            session.goto(data["current"])
        return session


#: :class:`PanelSummary` fields that describe the current record (absent without one).
_RECORD_FIELDS = ("category", "symmetry", "pending", "dirty", "size", "scale", "provenance", "warnings",
                  "reviewed", "changed_on_disk", "confidence", "frame")


@dataclass(frozen=True)
class PanelSummary:
    """What the sidebar panel shows (:func:`panel_summary`). All text is display text.

    ``position`` ("3 / 40"), ``progress``, ``filter`` (the filter described), ``record``
    (current id, ``None`` when no record matches) and ``dirty_count`` (records with
    unsaved edits) are always set; the rest describe the current record: ``category``,
    ``symmetry`` (saved label), ``pending`` (lines of the unsaved edit), ``dirty``,
    ``size`` (saved extents), ``scale`` (method), ``provenance``, ``warnings``,
    ``reviewed``, ``changed_on_disk`` (file names; empty unless checked), ``confidence``
    (:func:`~.filters.review_confidence`, the walk's order) and ``frame`` (where the
    frame comes from: ``"aligned to <exemplar> (residual r)"``, ``"stability"`` ...).
    """

    position: str
    progress: Progress
    filter: str
    record: str | None
    dirty_count: int
    category: str = ""
    symmetry: str = ""
    pending: list[str] = field(default_factory=list)
    dirty: bool = False
    size: str = ""
    scale: str = ""
    provenance: str = ""
    warnings: list[str] = field(default_factory=list)
    reviewed: bool = False
    changed_on_disk: list[str] = field(default_factory=list)
    confidence: str = ""
    frame: str = ""

    def to_dict(self) -> dict:
        """The summary as a dict; without a current record only its first five keys."""
        out = {"position": self.position, "progress": self.progress, "filter": self.filter, "record": self.record,
               "dirty_count": self.dirty_count}
        if self.record is not None:
            out.update({name: getattr(self, name) for name in _RECORD_FIELDS})
        return out


def panel_summary(session: ReviewSession, check_disk: bool = False,
                  shown_delta: np.ndarray | None = None) -> PanelSummary:
    """The sidebar panel's data for ``session``'s current record. ``check_disk``: also
    list the record's files changed on disk since loading. ``shown_delta (4, 4)``: the
    edit the viewport shows now (the model object may have been moved by hand since the
    last operator)."""
    index, count = session.position()
    summary = PanelSummary(position=f"{index} / {count}", progress=session.progress(),
                           filter=session.filter.describe(), record=session.current_id,
                           dirty_count=len(session.dirty_ids()))
    record = session.current
    if record is None:
        return summary
    edit = session.pending.get(record.id, PendingEdit())
    if shown_delta is not None:
        edit = PendingEdit(delta=shown_delta, symmetry=edit.symmetry, scale_method=edit.scale_method,
                           accepted=edit.accepted, symmetry_frame=edit.symmetry_frame)
    prov = record.provenance or {}
    return replace(
        summary,
        category=record.category or "—",
        symmetry=parse_symmetry(record.symmetry).name,
        pending=edit.describe(record),
        dirty=not edit.is_empty,
        size=size_text(record.size),
        scale=str((record.scale or {}).get("method", "?")),
        provenance=", ".join(f"{k} {v}" for k, v in prov.items()),
        warnings=[warning_text(w) for w in (record.warnings or [])],
        reviewed=is_reviewed(record),
        changed_on_disk=session.changed_on_disk(record.id) if check_disk else [],
        confidence=f"{review_confidence(record):.2f}",
        frame=frame_text(record),
    )


def frame_text(record: CatalogRecord) -> str:
    """Where the record's frame comes from, as the panel says it."""
    o = record.orientation or {}
    source = str(o.get("up_source") or (record.provenance or {}).get("pose", "?"))
    if o.get("exemplar"):
        residual = o.get("residual")
        return f"{source} to {o['exemplar']}" + (f" (residual {residual:.3f})" if isinstance(residual, (int, float)) else "")
    return source
