"""Raw passes of one rendered frame: the contract between the Blender executor and
the pipeline's annotation step.

A raw frame is a folder (one per scene spec)::

    spec.json            # the scene spec that was executed
    rgb.png              # 8-bit sRGB colour render
    gt.exr               # float32 channels: planar depth (metres) and instance ids
    amodal/<inst>.exr    # per target instance: depth of the instance rendered alone
    ir_left.png          # optional: IR pair for active stereo (8- or 16-bit grey)
    ir_right.png
    meta.json            # written last: its presence marks the frame complete; the
                         # executor records key, blender_version, passes, timings,
                         # render_device {requested, type, devices, denoise_on_gpu,
                         # ground_truth: "CPU", warning} and ground_truth
                         # ("cycles" | "raycast": how gt.exr / amodal were made)

Channel names in ``gt.exr`` may be the plain ``depth`` / ``instance`` (as
:func:`write_raw_frame` writes them) or Blender's multilayer names
(``ViewLayer.Depth.Z``, ``ViewLayer.IndexOB.X`` / ``Object Index``); background depth
may be 0, inf or Blender's 1e10 and is read as 0. Row 0 is the top of the image.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.io_utils import atomic_path, write_json

META_FILE = "meta.json"
#: How ``gt.exr`` and ``amodal/`` are made (meta ``ground_truth``), the default first:
#: Embree ray casting of the spec's meshes at pixel centres (no ground-truth renders,
#: beside the RGB render), or 1-spp Cycles passes on the CPU.
GROUND_TRUTH_METHODS = ("raycast", "cycles")
#: Depth at or beyond this is background (Blender writes 1e10 where no surface is hit).
BACKGROUND_DEPTH = 1e5

_DEPTH_NAMES = ("depth", "Depth.Z", "Depth.V", "Z")
_INSTANCE_NAMES = ("instance", "IndexOB.X", "Object Index.X", "IndexOB.V", "IndexOB")


@dataclass
class RawFrame:
    """``rgb``: ``(h, w, 3) uint8``; ``depth``: ``(h, w) float32`` metres, 0 = none;
    ``instance``: ``(h, w) int32`` (0 = none); ``amodal``: instance id → ``(h, w) bool``;
    ``ir_left`` / ``ir_right``: ``(h', w') float32`` in [0, 1] or ``None``."""

    rgb: np.ndarray | None
    depth: np.ndarray
    instance: np.ndarray
    amodal: dict = field(default_factory=dict)
    ir_left: np.ndarray | None = None
    ir_right: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


def is_complete(frame_dir: str | Path) -> bool:
    return (Path(frame_dir) / META_FILE).is_file()


# --- EXR --------------------------------------------------------------------------------
def read_exr_channels(path: str | Path) -> dict:
    """All channels of an EXR file (every part) as ``name → (h, w) float32``."""
    import OpenEXR

    path = Path(path)
    try:
        f = OpenEXR.File(str(path), separate_channels=True)
    except Exception as e:  # OpenEXR raises plain exceptions with terse messages
        raise InputError(f"cannot read EXR: {e}", path) from None
    out = {}
    for part in f.parts:
        for name, ch in part.channels.items():
            out[name] = np.asarray(ch.pixels, dtype=np.float32)
    return out


def write_exr_channels(path: str | Path, channels: dict) -> None:
    """Write ``name → (h, w)`` float32 channels as a single-part scanline EXR (atomic)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    data = {name: np.ascontiguousarray(arr, dtype=np.float32) for name, arr in channels.items()}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, data) as f:
            f.write(str(tmp))


def _pick(channels: dict, names, path) -> np.ndarray:
    for want in names:
        for name, arr in channels.items():
            if name == want or name.endswith("." + want) or name.endswith(want):
                return arr
    raise InputError(f"no channel among {', '.join(names)} (has {', '.join(sorted(channels))})", path)


def _clean_depth(depth: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth, dtype=np.float32).copy()
    depth[~np.isfinite(depth) | (depth >= BACKGROUND_DEPTH) | (depth < 0)] = 0.0
    return depth


def read_depth_exr(path: str | Path) -> np.ndarray:
    """Planar depth ``(h, w) float32`` metres from an EXR with a depth channel (0 = none)."""
    return _clean_depth(_pick(read_exr_channels(path), _DEPTH_NAMES, path))


# --- images -----------------------------------------------------------------------------
def _read_png(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except Exception as e:
        raise InputError(f"cannot read image: {e}", path) from None


def _write_png(path: Path, arr: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")


# --- frames -----------------------------------------------------------------------------
#: PNG signature, then the IHDR chunk: length, type, width, height, bit depth, colour type.
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def rgb_png_bytes(frame_dir: str | Path) -> bytes | None:
    """The frame's ``rgb.png`` as it can go into a dataset unchanged — its bytes when it
    is an 8-bit RGB PNG (what the executor writes) — else ``None`` (absent, or another
    kind of PNG: decode it with :func:`read_raw_frame` and re-encode). Copying instead
    of decoding and re-encoding saves ≈ 30 ms per 640x480 image; pixels are the same."""
    path = Path(frame_dir) / "rgb.png"
    try:
        data = path.read_bytes()
    except OSError:
        return None
    # IHDR at bytes 8..33: bit depth at 24, colour type at 25 (2 = truecolour RGB).
    if len(data) < 33 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR" or data[24] != 8 or data[25] != 2:
        return None
    return data


def read_raw_frame(frame_dir: str | Path, rgb: bool = True) -> RawFrame:
    """Read a complete raw frame folder (see the module docstring); ``rgb=False`` leaves
    ``RawFrame.rgb`` ``None`` (a writer that copies :func:`rgb_png_bytes` needs no pixels)."""
    frame_dir = Path(frame_dir)
    if not is_complete(frame_dir):
        raise InputError("raw frame is incomplete (no meta.json)", frame_dir)
    meta = json.loads((frame_dir / META_FILE).read_text(encoding="utf-8"))
    gt_path = frame_dir / "gt.exr"
    ch = read_exr_channels(gt_path)
    depth = _clean_depth(_pick(ch, _DEPTH_NAMES, gt_path))
    instance = np.rint(_pick(ch, _INSTANCE_NAMES, gt_path)).astype(np.int32)
    instance[depth <= 0] = 0
    amodal = {}
    amodal_dir = frame_dir / "amodal"
    if amodal_dir.is_dir():
        for p in sorted(amodal_dir.iterdir()):
            if p.suffix == ".exr":
                amodal[int(p.stem)] = read_depth_exr(p) > 0
            elif p.suffix == ".png":
                amodal[int(p.stem)] = _read_png(p) > 0
    pixels = None
    if rgb and (frame_dir / "rgb.png").exists():
        pixels = _read_png(frame_dir / "rgb.png")[..., :3]
    ir: list[np.ndarray | None] = []
    for side in ("ir_left", "ir_right"):
        p = frame_dir / f"{side}.png"
        if p.exists():
            raw = _read_png(p)
            full_scale = 65535.0 if raw.dtype.itemsize > 1 else 255.0  # by bit depth, not by values
            img = raw.astype(np.float32)
            if img.ndim == 3:
                img = img[..., :3].mean(axis=2)
            ir.append(img / full_scale)
        else:
            ir.append(None)
    return RawFrame(pixels, depth, instance, amodal, ir[0], ir[1], meta)


def write_raw_frame(frame_dir: str | Path, frame: RawFrame, spec: dict | None = None) -> None:
    """Write a raw frame the way the executor does (used by tests and by non-Blender
    backends); ``meta.json`` is written last."""
    frame_dir = Path(frame_dir)
    frame_dir.mkdir(parents=True, exist_ok=True)
    if spec is not None:
        write_json(frame_dir / "spec.json", spec)
    if frame.rgb is not None:
        _write_png(frame_dir / "rgb.png", np.asarray(frame.rgb, dtype=np.uint8))
    write_exr_channels(frame_dir / "gt.exr", {"depth": frame.depth, "instance": frame.instance.astype(np.float32)})
    for inst, mask in frame.amodal.items():
        write_exr_channels(frame_dir / "amodal" / f"{int(inst)}.exr", {"depth": np.asarray(mask, dtype=np.float32)})
    for side, img in (("ir_left", frame.ir_left), ("ir_right", frame.ir_right)):
        if img is not None:
            _write_png(frame_dir / f"{side}.png", np.clip(np.rint(np.asarray(img) * 65535.0), 0, 65535).astype(np.uint16))
    write_json(frame_dir / META_FILE, frame.meta or {})
