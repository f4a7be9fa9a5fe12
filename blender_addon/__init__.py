"""poseforge's Blender side: the only package that imports ``bpy`` / ``mathutils``.

* As a Blender extension (``blender_manifest.toml``): ``register()`` adds the review UI
  (View3D › Sidebar › poseforge).
* As a plain package under the ``bpy`` wheel or ``blender -b -P``: the executor
  (:mod:`.executor`) builds and renders scene specs and :mod:`.catalog_import` loads
  catalog models; nothing needs registering.

``make addon`` (:mod:`.build_extension`) builds the installable zip; ``README.md`` here
documents install, the review workflow and the shortcuts.

Pure logic lives in ``pipeline/``; modules here read properties, call it, and talk to
Blender. Imports inside this package are relative, as extensions require.
"""


def register():
    from . import ui

    ui.register()


def unregister():
    from . import ui

    ui.unregister()
