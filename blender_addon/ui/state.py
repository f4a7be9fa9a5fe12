"""The review session of this Blender process, and the glue between it and the scene.

One :class:`pipeline.review.session.ReviewSession` per scene lives in :data:`_SESSIONS` (Blender
properties cannot hold Python objects). The loaded model object shows the pending edit
of its record: its ``matrix_world`` is the edit's ``delta`` in Blender axes, so a
free-hand rotate/grab in the viewport is an edit too; :func:`sync_from_object` reads it
back before every operation. After every poseforge operation the session (pending edits
included) is autosaved as JSON in the extension's user folder, so a crash or a closed
Blender loses no unsaved edit; opening the same catalog again brings them back.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from pipeline.core.frames import (
    blender_to_gltf_points,
    blender_to_gltf_transform,
    gltf_to_blender_transform,
    similarity_scale,
)
from pipeline.core.io_utils import read_json, write_json
from pipeline.review.filters import RecordFilter
from pipeline.review.overlay import OverlayGeometry, overlay_geometry
from pipeline.review.pending import PendingEdit, apply_delta, box_of
from pipeline.review.ring import RingUnavailable, ring_preview
from pipeline.review.session import ReviewSession

#: The extension's package (``bl_ext.<repo>.poseforge`` when installed, ``blender_addon``
#: from the source tree).
ADDON_PACKAGE = __package__.rpartition(".")[0]
#: scene name → ReviewSession
_SESSIONS: dict = {}
#: record id → (n, 3) canonical-frame vertices (m) of the loaded model (only that one)
_POINTS: dict = {}
#: scene name → cached overlay (key, OverlayGeometry)
_OVERLAY: dict = {}
_RING: dict = {}


def user_dir() -> Path:
    """Writable folder for poseforge's user data: ``$POSEFORGE_USER_DIR`` if set, else
    :func:`bpy.utils.extension_path_user` when running as an installed extension, else
    Blender's user config folder (running from the source tree)."""
    override = os.environ.get("POSEFORGE_USER_DIR")
    if override:
        path = Path(override)
    else:
        try:
            path = Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="", create=True))
        except ValueError:  # not an installed extension
            path = Path(bpy.utils.user_resource("CONFIG", path="poseforge", create=True))
    path.mkdir(parents=True, exist_ok=True)
    return path


def session_file(catalog_root: str | Path) -> Path:
    key = hashlib.sha256(str(Path(catalog_root).resolve()).encode("utf-8")).hexdigest()[:16]
    return user_dir() / "sessions" / f"{key}.json"


def get_session(scene) -> ReviewSession | None:
    return _SESSIONS.get(scene.name)


def open_session(scene, catalog_root: str, record_filter: RecordFilter) -> ReviewSession:
    """A session on ``catalog_root``; unsaved edits autosaved by an earlier Blender come back."""
    path = session_file(catalog_root)
    session = None
    if path.is_file():
        try:
            session = ReviewSession.from_dict(read_json(path))
            session.set_filter(record_filter)
        except Exception as e:  # a stale or broken autosave must never block opening
            print(f"poseforge: ignoring autosaved session {path}: {e}")
            session = None
    if session is None:
        session = ReviewSession(catalog_root, record_filter)
    _SESSIONS[scene.name] = session
    return session


def autosave(session: ReviewSession) -> None:
    write_json(session_file(session.root), session.to_dict())


def close_all() -> None:
    _SESSIONS.clear()
    _POINTS.clear()
    _OVERLAY.clear()
    _RING.clear()


# --- the model object ---------------------------------------------------------------
def review_object(scene) -> bpy.types.Object | None:
    """The object showing the session's current record, if loaded."""
    session = get_session(scene)
    if session is None or session.current_id is None:
        return None
    for obj in scene.objects:
        props = obj.poseforge
        if props.is_review_model and props.record_id == session.current_id:
            return obj
    return None


def _remove_review_objects(scene) -> None:
    """Remove the review object(s) with their mesh, materials and images once unused
    (only what the model import created: the user's other orphan data is left alone)."""
    for obj in [o for o in scene.objects if o.poseforge.is_review_model]:
        mesh = obj.data if obj.type == "MESH" else None
        materials = [m for m in (mesh.materials if mesh else []) if m is not None]
        images = {n.image for m in materials if m.node_tree for n in m.node_tree.nodes
                  if getattr(n, "image", None) is not None}
        bpy.data.objects.remove(obj, do_unlink=True)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
        for m in materials:
            if m.users == 0:
                bpy.data.materials.remove(m)
        for img in images:
            if img.users == 0:
                bpy.data.images.remove(img)


def object_points(obj) -> np.ndarray:
    """Vertices ``(n, 3)`` of the loaded object's mesh in the saved canonical frame (m)."""
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    return blender_to_gltf_points(co.reshape(-1, 3))


def load_current(scene) -> bpy.types.Object | None:
    """Replace the review object by the session's current record, in its canonical frame
    with its pending edit applied, and remember the disk state for change detection."""
    from ..catalog_import import load_catalog_model

    session = get_session(scene)
    _remove_review_objects(scene)
    rid = session.current_id
    if rid is None:
        return None
    # a fresh mesh every time: after a save the model files are new
    obj = load_catalog_model(str(session.root), rid, collection=scene.collection, reuse_mesh=False)
    obj.poseforge.is_review_model = True
    obj.poseforge.record_id = rid
    obj.poseforge.catalog_root = str(session.root)
    session.mark_loaded(rid)
    _POINTS.clear()  # only the loaded model's vertices are needed (and memory stays flat)
    _POINTS[rid] = object_points(obj)
    show_delta(obj, session.edit(rid).delta)
    _OVERLAY.pop(scene.name, None)
    return obj


def show_delta(obj, delta: np.ndarray) -> None:
    """Display a pending edit: ``delta (4, 4)`` canonical frame → object ``matrix_world``."""
    obj.matrix_world = Matrix(gltf_to_blender_transform(delta).tolist())


def object_delta(obj) -> np.ndarray:
    """The edit the object currently shows, ``(4, 4)`` in the canonical frame."""
    return blender_to_gltf_transform(np.array(obj.matrix_world, dtype=np.float64))


def sync_from_object(scene) -> str | None:
    """Take a free-hand viewport transform of the review object into the pending edit;
    returns the current record id."""
    session = get_session(scene)
    if session is None:
        return None
    obj = review_object(scene)
    rid = session.current_id
    if obj is not None and rid is not None:
        delta = object_delta(obj)
        edit = session.edit(rid)
        # Blender stores matrices in float32: within that precision the object still
        # shows the (exact, float64) pending edit, so keep it
        if not np.allclose(delta, edit.delta, rtol=1e-6, atol=1e-6):
            edit.delta = delta
    return rid


def shown_delta(scene) -> np.ndarray | None:
    """The edit the review object shows now, ``(4, 4)`` canonical frame, or ``None``."""
    obj = review_object(scene)
    return None if obj is None else object_delta(obj)


def points_of(record_id: str) -> np.ndarray | None:
    return _POINTS.get(record_id)


def overlay_for(scene) -> OverlayGeometry | None:
    """The overlay geometry of the current model, rebuilt only when its inputs change."""
    session = get_session(scene)
    if session is None or session.current is None:
        return None
    rid = session.current_id
    obj = review_object(scene)
    edit = session.edit(rid)
    delta = object_delta(obj) if obj is not None else edit.delta
    points = _POINTS.get(rid)
    record = session.current
    props = scene.poseforge
    try:
        label = PendingEdit(delta=delta, symmetry=edit.symmetry, symmetry_frame=edit.symmetry_frame).symmetry_new(record)
    except ValueError:  # mirrored / sheared in the viewport: the panel says why it cannot be saved
        label = None
    key = (rid, delta.round(9).tobytes(), label, props.show_ring, props.show_candidates)
    cached = _OVERLAY.get(scene.name)
    if cached is not None and cached[0] == key:
        return cached[1]
    if points is not None and len(points):
        centre, extents = box_of(apply_delta(delta, points))
    else:
        centre, extents = np.zeros(3), np.asarray(record.size, dtype=np.float64)
    poses = candidates = None
    if props.show_ring or props.show_candidates:
        ring_key = (rid, np.round(extents, 6).tobytes())
        if _RING.get("key") != ring_key:
            try:
                plan, error = ring_preview(extents, record.diameter * similarity_scale(delta), record.obj_id), None
            except RingUnavailable as e:  # drawn without the ring; the overlay panel says why
                plan, error = None, str(e)
            _RING.update(key=ring_key, plan=plan, error=error)
        plan = _RING["plan"]
        if plan is not None:
            poses = plan["T_object_cam"] if props.show_ring else None
            candidates = plan["positions"] if props.show_candidates else None
    geometry = overlay_geometry(extents, label, poses, candidates, box_centre=centre)
    _OVERLAY[scene.name] = (key, geometry)
    return geometry


def ring_error() -> str | None:
    """Why the camera ring is not drawn (the planner cannot be imported), or ``None``."""
    return _RING.get("error")


def invalidate_overlay(scene) -> None:
    _OVERLAY.pop(scene.name, None)


_DISK_CHECK: dict = {}
DISK_CHECK_INTERVAL_S = 2.0


def changed_on_disk(scene) -> list:
    """Files of the current model changed on disk since loading; re-hashed at most every
    :data:`DISK_CHECK_INTERVAL_S` seconds (the panel asks on every redraw)."""
    import time

    session = get_session(scene)
    if session is None or session.current_id is None:
        return []
    key = (scene.name, session.current_id)
    now = time.monotonic()
    cached = _DISK_CHECK.get(key)
    if cached is None or now - cached[0] > DISK_CHECK_INTERVAL_S:
        try:
            cached = (now, session.changed_on_disk(session.current_id))
        except Exception as e:  # a catalog being rewritten right now: report, never crash a redraw
            cached = (now, [f"unreadable ({e})"])
        _DISK_CHECK[key] = cached
    return cached[1]
