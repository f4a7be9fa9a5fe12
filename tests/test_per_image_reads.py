"""No per-image re-reading: writing a dataset opens each catalog file (models, their
meshes), the sensor profile and every other file outside the raw frames as many times
for 3 views per scene as for 1 — models are read once per process, whatever the number
of images (every file open is counted, through ``open``)."""
from __future__ import annotations

import builtins
import io
from collections import Counter
from pathlib import Path

import pytest
import trimesh
from benchmark_fixtures import make_catalog, raycast_raw_frame, small_overrides

from pipeline.bop.writer import write_benchmark_dataset, write_scenes
from pipeline.geometry import spec_geometry
from pipeline.planning.benchmark import plan_benchmark
from pipeline.scene.frame_key import raw_frame_dir


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_catalog(tmp_path_factory.mktemp("catalog"), ("lpart", "mug"))


def _opens_while(fn, monkeypatch) -> tuple[Counter, Counter]:
    """Paths opened (``open`` / ``io.open``, any mode) and meshes loaded
    (``trimesh.load``) while ``fn()`` runs."""
    seen: Counter = Counter()
    loads: Counter = Counter()
    real_open, real_load = builtins.open, trimesh.load

    def counting(file, *a, **kw):
        if isinstance(file, (str, Path)):
            seen[str(Path(file).resolve())] += 1
        return real_open(file, *a, **kw)

    def loading(file, *a, **kw):
        loads[str(Path(file).resolve())] += 1
        return real_load(file, *a, **kw)

    with monkeypatch.context() as m:
        m.setattr(builtins, "open", counting)
        m.setattr(io, "open", counting)
        m.setattr(trimesh, "load", loading)
        fn()
    return seen, loads


def _written(catalog, root: Path, n_views: int, monkeypatch, depth_model: str, whole: bool):
    plan = plan_benchmark(catalog, overrides=small_overrides(n_views, (96, 72), **{"output.depth_model": depth_model}))
    raw = root / "raw"
    for spec in plan.specs:
        raycast_raw_frame(spec, raw_frame_dir(raw, spec))
    spec_geometry.clear_mesh_cache()  # a fresh writer process: nothing read yet
    writer = write_benchmark_dataset if whole else write_scenes
    out = {}
    opens, loads = _opens_while(lambda: out.setdefault("report", writer(plan, raw, root / "ds")), monkeypatch)
    images = out["report"]["timing_s"]["images"]
    # Only what is not one image's own (the raw frames and written files are per image),
    # and no module source (a first import reads its .py files).
    shared = Counter({p: n for p, n in opens.items() if not p.startswith(str(root.resolve())) and not p.endswith(".py")})
    return plan, images, shared, loads


@pytest.mark.parametrize("depth_model,whole", [("parametric", True), ("parametric", False), ("ideal", True)])
def test_models_and_profiles_are_read_once_whatever_the_number_of_images(catalog, tmp_path, monkeypatch,
                                                                         depth_model, whole):
    plan1, n1, few, loads1 = _written(catalog, tmp_path / "one", 1, monkeypatch, depth_model, whole)
    plan3, n3, many, loads3 = _written(catalog, tmp_path / "three", 3, monkeypatch, depth_model, whole)
    assert n3 >= 2 * n1 > 0 and len(plan3.specs) == n3
    assert many == few, {p: (few[p], many[p]) for p in set(few) | set(many) if few[p] != many[p]}
    # Each model's mesh, loaded once for all images (the targets' silhouettes, the
    # parametric model's shadow rays and, in the whole dataset, the models' shape points).
    glbs = sorted(str(catalog.glb_path(r.id).resolve()) for r in catalog)
    assert loads3 == loads1 == Counter(dict.fromkeys(glbs, 1))
    assert {p for p in many if p.endswith(".glb")} == set(glbs)
    if depth_model == "parametric":  # its sensor profile: read once per writer
        profile = [p for p in many if p.endswith("d415.yaml")]
        assert len(profile) == 1 and many[profile[0]] == 1
