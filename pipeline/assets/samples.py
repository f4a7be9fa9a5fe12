"""Built-in sample objects, generated deterministically by code (no downloads).

Each sample is a small textured GLB (glTF convention: y up, metres unless stated)
with per-triangle atlas UVs and a baked image texture, plus its ground truth:
category, symmetry label, canonical size, ``T_true_canonical`` (stored file
coordinates → canonical frame in metres, a similarity), the scale factor and the part
count. The set covers the four ObjaversePose symmetry classes and the label/geometry
corner cases:

=============== ============== ===================================================
sample          symmetry       why it is there
=============== ============== ===================================================
``mug``         none           handle breaks every rotation; handle = forward
``drill``       none           L shape lying more stably on its side than upright;
                               stored in millimetres, rotated and offset
``printed_box`` y-half         shape is ``box``; the print (top ≠ bottom, 180°
                               pattern) keeps only the turn about up
``plain_box``   box            same shape, texture symmetric under all three flips
``square_tin``  y-quarter      square prism with a knob on top (no flips)
``bottle``      y-cone         surface of revolution with a neck
``can``         y-cylinder     equal ends: revolution plus the flip
``teapot``      none           multi-part node hierarchy (body → spout, handle,
                               lid → knob), root node rotated and offset
=============== ============== ===================================================

Every sample is built in its canonical frame (origin at the bounding-box centre,
x forward, y up, metres), textured there, and then moved to its stored pose, so the
truth is exact by construction.
"""
from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from ..core.errors import InputError
from ..core.frames import invert_similarity, make_similarity
from ..core.io_utils import write_bytes, write_json
from ..core.symmetry import axis_rotation
from .loading import concatenate_meshes

SAMPLE_NAMES: tuple[str, ...] = (
    "mug", "drill", "printed_box", "plain_box", "square_tin", "bottle", "can", "teapot",
)

#: Texture atlas size (pixels, square) of every sample.
TEXTURE_SIZE = 512


# --- texture baking ---------------------------------------------------------------
def bake_texture(mesh: trimesh.Trimesh, color_fn, size: int = TEXTURE_SIZE, name: str = "material") -> trimesh.Trimesh:
    """A copy of ``mesh`` with one atlas cell per pair of triangles and an image texture
    whose texels carry ``color_fn(points (n, 3)) -> (n, 3) uint8`` evaluated on the
    surface point each texel maps to (``mesh`` coordinates).

    Vertices are split per face (each triangle owns its UVs). Every texel of a cell is
    filled (clamped barycentrics), so bilinear filtering never bleeds between cells.
    """
    faces = np.asarray(mesh.faces)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[faces]  # (f, 3, 3)
    nf = len(faces)
    cells = (nf + 1) // 2
    grid = int(np.ceil(np.sqrt(cells)))
    c = size / grid  # cell side, pixels
    m = min(1.0, c / 8.0)  # inset so texel centres of a triangle stay in its cell
    # triangle corners in cell pixel coordinates (col, row): A below the diagonal, B above
    corner_a = np.array([[m, m], [c - 2 * m, m], [m, c - 2 * m]])
    corner_b = np.array([[c - m, c - m], [2 * m, c - m], [c - m, 2 * m]])
    idx = np.arange(nf)
    cell = idx // 2
    origin = np.column_stack([(cell % grid) * c, (cell // grid) * c])  # (f, 2) pixels
    corners = np.where((idx % 2 == 0)[:, None, None], corner_a[None], corner_b[None]) + origin[:, None, :]
    uv = np.column_stack([corners[..., 0].reshape(-1) / size, 1.0 - corners[..., 1].reshape(-1) / size])

    # texels → (face, barycentric) → surface point → colour
    rows, cols = np.mgrid[0:size, 0:size]
    px = np.column_stack([cols.reshape(-1) + 0.5, rows.reshape(-1) + 0.5])
    cx = np.minimum((px[:, 0] // c).astype(int), grid - 1)
    cy = np.minimum((px[:, 1] // c).astype(int), grid - 1)
    local = px - np.column_stack([cx * c, cy * c])
    upper = (local[:, 0] + local[:, 1]) > c  # B side of the diagonal
    face = (cy * grid + cx) * 2 + upper.astype(int)
    valid = face < nf
    face = np.where(valid, face, 0)
    ref = np.where(upper[:, None, None], corner_b[None], corner_a[None])
    e1, e2 = ref[:, 1] - ref[:, 0], ref[:, 2] - ref[:, 0]
    d = local - ref[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    l1 = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
    l2 = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
    bary = np.clip(np.column_stack([1.0 - l1 - l2, l1, l2]), 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    pts = np.einsum("ni,nij->nj", bary, tri[face])
    rgb = np.asarray(color_fn(pts), dtype=np.uint8)
    rgb[~valid] = 128
    image = Image.fromarray(rgb.reshape(size, size, 3), mode="RGB")

    material = trimesh.visual.material.PBRMaterial(
        name=name, baseColorTexture=image, metallicFactor=0.0, roughnessFactor=0.7)
    out = trimesh.Trimesh(vertices=tri.reshape(-1, 3), faces=np.arange(3 * nf).reshape(-1, 3),
                          visual=trimesh.visual.TextureVisuals(uv=uv, material=material), process=False)
    return out


def _rgb(*colors) -> np.ndarray:
    return np.asarray(colors, dtype=np.float64)


def _pick(conditions, colors, default) -> np.ndarray:
    """Per-point colour ``(n, 3) uint8``: the first true condition's colour, else ``default``."""
    n = len(conditions[0])
    out = np.tile(np.asarray(default, dtype=np.float64), (n, 1))
    for cond, col in reversed(list(zip(conditions, colors))):
        out[cond] = col
    return np.clip(out, 0, 255).astype(np.uint8)


# --- geometry helpers (canonical frame, metres) ------------------------------------
def _revolve_y(profile, sections: int) -> trimesh.Trimesh:
    """Surface of revolution about +y of a (radius, height) polyline."""
    m = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    m.apply_transform(_rot4("x", -np.pi / 2))  # revolve's axis is +z; z → y
    return m


def _rot4(axis, angle) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = axis_rotation(axis, angle)
    return T


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return m


def _cylinder_x(radius, x0, x1, y, z=0.0, sections=24) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=radius, height=x1 - x0, sections=sections)
    m.apply_transform(_rot4("y", np.pi / 2))  # z → x
    m.apply_translation(((x0 + x1) / 2, y, z))
    return m


def _tube_arc(center, radius, tube, a0, a1, n_arc=24, n_tube=12) -> trimesh.Trimesh:
    """Open tube of radius ``tube`` along a circular arc in the xy plane (angles rad)."""
    u = np.linspace(a0, a1, n_arc)
    v = np.linspace(0, 2 * np.pi, n_tube, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = radius + tube * np.cos(vv)
    pts = np.stack([center[0] + r * np.cos(uu), center[1] + r * np.sin(uu), tube * np.sin(vv)], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(n_arc - 1):
        for j in range(n_tube):
            a, b = i * n_tube + j, i * n_tube + (j + 1) % n_tube
            c, d = a + n_tube, b + n_tube
            faces += [[a, c, b], [b, c, d]]
    return trimesh.Trimesh(pts, np.asarray(faces), process=False)


def _centred(meshes) -> tuple[list, np.ndarray]:
    """Shift parts so the joint bounding box is centred at the origin; returns the shift."""
    allv = np.vstack([m.vertices for m in meshes])
    shift = -(allv.min(axis=0) + allv.max(axis=0)) / 2
    return [m.copy().apply_translation(shift) for m in meshes], shift


def _join(meshes) -> trimesh.Trimesh:
    return concatenate_meshes(meshes)


# --- the samples (canonical geometry + colour function) ----------------------------
def _mug():
    body = _revolve_y([(0, 0), (0.042, 0), (0.040, 0.095), (0.036, 0.095), (0.038, 0.006), (0, 0.006)], 48)
    handle = _tube_arc((0.036, 0.050), 0.026, 0.0065, -np.pi / 2 * 0.95, np.pi / 2 * 0.95)
    (mesh,), _ = _centred([_join([body, handle])])

    def color(p):
        band = np.abs(p[:, 1] - 0.0) < 0.012
        dots = (np.hypot(p[:, 0], p[:, 2]) > 0.035) & (np.cos(np.arctan2(p[:, 2], p[:, 0]) * 5) > 0.8) & (p[:, 0] < 0.04)
        return _pick([band, dots], [_rgb(200, 40, 40), _rgb(30, 30, 140)], _rgb(235, 232, 220))
    return [("mug", mesh, color)], "mug"


def _drill():
    parts = [
        _box((-0.060, 0.0, -0.046), (0.060, 0.040, 0.046)),     # battery
        _box((-0.020, 0.035, -0.018), (0.020, 0.150, 0.018)),   # grip
        _box((-0.060, 0.150, -0.027), (0.110, 0.210, 0.027)),   # motor body
        _cylinder_x(0.018, 0.110, 0.150, 0.180),                # chuck
        _cylinder_x(0.004, 0.150, 0.200, 0.180, sections=12),   # bit
    ]
    (mesh,), _ = _centred([_join(parts)])

    def color(p):
        battery = p[:, 1] < -0.105 + 0.040
        chuck = p[:, 0] > 0.110 - 0.07
        return _pick([battery, chuck], [_rgb(40, 40, 40), _rgb(170, 170, 175)], _rgb(230, 160, 20))
    return [("drill", mesh, color)], "drill"


_BOX_LO, _BOX_HI = (-0.10, -0.03, -0.06), (0.10, 0.03, 0.06)


def _box_mesh():
    # subdivided so the atlas has enough texels per face for the print
    m = _box(_BOX_LO, _BOX_HI)
    for _ in range(3):
        m = m.subdivide()
    return m


def _printed_box():
    def color(p):
        x, y, z = p.T
        top, bottom = y > 0.0299, y < -0.0299
        # 180°-about-y pattern (f(-x, y, -z) == f(x, y, z)) that no flip preserves
        stripes = np.cos(60.0 * (x + 2.0 * z)) > 0.3
        dots = (np.hypot(np.abs(x) - 0.05, z * np.sign(x)) < 0.02)
        side_band = (np.abs(z) > 0.0599) & (np.cos(50.0 * x) > 0.5)
        return _pick([top & dots, top & stripes, top, bottom, side_band],
                     [_rgb(220, 30, 30), _rgb(250, 210, 40), _rgb(250, 250, 245), _rgb(25, 35, 90), _rgb(240, 120, 20)],
                     _rgb(40, 150, 80))
    return [("printed_box", _box_mesh(), color)], "printed_box"


def _plain_box():
    def color(p):
        x, y, z = p.T
        edge = (np.abs(x) > 0.085) | (np.abs(z) > 0.05)
        tape = np.abs(z) < 0.012
        return _pick([tape & (np.abs(y) > 0.0299), edge], [_rgb(200, 190, 150), _rgb(150, 110, 60)], _rgb(190, 145, 90))
    return [("plain_box", _box_mesh(), color)], "plain_box"


def _square_tin():
    base = _box((-0.05, 0.0, -0.05), (0.05, 0.05, 0.05))
    for _ in range(2):
        base = base.subdivide()
    knob = _box((-0.02, 0.05, -0.02), (0.02, 0.07, 0.02))
    (mesh,), _ = _centred([_join([base, knob])])

    def color(p):
        x, y, z = p.T
        # thresholds stay clear of face planes (y = 0.015 top, |x|, |z| = 0.05 sides), so
        # rounding never decides a colour and the 90° symmetry holds for the texture too
        r = np.maximum(np.abs(x), np.abs(z))
        side = (r > 0.0499) & (y < 0.0149)
        rim = side & ((y < -0.027) | (y > 0.007))
        flower = (np.hypot(x, z) > 0.025) & (np.cos(4 * np.arctan2(z, x)) > 0.6) & (y > 0.0149) & (y < 0.0151)
        return _pick([y > 0.0151, flower, rim, side],
                     [_rgb(200, 170, 40), _rgb(200, 40, 90), _rgb(200, 170, 40), _rgb(20, 110, 130)],
                     _rgb(230, 230, 230))
    return [("square_tin", mesh, color)], "square_tin"


def _bottle():
    profile = [(0, 0), (0.035, 0), (0.035, 0.15), (0.024, 0.18), (0.012, 0.195), (0.012, 0.22),
               (0.014, 0.22), (0.014, 0.24), (0, 0.24)]
    (mesh,), _ = _centred([_revolve_y(profile, 48)])

    def color(p):
        y = p[:, 1] + 0.12
        return _pick([y > 0.2199, (y > 0.07) & (y < 0.09), (y > 0.04) & (y < 0.12)],
                     [_rgb(250, 250, 250), _rgb(250, 220, 60), _rgb(200, 30, 40)], _rgb(40, 120, 60))
    return [("bottle", mesh, color)], "bottle"


def _can():
    profile = [(0, 0), (0.029, 0), (0.033, 0.007), (0.033, 0.113), (0.029, 0.12), (0, 0.12)]
    (mesh,), _ = _centred([_revolve_y(profile, 48)])

    def color(p):
        d = np.abs(p[:, 1])  # symmetric about mid-height: the flip is a colour symmetry too
        return _pick([d > 0.052, d < 0.012, d < 0.03], [_rgb(190, 190, 195), _rgb(250, 250, 250), _rgb(200, 20, 30)],
                     _rgb(20, 60, 160))
    return [("can", mesh, color)], "can"


def _teapot_parts():
    """Parts of the teapot: ``(node, parent, T_parent_node (4, 4), mesh in canonical
    (un-centred) coordinates or None, colour function)`` in hierarchy order."""
    body = _revolve_y([(0, 0), (0.050, 0), (0.066, 0.025), (0.070, 0.055), (0.062, 0.085), (0.040, 0.100), (0, 0.100)], 40)
    spout_T = _translation((0.055, 0.035, 0.0)) @ _rot4("z", np.radians(40.0))
    spout = _cylinder_x(0.010, 0.0, 0.095, 0.0, sections=16).apply_transform(spout_T)
    handle = _tube_arc((-0.066, 0.055), 0.026, 0.0065, np.pi / 2 * 1.05, np.pi * 1.5 * 0.98)
    lid = _revolve_y([(0, 0), (0.042, 0), (0.036, 0.010), (0, 0.014)], 32).apply_translation((0, 0.100, 0))
    knob = trimesh.creation.icosphere(subdivisions=1, radius=0.010).apply_translation((0, 0.120, 0))
    glaze = lambda p: _pick([np.abs(p[:, 1] - 0.06) < 0.008, p[:, 1] < 0.006],
                            [_rgb(30, 60, 150), _rgb(120, 110, 100)], _rgb(240, 240, 235))
    accent = lambda p: _pick([p[:, 1] > 0.11], [_rgb(200, 160, 40)], _rgb(30, 60, 150))
    return [
        ("body", "teapot", _translation((0.0, 0.05, 0.0)), body, glaze),
        ("spout", "body", _translation((0.0, -0.05, 0.0)) @ spout_T, spout, glaze),
        ("handle", "body", _translation((-0.066, 0.005, 0.0)), handle, accent),
        ("lid", "body", _translation((0.0, 0.05, 0.0)), lid, glaze),
        ("knob", "lid", _translation((0.0, 0.02, 0.0)), knob, accent),
    ]


# --- stored poses -----------------------------------------------------------------
#: Stored pose of each sample: ``T_stored_canonical`` (canonical metres → stored file
#: coordinates). Most are stored resting on y = 0 as modellers do; ``drill`` is in
#: millimetres, rotated and offset; ``teapot`` gets its pose from its root node.
def _stored_pose(name: str, canonical_bounds: np.ndarray) -> np.ndarray:
    lift = -canonical_bounds[0, 1]
    if name == "drill":
        R = axis_rotation(np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0), np.radians(130.0))
        return make_similarity(R, 1000.0, (120.0, -40.0, 300.0))
    if name == "teapot":
        return make_similarity(axis_rotation("y", np.radians(30.0)) @ axis_rotation("x", np.radians(4.0)), 1.0, (0.4, lift, -0.3))
    return make_similarity(t=(0.0, lift, 0.0))


_BUILDERS = {"mug": _mug, "drill": _drill, "printed_box": _printed_box, "plain_box": _plain_box,
             "square_tin": _square_tin, "bottle": _bottle, "can": _can}

_TRUTH = {
    "mug": ("mug", "none", "none", "handle side is forward (+x)"),
    "drill": ("drill", "none", "none", "stored in millimetres, rotated 130 deg and offset; its most stable pose is on its side, "
              "upright is in its mirror plane"),
    "printed_box": ("box", "y-half", "box", "shape alone is box; the print keeps only the 180 deg turn about up"),
    "plain_box": ("box", "box", "box", "same shape as printed_box, texture symmetric under all three flips"),
    "square_tin": ("tin", "y-quarter", "y-quarter", "square prism with a centred knob on top: 90 deg turns, no flips"),
    "bottle": ("bottle", "y-cone", "y-cone", "surface of revolution with a neck"),
    "can": ("can", "y-cylinder", "y-cylinder", "equal ends: any turn about up plus the flip"),
    "teapot": ("teapot", "none", "none", "node hierarchy teapot (rotated, offset) -> body -> spout (tilted), handle, "
               "lid -> knob; spout side is forward"),
}


@cache
def _built(name: str):
    """``(scene, truth)`` of one sample (cached: building bakes textures)."""
    if name not in SAMPLE_NAMES:
        raise InputError(f"unknown sample {name!r} (known: {', '.join(SAMPLE_NAMES)})")
    scene = trimesh.Scene()
    if name == "teapot":
        parts = _teapot_parts()
        bounds = np.array([np.min([p[3].bounds[0] for p in parts], axis=0), np.max([p[3].bounds[1] for p in parts], axis=0)])
        centre = bounds.mean(axis=0)
        T_sc = _stored_pose(name, bounds - centre)
        # the root node carries the stored pose: stored = T_sc @ (canonical_uncentred - centre)
        acc = {name: np.eye(4)}  # node → canonical-uncentred, the chain of node transforms
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=name, matrix=T_sc @ _translation(-centre))
        for node, parent, T_local, mesh_canon, color in parts:
            acc[node] = acc[parent] @ T_local
            local = bake_texture(mesh_canon, color, name=node, size=256)  # colours fixed in canonical coords
            local.apply_transform(np.linalg.inv(acc[node]))
            scene.add_geometry(local, node_name=node, geom_name=node, parent_node_name=parent, transform=T_local)
        size = bounds[1] - bounds[0]
        n_parts = len(parts)
    else:
        [(part_name, mesh, color)], _ = _BUILDERS[name]()
        textured = bake_texture(mesh, color, name=part_name)
        bounds = mesh.bounds
        T_sc = _stored_pose(name, bounds)
        stored = textured.copy()
        stored.apply_transform(T_sc)
        scene.add_geometry(stored, node_name=name, geom_name=name)
        size = bounds[1] - bounds[0]
        n_parts = 1
    T_true = invert_similarity(T_sc)
    category, sym, geo_sym, notes = _TRUTH[name]
    truth = {
        "category": category,
        "symmetry": sym,
        "geometric_symmetry": geo_sym,
        "size_m": [float(v) for v in size],
        "T_true_canonical": T_true.tolist(),
        "scale_factor": float(np.cbrt(abs(np.linalg.det(T_true[:3, :3])))),
        "parts": n_parts,
        "notes": notes,
    }
    return scene, truth


def _translation(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def build_sample(name: str) -> trimesh.Scene:
    """The sample as stored in its GLB (glTF y-up; may be off-canonical, in mm ...).
    A fresh copy on each call."""
    return _built(name)[0].copy()


def sample_truth(name: str) -> dict:
    """Ground truth: ``{"category", "symmetry" (label, texture included),
    "geometric_symmetry" (label of the shape alone), "size_m" [3] canonical extents (m),
    "T_true_canonical" (4x4 list, stored coords → canonical metres, a similarity),
    "scale_factor" (stored unit → m), "parts" (mesh nodes), "notes"}``."""
    import copy

    return copy.deepcopy(_built(name)[1])


def joined_mesh(scene: trimesh.Scene) -> trimesh.Trimesh:
    """All of a scene's meshes in its base frame, as one mesh (node transforms applied)."""
    mesh = scene.to_geometry()
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError("scene has no triangle meshes")
    return mesh


def sample_glb_bytes(name: str) -> bytes:
    """The GLB file of one sample (deterministic bytes)."""
    return build_sample(name).export(file_type="glb")


def write_samples(out_dir) -> dict:
    """Writes ``<name>.glb`` for every sample and ``samples.json`` (name → truth plus
    ``"file"``, relative to ``out_dir``) into ``out_dir``; atomic, deterministic bytes.
    Returns that mapping."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    index = {}
    for name in SAMPLE_NAMES:
        write_bytes(out_dir / f"{name}.glb", sample_glb_bytes(name))
        index[name] = {**sample_truth(name), "file": f"{name}.glb"}
    write_json(out_dir / "samples.json", index)
    return index
