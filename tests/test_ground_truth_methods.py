"""``--ground-truth raycast`` (Embree, no GT renders) against the Cycles passes on the
same frames: RGB untouched, depth and ids equal within the validator's tolerances."""
from __future__ import annotations

import json

import numpy as np
import pytest
from spec_fixtures import make_glb, make_spec

from pipeline.jobs import render_frames
from pipeline.scene.raw_frame import read_raw_frame


@pytest.mark.blender
def test_raycast_ground_truth_equals_cycles_passes(tmp_path):
    glb = make_glb(tmp_path / "catalog" / "models" / "lpart" / "model.glb")
    specs = [make_spec(im_id=i, glb=glb, samples=1, width=128, height=96, fx=150, fy=140, cx=63.2, cy=45.9)
             for i in range(2)]
    cyc = render_frames(specs, tmp_path / "cycles", progress=False, ground_truth="cycles")
    ray = render_frames(specs, tmp_path / "raycast", progress=False, ground_truth="raycast")
    assert cyc.ok and ray.ok
    for a_dir in sorted((tmp_path / "cycles").glob("test/*/*")):
        b_dir = tmp_path / "raycast" / a_dir.relative_to(tmp_path / "cycles")
        assert (a_dir / "rgb.png").read_bytes() == (b_dir / "rgb.png").read_bytes()
        meta = json.loads((b_dir / "meta.json").read_text())
        assert meta["ground_truth"] == "raycast" and "gt" not in meta["render_passes"]
        assert "gt_raycast" in meta["render_passes"]
        a, b = read_raw_frame(a_dir), read_raw_frame(b_dir)
        assert a.depth.shape == b.depth.shape == (96, 128)
        same = (a.instance == b.instance) & (a.depth > 0) & (b.depth > 0)
        dz = np.abs(a.depth[same] - b.depth[same])
        assert np.median(dz) < 5e-5 and dz.max() < 1e-3   # validator: median < 1 mm
        assert (a.instance != b.instance).sum() <= 0.005 * a.depth.size     # silhouette pixels only
        assert sorted(a.amodal) == sorted(b.amodal) == [1, 2, 3]
        for k in a.amodal:
            inter, union = (a.amodal[k] & b.amodal[k]).sum(), (a.amodal[k] | b.amodal[k]).sum()
            assert a.amodal[k].sum() > 50 and inter / union >= 0.98
