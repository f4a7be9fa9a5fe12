"""The review UI: properties, operators, panels, shortcuts and the viewport overlay.

Registered by the extension's ``register()``; classes go through
``bpy.utils.register_classes_factory``. Pure logic is :mod:`pipeline.review`.
"""
from __future__ import annotations

import bpy

from . import keymap, operators, overlay, panels, properties, state

CLASSES = properties.CLASSES + operators.CLASSES + panels.CLASSES
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    properties.attach()
    keymap.register()
    overlay.add_handlers()


def unregister():
    overlay.remove_handlers()
    keymap.unregister()
    properties.detach()
    _unregister_classes()
    state.close_all()
