"""One small ray-cast ObjaversePose benchmark shared by the baseline, query-mode and
honest-scoring tests (built once per test session): three objects (an L bracket, a mug,
a crate) standing on a support plane, 2 views × 4 visibility levels each, 160 × 120 px."""
from __future__ import annotations

from pathlib import Path

from benchmark_fixtures import make_dataset

_BUILT: dict = {}


def small_benchmark(tmp_path_factory) -> Path:
    """The dataset folder (built on first use in this session)."""
    if "dataset" not in _BUILT:
        root = tmp_path_factory.mktemp("baseline_benchmark")
        _BUILT["dataset"] = make_dataset(root, names=("lpart", "mug", "crate"), n_views=2, resolution=(160, 120))[3]
    return _BUILT["dataset"]
