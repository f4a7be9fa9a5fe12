"""The name of one rendered frame, written once for everyone who files frames by it.

A frame of a scene spec (``spec.frame``: ``split``, ``scene_id``, ``im_id``) is known
by its key ``<split>/<scene:06d>/<im:06d>``: the BOP layout of its scene folder and
image stem. The planners' specs (:attr:`pipeline.scene.scene_spec.SceneSpec.key`), the render
job (raw frame folders, failure lists), the dataset writers and the run summaries all
call these functions. Below every package that uses it (no imports from ``pipeline``).
"""
from __future__ import annotations

from pathlib import Path


def scene_folder_name(scene_id: int) -> str:
    """A BOP scene folder's name: ``<scene:06d>``."""
    return f"{int(scene_id):06d}"


def frame_key(split: str, scene_id: int, im_id: int) -> str:
    """``<split>/<scene:06d>/<im:06d>``, e.g. ``test/000001/000004``."""
    return f"{split}/{scene_folder_name(scene_id)}/{int(im_id):06d}"


def frame_key_of(frame: dict) -> str:
    """The key of a spec's ``frame`` dict (``split``, ``scene_id``, ``im_id``)."""
    return frame_key(str(frame["split"]), frame["scene_id"], frame["im_id"])


def raw_frame_dir(raw_root: str | Path, spec) -> Path:
    """Where the executor writes the raw frame of ``spec`` (a
    :class:`~pipeline.scene.scene_spec.SceneSpec` or its dict): ``raw_root/<frame key>``."""
    frame = spec["frame"] if isinstance(spec, dict) else spec.frame
    return Path(raw_root) / frame_key_of(frame)
