"""Load any supported mesh file as one joined mesh in glTF axes, with its parts kept
textured for export.

``load_model(path)`` returns a :class:`LoadedModel`:

* ``mesh`` — all parts baked (node transforms applied) and joined into one
  ``trimesh.Trimesh`` without visuals, in the file's own units and axes, which are
  taken as glTF axes (y up). This is what canonicalization and the PLY see.
* ``parts`` — the same geometry as separate textured meshes (one per glTF primitive /
  OBJ material ...), node transforms baked, for the textured GLB export.
* ``counts`` — ``{"vertices", "faces", "parts", "textures"}`` after cleaning;
  ``warnings`` — one line per problem that did not stop the load;
  ``unit`` — ``"m"`` when the format declares metres (glTF by spec; FBX/USD once Blender
  applied their unit scale), else ``None`` (OBJ, PLY, STL carry no unit);
  ``timings`` — seconds.

Formats: GLB/glTF, OBJ(+MTL), PLY, STL, OFF through trimesh; FBX, USD, Alembic, .blend
and Draco-compressed glTF through Blender (``blender_addon/batch.py convert IN OUT.glb``
run as a subprocess, see :func:`convert_with_blender`), whose GLB is then read by trimesh.

Bad input raises :class:`pipeline.core.errors.InputError` naming the file (corrupt or truncated
file, empty scene, points or lines only, nothing finite left, too many faces with
``on_large="reject"``); repairable problems become warnings: non-finite vertices and
zero-area faces are removed, every texture a file references that does not load
(missing, unreadable) is a warning naming the path it was looked for at (MTL maps are
resolved relative to their MTL, glTF URIs relative to the .gltf, percent-decoded; maps
trimesh's reader misses are attached here), geometry kept,
animations / skins are ignored (the rest pose is taken), meshes above ``face_budget``
faces are decimated (pymeshlab quadric edge collapse per part, UV textures kept).
"""
from __future__ import annotations

import json
import os
import struct
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import trimesh

from ..core.blender_jobs import BatchJobError, run_batch_job
from ..core.errors import InputError

#: Read by trimesh directly.
TRIMESH_FORMATS = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")
#: Read through Blender's importers (``blender_addon/convert.py``).
BLENDER_FORMATS = (".fbx", ".usd", ".usda", ".usdc", ".usdz", ".abc", ".blend")
SUPPORTED_FORMATS = TRIMESH_FORMATS + BLENDER_FORMATS

#: Faces above which a model is decimated (or rejected, ``on_large="reject"``).
DEFAULT_FACE_BUDGET = 500_000
#: Faces above which a model is rejected even when decimation is allowed (memory).
HARD_FACE_LIMIT = 20_000_000
#: A face is "zero-area" below this fraction of the squared bounding-box diagonal.
ZERO_AREA_REL = 1e-14
#: Seconds a Blender conversion may take.
BLENDER_TIMEOUT_S = 600

#: Up axis each format declares, and the source of that declaration (Blender formats:
#: the importer converts the file's axes to Blender's z-up, the converter's glTF export
#: turns that into y-up; ``blender_addon/convert.py`` reports the details).
DECLARED_UP = {
    ".glb": ("y", "glTF 2.0 spec (+y up)"),
    ".gltf": ("y", "glTF 2.0 spec (+y up)"),
    ".fbx": ("y", "FBX up axis (applied by Blender's importer)"),
    ".usd": ("y", "USD stage upAxis (applied by Blender's importer)"),
    ".usda": ("y", "USD stage upAxis (applied by Blender's importer)"),
    ".usdc": ("y", "USD stage upAxis (applied by Blender's importer)"),
    ".usdz": ("y", "USD stage upAxis (applied by Blender's importer)"),
    ".abc": ("y", "Alembic y-up (applied by Blender's importer)"),
    ".blend": ("y", ".blend z-up world"),
}

DRACO_EXTENSION = "KHR_draco_mesh_compression"


@dataclass
class LoadedModel:
    """A loaded mesh file (see the module docstring). Lengths in source units."""

    path: str
    format: str
    mesh: trimesh.Trimesh
    parts: list
    counts: dict
    warnings: list = field(default_factory=list)
    unit: str | None = None
    via_blender: bool = False
    decimated: bool = False
    #: the up axis the file declares, in ``mesh`` coordinates (``"y"``: glTF by spec, and
    #: every format converted through Blender, whose importers apply the file's own up
    #: axis and whose glTF export is y-up), or ``None`` (OBJ, PLY, STL, OFF: nothing
    #: trustworthy); ``declared_by`` says where it comes from
    declared_up: str | None = None
    declared_by: str | None = None
    timings: dict = field(default_factory=dict)


def load_model(
    path: str | os.PathLike,
    *,
    face_budget: int = DEFAULT_FACE_BUDGET,
    on_large: str = "decimate",
    blender: str | None = None,
) -> LoadedModel:
    """Load ``path`` as a :class:`LoadedModel`.

    ``face_budget``: faces above which the model is decimated to the budget
    (``on_large="decimate"``) or rejected (``"reject"``). ``blender``: a Blender binary
    for the formats trimesh cannot read; ``None`` uses the bpy wheel of this Python.
    """
    if on_large not in ("decimate", "reject"):
        raise ValueError(f"on_large must be 'decimate' or 'reject', not {on_large!r}")
    path = Path(path)
    t0 = time.perf_counter()
    if not path.is_file():
        raise InputError("file not found", path)
    ext = path.suffix.lower()
    if ext not in SUPPORTED_FORMATS:
        raise InputError(f"unsupported format {ext or '(none)'} (supported: {', '.join(SUPPORTED_FORMATS)})", path)
    if path.stat().st_size == 0:
        raise InputError("empty file (0 bytes)", path)

    warnings: list[str] = []
    gltf_json = None
    obj_maps: dict = {}
    if ext in (".glb", ".gltf"):
        gltf_json = read_gltf_json(path)
        warnings += gltf_warnings(gltf_json, path)
    elif ext == ".obj":
        obj_maps, obj_warnings = obj_texture_maps(path)
        warnings += obj_warnings

    needs_blender = ext in BLENDER_FORMATS or (gltf_json is not None and uses_draco(gltf_json))
    unit = "m" if ext in (".glb", ".gltf") or ext in BLENDER_FORMATS else None
    declared_up, declared_by = DECLARED_UP.get(ext, (None, None))
    if needs_blender:
        with tempfile.TemporaryDirectory(prefix="poseforge-convert-") as tmp:
            glb = Path(tmp) / "converted.glb"
            report = convert_with_blender(path, glb, blender=blender)
            warnings += report.get("warnings", [])
            if report.get("declared_up"):
                declared_by = str(report["declared_up"])
            scene = _trimesh_load(glb, path)
    else:
        scene = _trimesh_load(path, path)
    if obj_maps:
        warnings += attach_obj_textures(scene, obj_maps)
    t_read = time.perf_counter() - t0

    parts, n_instances = scene_parts(scene, path)
    parts, clean_warnings = clean_parts(parts, path)
    warnings += clean_warnings
    n_faces = sum(len(p.faces) for p in parts)
    decimated = False
    if n_faces > face_budget:
        if on_large == "reject" or n_faces > HARD_FACE_LIMIT:
            limit = face_budget if on_large == "reject" else HARD_FACE_LIMIT
            raise InputError(f"{n_faces} faces, above the limit of {limit} (rejected; raise --face-budget or use --on-large decimate)", path)
        parts, dropped = decimate_parts(parts, face_budget)
        kept = "UV textures kept" if not dropped else f"{dropped} part(s) lost their UV texture or colours"
        warnings.append(
            f"decimated from {n_faces} to {sum(len(p.faces) for p in parts)} faces "
            f"(face budget {face_budget}, quadric edge collapse per part; {kept})"
        )
        decimated = True
    if gltf_json is not None and not needs_blender:
        warnings += gltf_unloaded_textures(gltf_json, path, count_textures(parts))
    mesh = join_parts(parts)
    counts = {
        "vertices": int(len(mesh.vertices)),
        "faces": int(len(mesh.faces)),
        "parts": int(n_instances),
        "textures": count_textures(parts),
    }
    return LoadedModel(
        path=str(path), format=ext.lstrip("."), mesh=mesh, parts=parts, counts=counts,
        warnings=warnings, unit=unit, via_blender=needs_blender, decimated=decimated,
        declared_up=declared_up, declared_by=declared_by,
        timings={"read": t_read, "load": time.perf_counter() - t0},
    )


# --- reading ------------------------------------------------------------------------
class RelativeResolver(trimesh.resolvers.FilePathResolver):
    """Resolves the files a model references the way its format does: relative to the
    model's folder, ``..`` allowed (trimesh's own resolver refuses names outside the
    folder and falls back to the bare file name), glTF URIs percent-decoded."""

    def __init__(self, source: Path, percent_encoded: bool):
        super().__init__(str(source))
        self.percent_encoded = percent_encoded

    def get(self, name: str):
        ref = unquote(name) if self.percent_encoded else name
        path = Path(os.path.normpath(Path(self.parent) / ref.strip().replace("\\", "/")))
        if not path.is_file():
            raise FileNotFoundError(str(path))
        return path.read_bytes()


def _trimesh_load(path: Path, source: Path) -> trimesh.Scene:
    resolver = RelativeResolver(path, percent_encoded=path.suffix.lower() in (".gltf", ".glb"))
    try:
        loaded = trimesh.load_scene(str(path), process=False, resolver=resolver)
    except Exception as e:  # trimesh raises many types on bad files
        raise InputError(f"cannot read ({type(e).__name__}: {_short(e)}); corrupt or truncated?", source) from None
    return loaded


def _short(e: BaseException, n: int = 160) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= n else text[: n - 3] + "..."


def read_gltf_json(path: str | os.PathLike) -> dict:
    """The JSON part of a ``.glb`` or ``.gltf`` file; truncation and bad headers raise."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read: {e}", path) from None
    if path.suffix.lower() == ".gltf":
        try:
            return json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputError(f"invalid glTF JSON ({_short(e)})", path) from None
    if len(data) < 20 or data[:4] != b"glTF":
        raise InputError("not a GLB file (bad magic bytes)", path)
    _, length = struct.unpack_from("<II", data, 4)
    if length > len(data):
        raise InputError(f"truncated GLB: header says {length} bytes, file has {len(data)}", path)
    chunk_len, chunk_type = struct.unpack_from("<II", data, 12)
    if chunk_type != 0x4E4F534A or 20 + chunk_len > len(data):
        raise InputError("corrupt GLB: first chunk is not a complete JSON chunk", path)
    try:
        return json.loads(data[20:20 + chunk_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"corrupt GLB JSON chunk ({_short(e)})", path) from None


def uses_draco(gltf: dict) -> bool:
    return DRACO_EXTENSION in (gltf.get("extensionsRequired") or []) + (gltf.get("extensionsUsed") or [])


def gltf_warnings(gltf: dict, path: Path) -> list[str]:
    """Warnings for what a glTF holds but the catalog drops: animations, skins, morph
    targets, and external images that are missing."""
    out = []
    n_anim, n_skin = len(gltf.get("animations") or []), len(gltf.get("skins") or [])
    if n_anim or n_skin:
        out.append(f"{n_anim} animation(s), {n_skin} skin(s) ignored: took the rest pose (unskinned mesh, static node transforms)")
    if any(p.get("targets") for m in gltf.get("meshes") or [] for p in m.get("primitives") or []):
        out.append("morph targets ignored: took the base shape")
    for img in gltf.get("images") or []:
        uri = img.get("uri")
        if not uri or uri.startswith("data:"):
            continue
        # URIs are relative to the .gltf and percent-encoded (glTF 2.0, 3.3)
        problem = texture_problem(path.parent / unquote(uri))
        if problem:
            out.append(f"{problem} texture image {uri!r} ({path.parent / unquote(uri)}): geometry kept without it")
    return out


def gltf_unloaded_textures(gltf: dict, path: Path, n_loaded: int) -> list[str]:
    """A warning when fewer distinct texture images were loaded than the glTF's
    materials reference with a usable source (the reader dropped some): nothing is
    dropped silently. Missing / unreadable images are already warned by
    :func:`gltf_warnings`."""
    images = gltf.get("images") or []
    textures = gltf.get("textures") or []
    used = set()
    for mat in gltf.get("materials") or []:
        pbr = mat.get("pbrMetallicRoughness") or {}
        refs = [pbr.get("baseColorTexture"), pbr.get("metallicRoughnessTexture"), mat.get("normalTexture"),
                mat.get("emissiveTexture"), mat.get("occlusionTexture")]
        for ref in refs:
            if isinstance(ref, dict) and isinstance(ref.get("index"), int) and ref["index"] < len(textures):
                src = textures[ref["index"]].get("source")
                if isinstance(src, int) and src < len(images):
                    uri = images[src].get("uri")
                    if uri and not uri.startswith("data:") and texture_problem(path.parent / unquote(uri)):
                        continue  # warned already
                    used.add(src)
    if n_loaded < len(used):
        return [f"texture images not loaded: {len(used) - n_loaded} of the {len(used)} the materials use "
                f"were dropped by the reader: geometry kept without them"]
    return []


def texture_problem(image: Path) -> str | None:
    """Why ``image`` cannot be used as a texture: ``"missing"`` (no such file),
    ``"unreadable"`` (not a decodable image), or ``None`` when it loads."""
    if not image.is_file():
        return "missing"
    try:
        from PIL import Image

        with Image.open(image) as im:
            im.load()
    except Exception:  # PIL raises many types on bad images
        return "unreadable"
    return None


#: OBJ/MTL texture-map options and how many arguments each takes (at most; numbers).
MTL_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-bm": 1, "-boost": 1, "-cc": 1, "-clamp": 1, "-imfchan": 1,
                   "-mm": 2, "-o": 3, "-s": 3, "-t": 3, "-texres": 1, "-type": 1}


def mtl_map_name(words: list[str]) -> str:
    """The file name of an MTL ``map_*`` statement ``words`` (after the keyword), with
    options (``-s 1 1 1``, ``-bm 0.2`` ...) removed; names with spaces are kept whole."""
    i = 0
    while i < len(words) and words[i].lower() in MTL_MAP_OPTIONS:
        n = MTL_MAP_OPTIONS[words[i].lower()]
        i += 1
        while n and i < len(words) - 1:
            try:
                float(words[i])
            except ValueError:
                if words[i].lower() not in ("on", "off", "r", "g", "b", "m", "l", "z"):
                    break
            i += 1
            n -= 1
    return " ".join(words[i:])


def obj_texture_maps(path: Path) -> tuple[dict, list[str]]:
    """Texture maps of an OBJ's material libraries, resolved as the format does: the
    MTL relative to the OBJ, each map relative to its MTL (``..`` included, backslashes
    as separators). Returns ``{material: {"map_kd": Path, ...}}`` for the maps that load,
    and one warning per material library or map that does not (missing, unreadable),
    naming the path."""
    maps: dict = {}
    out: list[str] = []
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return maps, out
    for line in lines:
        words = line.split(None, 1)
        if not words or words[0] != "mtllib":
            continue
        ref = words[1].strip() if len(words) > 1 else ""
        mtl = path.parent / ref.replace("\\", "/")
        if not ref or not mtl.is_file():
            out.append(f"missing material library {ref!r} ({mtl}): geometry kept without materials")
            continue
        try:
            mtl_lines = mtl.read_text(errors="replace").splitlines()
        except OSError as e:
            out.append(f"unreadable material library {ref!r} ({mtl}: {e.strerror or e}): geometry kept without materials")
            continue
        material = None
        for mline in mtl_lines:
            mwords = mline.split()
            if not mwords:
                continue
            key = mwords[0].lower()
            if key == "newmtl":
                material = " ".join(mwords[1:])
                continue
            if not (key.startswith("map_") or key in ("bump", "disp", "decal", "refl", "norm")) or len(mwords) < 2:
                continue
            name = mtl_map_name(mwords[1:])
            image = Path(os.path.normpath(mtl.parent / name.replace("\\", "/")))
            problem = texture_problem(image)
            if problem:
                out.append(f"{problem} texture image {name!r} (in {mtl.name}, looked for {image}): geometry kept without it")
            elif material is not None:
                maps.setdefault(material, {})[key] = image
    return maps, out


def attach_obj_textures(scene: trimesh.Scene, maps: dict) -> list[str]:
    """Give each OBJ part the diffuse texture its MTL names where trimesh's reader did not
    find it (it looks beside the OBJ, not beside the MTL). Returns warnings for maps that
    cannot be applied (a part without UVs)."""
    from PIL import Image

    out = []
    for geom in scene.geometry.values():
        mat = getattr(getattr(geom, "visual", None), "material", None)
        if mat is None:
            continue
        image_path = maps.get(getattr(mat, "name", None), {}).get("map_kd")
        if image_path is None:
            continue
        if getattr(geom.visual, "uv", None) is None:
            out.append(f"texture image {str(image_path)!r} not applied to material {mat.name!r}: the part has no UVs")
            continue
        if getattr(mat, "image", None) is None:
            with Image.open(image_path) as im:
                mat.image = im.convert("RGBA" if im.mode in ("RGBA", "LA", "P") else "RGB")
    return out


def scene_parts(scene: trimesh.Scene, path: Path) -> tuple[list[trimesh.Trimesh], int]:
    """Triangle meshes of a scene with node transforms baked ``[(n_i, 3)...]`` and the
    number of mesh instances. Points / lines only or nothing raise :class:`InputError`."""
    parts, other = [], set()
    for node in scene.graph.nodes_geometry:
        T, geom_name = scene.graph[node]
        geom = scene.geometry.get(geom_name)
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces) > 0:
            part = geom.copy()
            if not np.allclose(T, np.eye(4)):
                part.apply_transform(T)
            parts.append(part)
        elif geom is not None:
            other.add(type(geom).__name__)
    if not parts:
        if other:
            raise InputError(f"no triangles: only {', '.join(sorted(other))} (points or lines)", path)
        raise InputError("empty scene: no mesh geometry", path)
    return parts, len(parts)


def clean_parts(parts: list[trimesh.Trimesh], path: Path) -> tuple[list[trimesh.Trimesh], list[str]]:
    """Remove faces touching non-finite vertices, then zero-area and repeated-index
    faces, then unreferenced vertices; one warning per kind with counts."""
    finite_pts = [p.vertices[np.isfinite(p.vertices).all(axis=1)] for p in parts]
    finite_pts = [f for f in finite_pts if len(f)]
    if not finite_pts:
        raise InputError("no finite vertices (all NaN/inf)", path)
    allp = np.vstack(finite_pts)
    diag2 = float(np.sum((allp.max(0) - allp.min(0)) ** 2))
    n_nonfinite = n_bad_faces = n_zero = n_unused = 0
    out = []
    for p in parts:
        bad_v = ~np.isfinite(p.vertices).all(axis=1)
        keep = ~bad_v[p.faces].any(axis=1)
        n_nonfinite += int(bad_v.sum())
        n_bad_faces += int((~keep).sum())
        tri = np.where(np.isfinite(p.vertices), p.vertices, 0.0)[p.faces]
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        f = p.faces
        repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
        zero = keep & ((area2 <= 2 * ZERO_AREA_REL * diag2) | repeated)
        n_zero += int(zero.sum())
        keep &= ~zero
        referenced = np.zeros(len(p.vertices), dtype=bool)
        referenced[p.faces.ravel()] = True
        # Vertices no face uses (stray points, leftovers of deleted geometry) would
        # still move the hull, the box centre, the size and the diameter.
        n_unused += int((~referenced & ~bad_v).sum())
        if keep.all() and referenced.all():
            out.append(p)
            continue
        if not keep.any():
            continue
        q = p.copy()
        q.update_faces(keep)
        q.remove_unreferenced_vertices()
        out.append(q)
    warnings = []
    if n_nonfinite:
        warnings.append(f"{n_nonfinite} NaN/inf vertices removed with their {n_bad_faces} faces")
    if n_zero:
        warnings.append(f"{n_zero} zero-area faces removed")
    if n_unused:
        warnings.append(f"{n_unused} vertices used by no face removed")
    if not out:
        raise InputError("no valid triangles left after removing NaN/inf vertices and zero-area faces", path)
    return out, warnings


def join_parts(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One geometry-only mesh of all parts (vertices in part order, not merged)."""
    verts, faces, offset = [], [], 0
    for p in parts:
        verts.append(np.asarray(p.vertices, dtype=np.float64))
        faces.append(np.asarray(p.faces, dtype=np.int64) + offset)
        offset += len(p.vertices)
    return trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)


def concatenate_meshes(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """``trimesh.util.concatenate`` of triangle meshes (vertices in order, visuals merged)
    as the one :class:`trimesh.Trimesh` it returns for them (trimesh declares any
    ``Geometry``)."""
    joined = trimesh.util.concatenate(meshes)
    if not isinstance(joined, trimesh.Trimesh):
        raise TypeError(f"concatenating triangle meshes gave a {type(joined).__name__}")
    return joined


def count_textures(parts: list[trimesh.Trimesh]) -> int:
    """Distinct texture images over the parts' materials."""
    seen = set()
    for p in parts:
        mat = getattr(p.visual, "material", None)
        if mat is None:
            continue
        for attr in ("image", "baseColorTexture", "normalTexture", "metallicRoughnessTexture", "emissiveTexture", "occlusionTexture"):
            img = getattr(mat, attr, None)
            if img is not None:
                seen.add(id(img))
    return len(seen)


def decimate_parts(parts: list[trimesh.Trimesh], face_budget: int) -> tuple[list[trimesh.Trimesh], int]:
    """Decimate every part to its share of ``face_budget`` (by face count), keeping UV
    textures (texture-aware quadric collapse on per-corner UVs); parts without UVs keep
    their material's base colour. Returns the parts and how many lost UVs / colours."""
    total = sum(len(p.faces) for p in parts)
    out, dropped = [], 0
    for p in parts:
        target = max(4, int(face_budget * len(p.faces) / total))
        if len(p.faces) <= target:
            out.append(p)
            continue
        uv = getattr(p.visual, "uv", None)
        if uv is not None and len(uv) == len(p.vertices) and np.isfinite(uv).all():
            try:
                out.append(_decimate_textured(p, target))
                continue
            except Exception:  # pymeshlab refuses some inputs: keep the geometry at least
                pass
        had_colors = isinstance(p.visual, trimesh.visual.ColorVisuals) and p.visual.kind is not None
        dropped += int(uv is not None or had_colors)
        out.append(_with_base_color(decimate(p, target), p))
    return out, dropped


def decimate(mesh: trimesh.Trimesh, target_faces: int) -> trimesh.Trimesh:
    """Geometry-only quadric edge-collapse decimation (pymeshlab) to at most
    ``target_faces``; coincident vertices are merged first."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(mesh.vertices, dtype=np.float64),
                               face_matrix=np.asarray(mesh.faces, dtype=np.int32)))
    ms.meshing_merge_close_vertices(threshold=pymeshlab.PercentageValue(0.0001))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target_faces), preservenormal=True,
                                                preserveboundary=True, optimalplacement=True)
    out = ms.current_mesh()
    return trimesh.Trimesh(out.vertex_matrix(), out.face_matrix(), process=False)


def _decimate_textured(part: trimesh.Trimesh, target_faces: int) -> trimesh.Trimesh:
    """Texture-aware decimation of a part with per-vertex UVs: vertices split at UV seams
    are welded and the UVs moved to face corners, so the collapse sees one surface and
    keeps the seams; corners are split again by (vertex, UV) afterwards."""
    import pymeshlab

    vis = part.visual
    if not isinstance(vis, trimesh.visual.TextureVisuals) or vis.uv is None:
        raise ValueError("part has no UV coordinates")  # the caller decimates its geometry only
    faces = np.asarray(part.faces, dtype=np.int64)
    wedge_uv = np.asarray(vis.uv, dtype=np.float64)[faces].reshape(-1, 6)
    welded, inverse = np.unique(np.round(np.asarray(part.vertices), 9), axis=0, return_inverse=True)
    # pymeshlab's textured collapse needs a texture index per face, which only its file
    # readers set: hand the mesh over as a PLY with per-face texcoords and a TextureFile
    face = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,)), ("m", "u1"), ("uv", "<f4", (6,))])
    face["n"], face["i"], face["m"], face["uv"] = 3, inverse.reshape(-1)[faces], 6, wedge_uv
    header = (f"ply\nformat binary_little_endian 1.0\ncomment TextureFile texture.png\nelement vertex {len(welded)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\nend_header\n")
    ms = pymeshlab.MeshSet()
    with tempfile.TemporaryDirectory(prefix="poseforge-decimate-") as tmp:
        from PIL import Image

        Image.new("RGB", (1, 1)).save(os.path.join(tmp, "texture.png"))
        with open(os.path.join(tmp, "mesh.ply"), "wb") as f:
            f.write(header.encode("ascii"))
            f.write(np.ascontiguousarray(welded, dtype="<f8").tobytes())
            f.write(face.tobytes())
        ms.load_new_mesh(os.path.join(tmp, "mesh.ply"))
    ms.meshing_decimation_quadric_edge_collapse_with_texture(targetfacenum=int(target_faces), preserveboundary=True,
                                                             optimalplacement=True)
    out = ms.current_mesh()
    V, F, W = out.vertex_matrix(), out.face_matrix().astype(np.int64), out.wedge_tex_coord_matrix()
    corners = np.column_stack([F.reshape(-1), W])
    unique, corner_to_vertex = np.unique(corners, axis=0, return_inverse=True)
    result = trimesh.Trimesh(V[unique[:, 0].astype(np.int64)], corner_to_vertex.reshape(-1, 3), process=False)
    result.visual = trimesh.visual.TextureVisuals(uv=unique[:, 1:], material=vis.material)
    return result


def material_base_color(part: trimesh.Trimesh) -> np.ndarray:
    """Base colour ``(4,) uint8`` RGBA of a part's material (PBR base colour, or the
    simple material's diffuse); light grey without one."""
    mat = getattr(part.visual, "material", None)
    for attr in ("baseColorFactor", "main_color", "diffuse"):
        c = getattr(mat, attr, None) if mat is not None else None
        if c is not None:
            c = np.asarray(c, dtype=np.float64).reshape(-1)
            c = c * 255.0 if c.max() <= 1.0 else c  # float factors are 0-1
            return np.clip(np.round(np.concatenate([c, [255.0] * 4])[:4]), 0, 255).astype(np.uint8)
    return np.array([200, 200, 200, 255], dtype=np.uint8)


def _with_base_color(mesh: trimesh.Trimesh, like: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` with a plain material of ``like``'s base colour."""
    mesh.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(baseColorFactor=material_base_color(like)))
    return mesh


# --- Blender conversion ---------------------------------------------------------------
def convert_with_blender(src: str | os.PathLike, out_glb: str | os.PathLike, blender: str | None = None,
                         timeout_s: float = BLENDER_TIMEOUT_S) -> dict:
    """Convert ``src`` to a GLB through Blender (the ``convert`` batch job); returns the
    job's report (``{"warnings": [...], "objects": n, ...}``). Failures raise
    :class:`InputError` naming ``src``."""
    src, out_glb = Path(src), Path(out_glb)
    report = out_glb.with_suffix(".report.json")
    # Absolute paths: the Blender job runs in the package's folder, not the caller's.
    try:
        run_batch_job("convert", [src.resolve(), out_glb.resolve(), "--report", report.resolve()], blender,
                      timeout_s=timeout_s, outputs=[out_glb.resolve()])
    except BatchJobError as e:
        if e.kind == "not-started":
            raise InputError(f"needs Blender to read {src.suffix} but {e.program!r} was not found", src) from None
        if e.kind == "timeout":
            raise InputError(f"Blender conversion took longer than {timeout_s:.0f} s", src) from None
        raise InputError(f"Blender could not convert it: {e.reason}", src) from None
    try:
        return json.loads(report.read_text())
    except (OSError, json.JSONDecodeError):
        return {"warnings": []}
