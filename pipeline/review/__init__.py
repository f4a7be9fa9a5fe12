"""Review sessions over a catalog: the pure logic behind the Blender review UI.

The Blender side (``blender_addon/ui``) only reads properties, calls these functions and
draws; everything that can be decided without Blender is decided here and tested headless.
One module per concern:

* :mod:`.filters` — filtering, order and progress: :class:`RecordFilter` (unreviewed, by
  category, by warning; least confident first, :func:`review_confidence`),
  :func:`is_reviewed`, :class:`Progress`;
* :mod:`.pending` — pending edits: :class:`PendingEdit` holds the user's unsaved
  correction of one model as a similarity ``delta`` in the canonical frame plus a new
  symmetry label; pure functions compose rotations, flips, re-centring and scale into it,
  and :func:`apply_arguments` hands it to :func:`pipeline.assets.edits.apply_edit`, the
  edit ``poseforge annotate`` makes too; :func:`exemplar_edit` ("same frame as the
  exemplar") proposes the frame of the category's reviewed member;
* :mod:`.session` — on-disk change detection (:class:`DiskState`) and the session
  (:class:`ReviewSession`: walk, edit, save, align or accept a whole category;
  :func:`panel_summary` → :class:`PanelSummary`);
* :mod:`.sheet` — review sheets (front / side / top views per category,
  :mod:`pipeline.geometry.model_views`; PNG + HTML; not re-exported: it needs the ray caster and
  PIL, which the Blender extension does not have);
* :mod:`.overlay` — overlay geometry: :func:`overlay_geometry` builds, as plain arrays in
  Blender axes, what the viewport overlay draws;
* :mod:`.ring` — the benchmark camera ring, computed by the planner itself
  (:func:`ring_preview`).

Frames: every ``delta`` and point set is in the canonical frame (glTF axes: forward +x,
up +y, metres); only :func:`overlay_geometry` converts to Blender axes (z up) at the end.
The names below are re-exported so ``from pipeline import review; review.X`` keeps working.
"""
from __future__ import annotations

from .filters import (
    Progress,
    RecordFilter,
    categories,
    is_reviewed,
    progress,
    review_confidence,
    warning_kind,
    warning_kinds,
    warning_text,
)
from .overlay import (
    AXIS_LABELS,
    ORDER_GLYPHS,
    ORDER_TEXT,
    OVERLAY_COLORS,
    OverlayGeometry,
    axes_segments,
    box_segments,
    camera_segments,
    glyph_segments,
    overlay_geometry,
    size_text,
    symmetry_segments,
)
from .pending import (
    SIZE_MEASURES,
    ExemplarMatch,
    PendingEdit,
    apply_arguments,
    apply_delta,
    box_of,
    category_size_target,
    exemplar_edit,
    flip_forward_delta,
    propose_edit,
    quarter_turn,
    recentre_delta,
    rescale_delta,
    rotate_delta,
    size_measure,
)
from .ring import RingUnavailable, ring_preview
from .session import (
    MODEL_FILES,
    CategoryAccept,
    ChangedOnDiskError,
    DiskState,
    PanelSummary,
    ReviewSession,
    disk_state,
    frame_text,
    panel_summary,
    record_digest,
)

__all__ = [
    "AXIS_LABELS", "MODEL_FILES", "ORDER_GLYPHS", "ORDER_TEXT", "OVERLAY_COLORS", "SIZE_MEASURES",
    "CategoryAccept", "ChangedOnDiskError", "DiskState", "ExemplarMatch", "OverlayGeometry", "PanelSummary", "PendingEdit", "Progress", "RecordFilter", "ReviewSession",
    "RingUnavailable", "apply_arguments", "apply_delta", "axes_segments", "box_of", "box_segments", "camera_segments",
    "categories", "category_size_target", "disk_state", "exemplar_edit", "flip_forward_delta", "frame_text", "glyph_segments", "is_reviewed",
    "overlay_geometry", "panel_summary", "progress", "propose_edit", "quarter_turn", "recentre_delta",
    "record_digest", "rescale_delta", "review_confidence", "ring_preview", "rotate_delta", "size_measure",
    "size_text", "symmetry_segments", "warning_kind", "warning_kinds", "warning_text",
]
