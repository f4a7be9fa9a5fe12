"""Floor placement (pipeline.planning.placement): footprint circles never overlap, the
fixed circles are respected, the disc grows only when it must; and the physics job's
settle results read as types."""
import math

import numpy as np

from pipeline.planning.dr import dr_recipe
from pipeline.planning.physics import SettleResult
from pipeline.planning.placement import FloorPlacement, Footprint, place_on_floor

TRIES = dr_recipe().placement.max_attempts  # the DR recipe's positions per object


def test_place_on_floor_keeps_every_circle_clear():
    fps = [Footprint(0.05, 0.1), Footprint(0.08, 0.2), Footprint(0.03, 0.05), Footprint(0.06, 0.1)]
    fixed = [(0.0, 0.0, 0.1)]
    gap = 0.01
    out = place_on_floor(fps, np.random.default_rng(3), gap, 0.2, TRIES, fixed=fixed)
    assert isinstance(out, FloorPlacement) and out.xz.shape == (4, 2) and out.yaw.shape == (4,)
    xz, yaw, area = out  # still unpacks as the (xz, yaw, radius) tuple
    circles = [*fixed, *((float(x), float(z), f.radius) for (x, z), f in zip(xz, fps, strict=True))]
    for i in range(len(circles)):
        for j in range(i):
            (xi, zi, ri), (xj, zj, rj) = circles[i], circles[j]
            assert math.hypot(xi - xj, zi - zj) >= ri + rj + gap - 1e-12
    assert np.all(np.hypot(xz[:, 0], xz[:, 1]) <= area + 1e-12)
    assert np.all((yaw >= 0) & (yaw < 2 * math.pi))


def test_place_on_floor_grows_the_disc_only_when_needed():
    # ten 5 cm circles cannot fit a 6 cm disc: it grows; one fits without growing
    crowded = place_on_floor([Footprint(0.05, 0.1)] * 10, np.random.default_rng(0), 0.0, 0.06, max_attempts=20)
    assert crowded.area_radius > 0.06
    alone = place_on_floor([Footprint(0.05, 0.1)], np.random.default_rng(0), 0.0, 0.06, TRIES)
    assert alone.area_radius == 0.06


def test_settle_result_reads_the_physics_job_json():
    data = {"key": "mug/0", "T": {"1": np.eye(4).tolist()}, "speed_m_s": {"1": 0.001}, "frames": 120,
            "seconds": 0.5}
    r = SettleResult.from_dict(data)
    assert (r.key, r.speed_m_s, r.seconds) == ("mug/0", {"1": 0.001}, 0.5)
    np.testing.assert_array_equal(r.T["1"], np.eye(4))
    assert SettleResult.from_dict({"T": {}}).seconds is None
