"""The Blender executor and its worker, checked against the ray-cast geometry of the
same spec (pipeline.geometry.spec_geometry), through the real worker protocol."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from spec_fixtures import make_glb, make_spec

from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import object_mesh, raycast_scene_for_spec
from pipeline.jobs import WorkerProcess, worker_command
from pipeline.scene.raw_frame import read_raw_frame
from pipeline.scene.scene_spec import SceneSpec

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    return make_glb(tmp_path_factory.mktemp("catalog") / "models" / "lpart" / "model.glb")


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    # Cycles ground-truth passes: what these tests check against the ray-cast oracle.
    w = WorkerProcess(worker_command(threads=2) + ["--ground-truth", "cycles"], tmp_path_factory.mktemp("logs") / "worker.log")
    w.start()
    yield w
    assert w.close() == 0


def _render(worker, spec, out):
    answer = worker.request(spec, out)
    assert answer["ok"], answer.get("traceback")
    return read_raw_frame(out), answer


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@pytest.mark.blender
@pytest.mark.parametrize("fx,fy,cx,cy", [(190.0, 175.0, 86.3, 55.3), (168.0, 201.0, 71.0, 66.5)])
def test_gt_depth_instances_and_amodal_match_raycast(worker, glb, tmp_path, fx, fy, cx, cy):
    spec_d = make_spec(glb=glb, fx=fx, fy=fy, cx=cx, cy=cy, samples=1, passes=["depth", "instance", "amodal"])
    frame, answer = _render(worker, spec_d, tmp_path / "f")
    spec = SceneSpec.from_dict(spec_d)
    cam = spec.camera
    K, T = np.asarray(cam.K), np.asarray(cam.T_world_cam)
    ref = raycast_scene_for_spec(spec).render(K, T, cam.width, cam.height)
    assert frame.depth.shape == (120, 160) and frame.instance.dtype == np.int32
    for o in spec.objects:
        mine, theirs = frame.instance == o.instance_id, ref.instance == o.instance_id
        assert theirs.sum() > 100, "fixture object should be well visible"
        assert _iou(mine, theirs) >= 0.98, o.instance_id
        both = mine & theirs
        assert np.median(np.abs(frame.depth[both] - ref.depth[both])) < 1e-3
    # Support pixels (id 0 with depth): same planar depth too.
    sup = (frame.instance == 0) & (frame.depth > 0) & (ref.instance == 0) & (ref.depth > 0)
    assert sup.sum() > 1000 and np.median(np.abs(frame.depth[sup] - ref.depth[sup])) < 1e-3
    assert sorted(frame.amodal) == sorted(o.instance_id for o in spec.targets)
    for o in spec.targets:
        alone = RaycastScene([object_mesh(o)], [np.asarray(o.T_world_object)]).render(K, T, cam.width, cam.height)
        assert _iou(frame.amodal[o.instance_id], alone.depth > 0) >= 0.98
        # amodal ⊇ visible
        assert not np.any((frame.instance == o.instance_id) & ~frame.amodal[o.instance_id])
    # The occluder (id 4) hides part of a target in at least one case: amodal > visible somewhere.
    assert any(frame.amodal[i].sum() > (frame.instance == i).sum() for i in frame.amodal)
    meta = json.loads((tmp_path / "f" / "meta.json").read_text())
    assert meta["blender_version"].startswith("5.")
    t = meta["timings"]
    assert set(t) == {"build", "render", "write", "total"}
    assert 0 < t["render"] <= t["total"] and abs(sum(meta["render_passes"].values()) - t["render"]) < 1e-5
    assert json.loads((tmp_path / "f" / "spec.json").read_text()) == json.loads(json.dumps(spec.to_dict()))


@pytest.mark.blender
def test_rgb_and_library_cache_does_not_leak(worker, glb, tmp_path):
    """A spec that overrides the catalog model's material, rendered before one that keeps
    the asset's own, must not change the latter's image (cached library untouched)."""
    plain = make_spec(glb=glb, samples=2, im_id=1)
    override = make_spec(glb=glb, samples=2, im_id=1)
    override["objects"][-1]["material"] = {"kind": "principled", "params": {"base_color": [0.0, 0.9, 0.0]}}
    first, _ = _render(worker, plain, tmp_path / "a")
    green, _ = _render(worker, override, tmp_path / "b")
    again, _ = _render(worker, plain, tmp_path / "c")
    assert first.rgb.shape == (120, 160, 3) and first.rgb.dtype == np.uint8
    assert (tmp_path / "a" / "rgb.png").read_bytes() == (tmp_path / "c" / "rgb.png").read_bytes()
    m = first.instance == 3
    # The asset's faces are red/blue; the override is green.
    g_plain, g_green = first.rgb[m].astype(float), green.rgb[m].astype(float)
    assert g_green[:, 1].mean() > g_green[:, 0].mean() + 20
    assert g_plain[:, 1].mean() < max(g_plain[:, 0].mean(), g_plain[:, 2].mean())
    # Objects stand out from the support: the box's mean colour differs from the table's.
    box, table = first.rgb[first.instance == 1].mean(0), first.rgb[first.instance == 0].mean(0)
    assert np.abs(box - table).max() > 10


@pytest.mark.blender
def test_oidn_denoises(worker, glb, tmp_path):
    noisy, _ = _render(worker, make_spec(glb=glb, samples=4, denoiser=None), tmp_path / "n")
    clean, _ = _render(worker, make_spec(glb=glb, samples=4, denoiser="OIDN"), tmp_path / "d")
    table = (noisy.instance == 0) & (noisy.depth > 0)

    def roughness(img):
        g = img.astype(float).mean(axis=2)
        lap = np.abs(4 * g[1:-1, 1:-1] - g[:-2, 1:-1] - g[2:, 1:-1] - g[1:-1, :-2] - g[1:-1, 2:])
        return lap[table[1:-1, 1:-1]].mean()

    assert roughness(clean.rgb) < 0.7 * roughness(noisy.rgb)


@pytest.mark.blender
def test_failing_spec_answers_error_and_worker_goes_on(worker, glb, tmp_path):
    bad = make_spec(glb=glb)
    bad["objects"][-1]["mesh_path"] = str(tmp_path / "missing.glb")
    answer = worker.request(bad, tmp_path / "bad")
    assert answer["ok"] is False and "missing.glb" in answer["error"]
    assert not (tmp_path / "bad" / "meta.json").exists()
    weird = make_spec()
    weird["objects"][0]["material"] = {"kind": "procedural", "preset": "lava", "params": {}}
    answer = worker.request(weird, tmp_path / "weird")
    assert answer["ok"] is False and "lava" in answer["error"]
    frame, _ = _render(worker, make_spec(samples=1), tmp_path / "good")
    assert (frame.instance == 1).sum() > 100


@pytest.mark.blender
def test_every_procedural_preset_renders(worker, tmp_path):
    from pipeline.planning.materials import PRESET_NAMES, sample_params

    rng = np.random.default_rng(3)
    means = []
    for preset in PRESET_NAMES:
        spec = make_spec(samples=1, passes=["rgb", "depth", "instance"], width=64, height=48, fx=80, fy=80,
                         cx=31.5, cy=23.5)
        spec["support"]["material"] = {"kind": "procedural", "preset": preset, "params": sample_params(preset, rng)}
        frame, _ = _render(worker, spec, tmp_path / preset)
        table = frame.rgb[(frame.instance == 0) & (frame.depth > 0)].astype(float)
        means.append(table.mean(0))
        assert table.std() > 0.5, f"{preset}: flat support"
    # Different presets give different tables.
    assert len({tuple(np.round(m)) for m in means}) == len(PRESET_NAMES)


@pytest.mark.blender
def test_worker_protocol_and_exit_codes(tmp_path):
    """stdout carries only protocol lines; a malformed request is a script error (exit 1)."""
    spec = make_spec(samples=1, width=64, height=48, fx=80, fy=80, cx=31.5, cy=23.5, passes=["depth", "instance"])
    lines = json.dumps({"id": 1, "spec": spec, "out": str(tmp_path / "f")}) + "\nnot json\n"
    proc = subprocess.run(worker_command(), input=lines, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 1
    out = [l for l in proc.stdout.splitlines() if l.strip()]
    assert all(l.startswith("@@poseforge ") for l in out), out
    answers = [json.loads(l[len("@@poseforge "):]) for l in out]
    assert answers[0]["event"] == "ready" and answers[1]["ok"] and answers[2]["fatal"]
    assert "Saved" not in proc.stdout  # Blender's chatter went to stderr
    assert (tmp_path / "f" / "meta.json").exists()
    bad_args = subprocess.run(worker_command() + ["--no-such-option"], capture_output=True, text=True, cwd=REPO,
                              timeout=60)
    assert bad_args.returncode == 2
    unknown = subprocess.run([sys.executable, str(REPO / "blender_addon" / "batch.py"), "nope"], capture_output=True,
                             text=True, timeout=60)
    assert unknown.returncode == 2


@pytest.mark.blender
def test_library_cache_reuses_and_evicts(worker, glb, tmp_path):
    """A model is imported once per worker; beyond ``--library-size`` the least recently
    used one is dropped and re-imported when needed, with identical ground truth."""
    other = tmp_path / "other" / "model.glb"
    other.parent.mkdir()
    other.write_bytes(glb.read_bytes())
    spec = lambda path: make_spec(glb=path, samples=1, passes=["depth", "instance"], width=64, height=48,
                                  fx=80, fy=80, cx=31.5, cy=23.5)
    imports = [worker.request(spec(other), tmp_path / f"s{i}")["meta"]["library_imports"] for i in range(2)]
    assert imports == [1, 0]
    small = WorkerProcess(worker_command(threads=2) + ["--library-size", "1", "--ground-truth", "cycles"],
                          tmp_path / "small.log")
    try:
        imports = [small.request(spec(p), tmp_path / f"e{i}")["meta"]["library_imports"]
                   for i, p in enumerate([glb, other, glb, glb])]
    finally:
        assert small.close() == 0
    assert imports == [1, 1, 1, 0]
    assert (tmp_path / "e0" / "gt.exr").read_bytes() == (tmp_path / "e2" / "gt.exr").read_bytes()
    assert (tmp_path / "e0" / "gt.exr").read_bytes() == (tmp_path / "s0" / "gt.exr").read_bytes()


@pytest.mark.blender
def test_unsupported_render_settings_are_refused(worker, tmp_path):
    spec = make_spec(samples=1)
    spec["render"]["engine"] = "BLENDER_EEVEE"
    answer = worker.request(spec, tmp_path / "e")
    assert not answer["ok"] and "CYCLES only" in answer["error"]
    spec = make_spec(samples=1, denoiser="OPTIX")
    answer = worker.request(spec, tmp_path / "d")
    assert not answer["ok"] and "OIDN or null" in answer["error"]


@pytest.mark.parametrize("fx,fy", [(190.0, 175.0), (168.0, 201.0), (500.0, 500.0)])
def test_blender_camera_from_K(fx, fy):
    """Settings the executor gives Blender (the renders above check them against ray casts)."""
    from pipeline.core.frames import blender_camera_from_K

    w, h = 160, 120
    c = blender_camera_from_K([[fx, 0, (w - 1) / 2], [0, fy, (h - 1) / 2], [0, 0, 1]], w, h)
    assert c["shift_x"] == 0.0 and c["shift_y"] == 0.0  # principal point at the image centre
    assert min(c["pixel_aspect_x"], c["pixel_aspect_y"]) == 1.0
    assert c["pixel_aspect_x"] / c["pixel_aspect_y"] == pytest.approx(fy / fx)
    assert c["lens"] / c["sensor_width"] * w == pytest.approx(fx)
    off = blender_camera_from_K([[fx, 0, (w - 1) / 2 + 8], [0, fy, (h - 1) / 2 - 6], [0, 0, 1]], w, h)
    assert off["shift_x"] == pytest.approx(-8 / w)
    assert off["shift_y"] == pytest.approx(-6 / w * c["pixel_aspect_y"] / c["pixel_aspect_x"])
