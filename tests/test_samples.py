"""Built-in samples: files re-read from disk, truth checked against the geometry."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh

from pipeline.assets.samples import (
    SAMPLE_NAMES,
    build_sample,
    joined_mesh,
    sample_truth,
    write_samples,
)
from pipeline.assets.symmetry_detect import SurfaceSamples, surface_color_sampler
from pipeline.core.errors import InputError
from pipeline.core.io_utils import read_json
from pipeline.core.symmetry import axis_rotation, parse_symmetry


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    index = write_samples(out)
    return out, index


def _loaded_parts_canonical(path, T_true):
    """Each mesh node of a GLB as a separate mesh (own texture) in the true canonical frame."""
    scene = trimesh.load(path, force="scene")
    parts = []
    for node in scene.graph.nodes_geometry:
        T_node, geom = scene.graph[node]
        m = scene.geometry[geom].copy()
        m.apply_transform(T_true @ T_node)
        parts.append(m)
    return scene, parts


def test_index_covers_every_symmetry_class(written):
    out, index = written
    on_disk = read_json(out / "samples.json")
    assert list(on_disk) == list(SAMPLE_NAMES) and len(SAMPLE_NAMES) >= 8
    labels = {v["symmetry"] for v in on_disk.values()}
    assert {"none", "y-half", "y-quarter", "y-cone", "y-cylinder", "box"} <= labels
    assert any(v["parts"] > 1 for v in on_disk.values())
    for name, info in on_disk.items():
        assert (out / info["file"]).is_file()
        assert info == {**sample_truth(name), "file": f"{name}.glb"}
        parse_symmetry(info["symmetry"])  # every label parses


def test_write_is_deterministic(written, tmp_path):
    out, _ = written
    write_samples(tmp_path)
    for name in list(SAMPLE_NAMES) + ["samples"]:
        suffix = ".json" if name == "samples" else ".glb"
        a = hashlib.sha256((out / f"{name}{suffix}").read_bytes()).hexdigest()
        b = hashlib.sha256((tmp_path / f"{name}{suffix}").read_bytes()).hexdigest()
        assert a == b, name


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_glb_round_trip_geometry_texture_and_truth(written, name):
    out, index = written
    truth = index[name]
    T = np.asarray(truth["T_true_canonical"])
    scene, parts = _loaded_parts_canonical(out / truth["file"], T)
    assert len(parts) == truth["parts"]
    # the file holds the same geometry as build_sample (node transforms included)
    loaded = np.sort(scene.to_geometry().vertices, axis=0)
    built = np.sort(joined_mesh(build_sample(name)).vertices, axis=0)
    assert loaded.shape == built.shape and np.abs(loaded - built).max() < 1e-5 * np.abs(built).max()
    # small, textured, UVs in the unit square
    assert sum(len(p.faces) for p in parts) <= 5000
    for p in parts:
        assert p.visual.kind == "texture" and p.visual.material.baseColorTexture is not None
        assert p.visual.uv.min() >= 0.0 and p.visual.uv.max() <= 1.0
    # truth: T maps the stored file onto the canonical box centred at the origin
    canon = np.vstack([p.vertices for p in parts])
    lo, hi = canon.min(axis=0), canon.max(axis=0)
    assert np.allclose(lo, -hi, atol=1e-6) and np.allclose(hi - lo, truth["size_m"], atol=1e-6)
    A = T[:3, :3] / truth["scale_factor"]
    assert np.allclose(A @ A.T, np.eye(3), atol=1e-9) and np.linalg.det(A) > 0


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_true_label_holds_and_nothing_more(written, name):
    """Independent of the detector's search: every rotation of the true group maps the
    canonical mesh (and its texture, read back from the GLB) onto itself, and the 180°
    and 90° turns outside the group do not."""
    out, index = written
    truth = index[name]
    _, parts = _loaded_parts_canonical(out / truth["file"], np.asarray(truth["T_true_canonical"]))
    mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
    s = SurfaceSamples(mesh, n=3000, colors="auto" if len(parts) == 1 else None)
    sym = parse_symmetry(truth["symmetry"])
    group = sym.group(max_step=0.3)
    for G in group[1:]:
        sc = s.rotation_score(G)
        assert sc.distance < 0.005 and (sc.color is None or sc.color < 0.03), (name, G.round(3), sc)
    for axis in "xyz":
        for angle in (np.pi, np.pi / 2):
            R = axis_rotation(axis, angle)
            if sym.order_about[axis] >= (2 if angle == np.pi else 4):
                continue  # in the group
            sc = s.rotation_score(R)
            broken = sc.distance > 0.01 or sc.outliers > 0.01 or (sc.color or 0.0) > 0.03
            assert broken, (name, axis, angle, sc)


def test_texture_is_where_the_print_is(written):
    """The printed box's top is bright and its bottom dark, read through the GLB's UVs."""
    out, index = written
    truth = index["printed_box"]
    _, (mesh,) = _loaded_parts_canonical(out / truth["file"], np.asarray(truth["T_true_canonical"]))
    sampler = surface_color_sampler(mesh)
    centres = mesh.triangles_center
    top = np.nonzero(centres[:, 1] > 0.0299)[0]
    bottom = np.nonzero(centres[:, 1] < -0.0299)[0]
    bary = np.full((len(top), 3), 1.0 / 3.0)
    top_rgb = sampler(top, bary).mean(axis=0)
    bottom_rgb = sampler(bottom, np.full((len(bottom), 3), 1.0 / 3.0)).mean(axis=0)
    assert top_rgb.mean() > 0.6 and bottom_rgb.mean() < 0.25
    assert np.allclose(sampler(bottom, np.full((len(bottom), 3), 1.0 / 3.0)), np.array([25, 35, 90]) / 255.0, atol=0.02)


def test_off_canonical_and_multi_part_samples(written):
    out, index = written
    drill = index["drill"]
    raw = trimesh.load(out / drill["file"], force="scene").to_geometry()
    assert drill["scale_factor"] == pytest.approx(0.001)
    assert np.linalg.norm(raw.extents) > 100.0  # absurd in metres: stored in mm
    R = np.asarray(drill["T_true_canonical"])[:3, :3] / drill["scale_factor"]
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) > 90.0  # rotated far from canonical
    assert np.linalg.norm(np.asarray(drill["T_true_canonical"])[:3, 3]) > 0.1  # and offset
    teapot = trimesh.load(out / index["teapot"]["file"], force="scene")
    parents = teapot.graph.transforms.parents
    assert parents["knob"] == "lid" and parents["lid"] == "body" and parents["spout"] == "body"
    assert parents["body"] == "teapot"
    for node in ("teapot", "spout", "lid"):
        M, _ = teapot.graph.get(node, parents[node])
        assert not np.allclose(M, np.eye(4)), node


def test_unknown_sample_is_an_input_error():
    with pytest.raises(InputError, match="unknown sample"):
        sample_truth("teapot2")


def test_samples_command_writes_the_files(tmp_path, capsys):
    import argparse

    from pipeline.commands import samples as cmd

    parser = argparse.ArgumentParser(prog="poseforge")
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["samples", "--out", str(tmp_path / "s")])
    assert args.func(args) == 0
    index = read_json(tmp_path / "s" / "samples.json")
    assert set(index) == set(SAMPLE_NAMES)
    assert "wrote 8 samples" in capsys.readouterr().out
    bad = tmp_path / "file"
    bad.write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        args.func(parser.parse_args(["samples", "--out", str(bad)]))
