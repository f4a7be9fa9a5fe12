"""What both recipes (:mod:`.benchmark`, :mod:`.dr`) share: reading a template and
applying overrides, the seeded generators, the camera intrinsics, the sensor passes a
depth model asks for, and BOP's image limit per scene.

Frame keys (``<split>/<scene:06d>/<im:06d>``) and raw frame folders are
:mod:`pipeline.frame_key`'s: the render job and the dataset writers name frames by them
without importing planning.
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputError

#: BOP's largest scene: a recipe starts another scene id past this many images.
MAX_IMAGES_PER_SCENE = 1000


def read_template(path: str | Path) -> dict:
    """The recipe YAML at ``path`` as a dict; :class:`InputError` naming the file when it
    is missing, not YAML or not a mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("template not found", path) from None
    except yaml.YAMLError as e:
        raise InputError(f"invalid YAML: {e}".splitlines()[0], path) from None
    if not isinstance(data, dict):
        raise InputError("template must be a mapping", path)
    return data


def apply_overrides(template: dict, overrides: dict | None) -> dict:
    """A copy of ``template`` with ``overrides`` applied: nested dicts merge, dotted keys
    (``"views.n_views": 4``) set one leaf. Unknown top-level sections are refused."""
    out = copy.deepcopy(template)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        parts = key.split(".")
        if parts[0] not in out:
            raise InputError(f"unknown template key {key!r}")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        if isinstance(value, dict) and isinstance(node.get(parts[-1]), dict):
            node[parts[-1]] = apply_overrides(node[parts[-1]], value) if value else node[parts[-1]]
        else:
            node[parts[-1]] = value
    return out


def camera_intrinsics(cam: dict) -> tuple:
    """``(K (3, 3) float64 px, width, height)`` from a template's ``camera`` section
    (``resolution``; ``fx``/``fy``/``cx``/``cy`` or ``hfov_deg``, default 60°; principal
    point at the image centre, pixel centres at integers)."""
    width, height = (int(v) for v in cam["resolution"])
    fx = cam.get("fx") or (width / 2.0) / np.tan(np.radians(float(cam.get("hfov_deg", 60.0))) / 2.0)
    fy = cam.get("fy") or fx
    cx = cam.get("cx") if cam.get("cx") is not None else (width - 1) / 2.0
    cy = cam.get("cy") if cam.get("cy") is not None else (height - 1) / 2.0
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
    return K, width, height


def derive_rng(seed: int, *keys: int) -> np.random.Generator:
    """A generator for one purpose, independent of planning order (so any subset or
    worker count draws the same values): ``SeedSequence([seed & 0xFFFFFFFF, *keys])``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *[int(k) for k in keys]]))


def add_sensor_passes(specs: list, output: dict) -> None:
    """Ask for the IR pair where the template's ``output`` depth model needs one (active
    stereo): sets ``spec.ir`` and adds the ``ir`` pass of every spec, in place."""
    from ..sensors import get_depth_model

    model = get_depth_model(str(output.get("depth_model", "ideal")), output.get("depth_profile"))
    if "ir" not in getattr(model, "needs_passes", ()):
        return
    for spec in specs:
        spec.ir = model.ir_spec(spec)
        if "ir" not in spec.passes:
            spec.passes.append("ir")
