"""Exact oriented-box IoU: reference values, invariances, degenerate contacts, and two
independent cross-checks (manifold3d's exact intersection volume, Monte Carlo)."""
import manifold3d
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.core.symmetry import axis_rotation
from pipeline.metrics import box_intersection_volume, iou_3d, iou_3d_batch, iou_3d_symmetric_batch


def _T(R=np.eye(3), t=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _random_pairs(n, seed, spread=0.5):
    rng = np.random.default_rng(seed)
    sa, sb = rng.uniform(0.3, 2.0, (n, 3)), rng.uniform(0.3, 2.0, (n, 3))
    Ta = np.tile(np.eye(4), (n, 1, 1))
    Tb = Ta.copy()
    Ta[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    Tb[:, :3, :3] = Rotation.random(n, random_state=seed + 1).as_matrix()
    Ta[:, :3, 3] = rng.uniform(-spread, spread, (n, 3))
    Tb[:, :3, 3] = rng.uniform(-spread, spread, (n, 3))
    return sa, Ta, sb, Tb


def _manifold_volume(sa, Ta, sb, Tb):
    a = manifold3d.Manifold.cube(list(sa), True).transform(Ta[:3])
    b = manifold3d.Manifold.cube(list(sb), True).transform(Tb[:3])
    return (a ^ b).volume()


def test_reference_values():
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(t=(0.5, 0, 0))) == pytest.approx(1 / 3, abs=1e-12)
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(axis_rotation("y", np.pi / 4))) == pytest.approx(0.707107, abs=1e-6)


def test_hand_derived_cases():
    # the 45° cube: intersection = cube minus 4 corner triangles of legs 1 - 1/sqrt2 -> IoU = V / (2 - V)
    V = 1 - 4 * 0.5 * (1 - 1 / np.sqrt(2)) ** 2
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(axis_rotation("z", np.pi / 4))) == pytest.approx(V / (2 - V), abs=1e-12)
    # a box inside a bigger one: IoU = small / big
    assert iou_3d([1, 2, 3], _T(), [2, 4, 6], _T(t=(0.2, 0.3, -0.1))) == pytest.approx(1 / 8, abs=1e-12)
    # offset along two axes: overlap 0.5 x 0.75 x 1
    v = 0.5 * 0.75
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(t=(0.5, 0.25, 0))) == pytest.approx(v / (2 - v), abs=1e-12)
    # a box turned 90° about z onto itself with swapped extents
    assert iou_3d([2, 1, 1], _T(), [1, 2, 1], _T(axis_rotation("z", np.pi / 2))) == pytest.approx(1.0, abs=1e-9)


def test_identical_disjoint_touching_and_scale():
    R = Rotation.random(random_state=3).as_matrix()
    T = _T(R, (0.3, -1, 2))
    assert iou_3d([0.2, 0.5, 0.9], T, [0.2, 0.5, 0.9], T) == pytest.approx(1.0, abs=1e-9)
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(t=(3, 0, 0))) == 0.0
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(t=(1, 0, 0))) == pytest.approx(0.0, abs=1e-9)  # face contact
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(t=(1, 1, 0))) == pytest.approx(0.0, abs=1e-9)  # edge contact
    # a cube turned 45° about z whose edge touches the first cube's face: three planes on one line
    Rz = axis_rotation("z", np.pi / 4)
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(Rz, (0.5 + np.sqrt(0.5), 0, 0))) == pytest.approx(0.0, abs=1e-7)
    # ... and pushed 0.1 into it: the intersection is a triangular prism 0.1 deep, 0.2 wide, 1 long
    v = 0.1 * 0.1
    assert iou_3d([1, 1, 1], _T(), [1, 1, 1], _T(Rz, (0.4 + np.sqrt(0.5), 0, 0))) == pytest.approx(v / (2 - v), abs=1e-7)
    # IoU is unit-free: mm and m agree
    sa, Ta, sb, Tb = _random_pairs(5, 8)
    Ta_mm, Tb_mm = Ta.copy(), Tb.copy()
    Ta_mm[:, :3, 3] *= 1000
    Tb_mm[:, :3, 3] *= 1000
    np.testing.assert_allclose(iou_3d_batch(sa * 1000, Ta_mm, sb * 1000, Tb_mm), iou_3d_batch(sa, Ta, sb, Tb), atol=1e-12)


def test_symmetric_in_arguments_and_invariant_to_common_rigid_motion():
    sa, Ta, sb, Tb = _random_pairs(200, 11)
    ab = iou_3d_batch(sa, Ta, sb, Tb)
    np.testing.assert_allclose(iou_3d_batch(sb, Tb, sa, Ta), ab, atol=1e-12)
    M = _T(Rotation.random(random_state=2).as_matrix(), (5.0, -2.0, 1.0))
    np.testing.assert_allclose(iou_3d_batch(sa, M @ Ta, sb, M @ Tb), ab, atol=1e-11)
    assert (ab >= 0).all() and (ab <= 1).all() and (ab > 0.05).mean() > 0.5


def test_exact_volume_matches_manifold3d():
    sa, Ta, sb, Tb = _random_pairs(60, 21)
    ours = box_intersection_volume(sa, Ta, sb, Tb)
    ref = np.array([_manifold_volume(sa[i], Ta[i], sb[i], Tb[i]) for i in range(60)])
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-12)
    # near-aligned boxes (tiny rotations) are where clipping codes break
    for eps in (1e-7, 1e-5, 1e-3):
        R = axis_rotation(np.array([0.3, 0.5, 0.8]), eps)
        a, b = _T(), _T(R, (0.1, 0.0, 0.05))
        assert box_intersection_volume([1, 1, 1], a, [1, 1, 1], b) == pytest.approx(_manifold_volume([1, 1, 1], a, [1, 1, 1], b), rel=1e-7)


def test_exact_volume_matches_monte_carlo():
    rng = np.random.default_rng(5)
    sa, Ta, sb, Tb = _random_pairs(3, 31, spread=0.3)
    for i in range(3):
        n = 400_000
        # uniform samples in box A; fraction inside B times vol(A)
        local = (rng.random((n, 3)) - 0.5) * sa[i]
        world = local @ Ta[i, :3, :3].T + Ta[i, :3, 3]
        in_b = np.all(np.abs((world - Tb[i, :3, 3]) @ Tb[i, :3, :3]) <= sb[i] / 2, axis=1)
        p = in_b.mean()
        mc = p * np.prod(sa[i])
        sigma = np.sqrt(p * (1 - p) / n) * np.prod(sa[i])
        assert abs(box_intersection_volume(sa[i], Ta[i], sb[i], Tb[i]) - mc) < 5 * sigma + 1e-12


def test_symmetry_aware_iou_discrete_and_continuous():
    size = np.array([[0.2, 0.1, 0.4]])
    T_g = _T(Rotation.random(random_state=6).as_matrix(), (0.1, 0.0, 1.0))[None]
    T_e = T_g @ _T(axis_rotation("y", np.pi / 2))
    size_e = size[:, [2, 1, 0]]  # the estimate's box, turned 90° about y, describes the same solid
    assert iou_3d_symmetric_batch(size_e, T_e, size, T_g, None)[0] == pytest.approx(1.0, abs=1e-9)
    # with its own extents the turned box differs; the y-quarter group recovers the match
    plain = iou_3d_symmetric_batch(size, T_e, size, T_g, None)[0]
    assert plain < 0.6
    assert iou_3d_symmetric_batch(size, T_e, size, T_g, "y-quarter")[0] == pytest.approx(1.0, abs=1e-9)
    # continuous about y: the search reaches the dense-scan maximum (0.05° grid)
    rng = np.random.default_rng(2)
    for k in range(3):
        se = size * rng.uniform(0.8, 1.2, 3)
        Te = T_g @ _T(axis_rotation("y", rng.uniform(0, np.pi)) @ axis_rotation("x", 0.2), rng.normal(size=3) * 0.02)
        got = iou_3d_symmetric_batch(se, Te, size, T_g, "y-cone")[0]
        angles = np.arange(0, np.pi, np.radians(0.05))
        Tg_all = T_g @ np.array([_T(axis_rotation("y", a)) for a in angles])
        dense = iou_3d_batch(np.repeat(se, len(angles), 0), np.repeat(Te, len(angles), 0), np.repeat(size, len(angles), 0), Tg_all).max()
        assert got == pytest.approx(dense, abs=2e-4)
        assert got >= iou_3d_batch(se, Te, size, T_g)[0] - 1e-12
    # sphere: the GT cube takes the estimate's orientation, only the centres differ
    cube = np.array([[0.3, 0.3, 0.3]])
    Re = Rotation.random(random_state=9).as_matrix()
    Te = _T(Re, (0.01, 0, 1.0))[None]
    d = Re.T @ np.array([0.01, 0, 0])  # centre offset along the shared axes
    v = np.prod(0.3 - np.abs(d))
    assert iou_3d_symmetric_batch(cube, Te, cube, _T(t=(0, 0, 1.0))[None], "sphere")[0] == pytest.approx(
        v / (2 * 0.027 - v), abs=1e-9)


def test_grid_snapped_boxes_with_shared_planes_match_manifold3d():
    # sizes and centres on a 0.25 grid, rotations by multiples of 90° (and some 45°):
    # coplanar faces, shared edges and touching boxes everywhere
    rng = np.random.default_rng(13)
    n = 80
    sa = rng.integers(1, 6, (n, 3)) * 0.25
    sb = rng.integers(1, 6, (n, 3)) * 0.25
    quarter = [axis_rotation(a, k * np.pi / 2) for a in "xyz" for k in range(4)]
    eighth = [axis_rotation("z", np.pi / 4), axis_rotation("x", np.pi / 4)]
    Ta = np.array([_T(quarter[rng.integers(len(quarter))], rng.integers(-2, 3, 3) * 0.125) for _ in range(n)])
    Tb = np.array([_T((quarter + eighth)[rng.integers(len(quarter) + 2)], rng.integers(-2, 3, 3) * 0.125) for _ in range(n)])
    ours = box_intersection_volume(sa, Ta, sb, Tb)
    ref = np.array([_manifold_volume(sa[i], Ta[i], sb[i], Tb[i]) for i in range(n)])
    np.testing.assert_allclose(ours, ref, atol=1e-7)


def test_symmetry_from_bop_models_info_and_cylinder():
    from pipeline.core.symmetry import parse_symmetry

    T_e = _T(axis_rotation("y", np.pi / 2))
    info = {"diameter": 1.0, **parse_symmetry("y-quarter").to_bop()}
    assert iou_3d([0.2, 0.1, 0.4], T_e, [0.2, 0.1, 0.4], _T(), info) == pytest.approx(1.0, abs=1e-9)
    assert iou_3d([0.2, 0.1, 0.4], T_e, [0.2, 0.1, 0.4], _T(), {"diameter": 1.0}) == pytest.approx(
        iou_3d([0.2, 0.1, 0.4], T_e, [0.2, 0.1, 0.4], _T()), abs=1e-12)
    # a can turned about its axis and flipped upside down: the same can
    T_c = _T(axis_rotation("y", 0.7) @ axis_rotation("x", np.pi))
    assert iou_3d([0.06, 0.12, 0.06], T_c, [0.06, 0.12, 0.06], _T(), "y-cylinder") == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("eps", [0.0, 1e-14, 1e-11, 1e-10, 1e-9, 3e-9, 1e-8, 1e-6, 1e-3])
def test_nearly_aligned_boxes_on_a_grid_match_manifold3d(eps):
    # the hard regime: faces almost coplanar (tilted by eps) with shared offsets
    rng = np.random.default_rng(int(eps * 1e15) % 1000 + 1)
    n = 30
    quarter = [axis_rotation(a, q * np.pi / 2) for a in "xyz" for q in range(4)]
    sa, sb = rng.integers(1, 5, (n, 3)) * 0.25, rng.integers(1, 5, (n, 3)) * 0.25
    Ta = np.tile(np.eye(4), (n, 1, 1))
    Tb = np.array([_T(axis_rotation(rng.normal(size=3), eps) @ quarter[rng.integers(12)],
                      rng.integers(-3, 4, 3) * 0.125 + (rng.normal(size=3) * eps if k % 2 else 0.0)) for k in range(n)])
    ours = box_intersection_volume(sa, Ta, sb, Tb)
    ref = np.array([_manifold_volume(sa[i], Ta[i], sb[i], Tb[i]) for i in range(n)])
    np.testing.assert_allclose(ours, ref, atol=1e-6 * np.prod(sa, axis=1).max())
