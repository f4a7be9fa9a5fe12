"""Geometry without Blender: Embree ray casting through a pinhole camera
(:mod:`.raycast`, the independent oracle), a spec's meshes (:mod:`.spec_geometry`), full
silhouettes not cut by the image border (:mod:`.silhouette`) and shaded canonical views
of a model (:mod:`.model_views`).

Stands on :mod:`pipeline.core` and :mod:`pipeline.scene`.
"""
