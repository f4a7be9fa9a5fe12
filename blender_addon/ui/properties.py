"""The two property namespaces of the review UI: ``Scene.poseforge`` and ``Object.poseforge``."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from pipeline.assets.edits import SIZE_MEASURES
from pipeline.core.symmetry import STANDARD_NAMES
from pipeline.review.filters import categories, warning_kinds

from . import state

SYMMETRY_ITEMS = [(name, name, f"symmetry label {name}") for name in STANDARD_NAMES]
MEASURE_ITEMS = [
    ("max", "Longest side", "the longest side of the bounding box"),
    ("diagonal", "Box diagonal", "the diagonal of the bounding box"),
    ("height", "Height", "the extent along up (+y canonical, +z in Blender)"),
]
assert [m[0] for m in MEASURE_ITEMS] == list(SIZE_MEASURES)


def _redraw(self, context):
    state.invalidate_overlay(context.scene)
    for window in getattr(context.window_manager, "windows", []):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _search_categories(self, context, edit_text):
    session = state.get_session(context.scene)
    names = categories(session.catalog) if session else []
    return [n for n in names if edit_text.lower() in n.lower()]


def _search_warnings(self, context, edit_text):
    session = state.get_session(context.scene)
    kinds = (["*"] + warning_kinds(session.catalog)) if session else []
    return [k for k in kinds if edit_text.lower() in k.lower()]


class POSEFORGE_PG_scene(bpy.types.PropertyGroup):
    """Review-session settings of a scene."""

    catalog_root: StringProperty(name="Catalog", subtype="DIR_PATH", description="poseforge catalog folder (with catalog.json)")
    filter_unreviewed: BoolProperty(name="Unreviewed only", description="walk only models whose pose and symmetry no person has confirmed")
    filter_category: StringProperty(name="Category", description="walk only this category (empty: all)", search=_search_categories)
    filter_warning: StringProperty(name="Warning", description="walk only models with this warning (* = any warning; empty: all)", search=_search_warnings)
    least_confident_first: BoolProperty(name="Least confident first", default=True,
                                        description="walk the models the proposer is least sure of first (else catalog order)")
    symmetry: EnumProperty(name="Symmetry", items=SYMMETRY_ITEMS, default="none")
    custom_symmetry: StringProperty(name="Custom", description="any per-axis label, e.g. x-half+y-quarter (overrides the list when set)")
    scale_size: FloatProperty(name="Size", unit="LENGTH", default=0.1, min=1e-4, soft_max=10.0, precision=4,
                              description="metric size the chosen measure of the model should have")
    scale_measure: EnumProperty(name="Measure", items=MEASURE_ITEMS, default="max")
    show_axes: BoolProperty(name="Axes", default=True, update=_redraw)
    show_bbox: BoolProperty(name="Box", default=True, update=_redraw)
    show_symmetry: BoolProperty(name="Symmetry", default=True, update=_redraw)
    show_ring: BoolProperty(name="Camera ring", default=False, update=_redraw,
                            description="the 20 kept ObjaversePose benchmark views around the model")
    show_candidates: BoolProperty(name="Candidates", default=False, update=_redraw,
                                  description="all 500 candidate camera positions of the ring")
    show_labels: BoolProperty(name="Labels", default=True, update=_redraw)


class POSEFORGE_PG_object(bpy.types.PropertyGroup):
    """Marks an object as the loaded model of a review session."""

    is_review_model: BoolProperty(name="Review model", default=False)
    record_id: StringProperty(name="Record")
    catalog_root: StringProperty(name="Catalog", subtype="DIR_PATH")


CLASSES = (POSEFORGE_PG_scene, POSEFORGE_PG_object)


def attach() -> None:
    bpy.types.Scene.poseforge = bpy.props.PointerProperty(type=POSEFORGE_PG_scene)
    bpy.types.Object.poseforge = bpy.props.PointerProperty(type=POSEFORGE_PG_object)


def detach() -> None:
    for owner in (bpy.types.Scene, bpy.types.Object):
        if hasattr(owner, "poseforge"):
            del owner.poseforge
