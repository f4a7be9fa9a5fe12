"""Lights: colour temperature, radiometric conversions, and the exposure guarantee —
analytically (bound vs brute force over the object's surface) and in Blender (the
unit conventions the bound relies on, and a planned light set rendered on a white
sphere neither clips nor goes dark)."""
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pipeline.core.frames import make_transform
from pipeline.planning.benchmark import benchmark_recipe
from pipeline.planning.dr import dr_recipe
from pipeline.planning.lighting import (
    color_temperature_to_linear_rgb,
    exposure_bounds,
    irradiance_at,
    plan_lights,
    planckian_xy,
)
from pipeline.scene.scene_spec import LightSpec

#: The shipped recipes' light settings (benchmark, DR).
LIGHTS = (benchmark_recipe().lights, dr_recipe().lights)
#: The key light keeps the object's centre at least this bright (white-diffuse value):
#: below the lower end of either recipe's key_value, as a key is only dimmed when it
#: alone would exceed max_value.
MIN_KEY_VALUE = 0.2


def test_planckian_locus_matches_reference_chromaticities():
    # CIE illuminant A is a 2856 K black body: x = 0.44757, y = 0.40745.
    np.testing.assert_allclose(planckian_xy(2856), (0.44757, 0.40745), atol=1e-3)
    # Black body at 6500 K (not D65, which lies above the locus): (0.3135, 0.3237).
    np.testing.assert_allclose(planckian_xy(6500), (0.3135, 0.3237), atol=1e-3)


def test_colour_temperature_to_linear_rgb():
    warm, neutral, cool = (color_temperature_to_linear_rgb(k) for k in (2700, 6500, 10000))
    for c in (warm, neutral, cool):
        assert c.max() == pytest.approx(1.0) and c.min() >= 0
    assert warm[0] > warm[1] > warm[2] and warm[2] < 0.2
    assert neutral.min() > 0.9  # near white
    assert np.argmax(cool) == 2 and cool[0] < 0.7


def _light(kind, pos, target=(0, 0, 0), power=10.0):
    from pipeline.planning.lighting import _light_transform
    return LightSpec(kind=kind, T_world_light=_light_transform(np.array(pos, float), np.array(target, float)).tolist(),
                     power=power)


def test_irradiance_conventions():
    p = np.array([[0.0, 0.0, 0.0]])
    n = np.array([[0.0, 1.0, 0.0]])
    assert irradiance_at(_light("point", [0, 2, 0]), p, n)[0] == pytest.approx(10.0 / (4 * np.pi * 4))
    assert irradiance_at(_light("area", [0, 2, 0]), p, n)[0] == pytest.approx(10.0 / (np.pi * 4))
    assert irradiance_at(_light("sun", [0, 2, 0]), p, n)[0] == pytest.approx(10.0)
    # 60° incidence halves it; a back face gets nothing.
    tilted = _light("sun", [np.sqrt(3), 1, 0])
    assert irradiance_at(tilted, p, n)[0] == pytest.approx(5.0)
    assert irradiance_at(tilted, p, -n)[0] == 0.0


def _sphere_points(center, radius, n=3000, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return center + radius * d, d


def test_planned_lights_never_over_or_under_expose():
    center, radius = np.array([0.0, 0.05, 0.0]), 0.08
    for seed in range(60):
        rng = np.random.default_rng(seed)
        cam = center + 0.4 * np.array([np.cos(seed), 0.8, np.sin(seed)])
        settings = LIGHTS[seed % 2]
        lights, world = plan_lights(center, radius, cam, rng, settings)
        b = exposure_bounds(lights, world, center, radius)
        assert b.upper <= settings.max_value + 1e-9
        assert b.key_center >= MIN_KEY_VALUE
        # Brute force over the surface of any object inside the sphere (here the sphere
        # itself): white-diffuse value, brightest channel, no shadows.
        pts, normals = _sphere_points(center, radius, seed=seed)
        value = sum(irradiance_at(l, pts, normals) * max(l.color) for l in lights) / np.pi + b.ambient
        assert value.max() <= b.upper + 1e-9
        assert value.max() >= 0.5 * b.upper  # the bound is not vacuous
        # The side the camera sees is lit: key light on the camera's side.
        facing = normals @ ((cam - center) / np.linalg.norm(cam - center)) > 0.5
        assert np.median(value[facing]) >= 0.1


_BLENDER_SCRIPT = textwrap.dedent(r"""
    import json, sys, math
    import numpy as np
    import bpy, OpenEXR
    from mathutils import Matrix
    from pipeline.core import frames
    cases = json.loads(sys.argv[1])
    out = []
    for case in cases:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        sc.render.engine = 'CYCLES'; sc.cycles.samples = 32; sc.cycles.use_denoising = False
        sc.cycles.use_adaptive_sampling = False; sc.cycles.seed = 1
        sc.render.resolution_x = sc.render.resolution_y = 24
        sc.view_settings.view_transform = 'Standard'
        w = bpy.data.worlds.new('w'); sc.world = w
        bg = w.node_tree.nodes['Background']
        bg.inputs[0].default_value = (*case['world']['color'], 1.0); bg.inputs[1].default_value = case['world']['strength']
        if case['shape'] == 'plane':
            bpy.ops.mesh.primitive_plane_add(size=2.0)
        else:
            bpy.ops.mesh.primitive_uv_sphere_add(radius=case['radius'], segments=64, ring_count=32)
            bpy.ops.object.shade_smooth()
        ob = bpy.context.object
        ob.location = tuple(frames.gltf_to_blender_points(np.array([case['center']]))[0])
        m = bpy.data.materials.new('m'); nt = m.node_tree; nt.nodes.clear()
        d = nt.nodes.new('ShaderNodeBsdfDiffuse'); d.inputs[0].default_value = (1, 1, 1, 1)
        o = nt.nodes.new('ShaderNodeOutputMaterial'); nt.links.new(d.outputs[0], o.inputs[0])
        ob.data.materials.append(m)
        cam = bpy.data.cameras.new('c')
        co = bpy.data.objects.new('c', cam); sc.collection.objects.link(co); sc.camera = co
        if case['shape'] == 'plane':
            cam.type = 'ORTHO'; cam.ortho_scale = 0.02
        else:  # fx = 30 px at 24 px width, principal point at the centre
            cam.sensor_fit = 'HORIZONTAL'; cam.sensor_width = 36.0; cam.lens = 30.0 * 36.0 / 24
        co.matrix_world = Matrix(frames.opencv_camera_to_blender_matrix_world(np.array(case['T_world_cam'])).tolist())
        for i, l in enumerate(case['lights']):
            kind = l['kind'].upper()
            L = bpy.data.lights.new(f'l{i}', kind); L.energy = l['power']; L.color = l['color']
            if kind == 'SUN': L.angle = l['size']
            elif kind == 'AREA': L.shape = 'SQUARE'; L.size = l['size']
            else: L.shadow_soft_size = l['size']
            lo = bpy.data.objects.new(f'l{i}', L); sc.collection.objects.link(lo)
            lo.matrix_world = Matrix(frames.light_to_blender_matrix_world(np.array(l['T_world_light'])).tolist())
        sc.render.image_settings.file_format = 'OPEN_EXR'
        sc.render.filepath = case['path']
        bpy.ops.render.render(write_still=True)
        ch = OpenEXR.File(case['path'], separate_channels=True).parts[0].channels
        rgb = np.stack([np.asarray(ch[c].pixels, dtype=np.float64) for c in 'RGB'], axis=-1)
        out.append(rgb.tolist())
    print('RESULT' + json.dumps(out))
""")


def _run_blender(cases, tmp_path):
    script = tmp_path / "light_check.py"
    script.write_text(_BLENDER_SCRIPT)
    for i, c in enumerate(cases):
        c["path"] = str(tmp_path / f"r{i}.exr")
    import os
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.run([sys.executable, str(script), json.dumps(cases)], capture_output=True, text=True,
                          timeout=240, cwd=repo, env={**os.environ, "PYTHONPATH": repo})
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT")]
    assert line, proc.stderr[-2000:]
    return [np.asarray(r) for r in json.loads(line[0][6:])]


@pytest.mark.blender
def test_blender_units_and_a_planned_light_set(tmp_path):
    from pipeline.core.frames import look_at_opencv
    pytest.importorskip("bpy")
    # 1. A white Lambertian plane at y = 0 seen from above: pixel = E / π (the bound's premise).
    top = look_at_opencv(np.array([0.0, 0.5, 0.0]), np.zeros(3), up=(0, 0, -1)).tolist()
    black = {"color": [0.0, 0.0, 0.0], "strength": 0.0}
    singles = [_light("sun", [0.3, 1.0, 0.2], power=2.0), _light("point", [0, 1.0, 0], power=200.0),
               _light("area", [0, 1.5, 0], power=100.0)]
    for l in singles:
        l.size = 0.01
    cases = [{"shape": "plane", "center": [0, 0, 0], "T_world_cam": top, "world": black,
              "lights": [l.__dict__ for l in [light]]} for light in singles]
    # 2. A planned light set on a white sphere of the object's bounding radius.
    center, radius = np.array([0.0, 0.1, 0.0]), 0.1
    eye = center + np.array([0.25, 0.3, 0.2])
    lights, world = plan_lights(center, radius, eye, np.random.default_rng(11), LIGHTS[0])
    cases.append({"shape": "sphere", "center": center.tolist(), "radius": radius,
                  "T_world_cam": look_at_opencv(eye, center).tolist(), "world": world,
                  "lights": [l.__dict__ for l in lights]})
    images = _run_blender(cases, tmp_path)
    n = np.array([[0.0, 1.0, 0.0]])
    for light, img in zip(singles, images[:3]):
        want = irradiance_at(light, np.zeros((1, 3)), n)[0] / np.pi
        assert np.median(img[..., 0]) == pytest.approx(want, rel=0.05), light.kind
    sphere = images[3]
    bound = exposure_bounds(lights, world, center, radius)
    # Which pixels show the sphere: ray cast it through the same pinhole (fx = 30 px).
    import trimesh

    from pipeline.geometry.raycast import RaycastScene
    K = np.array([[30.0, 0, 11.5], [0, 30.0, 11.5], [0, 0, 1]])
    ball = trimesh.creation.icosphere(subdivisions=4, radius=radius * 0.98)
    hit = RaycastScene([ball], [make_transform(np.eye(3), center)]).render(
        K, np.asarray(cases[3]["T_world_cam"]), 24, 24).depth > 0
    assert hit.sum() > 100
    lum = sphere.max(axis=-1)[hit]
    assert lum.max() <= bound.upper * 1.05 and lum.max() < 1.0  # never clips
    assert np.median(lum) > 0.1  # the visible side is lit, not dark
    assert (lum > 2 * bound.ambient).mean() > 0.5
