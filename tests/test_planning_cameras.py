"""The ObjaversePose camera ring: uniform candidates, kept views in the band, spread,
distance from the fill share, deterministic."""
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from pipeline.core.sampling import farthest_point_indices
from pipeline.planning.benchmark import benchmark_recipe
from pipeline.planning.cameras import benchmark_views, camera_distance

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = np.array([0.12, 0.08, 0.05])
#: The shipped ring (500 candidates, 20 views in 15°–75°, fill 0.6), without its minimum
#: camera distance (the fill alone sets the distance here; see the last test).
RING = replace(benchmark_recipe().views, min_distance_m=0.0)


def test_the_shipped_ring():
    assert (RING.n_candidates, RING.n_views, RING.elevation_band, RING.fill) == (500, 20, (15.0, 75.0), 0.6)


@pytest.fixture(scope="module")
def plan():
    return benchmark_views(SIZE, 0.15, K, 640, 480, RING, seed=3)


def test_candidates_uniform_by_area_over_the_upper_hemisphere(plan):
    d = plan["directions"]
    assert d.shape == (500, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert d[:, 1].min() >= 0.0
    # Archimedes: uniform by area ⇔ height uniform in [0, 1] and azimuth uniform.
    assert stats.kstest(d[:, 1], "uniform").pvalue > 0.01
    assert stats.kstest(plan["azimuth_deg"] / 360.0, "uniform").pvalue > 0.01
    # Share of the hemisphere's area in the 15°–75° band: sin 75° − sin 15° = 0.7071.
    assert abs(plan["eligible"].mean() - (np.sin(np.radians(75)) - np.sin(np.radians(15)))) < 0.06


def test_kept_views_are_in_the_band_distinct_and_spread(plan):
    kept = plan["kept_indices"]
    assert len(kept) == 20 and len(set(kept.tolist())) == 20
    elev = plan["elevation_deg"][kept]
    assert elev.min() >= 15.0 and elev.max() <= 75.0
    assert plan["eligible"][kept].all()

    def min_angle(idx):
        d = plan["directions"][idx]
        cos = np.clip(d @ d.T, -1, 1)
        np.fill_diagonal(cos, -1)
        return np.degrees(np.arccos(cos.max()))

    rng = np.random.default_rng(0)
    eligible = np.flatnonzero(plan["eligible"])
    random_sep = [min_angle(rng.choice(eligible, 20, replace=False)) for _ in range(50)]
    # Farthest-point selection spreads the views far better than a random choice.
    assert min_angle(kept) > 2.0 * np.median(random_sep)
    assert min_angle(kept) > 20.0


def test_cameras_look_at_the_object_with_image_up_along_y(plan):
    T = plan["T_object_cam"]
    pos = plan["positions"][plan["kept_indices"]]
    np.testing.assert_allclose(T[:, :3, 3], pos, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 2], -pos / np.linalg.norm(pos, axis=1, keepdims=True), atol=1e-12)
    assert np.all(T[:, 1, 1] < 0)  # camera y (image down) points down in the world
    for R in T[:, :3, :3]:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0


def test_distance_makes_the_bounding_sphere_fill_the_share(plan):
    r = np.linalg.norm(SIZE) / 2
    assert plan["radius_m"] == pytest.approx(r)
    d = plan["distance_m"]
    # The sphere's projected diameter: 2 f tan(asin(r / d)) = fill × the shorter side.
    assert 2 * 500.0 * np.tan(np.arcsin(r / d)) == pytest.approx(0.6 * 480, rel=1e-9)
    # Every corner of the box projects inside the image from every kept camera.
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * SIZE / 2
    for T in plan["T_object_cam"]:
        P = (corners - T[:3, 3]) @ T[:3, :3]
        uv = P[:, :2] / P[:, 2:3] * 500.0 + [319.5, 239.5]
        assert uv[:, 0].min() > 0 and uv[:, 0].max() < 639 and uv[:, 1].min() > 0 and uv[:, 1].max() < 479
    # Non-square pixels: the tighter axis decides.
    K2 = K.copy()
    K2[1, 1] = 900.0
    assert camera_distance(r, K2, 640, 480, 0.5) == pytest.approx(r / np.sin(np.arctan(0.5 * 480 / 1800)))


def test_deterministic_from_the_seed_and_configurable():
    a = benchmark_views(SIZE, 0.15, K, 640, 480, RING, seed=5)
    b = benchmark_views(SIZE, 0.15, K, 640, 480, RING, seed=5)
    c = benchmark_views(SIZE, 0.15, K, 640, 480, RING, seed=6)
    np.testing.assert_array_equal(a["directions"], b["directions"])
    np.testing.assert_array_equal(a["kept_indices"], b["kept_indices"])
    assert not np.array_equal(a["kept_indices"], c["kept_indices"])
    narrow = benchmark_views(SIZE, 0.15, K, 640, 480, replace(RING, n_candidates=200, n_views=7, elevation_band=(30, 45)),
                             seed=5)
    assert narrow["directions"].shape == (200, 3) and len(narrow["kept_indices"]) == 7
    e = narrow["elevation_deg"][narrow["kept_indices"]]
    assert e.min() >= 30 and e.max() <= 45


def test_farthest_point_indices_on_a_line():
    pts = np.array([[0.0], [1.0], [2.0], [10.0], [5.0]])
    assert farthest_point_indices(pts, 3, start=0).tolist() == [0, 3, 4]


def test_minimum_distance_keeps_cameras_in_the_sensor_range():
    K = np.array([[554.3, 0, 319.5], [0, 554.3, 239.5], [0, 0, 1]])
    size = np.array([0.066, 0.12, 0.066])  # a can: the fill alone puts cameras ~0.30 m away
    small = replace(RING, n_candidates=100, n_views=5)
    near = benchmark_views(size, 0.14, K, 640, 480, small, seed=0)
    assert near["distance_m"] < 0.35
    far = benchmark_views(size, 0.14, K, 640, 480, replace(small, min_distance_m=0.5), seed=0)
    assert far["distance_m"] == 0.5 and far["min_distance_m"] == 0.5
    np.testing.assert_allclose(np.linalg.norm(far["T_object_cam"][:, :3, 3], axis=1), 0.5)
    np.testing.assert_array_equal(far["kept_indices"], near["kept_indices"])  # only the distance changes
    # A large object is unaffected: its fill distance is already beyond the minimum.
    big = benchmark_views(size * 10, 1.4, K, 640, 480, replace(small, min_distance_m=0.5), seed=0)
    assert big["distance_m"] == pytest.approx(camera_distance(np.linalg.norm(size * 10) / 2, K, 640, 480, 0.6))
