"""Pose errors, symmetry expansion, scores: issue 4 reference values, hand-derived cases
and brute-force cross-checks."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline import metrics
from pipeline.core.symmetry import axis_rotation, parse_symmetry
from pipeline.metrics import (
    MSSD_THRESHOLDS,
    add,
    adds,
    adds_batch,
    auc,
    average_recall,
    chamfer,
    mspd,
    mspd_batch,
    mssd,
    mssd_batch,
    n_deg_m_cm,
    recalls,
    rotation_error,
    rotation_error_batch,
    symmetry_transforms,
    translation_error,
)

BOX = np.array([[x, y, z] for x in (-50, 50) for y in (-30, 30) for z in (-20, 20)], float)
K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
R_G, T_G = np.eye(3), np.array([0.0, 0.0, 1000.0])


def _T(R, t=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_reference_values_rz90_shift():
    R_e, t_e = axis_rotation("z", np.pi / 2), T_G + [10, 0, 0]
    assert add(R_e, t_e, R_G, T_G, BOX) == pytest.approx(82.764790, abs=1e-6)
    assert adds(R_e, t_e, R_G, T_G, BOX) == pytest.approx(29.208096, abs=1e-6)
    assert mssd(R_e, t_e, R_G, T_G, BOX) == pytest.approx(92.195445, abs=1e-6)
    assert mspd(R_e, t_e, R_G, T_G, K, BOX) == pytest.approx(56.446191, abs=1e-6)
    assert rotation_error(R_e, R_G) == pytest.approx(90.0, abs=1e-9)
    assert translation_error(t_e, T_G) == pytest.approx(10.0)
    # (3, 1) translations, as bop_toolkit passes them, give the same numbers
    assert add(R_e, t_e.reshape(3, 1), R_G, T_G.reshape(3, 1), BOX) == pytest.approx(82.764790, abs=1e-6)


def test_reference_values_rz180_with_and_without_symmetry():
    R_e = axis_rotation("z", np.pi)
    info = {"symmetries_discrete": [list(_T(axis_rotation("z", np.pi)).reshape(-1))]}
    assert add(R_e, T_G, R_G, T_G, BOX) == pytest.approx(116.619038, abs=1e-6)
    assert adds(R_e, T_G, R_G, T_G, BOX) == pytest.approx(0.0, abs=1e-9)
    assert mssd(R_e, T_G, R_G, T_G, BOX) == pytest.approx(116.619038, abs=1e-6)
    assert mssd(R_e, T_G, R_G, T_G, BOX, symmetry_transforms(info)) == pytest.approx(0.0, abs=1e-9)
    assert mspd(R_e, T_G, R_G, T_G, K, BOX) == pytest.approx(71.399411, abs=1e-6)
    assert mspd(R_e, T_G, R_G, T_G, K, BOX, info) == pytest.approx(0.0, abs=1e-9)
    # the same symmetry as a poseforge label and as (R, t) pairs
    assert mssd(R_e, T_G, R_G, T_G, BOX, "z-half") == pytest.approx(0.0, abs=1e-9)
    assert mssd(R_e, T_G, R_G, T_G, BOX, [(np.eye(3), np.zeros(3)), (axis_rotation("z", np.pi), np.zeros(3))]) == pytest.approx(0.0, abs=1e-9)


def test_symmetry_transforms_continuous_count_identity_first_and_offset():
    T = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}, max_step=0.01)
    assert T.shape == (315, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-12)
    # samples spaced 2 pi / 315 about z
    ang = np.arctan2(T[:, 1, 0], T[:, 0, 0]) % (2 * np.pi)
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi / 315, atol=1e-9)
    # a discrete flip combines with every continuous sample: 2 x 315
    flip = list(_T(axis_rotation("x", np.pi)).reshape(-1))
    T2 = symmetry_transforms({"symmetries_discrete": [flip], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    assert T2.shape == (630, 4, 4)
    # an axis through an offset point keeps that point fixed
    off = np.array([10.0, -5.0, 0.0])
    T3 = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": off.tolist()}]})
    np.testing.assert_allclose(T3[:, :3, :3] @ off + T3[:, :3, 3], np.broadcast_to(off, (315, 3)), atol=1e-9)
    assert len(symmetry_transforms({})) == 1


def test_mssd_mspd_pruned_minimum_equals_brute_force():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(700, 3)) * [40, 25, 15]  # > 4 x 128: the pruned path
    info = {"symmetries_discrete": [list(_T(axis_rotation("x", np.pi)).reshape(-1))],
            "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    syms = symmetry_transforms(info, max_step=0.05)
    R_e = Rotation.random(20, random_state=1).as_matrix()
    t_e = rng.normal(size=(20, 3)) * 20 + T_G
    R_g = Rotation.random(20, random_state=2).as_matrix()
    R_e[10:] = R_g[10:] @ Rotation.from_rotvec(rng.normal(size=(10, 3)) * 0.1).as_matrix()  # near the GT too
    t_g = np.tile(T_G, (20, 1))
    fast = mssd_batch(R_e, t_e, R_g, t_g, pts, syms)
    fast_p = mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms)
    for i in range(20):
        est = pts @ R_e[i].T + t_e[i]
        brute, brute_p = np.inf, np.inf
        for S in syms:
            gt = pts @ (R_g[i] @ S[:3, :3]).T + R_g[i] @ S[:3, 3] + t_g[i]
            brute = min(brute, np.linalg.norm(est - gt, axis=1).max())
            pe = est @ K.T
            pg = gt @ K.T
            brute_p = min(brute_p, np.linalg.norm(pe[:, :2] / pe[:, 2:] - pg[:, :2] / pg[:, 2:], axis=1).max())
        assert fast[i] == pytest.approx(brute, rel=1e-10)
        assert fast_p[i] == pytest.approx(brute_p, rel=1e-10)


def test_adds_kdtree_equals_brute_force_and_is_at_most_add():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-50, 50, size=(300, 3))
    R_e = Rotation.random(10, random_state=5).as_matrix()
    t_e = rng.normal(size=(10, 3)) * 10 + T_G
    R_g, t_g = np.tile(np.eye(3), (10, 1, 1)), np.tile(T_G, (10, 1))
    got = adds_batch(R_e, t_e, R_g, t_g, pts)
    for i in range(10):
        e = pts @ R_e[i].T + t_e[i]
        g = pts @ R_g[i].T + t_g[i]
        brute = np.linalg.norm(g[:, None] - e[None], axis=2).min(axis=1).mean()
        assert got[i] == pytest.approx(brute, rel=1e-12)
        assert got[i] <= add(R_e[i], t_e[i], R_g[i], t_g[i], pts) + 1e-9


def test_errors_invariant_to_common_camera_motion_and_zero_for_identity():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-40, 40, size=(200, 3))
    R_e, R_g = Rotation.random(2, random_state=7).as_matrix()
    t_e, t_g = rng.normal(size=3) * 10 + T_G, T_G
    Q = Rotation.random(random_state=9).as_matrix()
    s = rng.normal(size=3) * 100
    for f in (add, adds, mssd):
        a = f(R_e, t_e, R_g, t_g, pts)
        b = f(Q @ R_e, Q @ t_e + s, Q @ R_g, Q @ t_g + s, pts)
        assert a == pytest.approx(b, rel=1e-9)
        assert f(R_g, t_g, R_g, t_g, pts) == pytest.approx(0.0, abs=1e-9)
    assert rotation_error(Q @ R_e, Q @ R_g) == pytest.approx(rotation_error(R_e, R_g), abs=1e-9)


def test_rotation_error_discrete_cone_cylinder_sphere():
    R_g = Rotation.random(random_state=4).as_matrix()
    # discrete: y-quarter makes a 90° turn about y free, a 100° turn costs 10°
    assert rotation_error(R_g @ axis_rotation("y", np.pi / 2), R_g, "y-quarter") == pytest.approx(0.0, abs=1e-6)
    assert rotation_error(R_g @ axis_rotation("y", np.radians(100)), R_g, "y-quarter") == pytest.approx(10.0, abs=1e-6)
    assert rotation_error(R_g @ axis_rotation("y", np.radians(100)), R_g) == pytest.approx(100.0, abs=1e-6)
    # cone (y-cone): any spin about y is free; tilting the axis by 25° costs 25°
    R_e = R_g @ axis_rotation("x", np.radians(25)) @ axis_rotation("y", 1.234)
    assert rotation_error(R_e, R_g, "y-cone") == pytest.approx(25.0, abs=1e-6)
    # upside down: a cone pays 180 - 0 = 180, a cylinder (flip symmetric) nothing
    R_flip = R_g @ axis_rotation("x", np.radians(170)) @ axis_rotation("y", 0.5)
    assert rotation_error(R_flip, R_g, "y-cone") == pytest.approx(170.0, abs=1e-6)
    assert rotation_error(R_flip, R_g, "y-cylinder") == pytest.approx(10.0, abs=1e-6)
    # the analytic cone error equals the minimum over a fine discretization (within its spacing)
    fine = parse_symmetry("y-cone").group(max_step=0.001)
    brute = rotation_error(R_e, R_g, fine)
    assert brute == pytest.approx(25.0, abs=0.2) and brute >= 25.0 - 1e-9
    assert rotation_error(Rotation.random(random_state=11).as_matrix(), R_g, "sphere") == 0.0
    # BOP model_info with a continuous axis is analytic too
    info = {"symmetries_continuous": [{"axis": [0, 1, 0], "offset": [0, 0, 0]}]}
    assert rotation_error(R_e, R_g, info) == pytest.approx(25.0, abs=1e-6)


def test_rotation_error_never_nan_from_rounding_and_nan_is_failure():
    R = axis_rotation("z", 1e-9)
    R_bad = R * (1 + 1e-12)  # trace slightly above 3
    assert np.isfinite(rotation_error(R_bad, np.eye(3)))
    assert rotation_error(axis_rotation("z", np.pi) * (1 + 1e-12), np.eye(3)) == pytest.approx(180.0, abs=1e-4)
    errs = rotation_error_batch(np.stack([np.eye(3), np.full((3, 3), np.nan)]), np.stack([np.eye(3)] * 2))
    assert errs[0] == 0.0 and np.isnan(errs[1])
    assert metrics.accuracy_below(errs, 15.0) == 0.5
    assert not n_deg_m_cm(np.nan, 0.0, 5, 5)


def test_n_deg_m_cm_is_inclusive():
    ok = n_deg_m_cm([5.0, 5.0, 5.0001, 4.0], [0.05, 0.0500001, 0.01, 0.05], 5, 5)
    assert ok.tolist() == [True, False, False, True]


def test_auc_conventions_reference_and_hand_values():
    assert auc([0, 0.01, 0.05, 0.2]) == pytest.approx(0.6025, abs=1e-12)
    assert auc([0.02] * 4) == pytest.approx(0.805, abs=1e-12)
    # VOC (PoseCNN VOCap): step areas taken at the first index of each group of equal errors
    assert auc([0.02] * 4, convention="voc") == pytest.approx((0.02 * 0.25 + 0.08 * 1.0) / 0.1, abs=1e-12)
    assert auc([0, 0.01, 0.05, 0.2], convention="voc") == pytest.approx((0.01 * 0.5 + 0.04 * 0.75 + 0.05 * 0.75) / 0.1)
    assert auc([np.nan, 0.0]) == pytest.approx(0.5)  # a failure counts in the denominator
    with pytest.raises(ValueError):
        auc([0.1], convention="nope")


def test_ar_mssd_reference_and_strict_thresholds():
    assert average_recall([0.02, 0.12, 0.3, 0.6], MSSD_THRESHOLDS) == pytest.approx(0.55, abs=1e-12)
    # an error equal to a threshold does not count (strict <); NaN never counts
    assert recalls([0.05, np.nan], [0.05, 0.1], n_targets=2).tolist() == [0.0, 0.5]
    assert metrics.ar_bop19(0.4, 0.5, 0.6) == pytest.approx(0.5)


def test_chamfer_reference_and_symmetry():
    A = [[0, 0, 0], [1, 0, 0]]
    B = [[0, 0, 0], [0, 2, 0]]
    assert chamfer(A, B, convention="pytorch3d") == pytest.approx(2.5)
    assert chamfer(A, B, convention="foundationpose") == pytest.approx(0.75)
    assert chamfer(B, A, "pytorch3d") == pytest.approx(chamfer(A, B, "pytorch3d"))
    assert chamfer(A, A) == 0.0
    with pytest.raises(ValueError):
        chamfer(A, B, convention="l1")


def test_success_rate_inclusive_and_strict():
    v = [0.25, 0.5, 0.2, np.nan]
    assert metrics.success_rate(v, 0.25) == 0.5
    assert metrics.success_rate(v, 0.25, strict=True) == 0.25
    avg, per = metrics.per_category_mean([1, 0, 0, 1, 1], ["a", "a", "a", "a", "b"])
    assert per == {"a": 0.5, "b": 1.0} and avg == 0.75


def _brute_mssd_mspd(R_e, t_e, R_g, t_g, pts, syms):
    """Brute force over every symmetry and every point, as bop_toolkit writes it."""
    out = []
    for i in range(len(R_e)):
        est = pts @ R_e[i].T + t_e[i]
        pe = est @ K.T
        d, dp = [], []
        for S in syms:
            gt = pts @ (R_g[i] @ S[:3, :3]).T + R_g[i] @ S[:3, 3] + t_g[i]
            pg = gt @ K.T
            d.append(np.linalg.norm(est - gt, axis=1).max())
            dp.append(np.linalg.norm(pe[:, :2] / pe[:, 2:] - pg[:, :2] / pg[:, 2:], axis=1).max())
        out.append((min(d), min(dp)))
    return np.array(out).T


def test_mssd_mspd_315_samples_offset_axis_and_blocks_equal_brute_force(monkeypatch):
    """The benchmark's case (315 samples of a continuous axis, here tilted and through an
    offset point), with pose and pair blocks forced small so every block boundary is
    crossed: the pruned minimum is still the brute-force minimum."""
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(600, 3)) * [50, 30, 20]
    syms = symmetry_transforms({"symmetries_continuous": [{"axis": [0.2, 0.1, 1.0], "offset": [4.0, -3.0, 1.0]}]})
    assert len(syms) == 315
    n = 12
    R_g = Rotation.random(n, random_state=21).as_matrix()
    R_e = Rotation.random(n, random_state=22).as_matrix()
    R_e[6:] = R_g[6:] @ Rotation.from_rotvec(rng.normal(size=(6, 3)) * 0.05).as_matrix()
    t_g = np.tile(T_G, (n, 1)) + rng.normal(size=(n, 3)) * 30
    t_e = t_g + rng.normal(size=(n, 3)) * 5
    brute, brute_p = _brute_mssd_mspd(R_e, t_e, R_g, t_g, pts, syms)
    default = (mssd_batch(R_e, t_e, R_g, t_g, pts, syms), mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms))
    monkeypatch.setattr(metrics.pose, "_POSE_BLOCK", 5)
    monkeypatch.setattr(metrics.pose, "_BLOCK_ELEMENTS", 3 * 128 * 7)
    blocked = (mssd_batch(R_e, t_e, R_g, t_g, pts, syms), mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms))
    for fast, fast_p in (default, blocked):
        np.testing.assert_allclose(fast, brute, rtol=1e-10)
        np.testing.assert_allclose(fast_p, brute_p, rtol=1e-10)


def test_mssd_mspd_ties_between_symmetries_and_identity():
    """A surface of revolution about the symmetry axis: every sample gives the same
    distance (ties at every level of the bounds), and the true pose gives 0."""
    rng = np.random.default_rng(5)
    ang = rng.uniform(0, 2 * np.pi, 800)
    h = rng.uniform(-40, 40, 800)
    r = 30 + 0.2 * h
    pts = np.stack([r * np.cos(ang), r * np.sin(ang), h], axis=1)
    syms = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}, max_step=0.05)
    R_g = Rotation.random(4, random_state=3).as_matrix()
    t_g = np.tile(T_G, (4, 1))
    R_e = R_g @ axis_rotation("x", 0.2)
    t_e = t_g + [5.0, 0.0, 0.0]
    brute, brute_p = _brute_mssd_mspd(R_e, t_e, R_g, t_g, pts, syms)
    np.testing.assert_allclose(mssd_batch(R_e, t_e, R_g, t_g, pts, syms), brute, rtol=1e-10)
    np.testing.assert_allclose(mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms), brute_p, rtol=1e-10)
    np.testing.assert_allclose(mssd_batch(R_g, t_g, R_g, t_g, pts, syms), 0.0, atol=1e-9)
    np.testing.assert_allclose(mspd_batch(R_g, t_g, R_g, t_g, K, pts, syms), 0.0, atol=1e-9)
