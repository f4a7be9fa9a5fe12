"""The Blender review UI, headless under the bpy wheel: registration, every operator on
a catalog made by the real ingest of the built-in samples, panels drawn against a layout
that checks every property, operator and icon against Blender's RNA, the overlay draw
callbacks with gpu/blf recorders, and the extension zip."""
from __future__ import annotations

import json
import os
import shutil
import sys
import types
import zipfile
from pathlib import Path

import numpy as np
import pytest

from pipeline import review
from pipeline.assets.catalog import Catalog
from pipeline.assets.export import read_ply_mm
from pipeline.core.frames import gltf_to_blender_points, gltf_to_blender_transform
from pipeline.core.symmetry import axis_rotation

REPO = Path(__file__).resolve().parents[1]
SAMPLES = ("mug", "square_tin", "can")


# --- the sample catalog (real ingest, once per module) ----------------------------------
@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    from pipeline.assets import samples
    from pipeline.assets.ingest import SourceItem, ingest

    base = tmp_path_factory.mktemp("ui")
    src = base / "samples"
    index = samples.write_samples(src)
    items = [SourceItem(str(src / index[n]["file"]), category=index[n]["category"]) for n in SAMPLES]
    report = ingest(items, base / "catalog", workers=1)
    assert len(report.added) == len(SAMPLES), report.failures
    return base / "catalog"


@pytest.fixture
def catalog_root(ingested, tmp_path):
    root = tmp_path / "catalog"
    shutil.copytree(ingested, root)
    return root


def ply_m(root, rid):
    v, _ = read_ply_mm(Catalog(root).ply_path(rid))
    return v / 1000.0


# --- registration ------------------------------------------------------------------------
@pytest.mark.blender
def test_register_unregister_twice():
    import bpy

    import blender_addon

    for _ in range(2):
        blender_addon.register()
        assert isinstance(bpy.context.scene.poseforge.show_axes, bool)
        assert hasattr(bpy.types.Object, "poseforge")
        assert "poseforge.save" in {k.idname for k in bpy.context.window_manager.keyconfigs.addon.keymaps["3D View"].keymap_items}
        assert hasattr(bpy.types, "POSEFORGE_PT_review")
        blender_addon.unregister()
        assert not hasattr(bpy.types.Scene, "poseforge")
        assert not hasattr(bpy.types, "POSEFORGE_PT_review")
        km = bpy.context.window_manager.keyconfigs.addon.keymaps.get("3D View")
        assert km is None or not any(k.idname.startswith("poseforge.") for k in km.keymap_items)


@pytest.fixture(scope="module")
def addon(tmp_path_factory):
    import bpy

    import blender_addon

    os.environ["POSEFORGE_USER_DIR"] = str(tmp_path_factory.mktemp("user"))
    blender_addon.register()
    yield bpy
    if hasattr(bpy.types.Scene, "poseforge"):
        blender_addon.unregister()
    os.environ.pop("POSEFORGE_USER_DIR", None)


def open_catalog(bpy, root, **filters):
    props = bpy.context.scene.poseforge
    props.catalog_root = str(root)
    props.filter_unreviewed = filters.get("unreviewed", False)
    props.filter_category = filters.get("category", "")
    props.filter_warning = filters.get("warning", "")
    assert bpy.ops.poseforge.open_catalog() == {"FINISHED"}
    from blender_addon.ui import state

    return state.get_session(bpy.context.scene), state


def object_vertices_blender(obj) -> np.ndarray:
    co = np.empty(len(obj.data.vertices) * 3)
    obj.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    M = np.array(obj.matrix_world)
    return co @ M[:3, :3].T + M[:3, 3]


# --- operators ---------------------------------------------------------------------------
@pytest.mark.blender
def test_rotate_save_reload(addon, catalog_root):
    bpy = addon
    session, state = open_catalog(bpy, catalog_root)
    rid = session.current_id
    obj = state.review_object(bpy.context.scene)
    assert np.allclose(object_vertices_blender(obj), gltf_to_blender_points(ply_m(catalog_root, rid)), atol=1e-5)
    T_before, ply_before = Catalog.load(catalog_root).get(rid).T, ply_m(catalog_root, rid)

    assert bpy.ops.poseforge.rotate(axis="z", angle=90.0) == {"FINISHED"}
    Rz = np.eye(4)
    Rz[:3, :3] = np.rint(axis_rotation("z", np.pi / 2))
    assert np.allclose(np.array(obj.matrix_world), gltf_to_blender_transform(Rz), atol=1e-7)  # shown, not saved
    assert session.is_dirty(rid)
    assert np.allclose(Catalog.load(catalog_root).get(rid).T, T_before)  # nothing written yet

    assert bpy.ops.poseforge.save() == {"FINISHED"}
    rec = Catalog.load(catalog_root).get(rid)
    assert np.allclose(rec.T, Rz @ T_before, atol=1e-9)
    assert np.allclose(ply_m(catalog_root, rid), ply_before @ Rz[:3, :3].T, atol=2e-6)
    assert rec.provenance["pose"] == "manual" and review.is_reviewed(rec)
    # reloaded: identity transform, the new vertices
    obj = state.review_object(bpy.context.scene)
    assert np.allclose(np.array(obj.matrix_world), np.eye(4))
    assert np.allclose(object_vertices_blender(obj), gltf_to_blender_points(ply_m(catalog_root, rid)), atol=1e-5)
    assert not session.is_dirty(rid)
    assert len([o for o in bpy.context.scene.objects if o.poseforge.is_review_model]) == 1
    # loading the next model leaves no datablocks of the previous one behind
    counts = (len(bpy.data.meshes), len(bpy.data.materials), len(bpy.data.images))
    bpy.ops.poseforge.step(offset=1)
    bpy.ops.poseforge.step(offset=-1)
    assert (len(bpy.data.meshes), len(bpy.data.materials), len(bpy.data.images)) == counts


@pytest.mark.blender
def test_set_symmetry_save_models_info(addon, catalog_root):
    bpy = addon
    session, _ = open_catalog(bpy, catalog_root, category="mug")
    assert session.order == [r.id for r in Catalog.load(catalog_root) if r.category == "mug"]
    rid = session.current_id
    obj_id = Catalog.load(catalog_root).get(rid).obj_id
    assert bpy.ops.poseforge.set_symmetry(label="y-quarter") == {"FINISHED"}
    assert bpy.ops.poseforge.save() == {"FINISHED"}
    info = json.loads((catalog_root / "models_info.json").read_text())[str(obj_id)]
    got = np.array(info["symmetries_discrete"]).reshape(-1, 4, 4)
    assert len(got) == 3 and "symmetries_continuous" not in info
    for k in (1, 2, 3):
        W = np.rint(axis_rotation("y", k * np.pi / 2))
        assert any(np.allclose(G[:3, :3], W, atol=1e-9) and np.allclose(G[:3, 3], 0.0) for G in got)
    assert Catalog.load(catalog_root).get(rid).provenance["symmetry"] == "manual"
    # the panel's list choice is used when the operator gets no label
    bpy.context.scene.poseforge.symmetry = "y-cone"
    assert bpy.ops.poseforge.set_symmetry() == {"FINISHED"}
    assert session.pending[rid].symmetry == "y-cone"


@pytest.mark.blender
def test_walk_filter_progress_and_unsaved_flags(addon, catalog_root):
    bpy = addon
    session, state = open_catalog(bpy, catalog_root, unreviewed=True)
    # least confident first (the walk order of a review; ties in catalog order)
    ids = [r.id for r in sorted(Catalog.load(catalog_root), key=review.review_confidence)]
    assert session.order == ids and session.progress().reviewed == 0
    first = session.current_id
    bpy.ops.poseforge.rotate(axis="x", angle=-90.0)
    bpy.ops.poseforge.step(offset=1)
    assert session.current_id == ids[1] and state.review_object(bpy.context.scene).poseforge.record_id == ids[1]
    # a free-hand viewport rotation is an edit too, kept when moving on
    obj = state.review_object(bpy.context.scene)
    from mathutils import Matrix

    obj.matrix_world = Matrix.Rotation(0.3, 4, "Z")
    bpy.ops.poseforge.step(offset=-1)
    assert session.dirty_ids() == [first, ids[1]]
    assert np.allclose(session.pending[ids[1]].delta[:3, :3], axis_rotation("y", 0.3), atol=1e-6)  # Blender z = up = y
    # back on the first one: its edit is shown again
    shown = np.array(state.review_object(bpy.context.scene).matrix_world)
    assert np.allclose(shown, gltf_to_blender_transform(session.pending[first].delta), atol=1e-7)
    assert bpy.ops.poseforge.save(and_next=True) == {"FINISHED"}
    assert session.current_id == ids[1] and session.progress().reviewed == 1
    assert session.dirty_ids() == [ids[1]]
    # filter re-applied: the saved one drops out of "unreviewed"
    assert bpy.ops.poseforge.apply_filter() == {"FINISHED"}
    assert session.order == ids[1:]
    assert bpy.ops.poseforge.revert() == {"FINISHED"}
    assert not session.is_dirty(ids[1])
    assert np.allclose(np.array(state.review_object(bpy.context.scene).matrix_world), np.eye(4))
    # the autosaved session holds the pending edits of this catalog
    saved = json.loads(state.session_file(catalog_root).read_text())
    assert saved["current"] == ids[1] and set(saved["pending"]) == set(session.dirty_ids())


@pytest.mark.blender
def test_refuses_to_overwrite_model_changed_on_disk(addon, catalog_root):
    bpy = addon
    session, state = open_catalog(bpy, catalog_root)
    rid = session.current_id
    bpy.ops.poseforge.set_symmetry(label="y-half")
    from pipeline.assets.edits import annotate_record

    annotate_record(catalog_root, rid, rotate=["x:90"])  # someone else, meanwhile
    other = (catalog_root / "models" / rid / "model.ply").read_bytes()
    with pytest.raises(RuntimeError, match="changed on disk"):
        bpy.ops.poseforge.save()
    assert (catalog_root / "models" / rid / "model.ply").read_bytes() == other
    assert session.pending[rid].symmetry == "y-half"
    assert state.changed_on_disk(bpy.context.scene) or session.changed_on_disk(rid)
    assert bpy.ops.poseforge.save(force=True) == {"FINISHED"}
    assert Catalog.load(catalog_root).get(rid).symmetry == "y-half"


@pytest.mark.blender
def test_flip_recentre_scale_propose_accept_reload(addon, catalog_root):
    bpy = addon
    session, state = open_catalog(bpy, catalog_root, category="can")
    rid = session.current_id
    rec = Catalog.load(catalog_root).get(rid)
    bpy.ops.poseforge.flip_forward()
    assert np.allclose(session.pending[rid].delta[:3, :3], np.diag([-1.0, 1.0, -1.0]))
    obj = state.review_object(bpy.context.scene)
    from mathutils import Matrix

    obj.matrix_world = Matrix.Translation((0.05, 0.0, 0.0)) @ obj.matrix_world  # dragged off-centre
    bpy.ops.poseforge.recentre()
    centre, _ = review.box_of(object_vertices_blender(obj))
    assert np.allclose(centre, 0.0, atol=1e-6)
    props = bpy.context.scene.poseforge
    props.scale_size, props.scale_measure = 0.3, "height"
    assert bpy.ops.poseforge.set_scale(source="SIZE") == {"FINISHED"}
    _, ext = review.box_of(object_vertices_blender(obj))
    assert ext[2] == pytest.approx(0.3, rel=1e-6)  # height = Blender z
    assert bpy.ops.poseforge.set_scale(source="CATEGORY") == {"FINISHED"}
    from pipeline.assets.scale import category_prior

    _, ext = review.box_of(object_vertices_blender(obj))
    assert ext.max() == pytest.approx(category_prior("can"), rel=1e-6)
    assert bpy.ops.poseforge.save() == {"FINISHED"}
    saved = Catalog.load(catalog_root).get(rid)
    assert max(saved.size) == pytest.approx(category_prior("can"), rel=1e-5)
    assert saved.scale["method"] == "category-prior" and saved.provenance["scale"] == "manual"
    # propose: the automatic frame again, pending; accept; reload drops it
    assert bpy.ops.poseforge.propose() == {"FINISHED"}
    assert session.pending[rid].symmetry == rec.symmetry  # the can's own label comes back
    assert bpy.ops.poseforge.reload() == {"FINISHED"}
    assert not session.is_dirty(rid)
    assert bpy.ops.poseforge.accept() == {"FINISHED"} and session.is_dirty(rid)
    assert bpy.ops.poseforge.save() == {"FINISHED"}
    assert np.allclose(Catalog.load(catalog_root).get(rid).T, saved.T, atol=1e-9)


# --- panels against an RNA-checked layout --------------------------------------------------
class _OpProps:
    def __init__(self, rna, idname):
        object.__setattr__(self, "_rna", rna)
        object.__setattr__(self, "_idname", idname)

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"{self._idname} has no property {name}"
        object.__setattr__(self, name, value)


class RecordingLayout:
    """Stands in for ``bpy.types.UILayout``: checks prop names, operator ids and icons."""

    def __init__(self, log):
        self.log, self.alert, self.scale_y, self.enabled = log, False, 1.0, True

    def _icon(self, icon):
        import bpy

        if icon:
            icons = bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys()
            assert icon in icons, f"unknown icon {icon}"

    def row(self, **_):
        return RecordingLayout(self.log)

    column = box = row

    def grid_flow(self, **_):
        return RecordingLayout(self.log)

    def label(self, text="", icon="NONE"):
        self._icon(icon)
        self.log.append(("label", text))

    def prop(self, data, name, text=None, icon="NONE", **_):
        self._icon(icon)
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name}"
        self.log.append(("prop", name))

    def operator(self, idname, text=None, icon="NONE", **_):
        import bpy

        self._icon(icon)
        module, fn = idname.split(".")
        rna = getattr(getattr(bpy.ops, module), fn).get_rna_type()
        self.log.append(("operator", idname, text))
        return _OpProps(rna, idname)


def draw_panel(cls, bpy):
    log = []
    if hasattr(cls, "poll") and not cls.poll(bpy.context):
        return None
    cls.draw(types.SimpleNamespace(layout=RecordingLayout(log)), bpy.context)
    return log


@pytest.mark.blender
def test_panels_draw(addon, catalog_root):
    bpy = addon
    from blender_addon.ui import panels, state

    state.close_all()
    log = draw_panel(panels.POSEFORGE_PT_review, bpy)
    assert ("label", "Open a catalog folder to start") in log
    assert draw_panel(panels.POSEFORGE_PT_frame, bpy) is None  # needs a session
    session, _ = open_catalog(bpy, catalog_root)
    bpy.ops.poseforge.rotate(axis="y", angle=90.0)
    logs = {cls.__name__: draw_panel(cls, bpy) for cls in panels.CLASSES}
    texts = [e[1] for e in logs["POSEFORGE_PT_review"] if e[0] == "label"]
    assert f"Reviewed 0 / {len(SAMPLES)}  ·  filter 0 / {len(SAMPLES)}" in texts
    assert f"1 / {len(SAMPLES)}" in texts and session.current_id in texts
    assert "Unsaved:" in texts and any(t.startswith("pose: rotated 90°") for t in texts)
    ops = {e[1] for log in logs.values() for e in log if e[0] == "operator"}
    assert {"poseforge.rotate", "poseforge.save", "poseforge.step", "poseforge.set_symmetry",
            "poseforge.set_scale", "poseforge.propose", "poseforge.flip_forward", "poseforge.recentre"} <= ops
    rotate_buttons = [e for e in logs["POSEFORGE_PT_frame"] if e[1] == "poseforge.rotate"]
    assert len(rotate_buttons) == 6
    # a model changed on disk: the panel says so and offers reload / overwrite
    (catalog_root / "models" / session.current_id / "model.ply").write_bytes(b"ply\n")
    state._DISK_CHECK.clear()
    texts = [e[1] for e in draw_panel(panels.POSEFORGE_PT_review, bpy) if e[0] == "label"]
    assert "Changed on disk: model.ply" in texts


# --- overlay draw callbacks ---------------------------------------------------------------
class _Recorder:
    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        def record(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return self
        return record


@pytest.mark.blender
def test_overlay_callbacks_draw_the_geometry(addon, catalog_root):
    bpy = addon
    from blender_addon.ui import overlay, state

    session, _ = open_catalog(bpy, catalog_root, category="can")
    props = bpy.context.scene.poseforge
    props.show_ring, props.show_candidates, props.show_bbox = True, True, False
    context = types.SimpleNamespace(scene=bpy.context.scene, region=types.SimpleNamespace(width=800, height=600), region_data=None)
    gpu = types.SimpleNamespace(shader=_Recorder(), state=_Recorder())
    batches = []

    def batch_for_shader(shader, kind, content):
        batches.append((kind, np.asarray(content["pos"])))
        return _Recorder()

    drawn = overlay.draw_lines(context, gpu=gpu, batch_for_shader=batch_for_shader)
    geometry = state.overlay_for(bpy.context.scene)
    kinds = [k for k, _ in batches]
    assert drawn == len(batches) == kinds.count("LINES") + 1 and kinds[-1] == "POINTS"
    lines = [p for k, p in batches if k == "LINES"]
    want = [g for layer, g in geometry.segments.items() if layer != "bbox"]
    assert len(lines) == len(want) and all(np.allclose(a, b.reshape(-1, 3), atol=1e-6) for a, b in zip(lines, want))
    assert batches[-1][1].shape == (500, 3)
    rec = session.current
    _, ext = review.box_of(gltf_to_blender_points(ply_m(catalog_root, rec.id)))
    assert np.allclose(np.sort(ext), np.sort(rec.size), atol=1e-5)
    # labels: projected and drawn, bbox label hidden with the box
    blf = _Recorder()
    n = overlay.draw_labels(context, blf=blf, to_region=lambda region, rv3d, p: (p[0] * 100.0, p[1] * 100.0))
    texts = [c[1][1] for c in blf.calls if c[0] == "draw"]
    assert n == len(texts) and "+x forward" in texts and "C∞ about y" in texts
    assert [t for t in texts if t.isdigit()] == [str(k) for k in range(1, 21)]
    assert not any(t.endswith("(x × y × z)") for t in texts)
    assert overlay.add_handlers() is False  # background: no gpu drawing


# --- the extension zip -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    """Built by Blender's own extension tool (blender_ext.py from the bpy wheel), which
    also validates the zip."""
    from blender_addon import build_extension

    out = tmp_path_factory.mktemp("addon")
    return build_extension.build(out, blender="auto")


@pytest.mark.blender  # Blender's extension tool comes with the bpy wheel
def test_extension_zip_layout(built_zip, tmp_path):
    from blender_addon import build_extension

    path = Path(built_zip["zip"])
    assert path.name == "poseforge-0.1.0.zip" and built_zip["method"] in ("blender", "blender_ext (bpy wheel)")
    fallback = build_extension.build(tmp_path, blender=None)  # no Blender tool at all: same layout
    assert fallback["method"] == "python"
    with zipfile.ZipFile(path) as a, zipfile.ZipFile(fallback["zip"]) as b:
        assert sorted(a.namelist()) == sorted(b.namelist())
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        manifest = build_extension.tomllib.loads(z.read("blender_manifest.toml").decode())
        wheel_names = [n for n in names if n.startswith("wheels/")]
        with zipfile.ZipFile(__import__("io").BytesIO(z.read(next(n for n in wheel_names if "poseforge" in n)))) as w:
            wheel_files = set(w.namelist())
    assert {"__init__.py", "ui/__init__.py", "ui/operators.py", "catalog_import.py", "blender_manifest.toml"} <= names
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert sorted(manifest["wheels"]) == sorted("./" + n for n in wheel_names)
    assert build_extension.validate_manifest(manifest, built_zip["stage"]) == []
    review_modules = {f"pipeline/review/{m}.py" for m in ("__init__", "filters", "pending", "session", "overlay", "ring")}
    assert review_modules | {"pipeline/assets/edits.py", "pipeline/core/frames.py", "pipeline/planning/benchmark.py"} <= wheel_files
    assert "pipeline/review.py" not in wheel_files  # the package replaced the module
    assert "pipeline/_data/scene_templates/benchmark.yaml" in wheel_files  # the ring preview's recipe
    assert any(n.endswith(".dist-info/RECORD") for n in wheel_files)
    assert any(n.startswith("wheels/trimesh-") for n in wheel_names)


def test_manifest_validation_catches_errors(tmp_path):
    from blender_addon import build_extension

    good = build_extension.tomllib.loads((REPO / "blender_addon" / "blender_manifest.toml").read_text())
    assert build_extension.validate_manifest(good, tmp_path) == []
    bad = dict(good, id="pose-forge", version="1.0", tagline="Ends with a dot.", wheels=["./wheels/missing.whl"])
    del bad["maintainer"]
    problems = build_extension.validate_manifest(bad, tmp_path)
    assert len(problems) == 5 and any("maintainer" in p for p in problems) and any("missing.whl" in p for p in problems)


@pytest.mark.blender
def test_installed_extension_registers_from_zip(built_zip, tmp_path):
    """Unpack the zip as Blender installs it (the package under a new name, wheels on
    sys.path) and register it: the UI imports only relative modules and wheel packages."""
    import bpy

    import blender_addon

    if hasattr(bpy.types.Scene, "poseforge"):
        blender_addon.unregister()
    pkg = tmp_path / "bl_ext_test" / "poseforge"
    with zipfile.ZipFile(built_zip["zip"]) as z:
        z.extractall(pkg)
    site = tmp_path / "site"
    for wheel in (pkg / "wheels").glob("*.whl"):
        with zipfile.ZipFile(wheel) as w:
            w.extractall(site)
    (tmp_path / "bl_ext_test" / "__init__.py").write_text("")
    sys.path.insert(0, str(tmp_path))
    saved = {k: v for k, v in sys.modules.items() if k == "pipeline" or k.startswith("pipeline.")}
    for k in saved:
        del sys.modules[k]
    sys.path.insert(0, str(site))
    try:
        import importlib

        ext = importlib.import_module("bl_ext_test.poseforge")
        ext.register()
        assert sys.modules["pipeline.review"].__file__.startswith(str(site))
        assert sys.modules["pipeline.review.session"].__file__.startswith(str(site))
        assert hasattr(bpy.types.Scene, "poseforge")
        ext.unregister()
        assert not hasattr(bpy.types.Scene, "poseforge")
    finally:
        sys.path.remove(str(site))
        sys.path.remove(str(tmp_path))
        for k in [k for k in sys.modules if k == "pipeline" or k.startswith("pipeline.") or k.startswith("bl_ext_test")]:
            del sys.modules[k]
        sys.modules.update(saved)


# --- the headless preview render (README figure, review sheets) ------------------------------
@pytest.mark.blender
def test_preview_render_shows_axes_where_they_project(ingested, tmp_path):
    from PIL import Image

    from blender_addon.ui import preview
    from pipeline.core.frames import blender_to_gltf_points, invert_transform, project_points

    rid = next(r.id for r in Catalog.load(ingested) if r.id.startswith("square_tin"))
    out = tmp_path / "preview.png"
    w, h = 200, 150
    info = preview.render_preview(str(ingested), rid, str(out), w, h)
    img = np.asarray(Image.open(out).convert("RGB"), dtype=np.float64) / 255.0
    assert img.shape == (h, w, 3)
    T_cam_world = invert_transform(info["T_world_cam"])

    def pixel_of(blender_point):
        p = blender_to_gltf_points(np.asarray(blender_point).reshape(1, 3))
        p_cam = p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        return np.rint(project_points(info["K"], p_cam)[0]).astype(int)

    def dominance(px, channel):
        x, y = px
        win = img[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2].reshape(-1, 3)
        others = np.delete(win, channel, axis=1).max(axis=1)
        return float((win[:, channel] - others).max())

    g = info["geometry"]
    for layer, channel in (("axis_x", 0), ("axis_y", 1)):
        a, b = g.segments[layer][0]
        px = pixel_of(a + 0.85 * (b - a))
        assert 0 <= px[0] < w and 0 <= px[1] < h
        assert dominance(px, channel) > 0.12, (layer, px, img[px[1], px[0]])  # studio light desaturates
    assert img[2, 2].max() < 0.25 and np.ptp(img[2, 2]) < 0.05  # dark grey background corner
    # the glyph of the tin's up-axis symmetry (whatever ingest decided: C2 or C4), magenta
    order = Catalog.load(ingested).get(rid).symmetry_obj.axes["y"]
    assert order in ("half", "quarter") and f"{review.ORDER_TEXT[order]} about y" in [t for _, _, t in g.labels]
    sym = g.segments["symmetry"]
    corner = sym[~np.all(np.abs(sym[:, :, :2]) < 1e-12, axis=(1, 2))][0, 0]
    x, y = pixel_of(corner)
    win = img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3)
    assert np.any((win[:, 0] - win[:, 1] > 0.2) & (win[:, 2] - win[:, 1] > 0.2))  # magenta: red and blue over green
