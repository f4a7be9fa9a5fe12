"""Review sessions over a catalog: the pure logic behind the Blender review UI.

The Blender side (``blender_addon/ui``) only reads properties, calls these functions and
draws; everything that can be decided without Blender is decided here and tested headless:

* **filtering, order and progress** — :class:`RecordFilter` (unreviewed, by category, by
  warning; least confident first, :func:`review_confidence`), :func:`is_reviewed`,
  :class:`Progress`;
* **pending edits** — :class:`PendingEdit` holds the user's unsaved correction of one model
  as a similarity ``delta`` in the canonical frame (``new canonical = delta @ old canonical``)
  plus a new symmetry label; pure functions compose rotations, flips, re-centring and scale
  into it. Nothing touches the disk until :meth:`ReviewSession.save`;
* **on-disk change detection** — :class:`DiskState` fingerprints a record and its model
  files when the model is loaded; :meth:`ReviewSession.save` refuses to overwrite a model
  whose fingerprint changed since (another ``annotate``, a re-``ingest``, a second Blender);
* **overlay geometry** — :func:`overlay_geometry` builds, as plain arrays in Blender axes,
  what the viewport overlay draws: the canonical axes, the bounding box with its size, the
  symmetry axes with a glyph per order, and the ObjaversePose camera ring.

Frames: every ``delta`` and point set here is in the canonical frame (glTF axes: forward +x,
up +y, metres); only :func:`overlay_geometry` converts to Blender axes (z up) at the end.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .assets.catalog import CATALOG_FILE, Catalog, CatalogRecord
from .errors import InputError, PoseforgeError
from .frames import gltf_to_blender_points, similarity_scale
from .io_utils import sha256_file
from .symmetry import AXES, axis_rotation, parse_symmetry

#: Files of a catalog model whose change on disk blocks an unforced save.
MODEL_FILES = ("model.glb", "model.ply")


# --------------------------------------------------------------------------------------
# Filtering and progress
# --------------------------------------------------------------------------------------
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


def _warning_text(warning) -> str:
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
    values = [o.get(k) for k in ("up_confidence", "forward_confidence")]
    values = [float(v) for v in values if isinstance(v, (int, float)) and np.isfinite(v)]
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
            if not any(needle in warning_kind(w).lower() or needle in _warning_text(w).lower() for w in warnings):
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


# --------------------------------------------------------------------------------------
# Pending edits (pure frame edits on a similarity delta)
# --------------------------------------------------------------------------------------
def quarter_turn(axis: str, quarters: int) -> np.ndarray:
    """Rotation ``(3, 3)`` by ``quarters`` × 90° about canonical ``axis``, with exact
    0/±1 entries (no 1e-17 residue, so four turns give the identity bit for bit)."""
    return np.rint(axis_rotation(axis, quarters * np.pi / 2.0))


def _about_origin(M3: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = M3
    return T


def apply_delta(delta: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` m of the saved canonical model → where ``delta (4, 4)`` puts them."""
    points = np.asarray(points, dtype=np.float64)
    return points @ delta[:3, :3].T + delta[:3, 3]


def box_of(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box of ``points (n, 3)``: ``centre (3,)``, ``extents (3,)`` (same unit)."""
    points = np.asarray(points, dtype=np.float64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (lo + hi) / 2.0, hi - lo


def rotate_delta(delta: np.ndarray, axis: str, degrees: float) -> np.ndarray:
    """``delta (4, 4)`` followed by a rotation of the model by ``degrees`` about canonical
    ``axis`` through the canonical origin. Multiples of 90° are exact."""
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, not {axis!r}")
    q = degrees / 90.0
    R = quarter_turn(axis, int(round(q))) if abs(q - round(q)) < 1e-12 else axis_rotation(axis, np.radians(degrees))
    return _about_origin(R) @ delta


def flip_forward_delta(delta: np.ndarray) -> np.ndarray:
    """Turn the model 180° about up (+y): what faced −x now faces forward (+x)."""
    return rotate_delta(delta, "y", 180.0)


def recentre_delta(delta: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``delta`` followed by the translation that puts the centre of the edited model's
    bounding box (``points (n, 3)`` m, saved canonical frame) at the canonical origin."""
    centre, _ = box_of(apply_delta(delta, points))
    T = np.eye(4)
    T[:3, 3] = -centre
    return T @ delta


#: Size measures a typed metric size can refer to.
SIZE_MEASURES = ("max", "diagonal", "height")


def size_measure(extents: np.ndarray, measure: str) -> float:
    """One number for a box ``extents (3,)``: its longest side (``max``), its ``diagonal``,
    or its ``height`` (canonical up, y)."""
    extents = np.asarray(extents, dtype=np.float64)
    if measure == "max":
        return float(extents.max())
    if measure == "diagonal":
        return float(np.linalg.norm(extents))
    if measure == "height":
        return float(extents[1])
    raise ValueError(f"size measure must be one of {SIZE_MEASURES}, not {measure!r}")


def rescale_delta(delta: np.ndarray, points: np.ndarray, target_m: float, measure: str = "max") -> tuple[np.ndarray, float]:
    """Re-centre, then scale the edited model uniformly about the origin so that its box
    ``measure`` equals ``target_m`` metres. Returns the new ``delta`` and the factor applied."""
    if not target_m > 0:
        raise ValueError(f"target size must be positive, not {target_m!r}")
    delta = recentre_delta(delta, points)
    _, extents = box_of(apply_delta(delta, points))
    current = size_measure(extents, measure)
    if not current > 0:
        raise ValueError("the model has zero size along that measure")
    factor = target_m / current
    return _about_origin(np.eye(3) * factor) @ delta, factor


@dataclass
class PendingEdit:
    """An unsaved correction of one record.

    ``delta (4, 4)``: similarity in the canonical frame applied on top of the saved
    ``T_canonical`` (``T_new = delta @ T_old``); ``symmetry``: a label the user set, or
    ``None`` (the saved label, carried along the rotation); ``symmetry_frame (3, 3)``: the
    rotation of ``delta`` when that label was set, so that later rotations carry it too;
    ``scale_method``: how a scale change was decided (``"manual-size"``,
    ``"category-prior"``), ``None`` when the scale was not touched; ``accepted``: "accept
    as is" (a save then confirms the record without changes).
    """

    delta: np.ndarray = field(default_factory=lambda: np.eye(4))
    symmetry: str | None = None
    scale_method: str | None = None
    accepted: bool = False
    symmetry_frame: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        self.delta = np.asarray(self.delta, dtype=np.float64).reshape(4, 4)
        self.symmetry_frame = np.asarray(self.symmetry_frame, dtype=np.float64).reshape(3, 3)
        if self.symmetry is not None:
            self.symmetry = parse_symmetry(self.symmetry).name

    def set_symmetry(self, label) -> None:
        """Set the label as seen now, i.e. in the frame the current ``delta`` shows."""
        self.symmetry = parse_symmetry(label).name
        self.symmetry_frame = self.rotation()

    @property
    def changes_pose(self) -> bool:
        return not np.allclose(self.delta, np.eye(4), atol=1e-12)

    @property
    def is_empty(self) -> bool:
        return not (self.changes_pose or self.symmetry is not None or self.accepted)

    def T_new(self, record: CatalogRecord) -> np.ndarray:
        """The record's ``T_canonical (4, 4)`` once this edit is saved."""
        return self.delta @ record.T

    def rotation(self) -> np.ndarray:
        """The rotation ``(3, 3)`` of ``delta``; raises ``ValueError`` for a mirror or a
        non-uniform scale (a viewport edit that is not a similarity)."""
        M = self.delta[:3, :3]
        if np.linalg.det(M) <= 0:
            raise ValueError("the model is mirrored (negative scale); only rotations, moves and uniform scale are edits")
        R = M / similarity_scale(self.delta)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError("the model is scaled non-uniformly; only rotations, moves and uniform scale are edits")
        return R

    def symmetry_new(self, record: CatalogRecord) -> str | None:
        """The label that a save writes: the one set, else the saved label carried along
        a rotation that maps axes onto axes; ``None`` when a free rotation leaves it to be
        detected again on save."""
        from .assets.edits import rotate_symmetry

        if self.symmetry is not None:
            label, R_since = self.symmetry, self.rotation() @ self.symmetry_frame.T
        else:
            label, R_since = record.symmetry, self.rotation()
        mapped = rotate_symmetry(label, np.where(np.abs(R_since - np.round(R_since)) < 1e-6, np.round(R_since), R_since))
        return None if mapped is None else mapped.name

    def describe(self, record: CatalogRecord) -> list[str]:
        """Short human lines of what this edit changes."""
        out = []
        if self.changes_pose:
            R = self.delta[:3, :3] / similarity_scale(self.delta)
            angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
            move = float(np.linalg.norm(self.delta[:3, 3]))
            s = similarity_scale(self.delta)
            bits = ([f"rotated {angle:.0f}°"] if angle > 1e-6 else []) + (
                [f"moved {move * 1000:.1f} mm"] if move > 1e-9 else []) + (
                [f"scaled ×{s:.4g}"] if abs(s - 1) > 1e-9 else [])
            out.append("pose: " + ", ".join(bits))
        saved = parse_symmetry(record.symmetry).name
        try:
            new = self.symmetry_new(record)
        except ValueError as e:
            return out + [f"cannot be saved: {e}"]
        if new is None:
            out.append("symmetry: re-detected on save (free rotation)")
        elif new != saved:
            out.append(f"symmetry: {saved} → {new}")
        if self.accepted and not out:
            out.append("accepted as is")
        return out

    def to_dict(self) -> dict:
        return {"delta": self.delta.tolist(), "symmetry": self.symmetry, "symmetry_frame": self.symmetry_frame.tolist(),
                "scale_method": self.scale_method, "accepted": self.accepted}

    @classmethod
    def from_dict(cls, data: dict) -> PendingEdit:
        return cls(delta=np.asarray(data.get("delta", np.eye(4))), symmetry=data.get("symmetry"),
                   scale_method=data.get("scale_method"), accepted=bool(data.get("accepted", False)),
                   symmetry_frame=np.asarray(data.get("symmetry_frame", np.eye(3))))


# --------------------------------------------------------------------------------------
# On-disk change detection
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------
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
    def save(self, record_id: str, points: np.ndarray | None = None, force: bool = False,
             annotate: Callable[..., CatalogRecord] | None = None) -> CatalogRecord:
        """Write the pending edit of ``record_id`` through ``annotate`` (default
        :func:`pipeline.assets.edits.annotate_record`, the code ``poseforge annotate``
        runs) and forget it.

        ``points (n, 3)`` m of the saved canonical model let a scale be saved as a size
        (see :func:`annotate_kwargs`). Raises :class:`ChangedOnDiskError` when the record
        or its model files changed since loading, unless ``force``.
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
            kwargs = annotate_kwargs(record, edit, points)
        except ValueError as e:
            raise InputError(f"record {record_id}: {e}", self.root / CATALOG_FILE) from None
        if annotate is None:
            from .assets.edits import annotate_record as annotate
        saved = annotate(self.root, record_id, **kwargs)
        self.discard(record_id)
        self.catalog = Catalog.load(self.root)
        self.loaded[record_id] = disk_state(self.root, record_id)
        return saved if saved is not None else self.catalog.get(record_id)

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


def annotate_kwargs(record: CatalogRecord, edit: PendingEdit, points: np.ndarray | None = None) -> dict:
    """Keyword arguments of :func:`pipeline.assets.edits.annotate_record` that reproduce a
    pending edit (``points (n, 3)`` m: the saved canonical model, to state a scale as a size).

    * rotation → ``up`` / ``forward``: the rows of ``R`` are the current-frame directions
      that become +x and +y, which ``annotate_record`` turns back into exactly ``R``;
    * translation → nothing: ``annotate_record`` always re-centres on the box centre;
    * scale ``k`` → ``scale_from_category`` (when set from the prior), else ``size`` (the
      new longest side, with ``points``) or the absolute ``scale`` factor;
    * symmetry → the label shown (:meth:`PendingEdit.symmetry_new`), always passed, so a
      save confirms it (provenance ``manual``); omitted only after a free rotation;
    * ``confirm_pose`` — a person looked at the frame and saved it: pose provenance
      ``manual`` too (so "accept as is" confirms both).
    """
    R = edit.rotation()
    # a free-hand turn that lands on a quarter turn (float32 in Blender) is that quarter turn
    R = np.where(np.abs(R - np.round(R)) < 1e-6, np.round(R), R)
    kwargs: dict = {}
    if not np.allclose(R, np.eye(3), atol=1e-12):
        kwargs["up"], kwargs["forward"] = R[1].copy(), R[0].copy()
    k = similarity_scale(edit.delta)
    if abs(k - 1.0) > 1e-9:
        if edit.scale_method == "category-prior":
            kwargs["scale_from_category"] = True
        elif points is not None and len(points):
            kwargs["size"] = float(k * np.ptp(np.asarray(points, dtype=np.float64) @ R.T, axis=0).max())
        else:
            kwargs["scale"] = float(k * similarity_scale(record.T))
    label = edit.symmetry_new(record)
    if label is not None:
        kwargs["symmetry"] = label
    kwargs["confirm_pose"] = True
    return kwargs


# --------------------------------------------------------------------------------------
# Overlay geometry (drawn by blender_addon/ui/overlay.py with gpu/blf)
# --------------------------------------------------------------------------------------
#: RGBA per overlay layer (canonical x/y/z follow Blender's red/green/blue axis colours).
OVERLAY_COLORS = {
    "axis_x": (0.95, 0.25, 0.25, 1.0),
    "axis_y": (0.35, 0.85, 0.25, 1.0),
    "axis_z": (0.3, 0.5, 1.0, 1.0),
    "bbox": (1.0, 0.85, 0.2, 1.0),
    "symmetry": (0.95, 0.4, 0.95, 1.0),
    "ring": (0.3, 0.9, 0.9, 1.0),
    "candidates": (0.3, 0.9, 0.9, 0.35),
}
#: Glyph of each symmetry order: a 2-fold axis is an ellipse (lens), a 4-fold one a
#: square, a continuous one a circle (the crystallographic symbols).
ORDER_GLYPHS = {"half": "ellipse", "quarter": "square", "any": "circle"}
ORDER_TEXT = {"half": "C2", "quarter": "C4", "any": "C∞"}
AXIS_LABELS = {"x": "+x forward", "y": "+y up", "z": "+z"}
_E = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


@dataclass
class OverlayGeometry:
    """Everything the review overlay draws, in Blender world axes (z up), metres.

    ``segments``: layer → ``(n, 2, 3)`` line segments; ``points``: layer → ``(n, 3)``;
    ``labels``: ``[(layer, position (3,), text)]``; ``colors``: layer → RGBA.
    """

    segments: dict
    points: dict
    labels: list
    colors: dict = field(default_factory=lambda: dict(OVERLAY_COLORS))


def _arrow(tip_dir: np.ndarray, side_dir: np.ndarray, length: float) -> np.ndarray:
    """Shaft plus a two-stroke head: ``(3, 2, 3)``."""
    tip = tip_dir * length
    back = tip - tip_dir * 0.08 * length
    return np.array([[np.zeros(3), tip], [tip, back + side_dir * 0.04 * length], [tip, back - side_dir * 0.04 * length]])


def axes_segments(length: float) -> dict:
    """Canonical axes from the origin, ``length`` m, with arrow heads: layer → ``(3, 2, 3)``."""
    side = {"x": _E["y"], "y": _E["x"], "z": _E["y"]}
    return {f"axis_{a}": _arrow(_E[a], side[a], length) for a in AXES}


def box_segments(extents: np.ndarray, centre: np.ndarray = np.zeros(3)) -> np.ndarray:
    """The 12 edges ``(12, 2, 3)`` of an axis-aligned box of ``extents (3,)`` about ``centre``."""
    h = np.asarray(extents, dtype=np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(corners[i] != corners[j]) == 1]
    pts = corners * h + np.asarray(centre, dtype=np.float64)
    return np.array([[pts[i], pts[j]] for i, j in edges])


def _loop(points: np.ndarray) -> np.ndarray:
    return np.stack([points, np.roll(points, -1, axis=0)], axis=1)


def glyph_segments(order: str, centre: np.ndarray, u: np.ndarray, v: np.ndarray, radius: float) -> np.ndarray:
    """Closed glyph for a symmetry ``order`` (:data:`ORDER_GLYPHS`) in the plane spanned by
    unit vectors ``u``, ``v`` at ``centre``: ``(n, 2, 3)``."""
    shape = ORDER_GLYPHS[order]
    if shape == "square":
        t = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * radius * 0.75
    else:
        ang = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        t = np.stack([np.cos(ang), np.sin(ang) * (0.45 if shape == "ellipse" else 1.0)], axis=1) * radius
    return _loop(centre + t[:, :1] * u + t[:, 1:] * v)


def symmetry_segments(symmetry, extents: np.ndarray) -> tuple[np.ndarray, list]:
    """Dashed symmetry axes through the origin, reaching past the box, each with the glyph
    of its order at the + end. Returns segments ``(n, 2, 3)`` and labels (canonical frame)."""
    extents = np.asarray(extents, dtype=np.float64)
    if symmetry is None:  # a free rotation: the label is detected again on save
        return np.zeros((0, 2, 3)), [("symmetry", np.zeros(3), "symmetry: detected again on save")]
    sym = parse_symmetry(symmetry)
    scale = float(extents.max())
    segs, labels = [], []
    for a in AXES:
        order = sym.axes[a]
        if order == "none":
            continue
        i = AXES.index(a)
        reach = extents[i] / 2.0 + 0.25 * scale
        ends = np.linspace(-reach, reach, 16)  # 15 intervals, every other drawn: a dashed line
        segs.extend([[_E[a] * ends[k], _E[a] * ends[k + 1]] for k in range(0, 15, 2)])
        u, v = (_E[b] for b in AXES if b != a)
        tip = _E[a] * reach
        segs.extend(glyph_segments(order, tip, u, v, 0.1 * scale))
        labels.append(("symmetry", tip + _E[a] * 0.05 * scale, f"{ORDER_TEXT[order]} about {a}"))
    if not labels:
        labels.append(("symmetry", np.array([0.0, 0.0, 0.0]), "no symmetry"))
    return np.array(segs).reshape(-1, 2, 3), labels


def camera_segments(T_obj_cam: np.ndarray, size: float) -> np.ndarray:
    """Small frusta ``(k * 9, 2, 3)`` of OpenCV cameras ``T_obj_cam (k, 4, 4)`` (camera →
    canonical frame): four rays from the centre, the image rectangle at depth ``size``, and
    a tick on the image's top edge (−y of the camera) so the roll is visible."""
    segs = []
    for T in np.asarray(T_obj_cam, dtype=np.float64).reshape(-1, 4, 4):
        c, x, y, z = T[:3, 3], T[:3, 0], T[:3, 1], T[:3, 2]
        corners = [c + size * (z + sx * 0.5 * x + sy * 0.375 * y) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        segs.extend([[c, k] for k in corners])
        segs.extend(_loop(np.array(corners)))
        top = c + size * (z - 0.375 * y)
        segs.append([top, top - size * 0.2 * y])
    return np.array(segs).reshape(-1, 2, 3)


def size_text(extents: np.ndarray) -> str:
    """``"0.120 × 0.080 × 0.050 m (x × y × z)"`` for ``extents (3,)`` m."""
    return " × ".join(f"{v:.3f}" for v in np.asarray(extents, dtype=np.float64)) + " m (x × y × z)"


def overlay_geometry(
    extents: np.ndarray,
    symmetry="none",
    camera_poses: np.ndarray | None = None,
    candidate_positions: np.ndarray | None = None,
    box_centre: np.ndarray = np.zeros(3),
) -> OverlayGeometry:
    """What the review overlay draws for a model of box ``extents (3,)`` m (canonical
    axes, box centred at ``box_centre``, the origin after a save) with ``symmetry``.

    ``camera_poses (k, 4, 4)``: the kept benchmark views as ``T_obj_cam`` (OpenCV camera →
    canonical frame), drawn as frusta numbered 1..k; ``candidate_positions (m, 3)``: all
    candidate camera centres, drawn as points. The axes are 0.9 × the longest side long
    (at least 5 cm), so they reach out of the box and stay readable. Everything is built
    in the canonical frame and converted to Blender axes once, here.
    """
    extents = np.asarray(extents, dtype=np.float64).reshape(3)
    scale = max(float(extents.max()), 1e-6)
    length = max(0.9 * scale, 0.05)
    segments = axes_segments(length)
    labels = [(f"axis_{a}", _E[a] * length * 1.08, AXIS_LABELS[a]) for a in AXES]
    segments["bbox"] = box_segments(extents, box_centre)
    top_corner = np.asarray(box_centre, dtype=np.float64) + extents / 2.0
    labels.append(("bbox", top_corner, size_text(extents)))
    segments["symmetry"], sym_labels = symmetry_segments(symmetry, extents)
    labels.extend(sym_labels)
    points = {}
    if camera_poses is not None and len(camera_poses):
        poses = np.asarray(camera_poses, dtype=np.float64).reshape(-1, 4, 4)
        distance = float(np.median(np.linalg.norm(poses[:, :3, 3], axis=1)))
        segments["ring"] = camera_segments(poses, 0.12 * distance)
        labels.extend(("ring", T[:3, 3] - T[:3, 2] * 0.04 * distance, str(k + 1)) for k, T in enumerate(poses))
    if candidate_positions is not None and len(candidate_positions):
        points["candidates"] = np.asarray(candidate_positions, dtype=np.float64).reshape(-1, 3)
    # canonical (glTF axes) → Blender axes, once
    segments = {k: gltf_to_blender_points(v.reshape(-1, 3)).reshape(-1, 2, 3) for k, v in segments.items() if len(v)}
    points = {k: gltf_to_blender_points(v) for k, v in points.items()}
    labels = [(layer, gltf_to_blender_points(np.asarray(p).reshape(1, 3))[0], text) for layer, p, text in labels]
    return OverlayGeometry(segments=segments, points=points, labels=labels)


# --------------------------------------------------------------------------------------
# Proposals and priors for the UI's "propose" and "category prior" buttons
# --------------------------------------------------------------------------------------
def propose_edit(catalog_root: str | Path, record_id: str, tol: float = 0.01) -> PendingEdit:
    """Rerun :func:`pipeline.assets.canonicalize.propose_canonical` on the record's saved
    canonical model (``model.glb``, its textures refine the symmetry as at ingest) and
    return it as a pending edit: ``delta`` = the proposal's rigid transform (the scale is
    kept), ``symmetry`` = the proposed label.

    The saved model rather than the source file is used: it is always there (sources may
    live on another machine), loads without Blender whatever the source format, and the
    proposal is invariant to the rigid pose it starts from.
    """
    import trimesh

    from .assets.canonicalize import propose_canonical

    path = Catalog(catalog_root).glb_path(record_id)
    try:
        loaded = trimesh.load(path, force="scene", process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise InputError(f"cannot load model: {e}", path) from None
    mesh = loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded
    proposal = propose_canonical(mesh, colors="auto", tol=tol)
    edit = PendingEdit(delta=np.asarray(proposal.T, dtype=np.float64))
    edit.set_symmetry(proposal.symmetry)  # the label is in the proposed frame
    return edit


def category_size_target(record: CatalogRecord) -> float | None:
    """Typical largest extent (m) of the record's category from the ingest priors
    (:data:`pipeline.assets.scale.CATEGORY_SIZE_PRIORS`), ``None`` without a prior; use
    with :func:`rescale_delta` and ``measure="max"``."""
    from .assets.scale import category_prior

    return category_prior(record.category)


#: The benchmark recipe's camera and view defaults (``scene_templates/benchmark.yaml``),
#: used when the template or its YAML reader is not available (the installed extension).
RING_DEFAULTS = {"seed": 0, "camera": {"resolution": [640, 480], "hfov_deg": 60.0},
                 "views": {"n_candidates": 500, "n_views": 20, "elevation_band": [15.0, 75.0], "fill": 0.6,
                           "min_distance_m": 0.5}}


def _ring_recipe(use_planner: bool = True) -> tuple:
    """``(views section, K (3, 3), width, height, seed -> per-object seed)`` from the
    benchmark planner and its template, or from :data:`RING_DEFAULTS` when the planner
    cannot be imported (the installed extension has no YAML reader or template)."""
    try:
        if not use_planner:
            raise ImportError("planner not used")
        from .planning.benchmark import camera_intrinsics, derive_rng, load_template

        tpl = load_template()
    except (ImportError, InputError):
        tpl = RING_DEFAULTS
        width, height = tpl["camera"]["resolution"]
        f = (width / 2.0) / np.tan(np.radians(tpl["camera"]["hfov_deg"]) / 2.0)

        def camera_intrinsics(_):
            return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]), width, height

        def derive_rng(seed, *keys):  # the planner's seed derivation (a test keeps them equal)
            return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *[int(k) for k in keys]]))
    K, width, height = camera_intrinsics(tpl["camera"])
    return tpl["views"], K, width, height, lambda obj_id: int(derive_rng(int(tpl["seed"]), int(obj_id), 0).integers(2**31))


def ring_preview(extents: np.ndarray, diameter_m: float, obj_id: int, use_planner: bool = True) -> dict:
    """The camera plan ``poseforge render benchmark`` uses for object ``obj_id`` (the
    template's camera, 500 candidates, 20 kept views, the per-object seed), from
    :func:`pipeline.planning.cameras.benchmark_views`; ``extents (3,)`` m."""
    from .planning.cameras import benchmark_views

    views, K, width, height, object_seed = _ring_recipe(use_planner)
    return benchmark_views(np.asarray(extents, dtype=np.float64), float(diameter_m), K, width, height,
                           n_candidates=int(views["n_candidates"]), n_views=int(views["n_views"]),
                           elevation_band=tuple(views["elevation_band"]), fill=float(views["fill"]),
                           seed=object_seed(obj_id), min_distance_m=float(views.get("min_distance_m") or 0.0))


# --------------------------------------------------------------------------------------
# What the panel shows
# --------------------------------------------------------------------------------------
def panel_summary(session: ReviewSession, check_disk: bool = False, shown_delta: np.ndarray | None = None) -> dict:
    """Plain data for the sidebar panel of ``session``'s current record.

    Keys: ``position`` ("3 / 40"), ``progress`` (:class:`Progress`), ``filter`` (text),
    ``record`` (id or ``None``), ``category``, ``symmetry`` (saved label), ``pending``
    (lines of the unsaved edit), ``dirty`` (bool), ``dirty_count`` (records with unsaved
    edits), ``size`` (saved extents text), ``scale`` (method), ``provenance`` (text),
    ``warnings`` (list of str), ``reviewed`` (bool), ``changed_on_disk`` (file names;
    only computed when ``check_disk``). ``shown_delta (4, 4)``: the edit the viewport
    shows now (the model object may have been moved by hand since the last operator).
    """
    index, count = session.position()
    out = {"position": f"{index} / {count}", "progress": session.progress(), "filter": session.filter.describe(),
           "record": session.current_id, "dirty_count": len(session.dirty_ids())}
    record = session.current
    if record is None:
        return out
    edit = session.pending.get(record.id, PendingEdit())
    if shown_delta is not None:
        edit = PendingEdit(delta=shown_delta, symmetry=edit.symmetry, scale_method=edit.scale_method,
                           accepted=edit.accepted, symmetry_frame=edit.symmetry_frame)
    prov = record.provenance or {}
    out.update({
        "category": record.category or "—",
        "symmetry": parse_symmetry(record.symmetry).name,
        "pending": edit.describe(record),
        "dirty": not edit.is_empty,
        "size": size_text(record.size),
        "scale": str((record.scale or {}).get("method", "?")),
        "provenance": ", ".join(f"{k} {v}" for k, v in prov.items()),
        "warnings": [_warning_text(w) for w in (record.warnings or [])],
        "reviewed": is_reviewed(record),
        "changed_on_disk": session.changed_on_disk(record.id) if check_disk else [],
    })
    return out
