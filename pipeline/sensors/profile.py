"""Sensor profiles: the numbers that describe a stereo depth camera (YAML, validated).

The default is ``configs/sensors/d415.yaml`` (Intel RealSense D415, every value with its
source). A profile is a mapping with these sections (lengths in metres, angles in
degrees, poses in the *depth frame* = the left IR camera, OpenCV axes)::

    schema_version: 1
    name: str
    rgb:       {width, height, fx, fy, cx, cy, translation_m: [3], rotation: 3x3}
    ir:        {width, height, fx, fy, cx, cy, baseline_m}      # rectified pair
    projector: {translation_m: [3], width, height, fx, fy, cx, cy,
                pattern: {seed, dots_per_kilopixel, dot_sigma_px, background}}
    depth:     {disparity_search_px, max_depth_m, sigma_disparity_px, subpixel_px,
                unit_m, registered_to: rgb}
    parametric:    {grazing_angle_deg, edge_fattening_px, flying_pixel_fraction, depth_jump_m}
    active_stereo: {ir_scale, samples, projector_power_w, ambient_scale,
                    ir_noise: {speckle_sigma, thermal_sigma, bits},
                    sgbm: {block_size, p1_per_pixel, p2_per_pixel, uniqueness_ratio,
                           speckle_window_size, speckle_range, disp12_max_diff,
                           pre_filter_cap, mode},
                    subpixel_refine: {window, iterations}}   # optional

``disparity_search_px`` and ``sigma_disparity_px`` refer to the full IR resolution, so
the minimum depth is ``fx_ir · baseline / disparity_search_px`` whatever the render size.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.resources import data_file

SCHEMA_VERSION = 1
#: The D415 profile shipped with poseforge.
DEFAULT_PROFILE = data_file("configs/sensors/d415.yaml")

_CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy")
#: section → (required numeric keys, optional sub-sections)
_REQUIRED = {
    "rgb": _CAMERA_KEYS,
    "ir": _CAMERA_KEYS + ("baseline_m",),
    "projector": _CAMERA_KEYS,
    "depth": ("disparity_search_px", "max_depth_m", "sigma_disparity_px", "subpixel_px", "unit_m"),
    "parametric": ("grazing_angle_deg", "edge_fattening_px", "flying_pixel_fraction", "depth_jump_m"),
    "active_stereo": ("ir_scale", "samples", "projector_power_w", "ambient_scale"),
}
_SUBSECTIONS = {
    ("projector", "pattern"): ("seed", "dots_per_kilopixel", "dot_sigma_px", "background"),
    ("active_stereo", "ir_noise"): ("speckle_sigma", "thermal_sigma", "bits"),
    ("active_stereo", "sgbm"): (
        "block_size", "p1_per_pixel", "p2_per_pixel", "uniqueness_ratio", "speckle_window_size",
        "speckle_range", "disp12_max_diff", "pre_filter_cap",
    ),
}
SGBM_MODES = ("SGBM", "HH", "SGBM_3WAY", "HH4")


def _K(sec: dict, scale: float = 1.0) -> np.ndarray:
    """``(3, 3)`` pinhole matrix of a camera section resized by ``scale`` (pixel centres
    at integers: ``c' = (c + 0.5) · s − 0.5``)."""
    s = float(scale)
    return np.array(
        [[sec["fx"] * s, 0.0, (sec["cx"] + 0.5) * s - 0.5],
         [0.0, sec["fy"] * s, (sec["cy"] + 0.5) * s - 0.5],
         [0.0, 0.0, 1.0]]
    )


def _pose(translation, rotation=None) -> np.ndarray:
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


@dataclass
class SensorProfile:
    """A validated profile (``data`` is the raw mapping; ``path`` where it came from)."""

    data: dict
    path: str | None = None

    # --- sections ---------------------------------------------------------------
    def __getitem__(self, key):
        """A raw profile section (``"ir"``, ``"depth"``, ``"active_stereo"`` ...) as a dict."""
        return self.data[key]

    @property
    def name(self) -> str:
        """The profile's ``name`` (``"sensor"`` when it has none)."""
        return str(self.data.get("name", "sensor"))

    # --- geometry ---------------------------------------------------------------
    @property
    def baseline_m(self) -> float:
        """Stereo baseline ``B`` in metres (left → right IR camera, along +x)."""
        return float(self.data["ir"]["baseline_m"])

    @property
    def fx_ir(self) -> float:
        """IR focal length in pixels at full IR resolution."""
        return float(self.data["ir"]["fx"])

    @property
    def min_depth_m(self) -> float:
        """``fx_ir · B / disparity_search_px`` — nearer surfaces are out of the search range."""
        return self.fx_ir * self.baseline_m / float(self.data["depth"]["disparity_search_px"])

    @property
    def max_depth_m(self) -> float:
        """Farthest valid depth in metres (farther pixels are invalid, 0)."""
        return float(self.data["depth"]["max_depth_m"])

    def K_rgb(self, scale: float = 1.0) -> np.ndarray:
        """Colour camera ``K (3, 3) float64`` px for the image scaled by ``scale``."""
        return _K(self.data["rgb"], scale)

    def K_ir(self, scale: float = 1.0) -> np.ndarray:
        """IR camera ``K (3, 3) float64`` px (both IR cameras, rectified) at ``scale``."""
        return _K(self.data["ir"], scale)

    def K_projector(self) -> np.ndarray:
        """Projector ``K (3, 3) float64`` in pattern pixels."""
        return _K(self.data["projector"])

    def ir_size(self, scale: float = 1.0) -> tuple[int, int]:
        """``(width, height)`` px of the IR images at ``scale``."""
        ir = self.data["ir"]
        return int(round(ir["width"] * scale)), int(round(ir["height"] * scale))

    def rgb_size(self, scale: float = 1.0) -> tuple[int, int]:
        """``(width, height)`` px of the colour image at ``scale``."""
        rgb = self.data["rgb"]
        return int(round(rgb["width"] * scale)), int(round(rgb["height"] * scale))

    @property
    def T_left_rgb(self) -> np.ndarray:
        """``(4, 4) float64``, metres: colour camera → depth (left IR) frame."""
        rgb = self.data["rgb"]
        return _pose(rgb.get("translation_m", [0.0, 0.0, 0.0]), rgb.get("rotation"))

    @property
    def T_left_right(self) -> np.ndarray:
        """``(4, 4) float64``, metres: right IR camera → left IR frame (rectified:
        +baseline along x)."""
        return _pose([self.baseline_m, 0.0, 0.0])

    @property
    def T_left_projector(self) -> np.ndarray:
        """``(4, 4) float64``, metres: projector → left IR frame (projector looks along
        +z like the cameras)."""
        proj = self.data["projector"]
        return _pose(proj["translation_m"], proj.get("rotation"))


def _check_number(value, where: str, path, positive: bool = False, nonneg: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f"sensor profile field {where} must be a number, got {value!r}", path)
    if positive and value <= 0:
        raise InputError(f"sensor profile field {where} must be > 0, got {value!r}", path)
    if nonneg and value < 0:
        raise InputError(f"sensor profile field {where} must be >= 0, got {value!r}", path)


def validate_profile(data: dict, path=None) -> None:
    """Raise :class:`InputError` naming the file and the first bad field."""
    if not isinstance(data, dict):
        raise InputError("sensor profile must be a mapping", path)
    if data.get("schema_version") != SCHEMA_VERSION:
        raise InputError(f"sensor profile schema_version must be {SCHEMA_VERSION}, got {data.get('schema_version')!r}", path)
    for section, keys in _REQUIRED.items():
        sec = data.get(section)
        if not isinstance(sec, dict):
            raise InputError(f"sensor profile has no section {section!r}", path)
        for key in keys:
            if key not in sec:
                raise InputError(f"sensor profile field {section}.{key} is missing", path)
            nonneg = key in ("cx", "cy", "sigma_disparity_px", "edge_fattening_px", "flying_pixel_fraction", "ambient_scale")
            _check_number(sec[key], f"{section}.{key}", path, positive=not nonneg, nonneg=nonneg)
    for (section, sub), keys in _SUBSECTIONS.items():
        sec = data[section].get(sub)
        if not isinstance(sec, dict):
            raise InputError(f"sensor profile has no section {section}.{sub}", path)
        for key in keys:
            if key not in sec:
                raise InputError(f"sensor profile field {section}.{sub}.{key} is missing", path)
            _check_number(sec[key], f"{section}.{sub}.{key}", path, nonneg=True)
    for section in ("rgb", "projector"):
        t = np.asarray(data[section].get("translation_m", [0.0, 0.0, 0.0]), dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InputError(f"sensor profile field {section}.translation_m must be 3 numbers", path)
        R = data[section].get("rotation")
        if R is not None:
            R = np.asarray(R, dtype=np.float64)
            if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise InputError(f"sensor profile field {section}.rotation must be a 3x3 rotation matrix", path)
    if data["depth"].get("registered_to", "rgb") != "rgb":
        raise InputError("sensor profile field depth.registered_to must be 'rgb'", path)
    mode = data["active_stereo"]["sgbm"].get("mode", "SGBM_3WAY")
    if mode not in SGBM_MODES:
        raise InputError(f"sensor profile field active_stereo.sgbm.mode must be one of {', '.join(SGBM_MODES)}, got {mode!r}", path)
    if int(data["active_stereo"]["sgbm"]["block_size"]) % 2 == 0:
        raise InputError("sensor profile field active_stereo.sgbm.block_size must be odd", path)
    refine = data["active_stereo"].get("subpixel_refine")
    if refine is not None:
        if not isinstance(refine, dict) or "window" not in refine or "iterations" not in refine:
            raise InputError("sensor profile field active_stereo.subpixel_refine needs window and iterations", path)
        _check_number(refine["window"], "active_stereo.subpixel_refine.window", path, positive=True)
        _check_number(refine["iterations"], "active_stereo.subpixel_refine.iterations", path, nonneg=True)
    if not 0.0 <= float(data["parametric"]["flying_pixel_fraction"]) <= 1.0:
        raise InputError("sensor profile field parametric.flying_pixel_fraction must be in [0, 1]", path)


def load_profile(profile: str | Path | dict | SensorProfile | None = None) -> SensorProfile:
    """A validated :class:`SensorProfile` from a YAML path, a mapping, or ``None`` (D415)."""
    if isinstance(profile, SensorProfile):
        return profile
    if isinstance(profile, dict):
        data = copy.deepcopy(profile)
        validate_profile(data)
        return SensorProfile(data)
    import yaml

    path = DEFAULT_PROFILE if profile is None else Path(profile)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("sensor profile not found", path) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"invalid YAML{where}: {getattr(e, 'problem', e)}", path) from None
    validate_profile(data, path)
    return SensorProfile(data, str(path))
