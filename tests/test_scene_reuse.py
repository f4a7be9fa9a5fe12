"""Build once, render many: the worker keeps a scene's objects and support while the
next spec has the same ones (only camera, lights and world change) and Cycles keeps its
synced data. Checked pixel for pixel against a worker that builds every spec from
scratch (``--no-scene-reuse``, no persistent data), and that any change of the static
content (a pose, a material, the support) makes the worker rebuild."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from spec_fixtures import make_glb, make_spec

from pipeline.core.frames import look_at_opencv
from pipeline.jobs import WorkerProcess, worker_command
from pipeline.scene.raw_frame import read_raw_frame
from pipeline.scene.scene_spec import SceneSpec, static_content_key

SMALL = {"samples": 1, "denoiser": None, "width": 96, "height": 72, "fx": 110.0, "fy": 104.0, "cx": 50.3, "cy": 33.8}


def _view(im_id: int, glb=None, **kw) -> dict:
    """View ``im_id`` of one scene: camera moved, and lights and world changed per view
    as the DR recipe does."""
    spec = make_spec(im_id=im_id, glb=glb, **{**SMALL, **kw})
    key, fill = spec["lights"]
    key["power"] = 40.0 + 15.0 * im_id
    key["T_world_light"] = (look_at_opencv(np.array([0.3 - 0.2 * im_id, 1.0, 0.4]), np.zeros(3))
                            @ np.diag([1.0, -1.0, -1.0, 1.0])).tolist()
    fill["color"] = [1.0, 0.9 - 0.1 * im_id, 0.8]
    spec["world"] = {"color": [0.3, 0.3 - 0.05 * im_id, 0.32], "strength": 0.4 + 0.1 * im_id}
    spec["render"]["seed"] = 11 + im_id
    return spec


def _key(spec: dict) -> str:
    return static_content_key(SceneSpec.from_dict(spec))


# --- the static-content key (pure) ------------------------------------------------------------
def test_views_of_one_scene_share_the_static_key():
    views = [_view(i) for i in range(4)]
    assert len({_key(v) for v in views}) == 1
    # ... although each view's camera, lights, world and seed differ
    assert len({json.dumps([v["camera"], v["lights"], v["world"], v["render"]]) for v in views}) == 4
    other_frame = copy.deepcopy(views[0])
    other_frame["frame"] = {"split": "train", "scene_id": 9, "im_id": 3, "tags": {"x": 1}}
    other_frame["passes"] = ["rgb"]
    assert _key(other_frame) == _key(views[0])


@pytest.mark.parametrize("change", ["pose", "tiny_pose", "material", "material_kind", "size", "support_material",
                                    "support_height", "no_support", "object_removed", "role", "mesh_path"])
def test_any_static_change_gives_another_key(tmp_path, change):
    base = _view(0, glb=tmp_path / "a" / "model.glb")
    spec = copy.deepcopy(base)
    objs = spec["objects"]
    if change == "pose":
        objs[0]["T_world_object"][0][3] += 0.01
    elif change == "tiny_pose":
        objs[1]["T_world_object"][2][3] = np.nextafter(objs[1]["T_world_object"][2][3], 1.0)
    elif change == "material":
        objs[0]["material"]["params"]["base_color"] = [0.7, 0.5, 0.21]
    elif change == "material_kind":
        objs[3]["material"] = {"kind": "principled", "params": {}}
    elif change == "size":
        objs[2]["size"] = [0.03, 0.08, 0.031]
    elif change == "support_material":
        spec["support"]["material"]["params"] = {"ring_scale": 3.0}
    elif change == "support_height":
        spec["support"]["height"] = 0.001
    elif change == "no_support":
        spec["support"] = None
    elif change == "object_removed":
        del objs[2]
    elif change == "role":
        objs[2]["role"] = "distractor"
    elif change == "mesh_path":
        objs[3]["mesh_path"] = str(tmp_path / "b" / "model.glb")
    assert _key(spec) != _key(base)


# --- in Blender: reuse vs scratch, pixel for pixel ------------------------------------------------
@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    return make_glb(tmp_path_factory.mktemp("catalog") / "models" / "lpart" / "model.glb")


def _worker(tmp_path_factory, *args):
    w = WorkerProcess(worker_command(threads=2) + list(args), tmp_path_factory.mktemp("logs") / "worker.log")
    w.start()
    return w


@pytest.fixture(scope="module")
def workers(tmp_path_factory):
    """Four workers: reuse and scratch, each with Cycles and with ray-cast ground truth."""
    ws = {(gt, mode): _worker(tmp_path_factory, "--ground-truth", gt, *(["--no-scene-reuse"] if mode == "scratch" else []))
          for gt in ("cycles", "raycast") for mode in ("reuse", "scratch")}
    yield ws
    for w in ws.values():
        assert w.close() == 0


def _files(frame_dir) -> dict:
    """Relative path → bytes of every file a frame holds but its meta."""
    return {str(p.relative_to(frame_dir)): p.read_bytes() for p in sorted(frame_dir.rglob("*"))
            if p.is_file() and p.name != "meta.json"}


def _render_all(worker, specs, out) -> list:
    metas = []
    for i, spec in enumerate(specs):
        answer = worker.request(spec, out / f"{i}")
        assert answer["ok"], answer.get("traceback")
        metas.append(answer["meta"])
    return metas


@pytest.mark.blender
@pytest.mark.parametrize("gt", ["cycles", "raycast"])
def test_views_rendered_on_a_kept_scene_equal_scratch_builds(workers, glb, tmp_path, gt):
    specs = [_view(i, glb=glb) for i in range(4)]
    reuse = _render_all(workers[(gt, "reuse")], specs, tmp_path / "reuse")
    scratch = _render_all(workers[(gt, "scratch")], specs, tmp_path / "scratch")
    assert [m["scene_reused"] for m in reuse] == [False, True, True, True]
    assert [m["scene_reused"] for m in scratch] == [False] * 4
    assert sum(m["library_imports"] for m in reuse[1:]) == 0
    for i in range(4):
        a, b = _files(tmp_path / "reuse" / f"{i}"), _files(tmp_path / "scratch" / f"{i}")
        assert sorted(a) == sorted(b) and {"rgb.png", "gt.exr", "amodal/1.exr", "amodal/3.exr"} <= set(a)
        assert a == b, f"view {i}: {[k for k in a if a[k] != b[k]]} differ"
    # The views really differ (moved camera, other lights): equal files are not trivial.
    frames = [read_raw_frame(tmp_path / "reuse" / f"{i}") for i in range(4)]
    for f0, f1 in zip(frames, frames[1:]):
        assert np.abs(f0.rgb.astype(int) - f1.rgb.astype(int)).mean() > 2
        assert (f0.instance != f1.instance).mean() > 0.02
    for f in frames:
        assert (f.instance == 3).sum() > 30 and f.amodal[3].sum() >= (f.instance == 3).sum()


def _changed(spec: dict, change: str) -> dict:
    spec = copy.deepcopy(spec)
    if change == "pose":  # the cylinder (target 2) moved by 2 cm
        spec["objects"][1]["T_world_object"][0][3] += 0.02
    elif change == "material":  # the box turns blue
        spec["objects"][0]["material"]["params"]["base_color"] = [0.1, 0.2, 0.9]
    elif change == "support":
        spec["support"]["material"] = {"kind": "principled", "params": {"base_color": [0.02, 0.15, 0.02]}}
    return spec


@pytest.mark.blender
@pytest.mark.parametrize("change", ["pose", "material", "support"])
def test_changed_static_content_is_rebuilt(workers, glb, tmp_path, change):
    """Views 0, 1 of a scene, then views 2, 3 with one static change: the worker rebuilds
    at view 2 and its frames equal a scratch build's; the change shows in the images."""
    first = [_view(i, glb=glb) for i in range(2)]
    changed = [_changed(_view(i, glb=glb), change) for i in range(2, 4)]
    specs = first + changed
    reuse = _render_all(workers[("cycles", "reuse")], specs, tmp_path / "reuse")
    _render_all(workers[("cycles", "scratch")], specs, tmp_path / "scratch")
    # (view 0 may find the scene of the test before: the worker is shared)
    assert [m["scene_reused"] for m in reuse[1:]] == [True, False, True]
    for i in range(4):
        a, b = _files(tmp_path / "reuse" / f"{i}"), _files(tmp_path / "scratch" / f"{i}")
        assert a == b, f"view {i} after a {change} change: {[k for k in a if a[k] != b[k]]} differ"
    # Against the unchanged scene seen from view 2: the change is visible.
    _render_all(workers[("cycles", "scratch")], [_view(2, glb=glb)], tmp_path / "unchanged")
    old, new = read_raw_frame(tmp_path / "unchanged" / "0"), read_raw_frame(tmp_path / "reuse" / "2")
    if change == "pose":
        assert (old.instance == 2).sum() > 30 and ((old.instance == 2) != (new.instance == 2)).sum() > 10
    elif change == "material":
        box = new.instance == 1
        assert new.rgb[box][:, 2].mean() > old.rgb[box][:, 2].mean() + 20
    else:
        table = (new.instance == 0) & (new.depth > 0)
        green = lambda f: f.rgb[table].astype(float).mean(0) @ [-1.0, 1.0, 0.0]  # mean green - red
        assert green(new) > 20 and green(old) < 5


@pytest.mark.blender
def test_a_failed_view_leaves_no_half_built_scene(workers, glb, tmp_path):
    """A view that fails after the objects were built (an unknown light kind) is answered
    with an error; the next view of the scene is built afresh and equals a scratch build."""
    worker = workers[("cycles", "reuse")]
    good = _view(0, glb=glb)
    bad = _view(1, glb=glb)
    bad["lights"][1]["kind"] = "laser"
    _render_all(worker, [good], tmp_path / "a")
    answer = worker.request(bad, tmp_path / "bad")
    assert answer["ok"] is False and "laser" in answer["error"]
    after = _render_all(worker, [_view(2, glb=glb)], tmp_path / "after")
    assert after[0]["scene_reused"] is False
    _render_all(workers[("cycles", "scratch")], [_view(2, glb=glb)], tmp_path / "scratch")
    assert _files(tmp_path / "after" / "0") == _files(tmp_path / "scratch" / "0")


@pytest.mark.blender
def test_ir_views_on_a_kept_scene_equal_scratch_builds(workers, glb, tmp_path):
    """The IR pair adds and removes its projector and cameras around a kept scene: the
    next views (RGB, ground truth, IR) still equal scratch builds."""
    from pipeline.sensors import get_depth_model

    model = get_depth_model("active-stereo", ir_scale=0.125, samples=1, pattern_dir=tmp_path / "pattern")
    specs = []
    for i in range(3):
        spec = SceneSpec.from_dict(_view(i, glb=glb))
        spec.ir = model.ir_spec(spec)
        spec.passes.append("ir")
        specs.append(spec.to_dict())
    reuse = _render_all(workers[("cycles", "reuse")], specs, tmp_path / "reuse")
    _render_all(workers[("cycles", "scratch")], specs, tmp_path / "scratch")
    assert [m["scene_reused"] for m in reuse[1:]] == [True, True]
    for i in range(3):
        a, b = _files(tmp_path / "reuse" / f"{i}"), _files(tmp_path / "scratch" / f"{i}")
        assert {"ir_left.png", "ir_right.png", "rgb.png", "gt.exr"} <= set(a)
        assert a == b, f"view {i}: {[k for k in a if a[k] != b[k]]} differ"


@pytest.mark.blender
def test_amodal_passes_rendered_in_their_box_equal_full_renders(glb, tmp_path, monkeypatch):
    """Cycles amodal passes render only each target's projected box: the files equal full
    renders byte for byte, for a target cut by the image border, one outside the image
    and one behind the camera."""
    import blender_addon.executor as ex_mod
    from blender_addon.executor import Executor

    spec = make_spec(glb=glb, **{**SMALL, "samples": 1}, passes=["depth", "instance", "amodal"])
    far = copy.deepcopy(spec)  # from between the objects: box 1 behind, others cut or outside
    far["camera"]["T_world_cam"] = look_at_opencv(np.array([-0.02, 0.06, 0.06]), np.array([0.3, 0.02, -0.4])).tolist()
    ex = Executor(threads=2, ground_truth="cycles")  # the Cycles amodal passes' render border
    full_border = ex_mod.render_border
    for name, s in (("near", spec), ("far", far)):
        ex.execute(s, tmp_path / f"box_{name}")
        monkeypatch.setattr(ex_mod, "render_border", lambda render, roi, w, h: full_border(render, None, w, h))
        ex.clear()
        ex.execute(s, tmp_path / f"full_{name}")
        monkeypatch.setattr(ex_mod, "render_border", full_border)
        a, b = _files(tmp_path / f"box_{name}"), _files(tmp_path / f"full_{name}")
        assert sorted(k for k in a if k.startswith("amodal/")) == ["amodal/1.exr", "amodal/2.exr", "amodal/3.exr"]
        assert a == b, f"{name}: {[k for k in a if a[k] != b[k]]} differ"
    frame = read_raw_frame(tmp_path / "box_far")
    sizes = sorted(int(m.sum()) for m in frame.amodal.values())
    cut = [m for m in frame.amodal.values() if m.any() and (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())]
    assert sizes[0] == 0 and cut, f"the far view should miss a target and cut another (sizes {sizes})"
    ex.clear()
