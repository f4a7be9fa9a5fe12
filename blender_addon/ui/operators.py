"""Review operators: read properties, call :mod:`pipeline.review`, report.

Every edit goes into the session's pending edit of the current record
(:class:`pipeline.review.pending.PendingEdit`) and is shown on the model object; only
``poseforge.save`` writes, through :func:`pipeline.assets.edits.apply_edit` (the edit
``poseforge annotate`` makes too).
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from pipeline.core.errors import PoseforgeError
from pipeline.core.symmetry import SymmetryError, parse_symmetry
from pipeline.review.filters import RecordFilter
from pipeline.review.pending import category_size_target, exemplar_edit, propose_edit

from ..catalog_import import CatalogImportError
from . import state

#: failures reported to the user (one line) instead of a traceback
USER_ERRORS = (PoseforgeError, SymmetryError, ValueError, CatalogImportError, OSError)

AXIS_ITEMS = [("x", "x (forward)", "canonical forward axis"), ("y", "y (up)", "canonical up axis (Blender z)"),
              ("z", "z (side)", "canonical side axis (Blender -y)")]


def record_filter(props) -> RecordFilter:
    return RecordFilter(unreviewed=props.filter_unreviewed, category=props.filter_category.strip() or None,
                               warning=props.filter_warning.strip() or None,
                               least_confident_first=props.least_confident_first)


class _SessionOperator:
    """Shared plumbing: needs an open session; user-facing errors become reports."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return state.get_session(context.scene) is not None

    def execute(self, context):
        try:
            result = self.run(context, state.get_session(context.scene))
        except USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        session = state.get_session(context.scene)
        if session is not None:
            state.autosave(session)
        state.invalidate_overlay(context.scene)
        return result or {"FINISHED"}

    def edit_current(self, context, session, fn):
        """Apply ``fn(edit)`` to the current record's pending edit and show it."""
        rid = state.sync_from_object(context.scene)
        if rid is None:
            raise PoseforgeError("no model loaded")
        edit = session.update(rid, fn)
        obj = state.review_object(context.scene)
        if obj is not None:
            state.show_delta(obj, edit.delta)
        return edit


class POSEFORGE_OT_open_catalog(bpy.types.Operator):
    """Open the catalog folder of the poseforge panel and load its first model"""

    bl_idname = "poseforge.open_catalog"
    bl_label = "Open catalog"
    bl_options = {"REGISTER"}

    def execute(self, context):
        props = context.scene.poseforge
        root = bpy.path.abspath(props.catalog_root).rstrip("/\\") or props.catalog_root
        try:
            session = state.open_session(context.scene, root, record_filter(props))
            if session.current_id is None:
                self.report({"WARNING"}, f"no model matches ({session.filter.describe()})")
                return {"FINISHED"}
            state.load_current(context.scene)
        except USER_ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{session.root}: {session.progress()}")
        return {"FINISHED"}


class POSEFORGE_OT_apply_filter(_SessionOperator, bpy.types.Operator):
    """Walk only the models matching the filter (unreviewed, category, warning)"""

    bl_idname = "poseforge.apply_filter"
    bl_label = "Apply filter"

    def run(self, context, session):
        state.sync_from_object(context.scene)
        before = session.current_id
        session.set_filter(record_filter(context.scene.poseforge))
        if session.current_id != before:
            state.load_current(context.scene)
        self.report({"INFO"}, f"{len(session.order)} models: {session.filter.describe()}")


class POSEFORGE_OT_step(_SessionOperator, bpy.types.Operator):
    """Go to the next (or previous) model; unsaved edits are kept and flagged"""

    bl_idname = "poseforge.step"
    bl_label = "Next model"
    bl_options = {"REGISTER"}

    offset: IntProperty(name="Offset", default=1, description="+1 next, -1 previous")

    def run(self, context, session):
        state.sync_from_object(context.scene)
        before = session.current_id
        after = session.step(self.offset)
        if after == before:
            self.report({"INFO"}, "already at the " + ("last" if self.offset > 0 else "first") + " model")
            return
        state.load_current(context.scene)
        index, count = session.position()
        flag = " (unsaved edits)" if session.is_dirty(after) else ""
        self.report({"INFO"}, f"{index} / {count}: {after}{flag}")


class POSEFORGE_OT_rotate(_SessionOperator, bpy.types.Operator):
    """Rotate the model in its canonical frame about a canonical axis"""

    bl_idname = "poseforge.rotate"
    bl_label = "Rotate 90°"

    axis: EnumProperty(name="Axis", items=AXIS_ITEMS, default="y")
    angle: FloatProperty(name="Angle", default=90.0, description="degrees, right-handed about the canonical axis")

    def run(self, context, session):
        self.edit_current(context, session, lambda e: e.rotate(self.axis, self.angle))


class POSEFORGE_OT_flip_forward(_SessionOperator, bpy.types.Operator):
    """Turn the model 180° about up, so that its back becomes forward (+x)"""

    bl_idname = "poseforge.flip_forward"
    bl_label = "Flip forward"

    def run(self, context, session):
        self.edit_current(context, session, lambda e: e.flip_forward())


class POSEFORGE_OT_recentre(_SessionOperator, bpy.types.Operator):
    """Move the model so that its bounding-box centre is the canonical origin"""

    bl_idname = "poseforge.recentre"
    bl_label = "Re-centre"

    def run(self, context, session):
        points = state.points_of(session.current_id)
        if points is None:
            raise PoseforgeError("no model loaded")
        self.edit_current(context, session, lambda e: e.recentre(points))


class POSEFORGE_OT_set_scale(_SessionOperator, bpy.types.Operator):
    """Scale the model to a metric size: the typed size or its category's prior"""

    bl_idname = "poseforge.set_scale"
    bl_label = "Set size"

    source: EnumProperty(name="From", items=[("SIZE", "Typed size", "the size in the panel"),
                                             ("CATEGORY", "Category prior", "the category's typical longest side")])

    def run(self, context, session):
        props = context.scene.poseforge
        points = state.points_of(session.current_id)
        if points is None:
            raise PoseforgeError("no model loaded")
        if self.source == "CATEGORY":
            target, measure, method = category_size_target(session.current), "max", "category-prior"
            if target is None:
                raise PoseforgeError(f"no size prior for category {session.current.category!r}")
        else:
            target, measure, method = props.scale_size, props.scale_measure, "manual-size"

        self.edit_current(context, session, lambda e: e.rescale(points, target, measure, method))
        self.report({"INFO"}, f"{measure} = {target:.4g} m ({method})")


class POSEFORGE_OT_set_symmetry(_SessionOperator, bpy.types.Operator):
    """Set the symmetry label of the model (pending until saved)"""

    bl_idname = "poseforge.set_symmetry"
    bl_label = "Set symmetry"

    label: StringProperty(name="Label", description="symmetry label; empty: the panel's choice")

    def run(self, context, session):
        props = context.scene.poseforge
        text = self.label or props.custom_symmetry.strip() or props.symmetry
        name = parse_symmetry(text).name
        self.edit_current(context, session, lambda e: e.set_symmetry(name))
        self.report({"INFO"}, f"symmetry {name} (unsaved)")


class POSEFORGE_OT_accept(_SessionOperator, bpy.types.Operator):
    """Mark the model's pose and symmetry as checked by a person (saved with Save)"""

    bl_idname = "poseforge.accept"
    bl_label = "Accept as is"

    def run(self, context, session):
        self.edit_current(context, session, lambda e: setattr(e, "accepted", True))


class POSEFORGE_OT_propose(_SessionOperator, bpy.types.Operator):
    """Rerun the automatic canonical-frame and symmetry proposal (pending until saved)"""

    bl_idname = "poseforge.propose"
    bl_label = "Propose"

    def run(self, context, session):
        rid = state.sync_from_object(context.scene)
        proposal = propose_edit(session.root, rid)
        session.pending[rid] = proposal
        obj = state.review_object(context.scene)
        if obj is not None:
            state.show_delta(obj, proposal.delta)
        self.report({"INFO"}, "; ".join(proposal.describe(session.current)) or "the proposal equals the saved frame")


class POSEFORGE_OT_same_as_exemplar(_SessionOperator, bpy.types.Operator):
    """Give the model the frame and symmetry of its category's reviewed exemplar (pending until saved)"""

    bl_idname = "poseforge.same_as_exemplar"
    bl_label = "Same frame as exemplar"

    def run(self, context, session):
        rid = state.sync_from_object(context.scene)
        if rid is None:
            raise PoseforgeError("no model loaded")
        match = exemplar_edit(session.root, rid)
        session.pending[rid] = match.edit
        obj = state.review_object(context.scene)
        if obj is not None:
            state.show_delta(obj, match.edit.delta)
        self.report({"INFO"}, f"frame of {match.exemplar} (residual {match.residual:.3f}, "
                              f"confidence {match.confidence:.2f}); save to keep it")


def current_category(session) -> str:
    """The current model's category (else the filter's): what the category operators act on."""
    category = (session.current.category if session.current is not None else None) or session.filter.category
    if not category:
        raise PoseforgeError("the current model has no category")
    return category


class POSEFORGE_OT_align_category(_SessionOperator, bpy.types.Operator):
    """Give every unreviewed model of this category the frame of its reviewed exemplar (poseforge align), then walk them least confident first"""

    bl_idname = "poseforge.align_category"
    bl_label = "Align category"
    bl_options = {"REGISTER"}

    def run(self, context, session):
        state.sync_from_object(context.scene)
        category = current_category(session)
        report = session.align_category(category)
        state.load_current(context.scene)
        self.report({"WARNING"} if report.count("failed") or report.count("skipped") else {"INFO"},
                    f"{category}: {report.summary()}" + (f", {report.count('skipped')} with unsaved edits skipped"
                                                         if report.count("skipped") else ""))


class POSEFORGE_OT_accept_category(_SessionOperator, bpy.types.Operator):
    """Save every unreviewed model of this category as it is shown (unsaved edits included): a person's review"""

    bl_idname = "poseforge.accept_category"
    bl_label = "Accept all in category"
    bl_options = {"REGISTER"}

    def run(self, context, session):
        state.sync_from_object(context.scene)
        category = current_category(session)
        result = session.accept_category(category)
        state.load_current(context.scene)
        text = f"{category}: {len(result.saved)} accepted; {session.progress()}"
        if result.skipped:
            self.report({"WARNING"}, text + f"; {len(result.skipped)} skipped: "
                        + "; ".join(f"{rid}: {why}" for rid, why in result.skipped.items()))
        else:
            self.report({"INFO"}, text)


class POSEFORGE_OT_revert(_SessionOperator, bpy.types.Operator):
    """Drop the unsaved edits of this model"""

    bl_idname = "poseforge.revert"
    bl_label = "Revert"

    def run(self, context, session):
        session.discard(session.current_id)
        obj = state.review_object(context.scene)
        if obj is not None:
            state.show_delta(obj, session.edit(session.current_id).delta)


class POSEFORGE_OT_reload(_SessionOperator, bpy.types.Operator):
    """Reload the model from disk, dropping its unsaved edits"""

    bl_idname = "poseforge.reload"
    bl_label = "Reload from disk"

    def run(self, context, session):
        session.reload(session.current_id)
        state.load_current(context.scene)


class POSEFORGE_OT_save(_SessionOperator, bpy.types.Operator):
    """Write this model's edits to the catalog (provenance manual, model files regenerated)"""

    bl_idname = "poseforge.save"
    bl_label = "Save"
    bl_options = {"REGISTER"}

    force: BoolProperty(name="Overwrite changes on disk", default=False,
                        description="save even though the model changed on disk since it was loaded")
    and_next: BoolProperty(name="Then next", default=False)

    def run(self, context, session):
        rid = state.sync_from_object(context.scene)
        if rid is None:
            raise PoseforgeError("no model loaded")
        record = session.save(rid, force=self.force)
        if self.and_next:
            session.step(1)
        state.load_current(context.scene)
        self.report({"INFO"}, f"saved {record.id}: symmetry {record.symmetry}; {session.progress()}")


CLASSES = (
    POSEFORGE_OT_open_catalog, POSEFORGE_OT_apply_filter, POSEFORGE_OT_step, POSEFORGE_OT_rotate,
    POSEFORGE_OT_flip_forward, POSEFORGE_OT_recentre, POSEFORGE_OT_set_scale, POSEFORGE_OT_set_symmetry,
    POSEFORGE_OT_accept, POSEFORGE_OT_propose, POSEFORGE_OT_same_as_exemplar, POSEFORGE_OT_align_category,
    POSEFORGE_OT_accept_category, POSEFORGE_OT_revert, POSEFORGE_OT_reload, POSEFORGE_OT_save,
)
