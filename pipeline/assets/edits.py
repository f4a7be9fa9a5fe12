"""Manual corrections of a catalog record's canonical frame, scale and symmetry.

One edit model: an edit is a **similarity delta** ``(4, 4)`` in the record's current
canonical frame (metres; ``new canonical = delta @ old canonical``), a **symmetry** label
in the new frame (or ``None``: carried along the rotation) and an :class:`EditProvenance`
(what the person asked for and how a scale was decided). :func:`apply_edit` applies one
to a record: it rewrites the model files and saves the record with provenance ``manual``
for what was edited. Both front ends build such an edit and call :func:`apply_edit`:

* ``poseforge annotate`` states edits as flags; :func:`edit_from_request` turns them into
  a delta (:func:`annotate_record` is that conversion plus :func:`apply_edit`);
* the Blender review UI composes the delta directly (:mod:`pipeline.review.pending`).

Directions in a request are named **in the record's current canonical frame** (what the
user sees when the model is loaded as it is): ``up="z"`` means "the object's real up is
the current +z axis". Accepted forms: ``"x"``, ``"+x"``, ``"-z"`` or three numbers
``"0,0.7,0.7"``. A request composes, in this order: rotations (``up``/``forward``, then
each ``rotate`` step, then ``flip_forward``), then scale.

:func:`apply_edit` keeps the delta's rotation and uniform scale and always re-centres on
the bounding-box centre (the canonical origin), so a delta's translation is not kept.
The model files are transformed by the resulting ``E`` (the source file is not needed);
``T_canonical`` becomes ``E @ T_canonical``. An edit never changes the object's symmetry
group, only its axes: a rotation by multiples of 90° maps the label exactly (``y-cone``
under ``rotate x:90`` is ``z-cone``); after any other rotation an automatic label is
detected again.
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..core.errors import InputError
from ..core.frames import make_similarity, similarity_scale
from ..core.symmetry import AXES, Symmetry, SymmetryError, axis_rotation, parse_symmetry
from .catalog import CATALOG_FILE, Catalog, CatalogRecord
from .scale import category_prior

#: Provenance of what a person set or confirmed.
MANUAL = "manual"
_UNIT = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
Direction = str | Sequence[float] | np.ndarray


# --- pure frame edits ---------------------------------------------------------------
def parse_direction(value: Direction) -> np.ndarray:
    """``"x"``, ``"+y"``, ``"-z"``, ``"0,0,1"`` or 3 numbers → unit vector ``(3,)``."""
    if isinstance(value, str):
        text = value.strip().lower()
        sign = -1.0 if text.startswith("-") else 1.0
        name = text.lstrip("+-")
        if name in _UNIT:
            return sign * _UNIT[name]
        try:
            value = [float(v) for v in text.replace(" ", "").split(",")]
        except ValueError:
            raise ValueError(f"cannot read direction {value!r} (use x, -y, +z or three numbers 'a,b,c')") from None
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise ValueError(f"direction must be 3 finite numbers, not all zero: {value!r}")
    return v / np.linalg.norm(v)


def parse_rotation(step: str | tuple) -> tuple[str, float]:
    """``"x:90"`` / ``("x", 90)`` → (axis, degrees)."""
    if isinstance(step, str):
        axis, sep, deg = step.partition(":")
        if not sep:
            raise ValueError(f"rotation {step!r}: expected AXIS:DEGREES, e.g. x:90")
        step = (axis, deg)
    axis, deg = step
    axis = str(axis).strip().lower()
    if axis not in AXES:
        raise ValueError(f"rotation axis {axis!r}: expected x, y or z")
    try:
        return axis, float(deg)
    except ValueError:
        raise ValueError(f"rotation angle {deg!r}: expected degrees") from None


def rotation_matrix(axis: str, degrees: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``degrees`` about canonical ``axis`` (right-handed); exact
    for multiples of 90°."""
    R = axis_rotation(axis, np.deg2rad(degrees))
    return np.where(np.abs(R - np.round(R)) < 1e-12, np.round(R), R)


def frame_from_up_forward(up: Direction, forward: Direction | None = None) -> np.ndarray:
    """Rotation ``R (3, 3)`` taking direction ``up`` to +y and ``forward`` to +x (both in
    the current frame). ``forward`` is made orthogonal to ``up``; without it, ``R`` is the
    smallest rotation taking ``up`` to +y (a 180° turn about x when ``up`` is -y)."""
    u = parse_direction(up)
    if forward is None:
        y = _UNIT["y"]
        axis = np.cross(u, y)
        s, c = np.linalg.norm(axis), float(np.dot(u, y))
        if s < 1e-12:
            R = np.eye(3) if c > 0 else rotation_matrix("x", 180.0)
        else:
            R = axis_rotation(axis / s, np.arctan2(s, c))
        return np.where(np.abs(R - np.round(R)) < 1e-12, np.round(R), R)
    f = parse_direction(forward)
    f = f - np.dot(f, u) * u
    if np.linalg.norm(f) < 1e-6:
        raise ValueError("forward is parallel to up")
    f /= np.linalg.norm(f)
    return np.vstack([f, u, np.cross(f, u)])


def recenter(E: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``E`` followed by the translation putting the bounding-box centre of
    ``trimesh.transform_points(points, E)`` at the origin."""
    p = trimesh.transform_points(np.asarray(points, dtype=np.float64), E)
    centre = (p.max(axis=0) + p.min(axis=0)) / 2.0
    return make_similarity(t=-centre) @ E


def is_signed_permutation(R: np.ndarray, atol: float = 1e-9) -> bool:
    R = np.asarray(R, dtype=np.float64)
    return bool(np.allclose(R, np.round(R), atol=atol) and np.allclose(np.abs(np.round(R)).sum(axis=0), 1))


def rotate_symmetry(label, R: np.ndarray) -> Symmetry | None:
    """The symmetry of an object expressed in a frame rotated by ``R (3, 3)`` (new =
    ``R @ old``), or ``None`` when ``R`` does not map axes onto axes."""
    sym = parse_symmetry(label)
    if not is_signed_permutation(R):
        return None
    Ri = np.round(np.asarray(R)).astype(int)
    new = {}
    for j, new_axis in enumerate(AXES):
        i = int(np.flatnonzero(Ri[j])[0])
        new[new_axis] = sym.axes[AXES[i]]
    return Symmetry.from_axes(new)


#: Size measures a metric size can refer to.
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


def linear_part(E: np.ndarray) -> np.ndarray:
    """``E (4, 4)`` without its translation: rotation and scale about the origin."""
    out = np.array(E, dtype=np.float64).reshape(4, 4)
    out[:3, 3] = 0.0
    return out


def scale_to_size(E: np.ndarray, points: np.ndarray, target_m: float, measure: str = "max") -> tuple[np.ndarray, float]:
    """``E (4, 4)`` followed by the uniform scale ``k`` about the origin after which the box
    of the edited model has ``measure`` (:data:`SIZE_MEASURES`) ``target_m`` metres.

    points: ``(n, 3)`` m, the current canonical model; the box is measured on
    ``linear_part(E)`` (a translation does not change the size). Returns ``(k E, k)``.
    The one place a size becomes a scale, for ``annotate --size`` and the review UI alike.
    """
    if not target_m > 0:
        raise ValueError(f"target size must be positive, not {target_m!r}")
    current = size_measure(np.ptp(trimesh.transform_points(np.asarray(points, dtype=np.float64), linear_part(E)), axis=0),
                           measure)
    if not current > 0:
        raise ValueError("the model has zero size along that measure")
    k = float(target_m) / current
    return make_similarity(scale=k) @ np.asarray(E, dtype=np.float64), k


def similarity_rotation(delta: np.ndarray) -> tuple[np.ndarray, float]:
    """``(R (3, 3), scale)`` of a similarity ``delta (4, 4)``; ``ValueError`` for a mirror,
    a non-uniform scale, a shear or a projective bottom row."""
    delta = np.asarray(delta, dtype=np.float64)
    if delta.shape != (4, 4) or not np.all(np.isfinite(delta)):
        raise ValueError("the edit must be a finite 4x4 matrix")
    if not np.array_equal(delta[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("the edit's last row must be 0 0 0 1")
    M = delta[:3, :3]
    if np.linalg.det(M) <= 0:
        raise ValueError("the model is mirrored (negative scale); only rotations, moves and uniform scale are edits")
    k = similarity_scale(delta)
    R = M / k
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError("the model is scaled non-uniformly; only rotations, moves and uniform scale are edits")
    return R, k


@dataclass(frozen=True)
class ScaleChange:
    """How the scale of an edit was decided: the record's new ``scale`` entry.

    method: ``"manual-factor"`` (metres per source unit given), ``"manual-size"`` (a
    size given) or ``"category-prior"`` (the category's typical size); metres_per_unit:
    the absolute scale after the edit (``scale["factor"]``), which must agree with the
    delta's scale times the record's; size_m: the size the model was scaled to (m),
    for the size methods; measure: what ``size_m`` measures (:data:`SIZE_MEASURES`).
    """

    method: str
    metres_per_unit: float
    size_m: float | None = None
    measure: str = "max"

    def entry(self) -> dict:
        out = {"factor": float(self.metres_per_unit), "method": self.method}
        if self.size_m is not None:
            out["size_m"] = float(self.size_m)
        if self.measure != "max":
            out["measure"] = self.measure
        return out


@dataclass(frozen=True)
class EditProvenance:
    """Where an edit comes from, recorded with it.

    request: the edit as the person stated it (``{"rotate": ["x:90"], "size": 0.3}``),
    appended to the record's ``edits`` log for audit; scale: how a scale change was
    decided (``None``: the delta's scale, if any, is a factor set by hand).

    by: who decided the frame and the label: :data:`MANUAL` (a person: ``annotate``, the
    review UI) or ``"aligned"`` (``poseforge align``: a reviewed exemplar's frame, see
    :mod:`pipeline.assets.align`); the provenance of what the edit sets. An edit by anyone
    but a person always sets the pose (even an unchanged one). orientation: the record's
    new ``orientation`` when the edit sets the pose (``None``: a person's, confidence 1).
    warnings: lines added to the record's warnings; earlier warnings of the kinds in
    replaces_warnings (the text before the first ``:``) are dropped first.
    """

    request: dict = field(default_factory=dict)
    scale: ScaleChange | None = None
    by: str = "manual"
    orientation: dict | None = None
    warnings: tuple[str, ...] = ()
    replaces_warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class CatalogEdit:
    """One edit of a catalog record, as :func:`apply_edit` takes it; what both front ends
    build (:func:`edit_from_request` for ``poseforge annotate``,
    :func:`pipeline.review.apply_arguments` for the review UI).

    ``delta``: ``(4, 4) float64`` similarity in the record's current canonical frame
    (metres); ``symmetry``: label in the new frame, or ``None`` (carried along the
    rotation, else detected again); ``provenance``: the request and how a scale was
    decided; ``confirm_pose``: a person checked the canonical frame.
    """

    delta: np.ndarray
    symmetry: str | None = None
    provenance: EditProvenance = field(default_factory=EditProvenance)
    confirm_pose: bool = False


def model_points(catalog: Catalog, record_id: str) -> np.ndarray:
    """Vertices ``(n, 3)`` m of the record's canonical ``model.glb`` (parts joined)."""
    from .export import load_glb_parts
    from .loading import join_parts

    return join_parts(load_glb_parts(_model_glb(catalog, catalog.get(record_id)))).vertices


def _model_glb(catalog: Catalog, rec: CatalogRecord):
    glb = catalog.root / rec.files.get("glb", f"models/{rec.id}/model.glb")
    if not glb.is_file():
        raise InputError(f"model file of record {rec.id!r} is missing (re-run ingest)", glb)
    return glb


# --- the request form (poseforge annotate) → a delta -----------------------------------
def edit_from_request(
    record: CatalogRecord,
    points: np.ndarray,
    *,
    up: Direction | None = None,
    forward: Direction | None = None,
    rotate: Iterable[str | tuple] = (),
    flip_forward: bool = False,
    symmetry: str | None = None,
    scale: float | None = None,
    size: float | None = None,
    scale_from_category: bool = False,
    category: str | None = None,
    split: str | None = None,
) -> CatalogEdit:
    """The edit a request states (``confirm_pose`` False: that is no part of the request);
    arguments as in :func:`annotate_record`, ``points (n, 3)`` m the record's current
    canonical model (to turn a size into a scale). Raises :class:`InputError` for bad
    values."""
    n_scale = sum(v is not None and v is not False for v in (scale, size, scale_from_category or None))
    if n_scale > 1:
        raise InputError("give only one of scale, size and scale_from_category")
    try:
        steps = [parse_rotation(s) for s in rotate]
        R = np.eye(3)
        if up is not None or forward is not None:
            R = frame_from_up_forward(up if up is not None else "y", forward)
        for axis, deg in steps:
            R = rotation_matrix(axis, deg) @ R
        if flip_forward:
            R = rotation_matrix("y", 180.0) @ R
        label = parse_symmetry(symmetry).name if symmetry is not None else None
    except (ValueError, SymmetryError) as e:
        raise InputError(f"record {record.id}: {e}") from None
    delta = make_similarity(R)
    scale_change = None
    if scale is not None:
        if not scale > 0:
            raise InputError(f"record {record.id}: scale must be positive, not {scale}")
        delta = make_similarity(scale=float(scale) / similarity_scale(record.T)) @ delta
        scale_change = ScaleChange("manual-factor", float(scale))
    elif size is not None or scale_from_category:
        target = size
        if scale_from_category:
            cat = category if category is not None else record.category
            target = category_prior(cat)
            if target is None:
                raise InputError(f"record {record.id}: no size prior for category {cat!r}")
        assert target is not None  # this branch has a size when it has no category prior
        if not target > 0:
            raise InputError(f"record {record.id}: size must be positive, not {target}")
        delta, k = scale_to_size(delta, points, float(target))
        scale_change = ScaleChange("category-prior" if scale_from_category else "manual-size",
                                   similarity_scale(record.T) * k, size_m=float(target))
    request = {k: v for k, v in dict(up=up, forward=forward, rotate=[f"{a}:{d:g}" for a, d in steps] or None,
                                      flip_forward=flip_forward or None, symmetry=symmetry, scale=scale, size=size,
                                      scale_from_category=scale_from_category or None, category=category,
                                      split=split).items()
               if v is not None}
    return CatalogEdit(delta=delta, symmetry=label, provenance=EditProvenance(request=request, scale=scale_change))


# --- the one record-level edit ------------------------------------------------------------
def apply_edit(
    catalog_root: str | os.PathLike,
    record_id: str,
    delta: np.ndarray,
    *,
    symmetry: str | None = None,
    provenance: EditProvenance | None = None,
    confirm_pose: bool = False,
    category: str | None = None,
    split: str | None = None,
) -> CatalogRecord:
    """Apply an edit to record ``record_id`` of the catalog at ``catalog_root``; returns the
    saved record.

    delta: ``(4, 4)`` similarity in the record's current canonical frame, metres (rotation
    and uniform scale are kept, the result is re-centred on its bounding-box centre).
    symmetry: a label of :mod:`pipeline.core.symmetry` in the *new* frame, or ``None``: the
    saved label carried along a rotation that maps axes onto axes, else detected again
    (colour-aware). provenance: the request (logged in ``record.edits``) and how a scale
    was decided. confirm_pose: a person checked the canonical frame (provenance ``pose``
    becomes ``manual`` even without a rotation). category, split: metadata.

    Provenance becomes ``manual`` for what was edited (``pose``, ``symmetry``, ``scale``,
    ``category``) — or ``provenance.by`` for the pose and symmetry (``aligned``); the model files are rewritten before the record. Raises
    :class:`pipeline.core.errors.InputError` for a bad delta or label, or an unknown record.
    """
    # model file I/O needs scipy (convex hulls): imported here, so that the pure edits above
    # import in a Blender extension installed without binary dependencies
    from .export import extents_and_diameter, load_glb_parts, transform_parts, write_model_files
    from .loading import join_parts

    provenance = provenance if provenance is not None else EditProvenance()
    catalog = Catalog.load(Path(catalog_root))
    rec = catalog.get(record_id)
    glb = _model_glb(catalog, rec)
    try:
        R, k = similarity_rotation(delta)
        new_sym = parse_symmetry(symmetry) if symmetry is not None else None
    except (ValueError, SymmetryError) as e:
        raise InputError(f"record {record_id}: {e}", catalog.root / CATALOG_FILE) from None
    rotated = not np.allclose(R, np.eye(3), atol=1e-12)
    scale_info = None
    if provenance.scale is not None:
        scale_info = provenance.scale.entry()
        implied = similarity_scale(rec.T) * k
        if not abs(scale_info["factor"] - implied) <= 1e-6 * implied:
            raise InputError(f"record {record_id}: the scale provenance says {scale_info['factor']:.9g} m per unit, "
                             f"the edit gives {implied:.9g}", catalog.root / CATALOG_FILE)
    elif abs(k - 1.0) > 1e-9:
        scale_info = {"factor": similarity_scale(rec.T) * k, "method": "manual-factor"}

    parts = load_glb_parts(glb)
    E = recenter(linear_part(delta), join_parts(parts).vertices)

    new_provenance = dict(rec.provenance or {})
    warnings = []
    by = provenance.by
    sets_pose = rotated or confirm_pose or by != MANUAL
    if new_sym is not None:
        sym_label = new_sym.name
        new_provenance["symmetry"] = by
    elif rotated:
        mapped = rotate_symmetry(rec.symmetry, R)
        if mapped is not None:
            sym_label = mapped.name
        else:
            from .symmetry_detect import detect_symmetry, joined_color_sampler

            moved = transform_parts(parts, E)
            # colour-aware, as at ingest: a print that breaks a symmetry keeps breaking it
            detected, _ = detect_symmetry(join_parts(moved), colors=joined_color_sampler(moved))
            sym_label = detected.name
            if new_provenance.get("symmetry") == "manual":
                warnings.append(f"manual symmetry {rec.symmetry!r} could not follow a non-axis rotation; re-detected as {sym_label!r}")
            new_provenance["symmetry"] = "auto"
    else:
        sym_label = rec.symmetry
    if sets_pose:
        new_provenance["pose"] = by
    if scale_info is not None:
        new_provenance["scale"] = "manual"
    if category is not None:
        new_provenance["category"] = "manual"

    new_parts = transform_parts(parts, E)
    rec.files_version = int(rec.files_version) + 1
    files = write_model_files(catalog.model_dir(record_id), new_parts, version=rec.files_version)
    extents, diameter = extents_and_diameter(join_parts(new_parts).vertices)
    rec.T_canonical = (E @ rec.T).tolist()
    rec.size = [float(v) for v in extents]
    rec.diameter = float(diameter)
    rec.symmetry = sym_label
    rec.provenance = new_provenance
    if sets_pose:  # a person (or an exemplar) set the axes: the figures they replace move aside
        old = rec.orientation or {}
        proposed = old.get("proposed") if old.get("up_source") == by else (dict(old) or None)
        new_orientation = provenance.orientation if provenance.orientation is not None else {
            "up_source": "manual", "forward_source": "manual", "up_confidence": 1.0, "forward_confidence": 1.0,
            "forward_sign_guess": False, "up_reason": "set or confirmed by a person (annotate / review UI)"}
        rec.orientation = {**new_orientation, "proposed": proposed}
    rec.files = files
    if scale_info is not None:
        previous = {key: v for key, v in (rec.scale or {}).items() if key != "previous"}
        rec.scale = {**scale_info, "previous": previous}
    if category is not None:
        rec.category = category
    if split is not None:
        rec.split = split
    dropped = set(provenance.replaces_warnings)
    rec.warnings = [w for w in rec.warnings if str(w).split(":", 1)[0].strip() not in dropped] + warnings + list(
        provenance.warnings)
    rec.edits = list(rec.edits or []) + [{key: (np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v)
                                          for key, v in provenance.request.items()}]
    catalog.save()
    return rec


def annotate_record(
    catalog_root: str | os.PathLike,
    record_id: str,
    *,
    up: Direction | None = None,
    forward: Direction | None = None,
    rotate: Iterable[str | tuple] = (),
    flip_forward: bool = False,
    symmetry: str | None = None,
    scale: float | None = None,
    size: float | None = None,
    scale_from_category: bool = False,
    category: str | None = None,
    split: str | None = None,
    confirm_pose: bool = False,
) -> CatalogRecord:
    """Edit record ``record_id`` as a request states it (what ``poseforge annotate`` does):
    :func:`edit_from_request`, then :func:`apply_edit`; returns the saved record.

    up, forward: the object's real up / forward as directions of the current canonical
    frame (see the module docstring). rotate: steps ``"x:90"`` or ``("x", 90)``, applied in
    order, each rotating the object about a canonical axis (right-handed, degrees).
    flip_forward: turn the object 180° about up. symmetry: a label of
    :mod:`pipeline.core.symmetry` in the *new* frame. scale: metres per source unit
    (absolute, e.g. 0.001 for a millimetre file). size: the largest canonical extent in
    metres. scale_from_category: size from the category's prior
    (:data:`pipeline.assets.scale.CATEGORY_SIZE_PRIORS`). category, split: metadata.
    confirm_pose: a person checked the canonical frame as it is.
    """
    catalog = Catalog.load(Path(catalog_root))
    record = catalog.get(record_id)
    points = model_points(catalog, record_id)
    edit = edit_from_request(
        record, points, up=up, forward=forward, rotate=rotate, flip_forward=flip_forward, symmetry=symmetry,
        scale=scale, size=size, scale_from_category=scale_from_category, category=category, split=split)
    return apply_edit(catalog_root, record_id, edit.delta, symmetry=edit.symmetry, provenance=edit.provenance,
                      confirm_pose=confirm_pose, category=category, split=split)
