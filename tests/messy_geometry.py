"""Bad-but-real geometry, generated (no downloads, deterministic): the shapes real
model files arrive in, for the DR physics tests (``tests/test_dr_messy_geometry.py``).

Each builder returns one :class:`trimesh.Trimesh` in metres, some with an image texture;
:func:`write_corpus` writes them as files the way exporters lay them out (GLB, OBJ with
MTL and texture, PLY, STL). The cases:

* ``box_textured`` — a cube as the Khronos ``BoxTextured`` sample has it: 24 vertices,
  4 per face and none shared, every face its own UV rectangle of one texture;
* ``duck_like`` — a closed bumpy ellipsoid split at UV seams into 10 charts (vertices
  duplicated along every seam, as baked and glTF-exported models are);
* ``fuze_like`` — a closed bottle whose UV charts include one single triangle (3 own
  vertices), like trimesh's ``fuze.obj`` (OBJ + MTL + PNG);
* ``triangle_soup`` — disjoint single triangles, every one its own 3 vertices;
* ``zero_thickness_plane`` — a flat sheet (two triangles, no thickness);
* ``point_parts`` — a box plus triangles collapsed to a point, a needle of collinear
  vertices and vertices no face uses;
* ``non_manifold`` — fins (three quads on one edge) and two cubes sharing one edge;
* ``open_bowl`` — an open hemispherical shell (no volume);
* ``huge_km`` / ``tiny_um`` — a 2 km box and a 5 µm sphere;
* ``many_components_textured`` — :func:`many_components_textured`: hundreds of unwelded
  cubes sharing one large texture (the memory case; 6 pieces per cube unwelded);
* ``concave_u`` — a welded, watertight U (one piece, far from its convex hull).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image


def texture_image(size: int = 64, seed: int = 0) -> Image.Image:
    """A ``size x size`` RGB noise texture (every pixel its own colour: incompressible)."""
    rng = np.random.default_rng(seed)
    return Image.fromarray(rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8), mode="RGB")


def _textured(vertices, faces, uv, image: Image.Image) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    mesh.visual = trimesh.visual.TextureVisuals(uv=np.asarray(uv, dtype=np.float64), image=image)
    return mesh


def _unwelded_faces(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Every triangle with its own three vertices: ``(vertices (3 F, 3), faces (F, 3))``."""
    v = np.asarray(mesh.vertices)[np.asarray(mesh.faces).reshape(-1)]
    return v, np.arange(len(v)).reshape(-1, 3)


def box_textured(size_m: float = 0.1, image: Image.Image | None = None) -> trimesh.Trimesh:
    """The ``BoxTextured`` layout: 6 quads of 4 own vertices (24, none shared), 12
    triangles, outward winding, each face one cell of a 3 x 2 UV atlas."""
    h = size_m / 2.0
    verts, faces, uv = [], [], []
    for k, (axis, sign) in enumerate((a, s) for a in range(3) for s in (1.0, -1.0)):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        corners = []
        for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            p = np.zeros(3)
            p[axis], p[u_ax], p[v_ax] = sign * h, cu * h, cv * h
            corners.append(p)
        base = len(verts)
        verts += corners
        quad = [[base, base + 1, base + 2], [base, base + 2, base + 3]]
        n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        faces += quad if n[axis] * sign > 0 else [f[::-1] for f in quad]
        cu0, cv0 = (k % 3) / 3.0, (k // 3) / 2.0
        uv += [(cu0, cv0), (cu0 + 1 / 3, cv0), (cu0 + 1 / 3, cv0 + 0.5), (cu0, cv0 + 0.5)]
    return _textured(verts, faces, uv, image if image is not None else texture_image())


def _grid_surface(n_lat: int, n_lon: int, radius_fn) -> tuple[np.ndarray, np.ndarray]:
    """A closed, welded surface of revolution-like grid: poles plus ``n_lat - 1`` rings of
    ``n_lon`` vertices at ``radius_fn(theta, phi) -> (x, y, z)``; outward triangles."""
    verts = [radius_fn(0.0, 0.0)]
    for i in range(1, n_lat):
        for j in range(n_lon):
            verts.append(radius_fn(np.pi * i / n_lat, 2 * np.pi * j / n_lon))
    verts.append(radius_fn(np.pi, 0.0))
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)
    faces = []
    for j in range(n_lon):
        faces.append([0, ring(1, j + 1), ring(1, j)])
        faces.append([len(verts) - 1, ring(n_lat - 1, j), ring(n_lat - 1, j + 1)])
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            faces += [[a, b, d], [a, d, c]]
    mesh = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _split_at_charts(vertices, faces, chart_of_face, image: Image.Image) -> trimesh.Trimesh:
    """Duplicate the vertices of every chart (faces ``chart_of_face (F,)``), so the mesh
    is unwelded along chart borders, each chart packed into its own UV cell."""
    charts = np.unique(chart_of_face)
    n_cells = int(np.ceil(np.sqrt(len(charts))))
    out_v, out_f, out_uv = [], [], []
    for k, c in enumerate(charts):
        fi = np.flatnonzero(chart_of_face == c)
        used, inverse = np.unique(faces[fi].reshape(-1), return_inverse=True)
        v = vertices[used]
        # planar projection of the chart into its cell of the atlas
        lo, hi = v[:, [0, 1]].min(0), v[:, [0, 1]].max(0)
        local = (v[:, [0, 1]] - lo) / np.maximum(hi - lo, 1e-12)
        cell = np.array([k % n_cells, k // n_cells], dtype=np.float64)
        out_uv.append((cell + 0.05 + 0.9 * local) / n_cells)
        out_f.append(inverse.reshape(-1, 3) + sum(len(x) for x in out_v))
        out_v.append(v)
    return _textured(np.concatenate(out_v), np.concatenate(out_f), np.concatenate(out_uv), image)


def duck_like(size_m: float = 0.12, n_charts: int = 10, image: Image.Image | None = None) -> trimesh.Trimesh:
    """A closed bumpy ellipsoid (nearly convex) cut at UV seams into ``n_charts``
    longitude bands, vertices duplicated along every seam (the Khronos Duck: 10 pieces)."""
    def point(theta, phi):
        r = 1.0 + 0.04 * np.sin(3 * theta) * np.cos(2 * phi)
        return np.array([r * np.sin(theta) * np.cos(phi), 0.8 * r * np.cos(theta), 0.6 * r * np.sin(theta) * np.sin(phi)]
                        ) * size_m / 2.0
    v, f = _grid_surface(16, 30, point)
    centroid_phi = np.arctan2(v[f].mean(1)[:, 2] / 0.6, v[f].mean(1)[:, 0]) % (2 * np.pi)
    chart = np.minimum((centroid_phi / (2 * np.pi) * n_charts).astype(int), n_charts - 1)
    return _split_at_charts(v, f, chart, image if image is not None else texture_image(seed=1))


def fuze_like(size_m: float = 0.2, image: Image.Image | None = None) -> trimesh.Trimesh:
    """A closed bottle (radius varying along its height) whose UV charts are 7 bands and
    one single triangle: a part of 3 vertices once split at seams (trimesh's fuze.obj)."""
    def point(theta, phi):
        r = 0.35 * (1.0 - 0.35 * np.exp(-((theta - 1.0) / 0.3) ** 2))
        return np.array([r * np.sin(theta) * np.cos(phi), np.cos(theta), r * np.sin(theta) * np.sin(phi)]) * size_m / 2.0
    v, f = _grid_surface(12, 16, point)
    chart = (np.arange(len(f)) * 7) // len(f)
    chart[len(f) // 2] = 7  # one triangle is a chart of its own
    return _split_at_charts(v, f, chart, image if image is not None else texture_image(seed=2))


def triangle_soup(n: int = 200, extent_m: float = 0.1, seed: int = 0) -> trimesh.Trimesh:
    """``n`` disjoint triangles (each its own 3 vertices, random sizes and tilts) in a
    box of ``extent_m``: every part flat and of 3 points."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-extent_m / 2, extent_m / 2, size=(n, 1, 3))
    verts = (centres + rng.normal(scale=extent_m / 40, size=(n, 3, 3))).reshape(-1, 3)
    return trimesh.Trimesh(verts, np.arange(3 * n).reshape(-1, 3), process=False)


def zero_thickness_plane(size_m=(0.2, 0.15)) -> trimesh.Trimesh:
    """A flat rectangle sheet, two triangles, no thickness."""
    x, z = size_m[0] / 2.0, size_m[1] / 2.0
    return trimesh.Trimesh([[-x, 0, -z], [x, 0, -z], [x, 0, z], [-x, 0, z]], [[0, 2, 1], [0, 3, 2]], process=False)


def point_parts(size_m: float = 0.08) -> trimesh.Trimesh:
    """A box plus degenerate parts: 3 triangles collapsed to single points, a needle
    (a triangle of 3 collinear vertices) and 5 vertices no face uses."""
    box = trimesh.creation.box(extents=(size_m, size_m, size_m))
    verts, faces = [np.asarray(box.vertices)], [np.asarray(box.faces)]
    n = len(box.vertices)
    for p in ((0.1, 0.0, 0.0), (0.0, 0.1, 0.02), (-0.09, -0.05, 0.05)):
        verts.append(np.tile(p, (3, 1)))
        faces.append(np.array([[n, n + 1, n + 2]]))
        n += 3
    verts.append(np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.13], [0.0, 0.0, 0.16]]))  # collinear
    faces.append(np.array([[n, n + 1, n + 2]]))
    verts.append(np.random.default_rng(3).uniform(-0.05, 0.05, size=(5, 3)))  # referenced by no face
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


def non_manifold(size_m: float = 0.1) -> trimesh.Trimesh:
    """Non-manifold geometry: three quads on one shared edge (fins), and two cubes that
    share one edge (a bow tie of solids)."""
    h = size_m / 2.0
    verts = [[0, -h, 0], [0, h, 0]]
    faces = []
    for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3):
        d = np.array([np.cos(a), 0.0, np.sin(a)]) * size_m
        k = len(verts)
        verts += [list(np.array([0, -h, 0]) + d), list(np.array([0, h, 0]) + d)]
        faces += [[0, k, k + 1], [0, k + 1, 1]]
    fins = trimesh.Trimesh(np.asarray(verts, dtype=np.float64), faces, process=False)
    a = trimesh.creation.box(extents=(h, h, h))
    a.apply_translation((h / 2 + 2 * size_m, h / 2, h / 2))
    b = trimesh.creation.box(extents=(h, h, h))
    b.apply_translation((-h / 2 + 2 * size_m, -h / 2, h / 2))
    bowtie = trimesh.util.concatenate([a, b])
    bowtie.merge_vertices()  # the shared edge is one pair of vertices
    return trimesh.util.concatenate([fins, bowtie])


def open_bowl(radius_m: float = 0.06) -> trimesh.Trimesh:
    """An open hemispherical shell (one-sided surface, no volume)."""
    s = trimesh.creation.uv_sphere(radius=radius_m, count=[16, 16])
    keep = s.triangles_center[:, 1] < 0
    used, faces = np.unique(s.faces[keep], return_inverse=True)
    return trimesh.Trimesh(s.vertices[used], faces.reshape(-1, 3), process=False)


def huge_km() -> trimesh.Trimesh:
    """A 2 km x 1 km x 0.5 km box (metres)."""
    return trimesh.creation.box(extents=(2000.0, 1000.0, 500.0))


def tiny_um() -> trimesh.Trimesh:
    """A 5 µm sphere (metres)."""
    return trimesh.creation.icosphere(subdivisions=2, radius=2.5e-6)


def many_components_textured(n: int = 600, texture_px: int = 2048, size_m: float = 0.1) -> trimesh.Trimesh:
    """``n`` small unwelded cubes (24 own vertices each, as :func:`box_textured`) on a
    grid, all on one ``texture_px`` square texture: ``6 n`` connected pieces before
    welding (every face a plate), ``n`` after (the cubes do not touch)."""
    image = texture_image(texture_px, seed=4)
    cube = box_textured(1.0, image=image)
    k = int(np.ceil(n ** (1 / 3)))
    cell = size_m / k
    verts, faces, uvs = [], [], []
    for i in range(n):
        offset = (np.array([i % k, (i // k) % k, i // (k * k)]) + 0.5) * cell - size_m / 2.0
        faces.append(np.asarray(cube.faces) + len(verts) * len(cube.vertices))
        verts.append(np.asarray(cube.vertices) * 0.6 * cell + offset)
        uvs.append(np.asarray(cube.visual.uv))
    return _textured(np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs), image)


def concave_u(size_m: float = 0.12) -> trimesh.Trimesh:
    """A welded, watertight U: two uprights on a base, one connected piece (its convex
    hull is about twice its volume)."""
    t = size_m / 4.0
    base = trimesh.creation.box(extents=(size_m, t, t))
    left = trimesh.creation.box(extents=(t, size_m, t))
    left.apply_translation((-(size_m - t) / 2.0, (size_m - t) / 2.0, 0.0))
    right = left.copy()
    right.apply_translation((size_m - t, 0.0, 0.0))
    u = trimesh.boolean.union([base, left, right], engine="manifold")
    return trimesh.Trimesh(u.vertices, u.faces, process=True)


#: name → (builder, file name): the corpus as :func:`write_corpus` writes it.
CORPUS = {
    "box_textured": (box_textured, "box_textured.glb"),
    "duck_like": (duck_like, "duck_like.glb"),
    "fuze_like": (fuze_like, "fuze_like.obj"),
    "triangle_soup": (triangle_soup, "triangle_soup.ply"),
    "zero_thickness_plane": (zero_thickness_plane, "zero_thickness_plane.glb"),
    "point_parts": (point_parts, "point_parts.ply"),
    "non_manifold": (non_manifold, "non_manifold.obj"),
    "open_bowl": (open_bowl, "open_bowl.stl"),
    "huge_km": (huge_km, "huge_km.ply"),
    "tiny_um": (tiny_um, "tiny_um.ply"),
    "many_components_textured": (lambda: many_components_textured(200, 128), "many_components_textured.glb"),
    "concave_u": (concave_u, "concave_u.ply"),
}


def write_corpus(root: Path, names=None) -> dict:
    """Write the corpus (or the ``names`` of :data:`CORPUS`) under ``root``; returns
    ``{name: path}``. OBJ files get their MTL and PNG beside them (trimesh's exporter)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in names or CORPUS:
        build, fname = CORPUS[name]
        mesh, path = build(), root / fname
        if path.suffix == ".glb":
            path.write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
        elif path.suffix == ".obj":
            mesh.export(path, include_texture=True, mtl_name=f"{path.stem}.mtl")
        else:
            mesh.export(path)
        out[name] = path
    return out
