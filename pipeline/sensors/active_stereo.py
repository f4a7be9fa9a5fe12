"""Active-stereo depth, as SAPIEN's StereoDepthSensor does it: Blender renders the left
and right IR images with the projector's dot pattern (``blender_addon/ir.py``), sensor
noise is added here, OpenCV's semi-global matching finds the disparity, and the depth
of the left IR camera is registered into the RGB frame.

The spec's ``ir`` section (:meth:`ActiveStereoDepth.ir_spec`) places the IR pair and the
projector from the profile: left IR = depth camera at ``T_left_rgb⁻¹`` in the RGB camera.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.frames import invert_transform
from ..scene.scene_spec import IRSpec
from .pattern import write_pattern_png
from .profile import load_profile
from .stereo import (
    disparity_to_depth,
    num_disparities,
    refine_subpixel,
    register_depth,
    sgbm_disparity,
)

#: Default folder for pattern PNGs when the planner gives none (content-addressed names).
PATTERN_CACHE = Path(tempfile.gettempdir()) / "poseforge_patterns"


def add_ir_noise(img: np.ndarray, rng: np.random.Generator, speckle_sigma: float, thermal_sigma: float,
                 gain: float = 1.0, bits: int = 8) -> np.ndarray:
    """An IR image ``(h, w)`` in [0, 1] (linear) as the sensor reads it: ``gain · I`` times
    ``(1 + speckle_sigma · n₁)`` (multiplicative laser speckle) plus ``thermal_sigma · n₂``
    (additive read/thermal noise, fraction of full scale), clipped and quantized to
    ``bits``; returned as ``uint8`` (what StereoSGBM matches)."""
    i = np.asarray(img, dtype=np.float32) * np.float32(gain)
    i = i * (1.0 + np.float32(speckle_sigma) * rng.standard_normal(i.shape, dtype=np.float32))
    i += np.float32(thermal_sigma) * rng.standard_normal(i.shape, dtype=np.float32)
    levels = float(2 ** int(bits) - 1)
    q = np.rint(np.clip(i, 0.0, 1.0) * levels) / levels
    return np.rint(q * 255.0).astype(np.uint8)


def auto_gain(img: np.ndarray, target: float = 0.8, percentile: float = 99.0,
              limits: tuple = (0.25, 16.0)) -> float:
    """Gain that maps the image's ``percentile`` to ``target`` (the sensor's auto exposure)."""
    ref = float(np.percentile(np.asarray(img, dtype=np.float32), percentile))
    if ref <= 0:
        return limits[1]
    return float(np.clip(target / ref, *limits))


class ActiveStereoDepth:
    """The ``active-stereo`` depth model.

    ``profile``: path, mapping or ``None`` (D415); ``ir_scale``: IR render size relative to
    the profile's IR resolution (default from the profile, 0.5 = the D415's 640x360
    mode); ``samples``: Cycles samples per IR render; ``pattern_dir``: where
    :meth:`ir_spec` writes the pattern PNG.
    """

    name = "active-stereo"
    needs_passes: tuple = ("ir",)

    def __init__(self, profile=None, ir_scale: float | None = None, samples: int | None = None,
                 pattern_dir: str | Path | None = None, **_):
        self.profile = load_profile(profile)
        act = self.profile["active_stereo"]
        self.ir_scale = float(act["ir_scale"] if ir_scale is None else ir_scale)
        self.samples = int(act["samples"] if samples is None else samples)
        self.pattern_dir = Path(pattern_dir) if pattern_dir is not None else PATTERN_CACHE

    # --- planning ---------------------------------------------------------------------
    def ir_spec(self, spec, pattern_dir: str | Path | None = None) -> IRSpec:
        """The IR section for ``spec`` (a :class:`SceneSpec`): IR pair and projector from
        the profile, the depth camera registered to ``spec.camera`` via the profile's
        extrinsics, projector power scaled by the squared distance to the scene's targets
        (a fixed auto-exposure, so the pattern neither saturates near nor fades far)."""
        p = self.profile
        w, h = p.ir_size(self.ir_scale)
        pattern = write_pattern_png(p, pattern_dir or self.pattern_dir)
        T_cam_left = invert_transform(p.T_left_rgb)
        act = p["active_stereo"]
        z_ref = max(self._target_distance(spec, T_cam_left), p.min_depth_m)
        return IRSpec(
            K=p.K_ir(self.ir_scale).tolist(), width=w, height=h,
            T_left_right=p.T_left_right.tolist(), T_left_projector=p.T_left_projector.tolist(),
            K_projector=p.K_projector().tolist(), pattern=str(pattern),
            projector_power=float(act["projector_power_w"]) * z_ref ** 2,
            ambient_scale=float(act["ambient_scale"]), T_cam_left=T_cam_left.tolist(), samples=self.samples,
        )

    @staticmethod
    def _target_distance(spec, T_cam_left: np.ndarray) -> float:
        """Depth (m) along the left IR axis of the targets' centre (or all objects')."""
        objs = spec.targets or spec.objects
        if not objs:
            return 1.0
        centres = np.array([np.asarray(o.T_world_object, dtype=np.float64)[:3, 3] for o in objs])
        T_left_world = invert_transform(np.asarray(spec.camera.T_world_cam, dtype=np.float64) @ T_cam_left)
        z = centres @ T_left_world[2, :3] + T_left_world[2, 3]
        z = z[z > 0]
        return float(np.median(z)) if len(z) else 1.0

    # --- simulation -------------------------------------------------------------------
    def disparity(self, ir_left: np.ndarray, ir_right: np.ndarray, ir: IRSpec, rng: np.random.Generator) -> np.ndarray:
        """Disparity ``(h', w') float32`` px of the IR pair after sensor noise (≤ 0 = none)."""
        act = self.profile["active_stereo"]
        noise = act["ir_noise"]
        gain = auto_gain(ir_left)
        left = add_ir_noise(ir_left, rng, noise["speckle_sigma"], noise["thermal_sigma"], gain, int(noise["bits"]))
        right = add_ir_noise(ir_right, rng, noise["speckle_sigma"], noise["thermal_sigma"], gain, int(noise["bits"]))
        scale = float(np.asarray(ir.K)[0, 0]) / self.profile.fx_ir
        n_disp = num_disparities(self.profile["depth"]["disparity_search_px"], scale)
        disp = sgbm_disparity(left, right, act["sgbm"], n_disp)
        refine = act.get("subpixel_refine") or {}
        if int(refine.get("iterations", 0)) > 0:
            disp = refine_subpixel(left, right, disp, int(refine["window"]), int(refine["iterations"]))
        # The matcher reports disparity in steps of subpixel_px (1/32 px on the D415) at full
        # resolution, i.e. subpixel_px · scale here.
        q = float(self.profile["depth"]["subpixel_px"]) * scale
        return np.where(disp > 0, np.rint(disp / q) * q, disp).astype(np.float32)

    def simulate(self, frame, spec, rng: np.random.Generator) -> np.ndarray:
        """Measured depth ``(h, w) float32`` m in the RGB camera (``spec.camera``), 0 = invalid."""
        ir = spec.ir
        if ir is None or frame.ir_left is None or frame.ir_right is None:
            raise InputError(f"{spec.key}: the active-stereo depth model needs the IR pair "
                             "(add model.ir_spec(spec) as the spec's ir section and the 'ir' pass)")
        if np.shape(frame.ir_left) != (int(ir.height), int(ir.width)) or np.shape(frame.ir_right) != np.shape(frame.ir_left):
            raise InputError(f"{spec.key}: IR images are {np.shape(frame.ir_left)} and {np.shape(frame.ir_right)}, "
                             f"the spec's ir section says {ir.width}x{ir.height}")
        K_ir = np.asarray(ir.K, dtype=np.float64)
        baseline = float(np.linalg.norm(np.asarray(ir.T_left_right, dtype=np.float64)[:3, 3]))
        disp = self.disparity(frame.ir_left, frame.ir_right, ir, rng)
        d_min = K_ir[0, 0] * baseline / self.profile.max_depth_m
        z_left = disparity_to_depth(disp, K_ir[0, 0], baseline, min_disparity=d_min)
        T_rgb_left = np.asarray(ir.T_cam_left, dtype=np.float64)
        cam = spec.camera
        depth = register_depth(z_left, K_ir, cam.K, T_rgb_left, int(cam.width), int(cam.height))
        unit = float(self.profile["depth"]["unit_m"])
        return (np.rint(depth / unit) * unit).astype(np.float32)
