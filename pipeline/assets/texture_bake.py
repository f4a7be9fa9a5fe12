"""Offline texture baking in numpy: UV unwrapping (xatlas), texel rasterization, a
randomized procedural PBR texture (noise, stripes, checks, printed-label patches) and
vertex colours baked to images. No Blender: the result is an ordinary textured mesh
(trimesh ``TextureVisuals`` with a PBR material) any glTF renderer shows the same.

Conventions: UV ``(0, 0)`` is the bottom-left of the image (trimesh / OBJ; trimesh flips
v for glTF on export); texel ``(row, col)`` has its centre at
``u = (col + 0.5) / W``, ``v = 1 - (row + 0.5) / H``. Points in metres, colours sRGB in
[0, 1]. The procedural pattern is a function of the 3D surface point (not of the UV
chart), so it is continuous across chart seams.
"""
from __future__ import annotations

import colorsys

import numpy as np
import trimesh
from PIL import Image
from scipy import ndimage

#: Pattern families the ``baked`` variant kind draws from.
PATTERNS = ("noise", "stripes", "checks")


def unwrap(vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """xatlas charts of a mesh: ``(vmap (m,) int, faces (k, 3) int, uv (m, 2) float)``;
    new vertex ``i`` is the old vertex ``vmap[i]`` (seams split vertices), faces keep
    their order."""
    import xatlas

    v = np.asarray(vertices, dtype=np.float64)
    vmap, new_faces, uv = xatlas.parametrize(v.astype(np.float32), np.asarray(faces, dtype=np.uint32))
    if not np.isfinite(uv).all() and len(v):  # xatlas fails at µm / km scales: unwrap at unit size
        size = max(float(np.ptp(v, axis=0).max()), 1e-300)
        vmap, new_faces, uv = xatlas.parametrize(((v - v.min(axis=0)) / size).astype(np.float32),
                                                 np.asarray(faces, dtype=np.uint32))
    return np.asarray(vmap, dtype=np.int64), np.asarray(new_faces, dtype=np.int64), np.asarray(uv, dtype=np.float64)


def rasterize_uv(uv: np.ndarray, faces: np.ndarray, size: int) -> tuple:
    """Which triangle covers each texel centre of a ``size`` x ``size`` image.

    Returns ``(face (size, size) int64`` (-1: none), ``bary (size, size, 3) float``,
    ``coverage (size, size) int``)`` — ``coverage`` counts the triangles covering a texel
    (> 1: overlapping charts)."""
    size = int(size)
    face_of = np.full((size, size), -1, dtype=np.int64)
    bary = np.zeros((size, size, 3), dtype=np.float64)
    coverage = np.zeros((size, size), dtype=np.int32)
    px = np.column_stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5])  # (col, row) of texel centres
    tri = px[faces]  # (k, 3, 2)
    lo = np.clip(np.floor(tri.min(axis=1)).astype(int), 0, size - 1)
    hi = np.clip(np.ceil(tri.max(axis=1)).astype(int), 0, size - 1)
    for f in range(len(faces)):
        (c0, r0), (c1, r1) = lo[f], hi[f]
        cc, rr = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
        a, b, c = tri[f]
        den = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(den) < 1e-12:
            continue  # degenerate in UV space
        w0 = ((b[1] - c[1]) * (cc - c[0]) + (c[0] - b[0]) * (rr - c[1])) / den
        w1 = ((c[1] - a[1]) * (cc - c[0]) + (a[0] - c[0]) * (rr - c[1])) / den
        w2 = 1.0 - w0 - w1
        inside = (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
        if not inside.any():
            continue
        r_in, c_in = rr[inside], cc[inside]
        coverage[r_in, c_in] += 1
        face_of[r_in, c_in] = f
        bary[r_in, c_in] = np.column_stack([w0[inside], w1[inside], w2[inside]])
    return face_of, bary, coverage


def uvs_usable(uv, faces, size: int = 256, max_overlap: float = 0.01) -> bool:
    """Whether a mesh's own UVs can hold a baked texture: present, inside [0, 1], and
    charts overlapping on at most ``max_overlap`` of the covered texels (mirrored or
    stacked charts would repeat the pattern)."""
    if uv is None:
        return False
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or not np.all(np.isfinite(uv)) or uv.min() < -1e-6 or uv.max() > 1 + 1e-6:
        return False
    _, _, cov = rasterize_uv(uv, faces, size)
    covered = int((cov > 0).sum())
    return covered > 0 and int((cov > 1).sum()) <= max_overlap * covered


def surface_points(vertices, faces, face_of, bary) -> tuple:
    """3D point ``(n, 3)`` of each covered texel and the ``(rows, cols)`` index arrays."""
    rows, cols = np.nonzero(face_of >= 0)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[face_of[rows, cols]]]  # (n, 3, 3)
    return np.einsum("nk,nkd->nd", bary[rows, cols], tri), rows, cols


def dilate(image: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill texels outside the charts with the nearest chart texel (no dark seams when
    the renderer's filter reaches past a chart edge)."""
    if valid.all() or not valid.any():
        return image
    _, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return image[ri, ci]


# --- procedural pattern ------------------------------------------------------------------
def value_noise(points: np.ndarray, seed: int, frequency: float, octaves: int = 3) -> np.ndarray:
    """Smooth lattice value noise in [0, 1] at ``points (n, 3)`` m, ``frequency`` cells
    per metre, ``octaves`` octaves (each double frequency, half amplitude)."""
    table = np.random.default_rng(int(seed)).uniform(0.0, 1.0, size=(17, 17, 17))
    out, amp, total = np.zeros(len(points)), 1.0, 0.0
    for o in range(int(octaves)):
        p = np.asarray(points, dtype=np.float64) * float(frequency) * (2.0 ** o) + 3.7 * o
        i = np.floor(p).astype(np.int64)
        f = p - i
        f = f * f * (3.0 - 2.0 * f)  # smoothstep
        acc = np.zeros(len(points))
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    w = (np.where(dx, f[:, 0], 1 - f[:, 0]) * np.where(dy, f[:, 1], 1 - f[:, 1])
                         * np.where(dz, f[:, 2], 1 - f[:, 2]))
                    acc += w * table[(i[:, 0] + dx) % 17, (i[:, 1] + dy) % 17, (i[:, 2] + dz) % 17]
        out += amp * acc
        total += amp
        amp *= 0.5
    return out / total


def _hsv(rng, s, v) -> list:
    return [float(c) for c in colorsys.hsv_to_rgb(rng.uniform(0.0, 1.0), rng.uniform(*s), rng.uniform(*v))]


def _unit(rng) -> list:
    d = rng.normal(size=3)
    return [float(x) for x in d / np.linalg.norm(d)]


def draw_pattern_params(rng: np.random.Generator, diameter: float) -> dict:
    """Parameters of one procedural PBR texture for a model of ``diameter`` m: a base
    pattern (``pattern`` in :data:`PATTERNS`, two sRGB colours, ``period_m``,
    ``direction``), noise breakup, roughness pair and 0-3 printed labels."""
    d = max(float(diameter), 1e-3)
    labels = []
    for _ in range(int(rng.integers(0, 4))):
        labels.append({"direction": _unit(rng), "width_m": float(d * rng.uniform(0.2, 0.45)),
                       "height_m": float(d * rng.uniform(0.12, 0.3)), "color": _hsv(rng, (0.0, 0.3), (0.85, 1.0)),
                       "ink": _hsv(rng, (0.3, 1.0), (0.05, 0.5)), "lines": int(rng.integers(2, 6)),
                       "spin": float(rng.uniform(0.0, np.pi))})
    return {"pattern": PATTERNS[int(rng.integers(len(PATTERNS)))], "color_a": _hsv(rng, (0.3, 1.0), (0.3, 1.0)),
            "color_b": _hsv(rng, (0.0, 1.0), (0.1, 0.9)), "period_m": float(d * rng.uniform(0.08, 0.4)),
            "direction": _unit(rng), "noise_seed": int(rng.integers(2**31)), "noise_m": float(d * rng.uniform(0.1, 0.5)),
            "noise_amount": float(rng.uniform(0.1, 0.5)), "roughness": [float(rng.uniform(0.2, 0.6)),
                                                                         float(rng.uniform(0.5, 0.95))],
            "labels": labels}


def _label_frame(direction, spin):
    n = np.asarray(direction, dtype=np.float64)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return n, np.cos(spin) * u + np.sin(spin) * v, -np.sin(spin) * u + np.cos(spin) * v


def evaluate_pattern(points: np.ndarray, normals: np.ndarray, params: dict, support: dict) -> tuple:
    """Albedo ``(n, 3)`` sRGB and roughness ``(n,)`` of the pattern at surface
    ``points (n, 3)`` m with unit ``normals (n, 3)``; ``support`` maps a label direction (tuple) to the label's centre on the surface."""
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(params["direction"], dtype=np.float64)
    period = float(params["period_m"])
    kind = params["pattern"]
    if kind == "stripes":
        f = (np.floor(p @ d / (period / 2.0)) % 2).astype(np.float64)
    elif kind == "checks":
        f = (np.floor(p / period).astype(np.int64).sum(axis=1) % 2).astype(np.float64)
    else:
        f = value_noise(p, params["noise_seed"] + 1, 1.0 / period, octaves=4)
        f = np.clip((f - 0.5) * 2.5 + 0.5, 0.0, 1.0)
    breakup = value_noise(p, params["noise_seed"], 1.0 / float(params["noise_m"]))
    shade = 1.0 - float(params["noise_amount"]) * (breakup - 0.5)
    a, b = np.asarray(params["color_a"]), np.asarray(params["color_b"])
    rgb = (a[None] * (1.0 - f[:, None]) + b[None] * f[:, None]) * shade[:, None]
    r0, r1 = params["roughness"]
    rough = r0 + (r1 - r0) * f
    for lab in params.get("labels", []):
        n, u, v = _label_frame(lab["direction"], lab["spin"])
        c = support[tuple(lab["direction"])]
        q = p - c
        du, dv, dn = q @ u, q @ v, q @ n
        hw, hh = lab["width_m"] / 2.0, lab["height_m"] / 2.0
        on = (np.abs(du) <= hw) & (np.abs(dv) <= hh) & (np.abs(dn) <= max(hw, hh)) & (normals @ n > 0.3)
        # "text": ink bars on the label, one per line, with gaps between words
        line = (dv + hh) / (2.0 * hh) * lab["lines"]
        in_line = (line % 1.0 > 0.3) & (line % 1.0 < 0.7) & (np.abs(du) < 0.8 * hw)
        words = value_noise(np.column_stack([du, np.floor(line), dn * 0]), lab["lines"], 6.0 / max(hw, 1e-4), 1) > 0.35
        ink = on & in_line & words
        rgb[on] = np.asarray(lab["color"])
        rgb[ink] = np.asarray(lab["ink"])
        rough[on] = 0.35
    return np.clip(rgb, 0.0, 1.0), np.clip(rough, 0.02, 1.0)


def label_centres(vertices: np.ndarray, params: dict) -> dict:
    """Each label's centre: the surface point farthest along its direction from the
    model's bounding-box centre (a vertex: the label sits on the outside)."""
    v = np.asarray(vertices, dtype=np.float64)
    center = (v.min(axis=0) + v.max(axis=0)) / 2.0
    out = {}
    for lab in params.get("labels", []):
        d = np.asarray(lab["direction"])
        out[tuple(lab["direction"])] = v[int(np.argmax((v - center) @ d))]
    return out


def bake_pattern(mesh: trimesh.Trimesh, params: dict, size: int = 512) -> trimesh.Trimesh:
    """A copy of ``mesh`` (metres) textured with the procedural PBR pattern ``params``
    (:func:`draw_pattern_params`): the mesh's own UVs when usable (:func:`uvs_usable`),
    else an xatlas unwrap (vertices split along seams; triangle corners keep their
    positions and order). Material: base colour and metallic-roughness images
    ``size`` x ``size`` (roughness in G, metallic 0 in B, glTF packing)."""
    verts, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    own_uv = getattr(mesh.visual, "uv", None) if isinstance(mesh.visual, trimesh.visual.TextureVisuals) else None
    if own_uv is not None and len(own_uv) == len(verts) and uvs_usable(own_uv, faces):
        uv, new_verts, new_faces = np.asarray(own_uv, dtype=np.float64), verts, faces
    else:
        vmap, new_faces, uv = unwrap(verts, faces)
        new_verts = verts[vmap]
    face_of, bary, _ = rasterize_uv(uv, new_faces, size)
    pts, rows, cols = surface_points(new_verts, new_faces, face_of, bary)
    fn = trimesh.Trimesh(new_verts, new_faces, process=False).face_normals[face_of[rows, cols]]
    rgb, rough = evaluate_pattern(pts, fn, params, label_centres(new_verts, params))
    valid = face_of >= 0
    albedo = np.zeros((size, size, 3))
    albedo[rows, cols] = rgb
    mr = np.zeros((size, size, 3))
    mr[rows, cols, 1] = rough
    albedo, mr = dilate(albedo, valid), dilate(mr, valid)
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(np.rint(albedo * 255).astype(np.uint8), mode="RGB"),
        metallicRoughnessTexture=Image.fromarray(np.rint(mr * 255).astype(np.uint8), mode="RGB"),
        metallicFactor=1.0, roughnessFactor=1.0, name="pf_baked")
    return trimesh.Trimesh(new_verts, new_faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=material),
                           process=False)


def bake_vertex_colors(mesh: trimesh.Trimesh, size: int = 1024) -> trimesh.Trimesh:
    """A copy of a vertex-coloured ``mesh`` with its colours baked into a base-colour
    texture on an xatlas unwrap (barycentric interpolation, as a renderer shades vertex
    colours), so importers that ignore vertex colours still show them."""
    vis = mesh.visual
    if not isinstance(vis, trimesh.visual.ColorVisuals):
        raise TypeError(f"bake_vertex_colors needs a vertex-coloured mesh, not {type(vis).__name__}")
    verts, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    colors = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
    vmap, new_faces, uv = unwrap(verts, faces)
    face_of, bary, _ = rasterize_uv(uv, new_faces, size)
    rows, cols = np.nonzero(face_of >= 0)
    tri_colors = colors[vmap][new_faces[face_of[rows, cols]]]  # (n, 3 corners, 3)
    img = np.zeros((size, size, 3))
    img[rows, cols] = np.einsum("nk,nkd->nd", bary[rows, cols], tri_colors)
    img = dilate(img, face_of >= 0)
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(np.rint(np.clip(img, 0, 1) * 255).astype(np.uint8), mode="RGB"),
        metallicFactor=0.0, roughnessFactor=0.7, name="pf_vertex_colors")
    return trimesh.Trimesh(verts[vmap], new_faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=material),
                           process=False)
