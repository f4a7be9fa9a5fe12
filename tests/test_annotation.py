"""Ground truth: raw frame → BOP GT (poses, masks, BOP pixel counts for objects cut by the
border, boxes) and the 2048-point complete shape."""
import numpy as np
import pytest
import trimesh
from benchmark_fixtures import MODELS, make_catalog, raycast_raw_frame

from pipeline.annotation import cached_shape_points, frame_ground_truth, sample_shape_points
from pipeline.bop.writer import bop_gt_entries
from pipeline.core.frames import look_at_opencv, make_transform, object_pose_in_camera
from pipeline.core.symmetry import axis_rotation
from pipeline.geometry.raycast import RaycastScene
from pipeline.scene.raw_frame import read_raw_frame
from pipeline.scene.scene_spec import CameraSpec, MaterialSpec, ObjectSpec, SceneSpec


def _spec(catalog, cam_target, width=120, height=90, occluder=True):
    K = np.array([[110.0, 0, 57.3], [0, 100.0, 46.1], [0, 0, 1]])
    T_wc = look_at_opencv(np.array([0.25, 0.3, 0.35]), np.asarray(cam_target, dtype=float))
    objs = [ObjectSpec(1, "target", "catalog", make_transform(axis_rotation("y", 0.4), [0, 0.06, 0]).tolist(),
                       catalog_id="lpart", obj_id=1, mesh_path=str(catalog.glb_path("lpart"))),
            ObjectSpec(3, "target", "catalog", make_transform(np.eye(3), [0.15, 0.03, -0.05]).tolist(),
                       catalog_id="crate", obj_id=3, mesh_path=str(catalog.glb_path("crate")))]
    if occluder:
        objs.append(ObjectSpec(2, "occluder", "primitive", make_transform(np.eye(3), [0.1, 0.05, 0.12]).tolist(),
                               shape="box", size=[0.05, 0.1, 0.02], material=MaterialSpec()))
    return SceneSpec(frame={"split": "test", "scene_id": 1, "im_id": 0, "tags": {}},
                     camera=CameraSpec(K=K.tolist(), width=width, height=height, T_world_cam=T_wc.tolist()),
                     objects=objs, lights=[])


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_catalog(tmp_path_factory.mktemp("cat"))


def _uncut_count(obj_mesh, K, R, t, w, h, pad=200):
    """Reference: the same camera on a canvas padded by ``pad`` pixels on every side."""
    Kp = np.asarray(K, dtype=float).copy()
    Kp[:2, 2] += pad
    T = np.linalg.inv(make_transform(R, t))
    d = RaycastScene([obj_mesh]).render(Kp, T, w + 2 * pad, h + 2 * pad).depth > 0
    ys, xs = np.nonzero(d)
    return int(d.sum()), [int(xs.min()) - pad, int(ys.min()) - pad, int(xs.ptp()) + 1, int(ys.ptp()) + 1]


def test_gt_inside_the_image(catalog, tmp_path):
    spec = _spec(catalog, [0.05, 0.04, 0.0])
    raycast_raw_frame(spec, tmp_path / "f")
    frame = read_raw_frame(tmp_path / "f")
    gts = frame_ground_truth(frame, spec)
    assert [g.obj_id for g in gts] == [1, 3]  # targets only, in spec order
    for g, obj in zip(gts, spec.targets):
        R, t = object_pose_in_camera(np.asarray(spec.camera.T_world_cam), np.asarray(obj.T_world_object))
        np.testing.assert_allclose(g.R, R, atol=1e-12)
        np.testing.assert_allclose(g.t, t, atol=1e-12)
        e, info = bop_gt_entries(g)
        np.testing.assert_allclose(e["cam_t_m2c"], t * 1000.0)
        np.testing.assert_allclose(np.reshape(e["cam_R_m2c"], (3, 3)), R, atol=1e-12)
        assert e["obj_id"] == obj.obj_id and info["px_count_visib"] == g.px_count_visib
        assert g.px_count_all == frame.amodal[obj.instance_id].sum()
        assert g.px_count_visib == (frame.instance == obj.instance_id).sum()
        assert g.visib_fract == pytest.approx(g.px_count_visib / g.px_count_all)
        assert not (g.mask_visib & ~g.mask).any()
        ys, xs = np.nonzero(g.mask)
        assert g.bbox_obj == [xs.min(), ys.min(), xs.ptp() + 1, ys.ptp() + 1]
        ys, xs = np.nonzero(g.mask_visib)
        assert g.bbox_visib == [xs.min(), ys.min(), xs.ptp() + 1, ys.ptp() + 1]
        assert g.px_count_valid == g.px_count_all  # ideal depth everywhere on the object
    assert gts[0].visib_fract < 0.999 or gts[1].visib_fract < 0.999  # the occluder hides something


def test_objects_cut_by_the_border_count_their_whole_silhouette(catalog, tmp_path):
    spec = _spec(catalog, [0.18, 0.06, -0.05], occluder=False)  # aim right of the crate: lpart leaves the image
    raycast_raw_frame(spec, tmp_path / "f")
    frame = read_raw_frame(tmp_path / "f")
    gts = frame_ground_truth(frame, spec)
    cut = [g for g in gts if g.mask[:, 0].any() or g.mask[0].any() or g.mask[-1].any() or g.mask[:, -1].any()]
    assert cut, "the test scene must put an object across the border"
    for g, obj in zip(gts, spec.targets):
        mesh = trimesh.load(obj.mesh_path, force="mesh")
        count, bbox = _uncut_count(mesh, spec.camera.K, g.R, g.t, spec.camera.width, spec.camera.height)
        assert g.px_count_all == count
        assert g.bbox_obj == bbox
        assert g.visib_fract == pytest.approx(g.px_count_visib / count)
    for g in cut:
        assert g.px_count_all > g.mask.sum() and g.visib_fract < 1.0
        assert g.bbox_obj[0] < 0 or g.bbox_obj[1] < 0 or g.bbox_obj[0] + g.bbox_obj[2] > spec.camera.width \
            or g.bbox_obj[1] + g.bbox_obj[3] > spec.camera.height


def test_valid_pixels_follow_the_sensor_depth(catalog, tmp_path):
    spec = _spec(catalog, [0.05, 0.04, 0.0])
    raycast_raw_frame(spec, tmp_path / "f")
    frame = read_raw_frame(tmp_path / "f")
    sensor = frame.depth.copy()
    sensor[:, : spec.camera.width // 2] = 0.0  # the sensor loses the left half
    gts = frame_ground_truth(frame, spec, sensor_depth=sensor)
    ref = frame_ground_truth(frame, spec)
    for g, r in zip(gts, ref):
        assert g.px_count_valid == (g.mask & (sensor > 0)).sum() < r.px_count_valid or g.mask[:, :60].sum() == 0
        # Masks and visibility come from ground truth only.
        np.testing.assert_array_equal(g.mask_visib, r.mask_visib)
        assert g.visib_fract == r.visib_fract


def test_shape_points_uniform_on_the_surface_and_deterministic(tmp_path):
    mesh = MODELS["lpart"][0]()
    pts = sample_shape_points(mesh)
    assert pts.shape == (2048, 3) and pts.dtype == np.float32
    np.testing.assert_array_equal(pts, sample_shape_points(mesh))
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts.astype(np.float64))
    assert dist.max() < 1e-6  # on the surface
    np.testing.assert_allclose(pts.min(axis=0), mesh.bounds[0], atol=4e-3)
    np.testing.assert_allclose(pts.max(axis=0), mesh.bounds[1], atol=4e-3)
    # Coverage: farthest-point thinning leaves no big holes — its covering radius over a
    # dense sample beats a random 2048-point subset's.
    dense = trimesh.sample.sample_surface(mesh, 20000, seed=1)[0]
    from scipy.spatial import cKDTree
    cover = cKDTree(pts).query(dense)[0].max()
    rand = trimesh.sample.sample_surface(mesh, 2048, seed=2)[0]
    assert cover < 0.6 * cKDTree(rand).query(dense)[0].max()
    # Area-uniform before thinning: the share of points per face group tracks area roughly.
    big_face = np.abs(pts[:, 1] - mesh.bounds[0][1]) < 1e-6  # the bottom face
    bottom_area = 0.12 * 0.07
    assert abs(big_face.mean() - bottom_area / mesh.area) < 0.05


def test_shape_points_cache(tmp_path):
    mesh = MODELS["crate"][0]()
    path = tmp_path / "sp" / "obj_000003.npy"
    a = cached_shape_points(lambda: mesh, path)
    assert path.is_file()
    b = cached_shape_points(lambda: (_ for _ in ()).throw(AssertionError("recomputed")), path)
    np.testing.assert_array_equal(a, b)
    np.save(path, np.zeros((10, 3)))  # a wrong cache is replaced
    np.testing.assert_array_equal(cached_shape_points(lambda: mesh, path), a)
