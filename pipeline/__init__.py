"""poseforge: synthetic data and evaluation for open-set 6D object pose, size and shape.

``pipeline`` is plain Python and never imports ``bpy``; ``blender_addon`` is the only
code that touches Blender. See :mod:`pipeline.core.frames` for the one pose convention.
"""
__version__ = "0.1.0"
