"""Pending edits: the user's unsaved correction of one model, composed in the viewport.

A :class:`PendingEdit` holds a similarity ``delta`` in the canonical frame (``new
canonical = delta @ old canonical``) plus a new symmetry label; small pure functions
compose rotations, flips, re-centring and scale into it. Nothing touches the disk until
it is saved: :func:`apply_arguments` turns it into the arguments of
:func:`pipeline.assets.edits.apply_edit`, the function ``poseforge annotate`` ends in —
the delta itself, no re-derived up/forward/size.

Frames: every ``delta`` and point set here is in the canonical frame (glTF axes: forward
+x, up +y, metres).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..assets.catalog import Catalog, CatalogRecord
from ..assets.edits import (
    SIZE_MEASURES,
    CatalogEdit,
    EditProvenance,
    ScaleChange,
    parse_rotation,
    recenter,
    rotate_symmetry,
    rotation_matrix,
    scale_to_size,
    similarity_rotation,
    size_measure,
)
from ..core.errors import InputError
from ..core.frames import make_similarity, similarity_scale
from ..core.symmetry import AXES, parse_symmetry

__all__ = [
    "SIZE_MEASURES", "ExemplarMatch", "PendingEdit", "apply_arguments", "apply_delta", "box_of",
    "category_size_target", "exemplar_edit", "flip_forward_delta", "propose_edit", "quarter_turn", "recentre_delta", "rescale_delta", "rotate_delta",
    "size_measure",
]


def quarter_turn(axis: str, quarters: int) -> np.ndarray:
    """Rotation ``(3, 3)`` by ``quarters`` × 90° about canonical ``axis``, with exact
    0/±1 entries (no 1e-17 residue, so four turns give the identity bit for bit)."""
    return rotation_matrix(axis, 90.0 * int(quarters))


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
    return make_similarity(rotation_matrix(axis, degrees)) @ delta


def flip_forward_delta(delta: np.ndarray) -> np.ndarray:
    """Turn the model 180° about up (+y): what faced −x now faces forward (+x)."""
    return rotate_delta(delta, "y", 180.0)


def recentre_delta(delta: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``delta`` followed by the translation that puts the centre of the edited model's
    bounding box (``points (n, 3)`` m, saved canonical frame) at the canonical origin."""
    return recenter(delta, points)


def rescale_delta(delta: np.ndarray, points: np.ndarray, target_m: float, measure: str = "max") -> tuple[np.ndarray, float]:
    """Re-centre, then scale the edited model uniformly about the origin so that its box
    ``measure`` (:data:`SIZE_MEASURES`) equals ``target_m`` metres
    (:func:`pipeline.assets.edits.scale_to_size`, as ``annotate --size``). Returns the new
    ``delta`` and the factor applied."""
    if not target_m > 0:
        raise ValueError(f"target size must be positive, not {target_m!r}")
    return scale_to_size(recentre_delta(delta, points), points, target_m, measure)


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

    What the person did, for the record's ``edits`` log: ``steps``, the quarter / free
    rotations of :meth:`rotate` in ``annotate --rotate`` form (``"z:90"``); ``scale_factor``
    (the product of the factors :meth:`rescale` applied, exact), ``scale_size_m`` and
    ``scale_measure`` (the last size set). A ``delta`` changed otherwise (a free-hand
    viewport transform, a proposal) is logged as the matrix itself.
    """

    delta: np.ndarray = field(default_factory=lambda: np.eye(4))
    symmetry: str | None = None
    scale_method: str | None = None
    accepted: bool = False
    symmetry_frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    steps: list = field(default_factory=list)
    scale_factor: float | None = None
    scale_size_m: float | None = None
    scale_measure: str = "max"

    def __post_init__(self):
        self.delta = np.asarray(self.delta, dtype=np.float64).reshape(4, 4)
        self.symmetry_frame = np.asarray(self.symmetry_frame, dtype=np.float64).reshape(3, 3)
        if self.symmetry is not None:
            self.symmetry = parse_symmetry(self.symmetry).name
        self.steps = [str(s) for s in self.steps]

    # --- the operations of the review UI ------------------------------------------------
    def rotate(self, axis: str, degrees: float) -> None:
        """Rotate the model by ``degrees`` about canonical ``axis`` (:func:`rotate_delta`)."""
        self.delta = rotate_delta(self.delta, axis, degrees)
        self.steps.append(f"{axis}:{float(degrees):g}")

    def flip_forward(self) -> None:
        """Turn the model 180° about up (:func:`flip_forward_delta`)."""
        self.rotate("y", 180.0)

    def recentre(self, points: np.ndarray) -> None:
        """Put the edited model's box centre at the origin (``points (n, 3)`` m, saved frame)."""
        self.delta = recentre_delta(self.delta, points)

    def rescale(self, points: np.ndarray, target_m: float, measure: str = "max", method: str = "manual-size") -> float:
        """Scale the edited model so that its box ``measure`` is ``target_m`` m
        (:func:`rescale_delta`); ``method``: ``"manual-size"`` or ``"category-prior"``.
        Returns the factor applied."""
        before = self.scale()  # tracked, or the delta's own after a free-hand scale
        self.delta, k = rescale_delta(self.delta, points, target_m, measure)
        self.scale_factor = before * k
        self.scale_method, self.scale_size_m, self.scale_measure = method, float(target_m), measure
        return k

    def set_symmetry(self, label) -> None:
        """Set the label as seen now, i.e. in the frame the current ``delta`` shows."""
        self.symmetry = parse_symmetry(label).name
        self.symmetry_frame = self.rotation()

    # --- what it amounts to ---------------------------------------------------------------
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
        return similarity_rotation(self.delta)[0]

    def steps_rotation(self) -> np.ndarray:
        """The rotation ``(3, 3)`` that :attr:`steps` compose (``annotate --rotate`` order)."""
        R = np.eye(3)
        for step in self.steps:
            axis, degrees = parse_rotation(step)
            R = rotation_matrix(axis, degrees) @ R
        return R

    def scale(self) -> float:
        """Uniform scale of ``delta``: the exact product of :meth:`rescale` factors while
        the delta still shows it, else the delta's own (a free-hand viewport scale)."""
        k = similarity_scale(self.delta)
        if self.scale_factor is not None and abs(k - self.scale_factor) <= 1e-9 * self.scale_factor:
            return self.scale_factor
        return k

    def symmetry_new(self, record: CatalogRecord) -> str | None:
        """The label that a save writes: the one set, else the saved label carried along
        a rotation that maps axes onto axes; ``None`` when a free rotation leaves it to be
        detected again on save."""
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
                "scale_method": self.scale_method, "accepted": self.accepted, "steps": list(self.steps),
                "scale_factor": self.scale_factor, "scale_size_m": self.scale_size_m,
                "scale_measure": self.scale_measure}

    @classmethod
    def from_dict(cls, data: dict) -> PendingEdit:
        return cls(delta=np.asarray(data.get("delta", np.eye(4))), symmetry=data.get("symmetry"),
                   scale_method=data.get("scale_method"), accepted=bool(data.get("accepted", False)),
                   symmetry_frame=np.asarray(data.get("symmetry_frame", np.eye(3))), steps=data.get("steps", []),
                   scale_factor=data.get("scale_factor"), scale_size_m=data.get("scale_size_m"),
                   scale_measure=data.get("scale_measure", "max"))


def apply_arguments(record: CatalogRecord, edit: PendingEdit) -> CatalogEdit:
    """The :class:`~pipeline.assets.edits.CatalogEdit` that
    :func:`pipeline.assets.edits.apply_edit` saves ``edit`` of ``record`` with: ``delta``
    as it is; ``symmetry`` the label shown
    (:meth:`PendingEdit.symmetry_new`), always passed so a save confirms it (provenance
    ``manual``), ``None`` only after a free rotation; ``confirm_pose`` — a person looked at
    the frame and saved it, so "accept as is" confirms both; ``provenance`` — the request
    in ``annotate`` vocabulary (``rotate`` steps, or the ``delta`` matrix after a free-hand
    or proposed change; ``symmetry``; ``size`` / ``scale_from_category`` / ``scale``) and
    how the scale was decided. Raises ``ValueError`` for a delta that is no similarity.
    """
    R = edit.rotation()
    request: dict = {}
    if not np.allclose(R, np.eye(3), atol=1e-12):
        if np.allclose(edit.steps_rotation(), R, rtol=0.0, atol=1e-12):
            request["rotate"] = list(edit.steps)
        else:
            request["delta"] = edit.delta.tolist()
    label = edit.symmetry_new(record)
    if label is not None:
        request["symmetry"] = label
    k = edit.scale()
    metres_per_unit = similarity_scale(record.T) * k
    scale = None
    if edit.scale_method is not None and k == edit.scale_factor:  # the delta still shows the sizes set
        scale = ScaleChange(edit.scale_method, metres_per_unit, size_m=edit.scale_size_m, measure=edit.scale_measure)
        if edit.scale_method == "category-prior":
            request["scale_from_category"] = True
        else:
            request["size"] = edit.scale_size_m
            if edit.scale_measure != "max":
                request["size_measure"] = edit.scale_measure
    elif abs(k - 1.0) > 1e-9:  # scaled free-hand in the viewport
        scale = ScaleChange("manual-factor", metres_per_unit)
        request["scale"] = metres_per_unit
    return CatalogEdit(delta=edit.delta, symmetry=label, provenance=EditProvenance(request=request, scale=scale),
                       confirm_pose=True)


# --- proposals and priors for the UI's "propose" and "category prior" buttons -------------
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

    from ..assets.canonicalize import propose_canonical

    path = Catalog(catalog_root).glb_path(record_id)
    try:
        scene = trimesh.load_scene(path, process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise InputError(f"cannot load model: {e}", path) from None
    mesh = scene.to_geometry()
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"model is a {type(mesh).__name__}, not a triangle mesh", path)
    proposal = propose_canonical(mesh, colors="auto", tol=tol)
    edit = PendingEdit(delta=np.asarray(proposal.T, dtype=np.float64))
    edit.set_symmetry(proposal.symmetry)  # the label is in the proposed frame
    return edit


@dataclass(frozen=True)
class ExemplarMatch:
    """"Same frame as the exemplar" for one record (:func:`exemplar_edit`): the pending
    ``edit`` (the rotation onto the nearest reviewed member of its category, that member's
    symmetry label), the ``exemplar`` id, the registration's ``residual`` and
    ``confidence`` (:class:`pipeline.assets.align.Registration`)."""

    edit: PendingEdit
    exemplar: str
    residual: float
    confidence: float


def exemplar_edit(catalog_root: str | Path, record_id: str) -> ExemplarMatch:
    """The frame and label of the nearest reviewed member of the record's category
    (:func:`pipeline.assets.align.best_registration` of the saved canonical models), as a
    pending edit; what ``poseforge align`` would save, left for the person to check and
    save. Raises :class:`InputError` when the category has no other reviewed member."""
    from ..assets.align import (
        ShapeSamples,
        best_registration,
        canonical_mesh,
        category_key,
        exemplars_by_category,
    )
    from ..assets.catalog import CATALOG_FILE

    catalog = Catalog.load(Path(catalog_root))
    record = catalog.get(record_id)
    members = exemplars_by_category(catalog).get(category_key(record.category) or "", [])
    exemplars = [(e, ShapeSamples.of_mesh(canonical_mesh(catalog, e))) for e in members if e.id != record_id]
    if not exemplars:
        raise InputError(f"record {record_id}: no other reviewed member of category {record.category!r} to take the "
                         "frame from (review one first)", catalog.root / CATALOG_FILE)
    exemplar, reg = best_registration(ShapeSamples.of_mesh(canonical_mesh(catalog, record)), exemplars)
    edit = PendingEdit(delta=make_similarity(reg.R))
    edit.set_symmetry(exemplar.symmetry)  # the exemplar's label, in the frame now shown
    return ExemplarMatch(edit=edit, exemplar=exemplar.id, residual=reg.residual, confidence=reg.confidence)


def category_size_target(record: CatalogRecord) -> float | None:
    """Typical largest extent (m) of the record's category from the ingest priors
    (:data:`pipeline.assets.scale.CATEGORY_SIZE_PRIORS`), ``None`` without a prior; use
    with :meth:`PendingEdit.rescale` and ``measure="max"``."""
    from ..assets.scale import category_prior

    return category_prior(record.category)
