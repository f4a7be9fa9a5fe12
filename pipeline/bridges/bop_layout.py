"""What a BOP-reading method needs of a dataset folder (filled in by
:mod:`~pipeline.bridges.sam6d`, :mod:`~pipeline.bridges.gigapose`,
:mod:`~pipeline.bridges.megapose`; written by :mod:`~pipeline.bridges.bop_method`)."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: ``(visible mask (h, w) bool, depth (h, w) m (0 = none), K (3, 3), model diameter m)``
#: → why the method's loader drops this detection, or ``None`` when it keeps it.
DetectionCheck = Callable[[np.ndarray, np.ndarray, np.ndarray, float], "str | None"]


@dataclass(frozen=True)
class BopMethodLayout:
    """A method's expectations, each taken from its public code at the commit named
    in ``checked_against`` (see the module that defines it).

    ``dataset_names``: names the method's code handles without special cases (it finds
    a dataset by name, so a poseforge benchmark is exported under one of them);
    ``refused_names``: names it special-cases in ways a poseforge dataset does not fit,
    with the reason; ``split``: the split folder it reads; ``model_dirs``: folders under
    the dataset that must hold ``obj_XXXXXX.ply`` + ``models_info.json``;
    ``detections``: paths (under the export root, ``{name}`` / ``{cnos_file}`` filled in)
    of the CNOS-format detections file the method opens, several when its versions
    differ (empty: it reads none); ``detection_check``: the loader's per-detection
    filter (:data:`DetectionCheck`), so that no detection it would drop is exported;
    ``images_need_target_and_detection``: the loader fails on a split image without a
    BOP19 target or without a detection, so the split lists only images that have both;
    ``howto``: the steps to run the method, ``{root}`` / ``{name}`` filled in;
    ``fixed_depth_scale``: ``(depth_scale mm, how to change it)`` when the method
    ignores ``scene_camera.json``'s ``depth_scale`` and assumes one (an export with
    another is noted); ``checked_against``: ``owner/repo@short sha`` of the code read.
    """

    method: str
    dataset_names: tuple
    refused_names: dict
    split: str
    model_dirs: tuple
    detections: tuple[str, ...]
    howto: str
    checked_against: str
    fixed_depth_scale: tuple | None = None
    detection_check: DetectionCheck | None = None
    images_need_target_and_detection: bool = False
