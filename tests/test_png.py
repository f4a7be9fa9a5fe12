"""The fast PNG encoder of dataset images and the copied raw RGB: pixels re-read by
OpenCV and Pillow equal the arrays written; the same pixels give the same bytes."""
from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from PIL import Image

from pipeline.bop.png import encode_png_fast
from pipeline.scene.raw_frame import RawFrame, read_raw_frame, rgb_png_bytes, write_raw_frame


def _arrays():
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:37, 0:53]
    return {
        "depth_ramp": (20000 + 37 * xx + 11 * yy).astype(np.uint16),
        "depth_random": rng.integers(0, 65536, (37, 53)).astype(np.uint16),   # every byte wraps in the Up filter
        "mask": np.where((xx - 20) ** 2 + (yy - 18) ** 2 < 150, 255, 0).astype(np.uint8),
        "grey_random": rng.integers(0, 256, (37, 53)).astype(np.uint8),
        "rgb_random": rng.integers(0, 256, (37, 53, 3)).astype(np.uint8),
        "one_row": rng.integers(0, 65536, (1, 9)).astype(np.uint16),
    }


@pytest.mark.parametrize("name", list(_arrays()))
def test_round_trip_through_opencv_and_pillow(name):
    arr = _arrays()[name]
    data = encode_png_fast(arr)
    back_cv = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr.ndim == 3:
        back_cv = back_cv[..., ::-1]  # OpenCV reads BGR
    back_pil = np.asarray(Image.open(io.BytesIO(data)))
    assert back_cv.dtype == arr.dtype and back_pil.dtype == arr.dtype
    np.testing.assert_array_equal(back_cv, arr)
    np.testing.assert_array_equal(back_pil, arr)
    assert encode_png_fast(arr.copy()) == data  # deterministic


def test_smooth_depth_compresses_like_opencv():
    yy, xx = np.mgrid[0:480, 0:640]
    depth = (9000 + 3 * xx + 7 * yy).astype(np.uint16)
    ours = len(encode_png_fast(depth))
    theirs = len(cv2.imencode(".png", depth, [cv2.IMWRITE_PNG_COMPRESSION, 3])[1])
    assert ours < 2 * theirs


def test_unsupported_arrays_are_refused():
    with pytest.raises(ValueError, match="float32"):
        encode_png_fast(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match=r"\(4, 4, 4\)"):
        encode_png_fast(np.zeros((4, 4, 4), np.uint8))


def test_raw_rgb_is_copied_only_when_it_is_8_bit_rgb(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (12, 16, 3)).astype(np.uint8)
    frame = RawFrame(rgb, np.ones((12, 16), np.float32), np.zeros((12, 16), np.int32))
    write_raw_frame(tmp_path / "f", frame)
    data = rgb_png_bytes(tmp_path / "f")
    assert data == (tmp_path / "f" / "rgb.png").read_bytes()
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(data))), rgb)
    assert read_raw_frame(tmp_path / "f", rgb=False).rgb is None
    np.testing.assert_array_equal(read_raw_frame(tmp_path / "f").rgb, rgb)
    Image.fromarray(np.zeros((12, 16, 4), np.uint8)).save(tmp_path / "f" / "rgb.png")   # RGBA: decode instead
    assert rgb_png_bytes(tmp_path / "f") is None
    (tmp_path / "f" / "rgb.png").unlink()
    assert rgb_png_bytes(tmp_path / "f") is None
