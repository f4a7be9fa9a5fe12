"""Keyboard shortcuts of the review UI (3D View; change them in Preferences › Keymap).

Ctrl+Alt is the common prefix, so no default 3D-View key is shadowed.
"""
from __future__ import annotations

import bpy

from pipeline.core.symmetry import STANDARD_NAMES

#: (operator, key, modifiers, properties, what) — the README's shortcut table is this list.
SHORTCUTS = [
    ("poseforge.step", "PAGE_DOWN", {"ctrl": True, "alt": True}, {"offset": 1}, "next model"),
    ("poseforge.step", "PAGE_UP", {"ctrl": True, "alt": True}, {"offset": -1}, "previous model"),
    ("poseforge.rotate", "X", {"ctrl": True, "alt": True}, {"axis": "x", "angle": 90.0}, "rotate +90° about x (forward)"),
    ("poseforge.rotate", "X", {"ctrl": True, "alt": True, "shift": True}, {"axis": "x", "angle": -90.0}, "rotate −90° about x"),
    ("poseforge.rotate", "Y", {"ctrl": True, "alt": True}, {"axis": "y", "angle": 90.0}, "rotate +90° about y (up)"),
    ("poseforge.rotate", "Y", {"ctrl": True, "alt": True, "shift": True}, {"axis": "y", "angle": -90.0}, "rotate −90° about y"),
    ("poseforge.rotate", "Z", {"ctrl": True, "alt": True}, {"axis": "z", "angle": 90.0}, "rotate +90° about z (side)"),
    ("poseforge.rotate", "Z", {"ctrl": True, "alt": True, "shift": True}, {"axis": "z", "angle": -90.0}, "rotate −90° about z"),
    ("poseforge.flip_forward", "F", {"ctrl": True, "alt": True}, {}, "flip forward (180° about up)"),
    ("poseforge.recentre", "C", {"ctrl": True, "alt": True}, {}, "re-centre on the box centre"),
    ("poseforge.propose", "P", {"ctrl": True, "alt": True}, {}, "rerun the automatic proposal"),
    ("poseforge.accept", "A", {"ctrl": True, "alt": True}, {}, "accept pose and symmetry as they are"),
    ("poseforge.same_as_exemplar", "E", {"ctrl": True, "alt": True}, {}, "same frame as the category's exemplar"),
    ("poseforge.revert", "R", {"ctrl": True, "alt": True}, {}, "revert unsaved edits"),
    ("poseforge.save", "S", {"ctrl": True, "alt": True}, {"and_next": False}, "save"),
    ("poseforge.save", "RET", {"ctrl": True, "alt": True}, {"and_next": True}, "save and go to the next model"),
] + [
    ("poseforge.set_symmetry", key, {"ctrl": True, "alt": True}, {"label": name}, f"symmetry {name}")
    for key, name in zip(("ONE", "TWO", "THREE", "FOUR", "FIVE", "SIX", "SEVEN", "EIGHT"), STANDARD_NAMES)
]

_ITEMS: list = []


def register() -> int:
    """Add the shortcuts to the add-on keyconfig; returns how many were added (0 when
    Blender has no keyconfigs, e.g. some background runs)."""
    keyconfig = bpy.context.window_manager.keyconfigs.addon
    if keyconfig is None:
        return 0
    km = keyconfig.keymaps.new(name="3D View", space_type="VIEW_3D")
    for idname, key, mods, props, _ in SHORTCUTS:
        kmi = km.keymap_items.new(idname, key, "PRESS", **mods)
        for name, value in props.items():
            setattr(kmi.properties, name, value)
        _ITEMS.append((km, kmi))
    return len(SHORTCUTS)


def unregister() -> None:
    while _ITEMS:
        km, kmi = _ITEMS.pop()
        try:
            km.keymap_items.remove(kmi)
        except (ReferenceError, RuntimeError):
            pass
