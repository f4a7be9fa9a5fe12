"""Sidebar panels (View3D › Sidebar › poseforge). They only draw: data comes from
:func:`pipeline.review.session.panel_summary`, actions are operators."""
from __future__ import annotations

import bpy

from pipeline.review.session import panel_summary

from . import state


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "poseforge"


def _session_ready(context) -> bool:
    session = state.get_session(context.scene)
    return session is not None and session.current_id is not None


class _ModelPanel(_Panel):
    """A sub-panel of the review panel, shown once a model is loaded."""

    bl_parent_id = "POSEFORGE_PT_review"

    @classmethod
    def poll(cls, context):
        return _session_ready(context)


class POSEFORGE_PT_review(_Panel, bpy.types.Panel):
    bl_idname = "POSEFORGE_PT_review"
    bl_label = "Review"

    def draw(self, context):
        layout = self.layout
        props = context.scene.poseforge
        row = layout.row(align=True)
        row.prop(props, "catalog_root", text="")
        row.operator("poseforge.open_catalog", text="", icon="FILE_REFRESH")
        session = state.get_session(context.scene)
        if session is None:
            layout.label(text="Open a catalog folder to start", icon="INFO")
            return
        col = layout.column(align=True)
        col.prop(props, "filter_unreviewed")
        col.prop(props, "filter_category")
        col.prop(props, "filter_warning")
        col.prop(props, "least_confident_first")
        col.operator("poseforge.apply_filter", icon="FILTER")
        info = panel_summary(session, shown_delta=state.shown_delta(context.scene))
        progress = info.progress
        layout.label(text=f"Reviewed {progress.reviewed} / {progress.total}  ·  filter {progress.reviewed_in_filter} / {progress.in_filter}")
        row = layout.row(align=True)
        row.operator("poseforge.step", text="Previous", icon="TRIA_LEFT").offset = -1
        row.label(text=info.position)
        row.operator("poseforge.step", text="Next", icon="TRIA_RIGHT").offset = 1
        if info.record is None:
            layout.label(text=f"No model matches: {info.filter}", icon="ERROR")
            return
        box = layout.box()
        box.label(text=info.record, icon="CHECKMARK" if info.reviewed else "OBJECT_DATA")
        box.label(text=f"Category: {info.category}")
        box.label(text=f"Confidence {info.confidence}  ·  frame: {info.frame}")
        box.label(text=f"Size: {info.size}")
        box.label(text=f"Scale: {info.scale}  ·  {info.provenance}")
        for w in info.warnings:
            box.label(text=w, icon="ERROR")
        changed = state.changed_on_disk(context.scene)
        if changed:
            alert = layout.box()
            alert.alert = True
            alert.label(text="Changed on disk: " + ", ".join(changed), icon="ERROR")
            alert.operator("poseforge.reload", icon="FILE_REFRESH")
            alert.operator("poseforge.save", text="Save anyway (my edit on top)").force = True
        if info.dirty:
            pend = layout.box()
            pend.label(text="Unsaved:", icon="FILE_TICK")
            for line in info.pending:
                pend.label(text=line)
        if info.dirty_count:
            layout.label(text=f"{info.dirty_count} model(s) with unsaved edits", icon="INFO")
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("poseforge.save", icon="FILE_TICK").and_next = False
        row.operator("poseforge.save", text="Save & next").and_next = True
        row = layout.row(align=True)
        row.operator("poseforge.accept", icon="CHECKMARK")
        row.operator("poseforge.revert", icon="LOOP_BACK")
        layout.operator("poseforge.same_as_exemplar", icon="DUPLICATE")
        cat = layout.box()
        cat.label(text=f"Category {info.category}", icon="OUTLINER_COLLECTION")
        row = cat.row(align=True)
        row.operator("poseforge.align_category", icon="SNAP_ON")
        row.operator("poseforge.accept_category", icon="CHECKBOX_HLT")


class POSEFORGE_PT_frame(_ModelPanel, bpy.types.Panel):
    bl_idname = "POSEFORGE_PT_frame"
    bl_label = "Canonical frame"

    def draw(self, context):
        layout = self.layout
        grid = layout.grid_flow(columns=3, align=True)
        for axis, name in (("x", "x fwd"), ("y", "y up"), ("z", "z side")):
            for angle in (90.0, -90.0):
                op = grid.operator("poseforge.rotate", text=f"{name} {angle:+.0f}°")
                op.axis, op.angle = axis, angle
        row = layout.row(align=True)
        row.operator("poseforge.flip_forward", icon="ARROW_LEFTRIGHT")
        row.operator("poseforge.recentre", icon="PIVOT_BOUNDBOX")
        layout.operator("poseforge.propose", icon="SHADERFX")
        props = context.scene.poseforge
        col = layout.column(align=True)
        col.label(text="Metric size")
        row = col.row(align=True)
        row.prop(props, "scale_size", text="")
        row.prop(props, "scale_measure", text="")
        row = col.row(align=True)
        row.operator("poseforge.set_scale", text="Set size").source = "SIZE"
        row.operator("poseforge.set_scale", text="Category prior").source = "CATEGORY"


class POSEFORGE_PT_symmetry(_ModelPanel, bpy.types.Panel):
    bl_idname = "POSEFORGE_PT_symmetry"
    bl_label = "Symmetry"

    def draw(self, context):
        layout = self.layout
        session = state.get_session(context.scene)
        info = panel_summary(session)
        layout.label(text=f"Saved: {info.symmetry}")
        props = context.scene.poseforge
        layout.prop(props, "symmetry", expand=False)
        layout.prop(props, "custom_symmetry")
        layout.operator("poseforge.set_symmetry", icon="MOD_MIRROR").label = ""


class POSEFORGE_PT_overlay(_Panel, bpy.types.Panel):
    bl_idname = "POSEFORGE_PT_overlay"
    bl_label = "Overlay"
    bl_parent_id = "POSEFORGE_PT_review"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        props = context.scene.poseforge
        grid = self.layout.grid_flow(columns=2, align=True)
        for name in ("show_axes", "show_bbox", "show_symmetry", "show_labels", "show_ring", "show_candidates"):
            grid.prop(props, name)
        error = state.ring_error() if (props.show_ring or props.show_candidates) else None
        if error:
            self.layout.label(text=f"Camera ring unavailable: {error}", icon="ERROR")


CLASSES = (POSEFORGE_PT_review, POSEFORGE_PT_frame, POSEFORGE_PT_symmetry, POSEFORGE_PT_overlay)
