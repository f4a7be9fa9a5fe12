"""Automatic canonical frames and symmetry labels against the samples' ground truth.

Agreement = the recovered canonical mesh matches the true canonical mesh: with
point correspondences (the same surface samples mapped by both transforms), the mean
distance after the best symmetry of the shape is below 1 % of the diameter (stricter
than a surface distance), scale normalized since metric scale is decided at ingest.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from pipeline.assets.canonicalize import propose_canonical, surface_moments, surface_skewness
from pipeline.assets.samples import SAMPLE_NAMES, build_sample, joined_mesh, sample_truth
from pipeline.core.errors import InputError
from pipeline.core.symmetry import parse_symmetry

#: Measured agreement of the random-pose test (80 of 80 poses); the bar it must keep.
RANDOM_POSE_AGREEMENT_BAR = 1.0
N_RANDOM_POSES = 10
#: Vertex noise of the noisy-pose test (relative to the diameter) and its measured
#: agreement (40 of 40; at 0.5 % noise it falls to 30 of 40, not tested).
NOISE_SIGMA = 0.002
NOISY_AGREEMENT_BAR = 1.0
N_NOISY_POSES = 5
#: Random poses per sample written as GLBs declaring +y, and how many of those wrong
#: declarations stability overrules (measured).
N_MIS_AUTHORED = 5
MIS_AUTHORED_OVERRULED_BAR = 29


@pytest.fixture(scope="module")
def stored():
    """name → (joined stored mesh, truth, surface sample points (n, 3) stored coords)."""
    out = {}
    for name in SAMPLE_NAMES:
        mesh = joined_mesh(build_sample(name))
        pts, _ = trimesh.sample.sample_surface(mesh, 1500, seed=7)
        out[name] = (mesh, sample_truth(name), np.asarray(pts))
    return out


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def canonical_error(T_prop: np.ndarray, T_true: np.ndarray, pts: np.ndarray, symmetry: str, diameter_m: float) -> float:
    """Mean distance (relative to the diameter) between the proposed and the true canonical
    positions of the same points ``pts (n, 3)`` (source coords), minimized over the
    symmetry group; the proposal is scaled by the true scale (it carries none)."""
    s = np.cbrt(np.linalg.det(T_true[:3, :3]))
    true = _apply(T_true, pts)
    rec = _apply(T_prop, pts) * s
    G = parse_symmetry(symmetry).group(max_step=0.005)
    err = np.linalg.norm(np.einsum("gij,nj->gni", G, rec) - true[None], axis=2).mean(axis=1)
    return float(err.min() / diameter_m)


def _diameter_m(truth) -> float:
    return float(np.linalg.norm(truth["size_m"]))


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_proposal_matches_truth_on_stored_samples(stored, name):
    mesh, truth, pts = stored[name]
    prop = propose_canonical(mesh, colors="auto")
    T = np.asarray(prop.T)
    # rigid, right-handed, no scale
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    err = canonical_error(T, np.asarray(truth["T_true_canonical"]), pts, truth["geometric_symmetry"], _diameter_m(truth))
    assert err < 0.01, f"{name}: canonical mesh off by {err:.4f} of the diameter"
    assert prop.symmetry.name == truth["symmetry"]
    # origin at the bounding-box centre, extents = the true size (after the unit scale)
    canon = mesh.vertices @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(canon.min(axis=0), -canon.max(axis=0), atol=1e-9 * np.abs(canon).max())
    size = (canon.max(axis=0) - canon.min(axis=0)) * truth["scale_factor"]
    G = parse_symmetry(truth["geometric_symmetry"]).discrete_group()
    assert any(np.allclose(np.abs(R) @ size, truth["size_m"], atol=1e-3 * _diameter_m(truth)) for R in G) or \
        np.allclose(np.sort(size), np.sort(truth["size_m"]), atol=1e-3)
    assert set(prop.timings) >= {"sample", "upright", "forward", "symmetry", "total"}


def test_geometry_alone_says_box_texture_says_y_half(stored):
    mesh, truth, _ = stored["printed_box"]
    assert truth["geometric_symmetry"] == "box" and truth["symmetry"] == "y-half"
    assert propose_canonical(mesh).symmetry.name == "box"
    assert propose_canonical(mesh, colors="auto").symmetry.name == "y-half"
    # the flips are rejected by colour, not geometry: same shape, plain texture → box
    assert propose_canonical(stored["plain_box"][0], colors="auto").symmetry.name == "box"


def test_random_rotations_offsets_scales(stored):
    """10 random similarity transforms per sample (fixed seed): recovered canonical mesh
    vs true canonical mesh, up to the shape's symmetry, after normalizing scale. These
    are deliberately mis-authored files (a GLB of them would declare a wrong +y), so they
    declare nothing: ``declared_up=None``, what ``--source-up auto`` passes."""
    rng = np.random.default_rng(2024)
    results = []
    for name in SAMPLE_NAMES:
        mesh, truth, pts = stored[name]
        T_true = np.asarray(truth["T_true_canonical"])
        for k in range(N_RANDOM_POSES):
            M = np.eye(4)
            scale = 10.0 ** rng.uniform(-2.0, 2.0)
            M[:3, :3] = scale * Rotation.random(random_state=rng).as_matrix()
            M[:3, 3] = rng.uniform(-5.0, 5.0, 3) * scale
            moved = mesh.copy()
            moved.apply_transform(M)
            prop = propose_canonical(moved, colors="auto")
            T_true_moved = T_true @ np.linalg.inv(M)
            err = canonical_error(np.asarray(prop.T), T_true_moved, _apply(M, pts),
                                  truth["geometric_symmetry"], _diameter_m(truth))
            results.append((name, k, err, prop.symmetry.name == truth["symmetry"]))
    ok = [r for r in results if r[2] < 0.01]
    rate = len(ok) / len(results)
    label_rate = sum(r[3] for r in results) / len(results)
    print(f"\nrandom-pose agreement: {len(ok)}/{len(results)} = {rate:.3f}; labels {label_rate:.3f}; "
          f"worst error {max(r[2] for r in results):.4f} of the diameter")
    failed = [(n, k, round(e, 4)) for n, k, e, _ in results if e >= 0.01]
    assert rate >= RANDOM_POSE_AGREEMENT_BAR, failed
    assert label_rate >= RANDOM_POSE_AGREEMENT_BAR, [(n, k) for n, k, _, lab in results if not lab]


def test_deterministic(stored):
    mesh = stored["teapot"][0]
    a, b = propose_canonical(mesh.copy()), propose_canonical(mesh.copy())
    assert np.array_equal(a.T, b.T) and a.symmetry == b.symmetry and a.scores["tipping_deg"] == b.scores["tipping_deg"]


def test_colors_as_face_array_vertex_array_and_callable(stored):
    """The printed box's label from per-face colours, per-vertex colours and a callable
    all agree with the texture sampler (y-half), and a uniform colour gives box."""
    mesh = stored["printed_box"][0]
    top = mesh.triangles_center[:, 1] > mesh.bounds[1, 1] - 1e-6
    face_rgb = np.where(top[:, None], [250, 250, 245], [25, 35, 90]).astype(np.uint8)
    assert propose_canonical(mesh, colors=face_rgb).symmetry.name == "y-half"
    vert_rgb = np.where((mesh.vertices[:, 1] > mesh.bounds[1, 1] - 1e-6)[:, None], 1.0, 0.1)
    vert_rgb = np.repeat(vert_rgb, 3, axis=1)
    assert propose_canonical(mesh, colors=vert_rgb).symmetry.name == "y-half"
    calls = []

    def sampler(face_index, bary):
        calls.append(len(face_index))
        return face_rgb[face_index] / 255.0

    assert propose_canonical(mesh, colors=sampler).symmetry.name == "y-half" and calls
    assert propose_canonical(mesh, colors=np.full((len(mesh.faces), 3), 200, np.uint8)).symmetry.name == "box"
    with pytest.raises(InputError, match="colors have 3 rows"):
        propose_canonical(mesh, colors=np.zeros((3, 3)))


def test_bad_meshes_raise_input_errors():
    good = trimesh.creation.box()
    nan = good.copy()
    nan.vertices[0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        propose_canonical(trimesh.Trimesh(nan.vertices, nan.faces, process=False))
    with pytest.raises(InputError, match="no triangles"):
        propose_canonical(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False))
    zero = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 1]], [[0, 1, 2], [0, 1, 2]], process=False)
    with pytest.raises(InputError, match="no surface area"):
        propose_canonical(zero)


def test_large_mesh_same_frame_bounded_samples(stored):
    """A 240k-face version of the mug (4x subdivision) gives the same frame; the time
    split is reported (figures are printed, not asserted)."""
    mesh, truth, pts = stored["mug"]
    big = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    while len(big.faces) < 200_000:
        big = big.subdivide()
    prop = propose_canonical(big)
    small = propose_canonical(mesh)
    assert np.allclose(prop.T, small.T, atol=1e-6)
    assert prop.symmetry.name == "none" and prop.scores["symmetry"]["n_points"] <= 5000
    print(f"\n{len(big.faces)} faces: " + ", ".join(f"{k} {v:.2f}s" for k, v in prop.timings.items()))


def test_exact_surface_moments_against_dense_sampling():
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    c, cov, area = surface_moments(box)
    assert area == pytest.approx(7.0, rel=1e-12)
    assert np.allclose(c, 0.0, atol=1e-12)
    # E[x^2] by hand: the two x faces (area 0.5 each) sit at x^2 = 1, the other four
    # (areas 1, 1, 2, 2) spread x uniformly over [-1, 1] (E = 1/3): (1 + 6/3) / 7 = 3/7
    assert cov[0, 0] == pytest.approx(3.0 / 7.0, rel=1e-12)
    assert np.allclose(cov - np.diag(np.diag(cov)), 0.0, atol=1e-12)
    # a cone's surface is skewed towards its base: along +axis (tip) the tail is the tip
    cone = trimesh.creation.cone(radius=1.0, height=2.0, sections=64)
    c2, _, _ = surface_moments(cone)
    sk = surface_skewness(cone, c2, np.array([0.0, 0.0, 1.0]))
    p2, _ = trimesh.sample.sample_surface(cone, 400_000, seed=4)
    z = p2[:, 2] - c2[2]
    assert sk == pytest.approx((z ** 3).mean() / (z ** 2).mean() ** 1.5, abs=0.01)
    assert sk > 0.3


def test_random_poses_with_vertex_noise(stored):
    """Tessellation no longer exact: every vertex position moved by Gaussian noise of
    0.2 % of the diameter (split UV-seam vertices move together), then a random rotation.
    Flat faces become slivers of tilted hull triangles; the resting face must survive."""
    rng = np.random.default_rng(5)
    results = []
    for name in SAMPLE_NAMES:
        mesh, truth, pts = stored[name]
        T_true = np.asarray(truth["T_true_canonical"])
        unique, inverse = np.unique(np.round(mesh.vertices, 9), axis=0, return_inverse=True)
        sigma = NOISE_SIGMA * float(np.linalg.norm(mesh.extents))
        for k in range(N_NOISY_POSES):
            noise = rng.normal(0.0, sigma, unique.shape)[inverse.reshape(-1)]
            noisy = trimesh.Trimesh(mesh.vertices + noise, mesh.faces, visual=mesh.visual, process=False)
            M = np.eye(4)
            M[:3, :3] = Rotation.random(random_state=rng).as_matrix()
            noisy.apply_transform(M)
            prop = propose_canonical(noisy, colors="auto")
            err = canonical_error(np.asarray(prop.T), T_true @ np.linalg.inv(M), _apply(M, pts),
                                  truth["geometric_symmetry"], _diameter_m(truth))
            results.append((name, k, err, prop.symmetry.name == truth["symmetry"]))
    rate = sum(r[2] < 0.01 for r in results) / len(results)
    label_rate = sum(r[3] for r in results) / len(results)
    print(f"\nnoisy-pose agreement ({NOISE_SIGMA:.1%} noise): {rate:.3f}; labels {label_rate:.3f}")
    assert rate >= NOISY_AGREEMENT_BAR, [(n, k, round(e, 4)) for n, k, e, _ in results if e >= 0.01]
    assert label_rate >= NOISY_AGREEMENT_BAR, [(n, k) for n, k, _, lab in results if not lab]


def test_proposal_serializes_and_warns_on_the_printed_box(stored):
    """The record form is JSON; the printed box's up sign is a tie its label (y-half)
    does not explain (print on top or bottom), so it is flagged for review."""
    import json

    from pipeline.core.io_utils import dumps_json

    prop = propose_canonical(stored["printed_box"][0], colors="auto")
    data = json.loads(dumps_json(prop.to_dict()))
    assert data["symmetry"] == "y-half" and len(data["T"]) == 4
    assert any("near-tie" in w for w in prop.warnings)
    assert not propose_canonical(stored["plain_box"][0], colors="auto").warnings


def test_a_small_logo_breaks_the_continuous_symmetry(stored):
    """A can (y-cylinder) with a logo covering ~2 % of the surface, on one side and above
    mid-height: no rotation maps it onto itself, so with colours the label is none. (A
    logo centred at mid-height would keep the 180° turn about x through it: x-half.)"""
    mesh, truth, _ = stored["can"]
    canon = mesh.copy()
    canon.apply_transform(np.asarray(truth["T_true_canonical"]))
    tri = canon.triangles

    def logo(points):
        return (points[:, 0] > 0.03) & (np.abs(points[:, 1] - 0.02) < 0.015) & (np.abs(points[:, 2]) < 0.01)

    def sampler(face_index, bary):  # a point-exact "texture": red logo on white
        points = np.einsum("ni,nij->nj", bary, tri[face_index])
        return np.where(logo(points)[:, None], [0.86, 0.08, 0.08], [0.9, 0.9, 0.9])

    pts, _ = trimesh.sample.sample_surface(canon, 100_000, seed=1)
    assert 0.005 < logo(pts).mean() < 0.03
    assert propose_canonical(canon, colors=sampler).symmetry.name == "none"
    assert propose_canonical(canon).symmetry.name == "y-cylinder"


def test_flat_part_lies_across_its_mid_plane_mirror():
    """A flat, irregular plate (a wrench-like part) has one mirror: its mid-plane. The
    mirror rule must not stand it on an edge; it lies flat, up = the plate normal."""
    from shapely.geometry import Polygon

    plate = trimesh.creation.extrude_polygon(
        Polygon([(0, 0), (0.2, 0), (0.2, 0.03), (0.05, 0.03), (0.05, 0.09), (0.02, 0.12), (0, 0.08)]), 0.006)
    prop = propose_canonical(plate)
    assert abs(prop.up_source @ [0.0, 0.0, 1.0]) > 0.999
    assert prop.symmetry.name == "none" and prop.scores["n_mirrors"] == 1


def test_flat_sheet_lies_on_its_plane_visible_side_up():
    """All vertices in one plane (a decal): no hull volume; up is the plane normal on the
    side its faces face, forward the long side of the sheet."""
    sheet = trimesh.Trimesh([[0, 0, 0], [0.3, 0, 0], [0, 0, 0.1], [0.3, 0, 0.1]], [[0, 2, 1], [1, 2, 3]], process=False)
    assert np.allclose(sheet.face_normals, [0, 1, 0])
    R = Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix()
    sheet.apply_transform(np.vstack([np.hstack([R, [[1.0], [2.0], [3.0]]]), [0, 0, 0, 1]]))
    prop = propose_canonical(sheet)
    assert np.allclose(prop.up_source, R @ [0, 1, 0], atol=1e-9)
    assert abs(prop.forward_source @ (R @ [1, 0, 0])) > 1 - 1e-9
    assert any("flat mesh" in w for w in prop.warnings)


def test_mis_authored_declared_up_is_kept_only_where_the_model_stands_on_it(stored):
    """The same random rotations as GLBs that declare +y (wrong on purpose). A declared
    up that is no resting pose is overruled by stability (which then recovers the truth,
    as above); one the model can stand on is kept — that is the rule, and the price:
    a box authored on its side stays on its side. Measured: 29 of 40 overruled (57 of 80
    with 10 poses per sample)."""
    from pipeline.assets.canonicalize import declared_stance

    rng = np.random.default_rng(2024)
    overruled = 0
    for name in SAMPLE_NAMES:
        mesh, truth, pts = stored[name]
        T_true = np.asarray(truth["T_true_canonical"])
        for _ in range(N_MIS_AUTHORED):
            M = np.eye(4)
            M[:3, :3] = Rotation.random(random_state=rng).as_matrix()
            moved = mesh.copy()
            moved.apply_transform(M)
            prop = propose_canonical(moved, declared_up=[0.0, 1.0, 0.0], declared_forward=[0.0, 0.0, 1.0])
            if prop.scores["up_origin"] == "declared":
                assert prop.up_source @ [0.0, 1.0, 0.0] > np.cos(np.radians(5.0)) + 0.0, name
                hull = trimesh.convex.convex_hull(moved).vertices
                stance = declared_stance(hull, surface_moments(moved)[0], np.array([0.0, 1.0, 0.0]),
                                         prop.scores["diameter"], None)
                assert stance.tipping_deg >= 2.0 or prop.scores["up_confidence"] == 0.7, name
            else:
                overruled += 1
                assert "would topple" in prop.scores["up_reason"] and prop.scores["up_confidence"] <= 0.5
                err = canonical_error(np.asarray(prop.T), T_true @ np.linalg.inv(M), _apply(M, pts),
                                      truth["geometric_symmetry"], _diameter_m(truth))
                assert err < 0.01 or prop.scores["sign_method"] == "declared", (name, err)
    print(f"\nmis-authored +y declarations overruled by stability: {overruled}/{len(SAMPLE_NAMES) * N_MIS_AUTHORED}")
    assert overruled >= MIS_AUTHORED_OVERRULED_BAR


def test_declared_up_makes_tall_objects_stand():
    """A cereal box (0.2 x 0.3 x 0.07 m) and a milk carton lie flat by stability alone;
    declared +y (their authored up) stands them, with a high confidence and the reason."""
    box = trimesh.creation.box((0.2, 0.3, 0.07))
    carton = trimesh.util.concatenate([trimesh.creation.box((0.07, 0.2, 0.07)),  # with its sealed fin on top
                                       trimesh.creation.box((0.07, 0.02, 0.006)).apply_translation([0, 0.11, 0])])
    for mesh in (box, carton):
        auto = propose_canonical(mesh)
        assert abs(auto.up_source @ [0.0, 1.0, 0.0]) < 0.1  # lying down
        declared = propose_canonical(mesh, declared_up=[0.0, 1.0, 0.0])
        assert np.allclose(declared.up_source, [0.0, 1.0, 0.0])
        sc = declared.scores
        assert sc["up_origin"] == "declared" and sc["up_confidence"] >= 0.75 and "stands on that side" in sc["up_reason"]
    # upside down it still stands (a flat top): the declaration is kept
    assert np.allclose(propose_canonical(box, declared_up=[0.0, -1.0, 0.0]).up_source, [0.0, -1.0, 0.0])


def test_a_declared_up_that_topples_is_overruled_and_said_so():
    """A cone declared standing on its tip: stability decides (on its base), the reason and
    a warning say the declaration was overruled, and the confidence is halved."""
    cone = trimesh.creation.cone(0.05, 0.15, sections=64)  # tip at +z
    prop = propose_canonical(cone, declared_up=[0.0, 0.0, -1.0], declared_by="glTF 2.0 spec (+y up)")
    assert prop.up_source @ [0.0, 0.0, 1.0] > 0.999
    assert prop.scores["up_origin"] == "stability" and prop.scores["declared_up_tipping_deg"] < 0
    assert "declared up (glTF 2.0 spec (+y up)) would topple" in prop.scores["up_reason"]
    assert any("not a resting pose" in w for w in prop.warnings)
    assert prop.scores["up_confidence"] <= 0.5


def test_a_stool_stands_on_its_legs_without_a_declared_up():
    """Four thin legs under a seat: stability alone puts the seat on the floor; the legs
    cue stands it on its legs, in any pose, and tells the reason."""
    seat = trimesh.creation.box((0.4, 0.04, 0.3)).apply_translation([0, 0.45, 0])
    legs = [trimesh.creation.box((0.03, 0.43, 0.03)).apply_translation([sx * 0.18, 0.215, sz * 0.13])
            for sx in (-1, 1) for sz in (-1, 1)]
    stool = trimesh.util.concatenate([seat, *legs])
    rng = np.random.default_rng(11)
    for _ in range(4):
        R = Rotation.random(random_state=rng).as_matrix()
        moved = trimesh.Trimesh(stool.vertices @ R.T, stool.faces, process=False)
        prop = propose_canonical(moved)
        assert prop.up_source @ (R @ [0.0, 1.0, 0.0]) > 0.999
        assert prop.scores["up_method"] == "legs" and prop.scores["legs"]["n_contacts"] == 4
        assert "feet/wheels" in prop.scores["up_reason"]
    # a box with a flat bottom is not mistaken for legs
    assert propose_canonical(seat).scores["legs"] is None
