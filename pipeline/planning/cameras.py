"""The ObjaversePose camera ring of one object, in its canonical frame (up = +y).

``n_candidates`` directions are drawn uniformly by area over the upper hemisphere
(Archimedes: the height ``y`` of a uniform point on the sphere is uniform in [0, 1]);
of the candidates whose elevation lies in ``elevation_band``, ``n_views`` are kept by
farthest-point selection on the unit sphere (geodesic spread), starting from a
seeded candidate. Every camera looks at the canonical origin (the box centre) from a
distance at which the object's bounding sphere spans ``fill`` of the shorter image
side, with the image "up" along +y. Pure numpy, deterministic from ``seed``.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.frames import look_at_opencv
from ..core.sampling import farthest_point_indices
from .recipe_schema import BenchmarkViews


# Transcendental functions go through ``math`` element by element: numpy's SIMD loops
# may round the last bit differently depending on array alignment, and a plan must be
# bit-identical run to run (the same seed gives the same dataset).
def _map(fn, *arrays) -> np.ndarray:
    return np.array([fn(*vals) for vals in zip(*(np.asarray(a, dtype=np.float64).tolist() for a in arrays))],
                    dtype=np.float64)


def hemisphere_directions(n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit directions ``(n, 3)`` uniform by area over the hemisphere ``y >= 0``."""
    y = rng.uniform(0.0, 1.0, size=n)
    phi = rng.uniform(0.0, 2.0 * np.pi, size=n)
    r = np.sqrt(np.clip(1.0 - y * y, 0.0, None))
    return np.stack([r * _map(math.cos, phi), y, r * _map(math.sin, phi)], axis=1).reshape(-1, 3)


def elevation_deg(directions: np.ndarray) -> np.ndarray:
    """Elevation above the xz plane ``(n,)`` degrees of unit directions ``(n, 3)``."""
    return _map(lambda v: math.degrees(math.asin(min(1.0, max(-1.0, v)))), directions[:, 1])


def azimuth_deg(directions: np.ndarray) -> np.ndarray:
    """Azimuth ``(n,)`` degrees in [0, 360) measured from +x towards +z."""
    return _map(lambda z, x: math.degrees(math.atan2(z, x)) % 360.0, directions[:, 2], directions[:, 0])


def camera_distance(radius_m: float, K: np.ndarray, width: int, height: int, fill: float) -> float:
    """Distance (m) at which a sphere of ``radius_m`` spans ``fill`` of the shorter image
    side (in whichever of x / y is tighter for ``K``)."""
    K = np.asarray(K, dtype=np.float64)
    tan_half = min(fill * width / (2.0 * K[0, 0]), fill * height / (2.0 * K[1, 1]))
    return float(radius_m / math.sin(math.atan(tan_half)))


def benchmark_views(record_size_m, diameter_m: float, K, width: int, height: int, views: BenchmarkViews,
                    seed: int) -> dict:
    """Camera plan of one object (canonical frame, metres, OpenCV camera axes).

    ``record_size_m``: ``(3,)`` canonical extents; ``diameter_m``: model diameter (kept
    for the record; the bounding-sphere radius ``|size| / 2`` sets the distance, as it
    bounds every point of a box-centred model). ``K``: ``(3, 3)``; ``views``: the
    recipe's ``views`` (``n_candidates``, ``n_views``, ``elevation_band``, ``fill``,
    ``min_distance_m``); ``seed``: of the candidate draw.

    Returns a dict (numpy arrays; :func:`pipeline.core.io_utils.write_json` serializes it)::

        directions          (n_candidates, 3)  unit vectors object centre → camera
        elevation_deg       (n_candidates,)
        azimuth_deg         (n_candidates,)
        positions           (n_candidates, 3)  m, camera centres in the canonical frame
        eligible            (n_candidates,)    bool, elevation inside the band
        kept_indices        (n_views,)         candidate indices of the kept views, in
                                               selection order (view k = kept_indices[k])
        T_object_cam        (n_views, 4, 4)    camera → canonical frame (OpenCV axes)
        distance_m, radius_m, fill, elevation_band, seed, K, width, height, diameter_m

    ``views.min_distance_m``: cameras never come nearer (a depth sensor's minimum range;
    the object then fills less than ``fill``).

    Fewer than ``n_views`` are kept only when fewer candidates are eligible.
    """
    n_candidates, n_views, fill, min_distance_m = views.n_candidates, views.n_views, views.fill, views.min_distance_m
    size = np.asarray(record_size_m, dtype=np.float64).reshape(3)
    rng = np.random.default_rng(seed)
    directions = hemisphere_directions(int(n_candidates), rng)
    elev = elevation_deg(directions)
    lo, hi = views.elevation_band
    eligible = (elev >= lo) & (elev <= hi)
    eligible_idx = np.flatnonzero(eligible)
    kept = np.zeros(0, dtype=np.int64)
    if len(eligible_idx):
        start = int(rng.integers(len(eligible_idx)))
        local = farthest_point_indices(directions[eligible_idx], n_views, start=start)
        kept = eligible_idx[local]
    radius = float(np.linalg.norm(size) / 2.0)
    distance = max(camera_distance(radius, K, width, height, fill), float(min_distance_m))
    positions = directions * distance
    T_object_cam = np.array([look_at_opencv(positions[i], np.zeros(3), up=(0.0, 1.0, 0.0)) for i in kept])
    return {
        "directions": directions,
        "elevation_deg": elev,
        "azimuth_deg": azimuth_deg(directions),
        "positions": positions,
        "eligible": eligible,
        "kept_indices": kept,
        "T_object_cam": T_object_cam.reshape(-1, 4, 4),
        "distance_m": distance,
        "radius_m": radius,
        "diameter_m": float(diameter_m),
        "fill": float(fill),
        "min_distance_m": float(min_distance_m),
        "elevation_band": [lo, hi],
        "seed": int(seed),
        "K": np.asarray(K, dtype=np.float64),
        "width": int(width),
        "height": int(height),
    }
