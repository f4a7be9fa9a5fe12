"""Ray-cast ground truth kept per scene (annotation.raycast_gt.SpecRaycaster): its depth,
ids and amodal depths for any view equal, bit for bit, fresh full-image ray casts of the
spec's meshes (the amodal casts are limited to the target's projected box, which must
change nothing), including targets cut by the image border or behind the camera."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from spec_fixtures import make_glb, make_spec

from pipeline.annotation import raycast_ground_truth
from pipeline.annotation.raycast_gt import SpecRaycaster
from pipeline.core.frames import look_at_opencv
from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import object_mesh, raycast_scene_for_spec
from pipeline.scene.scene_spec import SceneSpec


def _reference(spec: SceneSpec):
    """Full-image casts, nothing kept: depth, ids and each target alone."""
    cam = spec.camera
    K, T = np.asarray(cam.K), np.asarray(cam.T_world_cam)
    res = raycast_scene_for_spec(spec).render(K, T, cam.width, cam.height)
    depth = res.depth.astype(np.float32)
    alone = {o.instance_id: RaycastScene([object_mesh(o)], [np.asarray(o.T_world_object)], [o.instance_id])
             .render(K, T, cam.width, cam.height).depth.astype(np.float32) for o in spec.targets}
    return depth, np.where(depth > 0, res.instance, 0).astype(np.float32), alone


def _views(glb) -> list:
    """Views of one scene: orbiting, close-ups that cut targets at the border, one camera
    between the objects looking away from some of them (targets behind it)."""
    base = make_spec(glb=glb, width=160, height=120)
    views = [SceneSpec.from_dict(make_spec(im_id=i, glb=glb, width=160, height=120)) for i in range(3)]
    for eye, look in [((0.05, 0.12, 0.25), (0.1, 0.0, -0.2)), ((0.2, 0.08, 0.0), (-0.3, 0.05, 0.0)),
                      ((0.0, 0.1, -0.02), (0.0, 0.1, 1.0))]:
        d = copy.deepcopy(base)
        d["camera"]["T_world_cam"] = look_at_opencv(np.array(eye), np.array(look)).tolist()
        views.append(SceneSpec.from_dict(d))
    return views


def test_kept_raycaster_equals_fresh_full_image_casts(tmp_path):
    glb = make_glb(tmp_path / "models" / "lpart" / "model.glb")
    views = _views(glb)
    kept = SpecRaycaster(views[0])
    seen_cut = seen_behind = False
    for spec in views:
        depth, ids, alone = kept.ground_truth(spec)
        ref_depth, ref_ids, ref_alone = _reference(spec)
        assert np.array_equal(depth, ref_depth) and np.array_equal(ids, ref_ids)
        assert sorted(alone) == sorted(ref_alone) == [1, 2, 3]
        for k in alone:
            assert alone[k].dtype == np.float32 and np.array_equal(alone[k], ref_alone[k]), k
            mask = ref_alone[k] > 0
            seen_cut |= bool(mask.any() and (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()))
            seen_behind |= not mask.any()
        # the one-shot function gives the same
        once = raycast_ground_truth(spec)
        assert np.array_equal(once[0], depth) and all(np.array_equal(once[2][k], alone[k]) for k in alone)
    assert seen_cut and seen_behind, "the views should cut a target at the border and leave one unseen"


@pytest.mark.parametrize("amodal", [True, False])
def test_amodal_only_when_asked(tmp_path, amodal):
    spec = SceneSpec.from_dict(make_spec())
    depth, ids, alone = SpecRaycaster(spec).ground_truth(spec, amodal=amodal)
    assert depth.shape == ids.shape == (120, 160) and (ids > 0).sum() > 500
    assert sorted(alone) == ([1, 2] if amodal else [])
