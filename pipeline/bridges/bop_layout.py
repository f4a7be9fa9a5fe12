"""What a BOP-reading method needs of a dataset folder (filled in by
:mod:`~pipeline.bridges.sam6d`, :mod:`~pipeline.bridges.gigapose`,
:mod:`~pipeline.bridges.megapose`; written by :mod:`~pipeline.bridges.bop_method`)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BopMethodLayout:
    """A method's expectations, each taken from its public code (see the module that
    defines it).

    ``dataset_names``: names the method's code handles without special cases (it finds
    a dataset by name, so a poseforge benchmark is exported under one of them);
    ``refused_names``: names it special-cases in ways a poseforge dataset does not fit,
    with the reason; ``split``: the split folder it reads; ``model_dirs``: folders under
    the dataset that must hold ``obj_XXXXXX.ply`` + ``models_info.json``;
    ``detections``: path (under the export root, ``{name}`` filled in) of the
    CNOS-format detections file, or ``None``; ``howto``: the steps to run the method,
    ``{root}`` / ``{name}`` filled in; ``fixed_depth_scale``: ``(depth_scale mm, how to
    change it)`` when the method ignores ``scene_camera.json``'s ``depth_scale`` and assumes
    one (an export with another is noted).
    """

    method: str
    dataset_names: tuple
    refused_names: dict
    split: str
    model_dirs: tuple
    detections: str | None
    howto: str
    fixed_depth_scale: tuple | None = None
