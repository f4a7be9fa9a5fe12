"""Manual corrections of a catalog record's canonical frame, scale and symmetry.

Pure edits on ``T_canonical`` (``(4, 4)`` similarity, source → canonical metres) are
small functions here; :func:`annotate_record` applies any of them to a record, rewrites
its model files and saves the record with provenance ``manual`` for what was edited.
``poseforge annotate`` and the Blender review UI both call :func:`annotate_record`.

Directions are named **in the record's current canonical frame** (what the user sees
when the model is loaded as it is): ``up="z"`` means "the object's real up is the current
+z axis". Accepted forms: ``"x"``, ``"+x"``, ``"-z"`` or three numbers ``"0,0.7,0.7"``.

Every edit composes a similarity ``E`` (current canonical → new canonical) in this order:
rotations (``up``/``forward``, then each ``rotate`` step, then ``flip_forward``), then
scale, then re-centring on the bounding-box centre (the canonical origin). The model
files are transformed by ``E`` (the source file is not needed); ``T_canonical`` becomes
``E @ T_canonical``. An edit never changes the object's symmetry group, only its axes:
a rotation by multiples of 90° maps the label exactly (``y-cone`` under ``rotate x:90``
is ``z-cone``); after any other rotation an automatic label is detected again.
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Sequence

import numpy as np
import trimesh

from ..errors import InputError
from ..frames import make_similarity, similarity_scale
from ..symmetry import AXES, Symmetry, SymmetryError, axis_rotation, parse_symmetry
from .catalog import Catalog, CatalogRecord
from .export import extents_and_diameter, load_glb_parts, transform_parts, write_model_files
from .loading import join_parts
from .scale import category_prior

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


# --- the record-level edit ----------------------------------------------------------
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
    """Edit record ``record_id`` of the catalog at ``catalog_root``; returns the saved record.

    up, forward: the object's real up / forward as directions of the current canonical
    frame (see the module docstring). rotate: steps ``"x:90"`` or ``("x", 90)``, applied in
    order, each rotating the object about a canonical axis (right-handed, degrees).
    flip_forward: turn the object 180° about up. symmetry: a label of
    :mod:`pipeline.symmetry` in the *new* frame. scale: metres per source unit
    (absolute, e.g. 0.001 for a millimetre file). size: the largest canonical extent in
    metres. scale_from_category: size from the category's prior
    (:data:`pipeline.assets.scale.CATEGORY_SIZE_PRIORS`). category, split: metadata.
    confirm_pose: a person checked the canonical frame (provenance ``pose`` becomes
    ``manual`` even without a rotation; the review UI's save and "accept as is").

    Provenance becomes ``manual`` for what was edited (``pose``, ``symmetry``,
    ``scale``, ``category``); the model files are rewritten before the record. Raises
    :class:`pipeline.errors.InputError` for bad values or an unknown record.
    """
    catalog = Catalog.load(catalog_root)
    rec = catalog.get(record_id)
    glb = catalog.root / rec.files.get("glb", f"models/{record_id}/model.glb")
    if not glb.is_file():
        raise InputError(f"model file of record {record_id!r} is missing (re-run ingest)", glb)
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
        new_sym = parse_symmetry(symmetry) if symmetry is not None else None
    except (ValueError, SymmetryError) as e:
        raise InputError(f"record {record_id}: {e}") from None
    rotated = not np.allclose(R, np.eye(3), atol=1e-12)

    parts = load_glb_parts(glb)
    verts = join_parts(parts).vertices
    E = make_similarity(R)
    scale_info = None
    if scale is not None or size is not None or scale_from_category:
        extents_now = np.ptp(trimesh.transform_points(verts, E), axis=0)
        cat = category if category is not None else rec.category
        if scale is not None:
            if not scale > 0:
                raise InputError(f"record {record_id}: scale must be positive, not {scale}")
            k = float(scale) / similarity_scale(rec.T)
            scale_info = {"factor": float(scale), "method": "manual-factor"}
        else:
            target = size
            if scale_from_category:
                target = category_prior(cat)
                if target is None:
                    raise InputError(f"record {record_id}: no size prior for category {cat!r}")
            if not target > 0:
                raise InputError(f"record {record_id}: size must be positive, not {target}")
            k = float(target) / float(extents_now.max())
            scale_info = {"factor": similarity_scale(rec.T) * k, "method": "category-prior" if scale_from_category else "manual-size",
                          "size_m": float(target)}
        E = make_similarity(scale=k) @ E
    E = recenter(E, verts)

    provenance = dict(rec.provenance or {})
    warnings = []
    if new_sym is not None:
        sym_label = new_sym.name
        provenance["symmetry"] = "manual"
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
            if provenance.get("symmetry") == "manual":
                warnings.append(f"manual symmetry {rec.symmetry!r} could not follow a non-axis rotation; re-detected as {sym_label!r}")
            provenance["symmetry"] = "auto"
    else:
        sym_label = rec.symmetry
    if rotated or confirm_pose:
        provenance["pose"] = "manual"
    if scale_info is not None:
        provenance["scale"] = "manual"
    if category is not None:
        provenance["category"] = "manual"

    new_parts = transform_parts(parts, E)
    rec.files_version = int(rec.files_version) + 1
    files = write_model_files(catalog.model_dir(record_id), new_parts, version=rec.files_version)
    extents, diameter = extents_and_diameter(join_parts(new_parts).vertices)
    T_new = E @ rec.T
    edit = {k: v for k, v in dict(up=up, forward=forward, rotate=[f"{a}:{d:g}" for a, d in steps] or None,
                                   flip_forward=flip_forward or None, symmetry=symmetry, scale=scale, size=size,
                                   scale_from_category=scale_from_category or None, category=category, split=split).items()
            if v is not None}
    rec.T_canonical = T_new.tolist()
    rec.size = [float(v) for v in extents]
    rec.diameter = float(diameter)
    rec.symmetry = sym_label
    rec.provenance = provenance
    rec.files = files
    if scale_info is not None:
        previous = {k: v for k, v in (rec.scale or {}).items() if k != "previous"}
        rec.scale = {**scale_info, "previous": previous}
    if category is not None:
        rec.category = category
    if split is not None:
        rec.split = split
    rec.warnings = list(rec.warnings) + warnings
    rec.edits = list(rec.edits or []) + [{k: (np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v)
                                          for k, v in edit.items()}]
    catalog.save()
    return rec
