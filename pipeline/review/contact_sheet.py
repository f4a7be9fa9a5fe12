"""A contact sheet PNG of a BOP dataset: does the ground truth sit on the pixels?

Per chosen image two tiles: the RGB with each GT instance's 3D box (from
``models_info``, mm) and its canonical axes (x red, y green, z blue) projected with
``cam_K`` and the GT pose, the visible-mask outline in yellow; and the masks (amodal
grey, visible in the instance's colour) with ``im_id`` and ``visib_fract``.
Reads only the dataset files.
"""
from __future__ import annotations

from itertools import product
from pathlib import Path

import numpy as np

from ..bop.schema import (
    MODELS_INFO_FILE,
    SCENE_CAMERA_FILE,
    SCENE_GT_FILE,
    SCENE_GT_INFO_FILE,
    camera_K,
    parse_scene_gt_entry,
    visib_fract,
)
from ..core.errors import InputError
from ..core.io_utils import read_json, write_bytes

_COLORS = [(230, 60, 60), (60, 200, 90), (70, 120, 240), (240, 200, 40), (200, 80, 220), (40, 210, 220)]


def box_corners_mm(info: dict) -> np.ndarray:
    """The 8 corners ``(8, 3)`` mm of a model's box from its BOP ``models_info`` entry."""
    lo = np.array([info["min_x"], info["min_y"], info["min_z"]], dtype=np.float64)
    size = np.array([info["size_x"], info["size_y"], info["size_z"]], dtype=np.float64)
    return np.array([lo + size * np.array(c) for c in product((0, 1), repeat=3)])


#: Corner index pairs of the 12 box edges (corners ordered as :func:`box_corners_mm`).
BOX_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def _project(K, R, t, pts):
    P = pts @ R.T + t
    z = np.clip(P[:, 2:3], 1e-6, None)
    return (P[:, :2] / z) @ K[:2, :2].T + K[:2, 2], P[:, 2] > 1e-6


def draw_gt(rgb: np.ndarray, K, gts: list, infos: dict, visib_masks: list) -> np.ndarray:
    """RGB ``(h, w, 3) uint8`` with boxes, axes and visible-mask outlines drawn."""
    import cv2

    img = np.ascontiguousarray(rgb.copy())
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    for k, gt in enumerate(gts):
        R, t, obj_id = parse_scene_gt_entry(gt)
        info = infos.get(str(obj_id))
        if k < len(visib_masks) and visib_masks[k] is not None:
            contours, _ = cv2.findContours(visib_masks[k].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, contours, -1, (255, 230, 0), 1)
        if info is None:
            continue
        uv, ok = _project(K, R, t, box_corners_mm(info))
        color = _COLORS[k % len(_COLORS)]
        for a, b in BOX_EDGES:
            if ok[a] and ok[b]:
                cv2.line(img, tuple(np.rint(uv[a]).astype(int)), tuple(np.rint(uv[b]).astype(int)), color, 1, cv2.LINE_AA)
        length = 0.5 * max(info["size_x"], info["size_y"], info["size_z"])
        axes = np.array([[0, 0, 0], [length, 0, 0], [0, length, 0], [0, 0, length]], dtype=np.float64)
        auv, aok = _project(K, R, t, axes)
        for i, c in zip((1, 2, 3), ((255, 0, 0), (0, 255, 0), (0, 0, 255))):
            if aok[0] and aok[i]:
                cv2.line(img, tuple(np.rint(auv[0]).astype(int)), tuple(np.rint(auv[i]).astype(int)), c, 2, cv2.LINE_AA)
    return img


def _mask_tile(shape, masks, visibs) -> np.ndarray:
    tile = np.full((*shape, 3), 20, dtype=np.uint8)
    for k, (m, v) in enumerate(zip(masks, visibs)):
        if m is not None:
            tile[m] = (110, 110, 110)
        if v is not None:
            tile[v] = _COLORS[k % len(_COLORS)]
    return tile


def _label(img, text):
    import cv2

    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)


def _read(path: Path, flags):
    import cv2

    img = cv2.imread(str(path), flags)
    return img


def make_contact_sheet(dataset: str | Path, out_png: str | Path, max_images: int = 12, split: str | None = None,
                       tile_width: int = 320, columns: int = 2) -> Path:
    """Write a contact sheet of up to ``max_images`` images spread evenly over the
    dataset (every scene, every visibility level); returns ``out_png``."""
    import cv2

    root = Path(dataset)
    infos = read_json(root / "models" / MODELS_INFO_FILE)
    splits = [root / split] if split else [p for p in sorted(root.iterdir())
                                            if p.is_dir() and p.name not in ("models", "camera_plans") and not p.name.startswith(".")]
    items = []
    for sp in splits:
        for sdir in sorted(d for d in sp.iterdir() if d.is_dir() and d.name.isdigit()):
            if (sdir / SCENE_GT_FILE).is_file():
                for im in sorted(read_json(sdir / SCENE_GT_FILE), key=int):
                    items.append((sdir, int(im)))
    if not items:
        raise InputError("no images to show (no <split>/<scene>/scene_gt.json)", root)
    pick = np.unique(np.linspace(0, len(items) - 1, min(max_images, len(items))).round().astype(int))
    tiles = []
    cache: dict = {}
    for i in pick:
        sdir, im_id = items[i]
        if sdir not in cache:
            cache[sdir] = tuple(read_json(sdir / n) for n in (SCENE_GT_FILE, SCENE_CAMERA_FILE, SCENE_GT_INFO_FILE))
        scene_gt, scene_cam, scene_info = cache[sdir]
        gts, cam, info = scene_gt[str(im_id)], scene_cam[str(im_id)], scene_info.get(str(im_id), [])
        bgr = _read(sdir / "rgb" / f"{im_id:06d}.png", cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        rgb = bgr[..., ::-1]
        masks = [_read(sdir / "mask" / f"{im_id:06d}_{k:06d}.png", cv2.IMREAD_GRAYSCALE) for k in range(len(gts))]
        visibs = [_read(sdir / "mask_visib" / f"{im_id:06d}_{k:06d}.png", cv2.IMREAD_GRAYSCALE) for k in range(len(gts))]
        masks = [None if m is None else m > 127 for m in masks]
        visibs = [None if m is None else m > 127 for m in visibs]
        left = draw_gt(rgb, camera_K(cam), gts, infos, visibs)
        right = _mask_tile(rgb.shape[:2], masks, visibs)
        vf = ", ".join(f"{visib_fract(g, 0):.2f}" for g in info)
        _label(left, f"{sdir.name}/{im_id:06d}")
        _label(right, f"visib {vf}")
        pair = np.concatenate([left, right], axis=1)
        scale = (2 * tile_width) / pair.shape[1]
        pair = cv2.resize(pair, (2 * tile_width, max(1, int(round(pair.shape[0] * scale)))), interpolation=cv2.INTER_AREA)
        tiles.append(pair)
    if not tiles:
        raise InputError("no readable RGB images", root)
    th = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    rows = []
    for r in range(0, len(tiles), columns):
        row = tiles[r:r + columns]
        row += [np.zeros_like(tiles[0])] * (columns - len(row))
        rows.append(np.concatenate(row, axis=1))
    sheet = np.concatenate(rows, axis=0)
    from ..bop.writer import encode_png

    out_png = Path(out_png)
    write_bytes(out_png, encode_png(sheet))
    return out_png
