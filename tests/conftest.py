"""Session set-up shared by every test module."""
import importlib.util

# pymeshlab bundles its own libembree4; once it is loaded, a later `import bpy` in the
# same process fails (undefined symbol rtcGetSceneTraversable), while the other order
# works. The product never imports both in one process in the bad order (Blender work
# runs in worker subprocesses or inside Blender), but the test session does, in an order
# pytest decides, so bpy is imported first here when it is installed.
if importlib.util.find_spec("bpy") is not None:
    import bpy  # noqa: F401  (imported for its side effect: the load order above)
