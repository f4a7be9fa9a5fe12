"""Texture variants of a catalog model: the same geometry, another appearance.

The OnePoseViaGen fine-tuning recipe puts the original object and a few re-textured
copies of it in every scene, each a separate BOP object a render-and-compare refiner
can render. Here a variant is a deterministic *pointwise* recolouring of the model's
base colour (texture texels, ``baseColorFactor``): every texel's new colour is a
function of its old colour only, so any symmetry of the textured original (its
``models_info`` symmetries) holds for the variant too, and the geometry, UVs and
vertex order are untouched.

Kinds (``params`` recorded per variant; colours in sRGB [0, 1])

``hsv``
    hue rotated by ``hue_shift`` turns, saturation ``s · sat_scale + sat_add`` (the
    added saturation tints grey models too), value ``v · val_scale``; all clipped.
``palette``
    gradient map: luminance ``L`` (Rec. 709 weights) mapped piecewise-linearly through
    ``colors`` (3 sRGB colours at L = 0, 0.5, 1), so shading detail survives.
``tint``
    multiplied by ``color`` (a saturated sRGB colour), then ``gain``, then gamma
    ``gamma`` (``c' = (c · color · gain) ^ gamma``).

``baked``
    a new texture, not a recolouring: the model is unwrapped (xatlas; its own UVs when
    they do not overlap) and a randomized procedural PBR texture — noise, stripes or
    checks, noise breakup, varying roughness and 0-3 printed-label patches with ink
    lines — is baked to base-colour and metallic-roughness images in numpy
    (:mod:`.texture_bake`). The triangles keep their positions (vertices are split at
    chart seams), so geometry holds; symmetries of the *appearance* do not (the variant
    keeps the original's ``models_info``: its geometric symmetries).
``external``
    a file of ``--variants-from`` (:mod:`.variant_import`), aligned to the model by a
    similarity and written in its canonical frame; ``params`` hold ``source``,
    ``T_canonical_variant`` and the measured shape error.

A recoloured model without a texture image (plain colours, vertex or face colours) gets one
``baseColorFactor`` material whose colour is the recoloured *mean* base colour (vertex
colours are not reliably used by Blender's glTF importer; a factor always is).

Files of variant ``v`` of obj_id ``o`` (:func:`variant_obj_id` gives its own id)::

    <root>/obj_XXXXXX.glb   # canonical frame, metres, the catalog GLB recoloured
    <root>/obj_XXXXXX.ply   # same vertices in mm (BOP), x y z nx ny nz + vertex colours

Pure numpy/trimesh/PIL, written atomically, deterministic from the parameters.
"""
from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from ..core.errors import InputError
from ..core.frames import canonical_points_to_bop_model
from ..core.io_utils import write_bytes
from .export import load_glb_parts
from .loading import concatenate_meshes
from .texture_bake import bake_pattern, draw_pattern_params
from .variant_import import aligned_variant_scene

#: Recolourings (pointwise, keep the texture's layout), the baked procedural texture, and
#: ``external`` (a file of ``--variants-from``; never drawn from ``variants.kinds``).
RECOLOR_KINDS = ("hsv", "palette", "tint")
VARIANT_KINDS = (*RECOLOR_KINDS, "baked")
EXTERNAL_KIND = "external"
#: variant ``v`` of object ``o`` is BOP object ``o + v · VARIANT_ID_STRIDE``; catalog ids
#: must stay below the stride. Any pool size: past v = 99 the file names simply have
#: more than 6 digits (``obj_1000003.ply``; BOP's ``{:06d}`` is a minimum width).
VARIANT_ID_STRIDE = 10000
MAX_OBJ_ID = 2**31 - 1
#: sRGB base colour trimesh gives an untextured mesh (and glTF's default is white).
DEFAULT_BASE_SRGB = (0.8, 0.8, 0.8)


def variant_obj_id(obj_id: int, variant: int) -> int:
    """BOP obj_id of texture variant ``variant`` (0 = the original) of ``obj_id``."""
    obj_id, variant = int(obj_id), int(variant)
    if not 0 < obj_id < VARIANT_ID_STRIDE:
        raise InputError(f"obj_id {obj_id} is out of the range texture variants can number (1..{VARIANT_ID_STRIDE - 1})")
    if variant < 0 or obj_id + variant * VARIANT_ID_STRIDE > MAX_OBJ_ID:
        raise InputError(f"variant index {variant} must lie in 0..{(MAX_OBJ_ID - obj_id) // VARIANT_ID_STRIDE}")
    return obj_id + variant * VARIANT_ID_STRIDE


def _srgb_hsv_color(rng: np.random.Generator, s=(0.5, 0.95), v=(0.35, 0.95)) -> list:
    return [float(c) for c in colorsys.hsv_to_rgb(rng.uniform(0.0, 1.0), rng.uniform(*s), rng.uniform(*v))]


def variant_params(kind: str, rng: np.random.Generator, diameter: float = 0.1) -> dict:
    """Draw the parameters of one variant of ``kind`` (see the module docstring);
    ``diameter`` m scales the baked pattern."""
    if kind == "baked":
        return {"texture_size": 512, **draw_pattern_params(rng, diameter)}
    if kind == "hsv":
        return {"hue_shift": float(rng.uniform(0.2, 0.8)), "sat_scale": float(rng.uniform(0.7, 1.3)),
                "sat_add": float(rng.uniform(0.3, 0.6)), "val_scale": float(rng.uniform(0.75, 1.1))}
    if kind == "palette":
        dark = _srgb_hsv_color(rng, v=(0.05, 0.3))
        mid = _srgb_hsv_color(rng, v=(0.4, 0.7))
        bright = _srgb_hsv_color(rng, s=(0.1, 0.6), v=(0.8, 1.0))
        return {"colors": [dark, mid, bright]}
    if kind == "tint":
        return {"color": _srgb_hsv_color(rng, s=(0.6, 1.0), v=(0.8, 1.0)), "gain": float(rng.uniform(0.9, 1.3)),
                "gamma": float(rng.uniform(0.8, 1.25))}
    raise InputError(f"unknown texture variant kind {kind!r} (known: {', '.join(VARIANT_KINDS)})")


def recolor(rgb: np.ndarray, kind: str, params: dict) -> np.ndarray:
    """Recoloured ``rgb (..., 3)`` sRGB in [0, 1] → ``(..., 3)`` sRGB in [0, 1]."""
    c = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    if kind == "hsv":
        # vectorised RGB → HSV (colorsys' formulas)
        mx, mn = c.max(axis=-1), c.min(axis=-1)
        delta = mx - mn
        s = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
        safe = np.where(delta > 0, delta, 1.0)
        r, g, b = c[..., 0], c[..., 1], c[..., 2]
        h = np.where(mx == r, (g - b) / safe, np.where(mx == g, 2.0 + (b - r) / safe, 4.0 + (r - g) / safe))
        h = np.where(delta > 0, (h / 6.0) % 1.0, 0.0)
        h = (h + params["hue_shift"]) % 1.0
        s = np.clip(s * params["sat_scale"] + params["sat_add"], 0.0, 1.0)
        v = np.clip(mx * params["val_scale"], 0.0, 1.0)
        i = np.floor(h * 6.0).astype(int) % 6
        f = h * 6.0 - np.floor(h * 6.0)
        p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
        table = np.stack([np.stack(x, axis=-1) for x in
                          ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))], axis=0)
        return np.take_along_axis(table, i[None, ..., None].repeat(3, axis=-1), axis=0)[0]
    if kind == "palette":
        L = c @ np.array([0.2126, 0.7152, 0.0722])
        cols = np.asarray(params["colors"], dtype=np.float64)
        stops = np.linspace(0.0, 1.0, len(cols))
        return np.stack([np.interp(L, stops, cols[:, k]) for k in range(3)], axis=-1)
    if kind == "tint":
        out = np.clip(c * np.asarray(params["color"]) * params["gain"], 0.0, 1.0)
        return out ** params["gamma"]
    raise InputError(f"unknown texture variant kind {kind!r}")


def _srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c):
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def _recolor_image(img: Image.Image, kind: str, params: dict) -> Image.Image:
    arr = np.asarray(img.convert("RGBA"), dtype=np.float64) / 255.0
    rgb = recolor(arr[..., :3], kind, params)
    out = np.concatenate([rgb, arr[..., 3:]], axis=-1)
    return Image.fromarray(np.rint(out * 255.0).astype(np.uint8), mode="RGBA")


def _mean_base_srgb(geom: trimesh.Trimesh) -> np.ndarray:
    """Mean sRGB base colour ``(3,)`` of an untextured part (factor × vertex colours)."""
    vis = geom.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        mat = vis.material
        f = getattr(mat, "baseColorFactor", None)
        if f is not None:
            return _linear_to_srgb(np.asarray(f, dtype=np.float64)[:3] / 255.0)
        diffuse = getattr(mat, "diffuse", None)
        return np.asarray(diffuse, dtype=np.float64)[:3] / 255.0 if diffuse is not None else np.array(DEFAULT_BASE_SRGB)
    if vis is None or vis.kind is None:
        return np.array(DEFAULT_BASE_SRGB)
    return np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3].mean(axis=0) / 255.0


def recolor_geometry(geom: trimesh.Trimesh, kind: str, params: dict) -> trimesh.Trimesh:
    """A copy of one part with its base colour recoloured (geometry and UVs unchanged)."""
    g = geom.copy()
    vis = g.visual
    if isinstance(vis, trimesh.visual.TextureVisuals) and vis.material is not None:
        mat = vis.material if isinstance(vis.material, trimesh.visual.material.PBRMaterial) else vis.material.to_pbr()
        mat = mat.copy()
        image = getattr(mat, "baseColorTexture", None)
        if image is not None and vis.uv is not None:
            mat.baseColorTexture = _recolor_image(image, kind, params)
        else:
            factor = np.asarray(mat.baseColorFactor if mat.baseColorFactor is not None else [255] * 4, dtype=np.float64) / 255.0
            srgb = recolor(_linear_to_srgb(factor[:3]), kind, params)
            mat.baseColorFactor = np.rint(np.append(_srgb_to_linear(srgb), factor[3]) * 255).astype(np.uint8)
        g.visual = trimesh.visual.TextureVisuals(uv=vis.uv, material=mat)
        return g
    srgb = recolor(_mean_base_srgb(g), kind, params)
    factor = np.rint(np.append(_srgb_to_linear(srgb), 1.0) * 255).astype(np.uint8)
    g.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        baseColorFactor=factor, metallicFactor=0.0, roughnessFactor=0.6))
    return g


def _vertex_colors(geom: trimesh.Trimesh) -> np.ndarray:
    """``(n, 4)`` uint8 colours of a part's vertices (texture sampled at the UVs, else the
    base colour factor)."""
    vis = geom.visual
    n = len(geom.vertices)
    if isinstance(vis, trimesh.visual.TextureVisuals):
        mat = vis.material
        if getattr(mat, "baseColorTexture", None) is not None and vis.uv is not None:
            return np.asarray(vis.to_color().vertex_colors, dtype=np.uint8).reshape(n, 4)
        f = getattr(mat, "baseColorFactor", None)
        srgb = _linear_to_srgb(np.asarray(f, dtype=np.float64)[:3] / 255.0) if f is not None else np.array(DEFAULT_BASE_SRGB)
        return np.tile(np.append(np.rint(srgb * 255), 255).astype(np.uint8), (n, 1))
    if vis is None or vis.kind is None:
        return np.tile(np.array([*(np.rint(np.array(DEFAULT_BASE_SRGB) * 255)), 255], dtype=np.uint8), (n, 1))
    return np.asarray(vis.vertex_colors, dtype=np.uint8).reshape(n, 4)


def write_colored_ply(parts: list, path: str | Path) -> None:
    """BOP model PLY (mm, binary, normals, vertex colours) of the joined ``parts``
    (canonical frame, metres), vertices in part order — the catalog PLY's order."""
    verts, faces, colors, offset = [], [], [], 0
    for p in parts:
        verts.append(np.asarray(p.vertices, dtype=np.float64))
        faces.append(np.asarray(p.faces, dtype=np.int64) + offset)
        colors.append(_vertex_colors(p))
        offset += len(p.vertices)
    mesh = trimesh.Trimesh(canonical_points_to_bop_model(np.concatenate(verts)), np.concatenate(faces),
                           vertex_colors=np.concatenate(colors), process=False)
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
    write_bytes(path, data)


def write_variant(src_glb: str | Path, kind: str | None, params: dict, glb_out: str | Path,
                  ply_out: str | Path) -> None:
    """Write the variant (``kind`` None: the original unchanged) of a catalog GLB: the
    recoloured GLB (same scene graph) and its coloured BOP PLY (mm)."""
    try:
        scene = trimesh.load_scene(str(src_glb), process=False)
    except Exception as e:
        raise InputError(f"cannot load model: {e}", src_glb) from None
    if kind == "baked":
        parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)]
        joined = parts[0] if len(parts) == 1 else concatenate_meshes(
            [trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts])
        scene = trimesh.Scene(bake_pattern(joined, params, int(params.get("texture_size", 512))))
    elif kind == EXTERNAL_KIND:
        scene = aligned_variant_scene(params["source"], params["T_canonical_variant"])
    elif kind is not None:
        for name in list(scene.geometry):
            scene.geometry[name] = recolor_geometry(_mesh_part(scene, name, src_glb), kind, params)
    buf = scene.export(file_type="glb")
    write_bytes(glb_out, buf)
    write_colored_ply(load_glb_parts(glb_out), ply_out)


def _mesh_part(scene: trimesh.Scene, name: str, path: str | Path) -> trimesh.Trimesh:
    """Geometry ``name`` of a catalog model's scene; :class:`InputError` naming the file
    when it is not a triangle mesh (catalog GLBs hold meshes only)."""
    geom = scene.geometry[name]
    if not isinstance(geom, trimesh.Trimesh):
        raise InputError(f"part {name!r} is a {type(geom).__name__}, not a triangle mesh", path)
    return geom


def probe_colors(src_glb: str | Path, size: int = 32) -> np.ndarray:
    """Representative base colours ``(m, 3)`` sRGB [0, 1] of a model: each texture
    resized to ``size`` x ``size``, the mean base colour of untextured parts."""
    try:
        scene = trimesh.load_scene(str(src_glb), process=False)
    except Exception as e:
        raise InputError(f"cannot load model: {e}", src_glb) from None
    out = []
    for name in scene.geometry:
        g = _mesh_part(scene, name, src_glb)
        vis = g.visual
        img = getattr(getattr(vis, "material", None), "baseColorTexture", None) if isinstance(
            vis, trimesh.visual.TextureVisuals) else None
        if img is not None:
            out.append(np.asarray(img.convert("RGB").resize((size, size)), dtype=np.float64).reshape(-1, 3) / 255.0)
        else:
            out.append(_mean_base_srgb(g)[None])
    return np.concatenate(out) if out else np.array([DEFAULT_BASE_SRGB])


def plan_variants(obj_id: int, n_variants: int, kinds, rng_for, probe: np.ndarray | None = None,
                  min_difference: float = 0.15, max_draws: int = 20, first_variant: int = 1,
                  diameter: float = 0.1, texture_size: int = 512) -> list:
    """Variant records of one object: ``[{variant, obj_id, kind, params}]``, variant 0
    the original (kind None), then ``n_variants`` generated ones numbered from
    ``first_variant``. ``rng_for(v)`` gives the generator of variant ``v``; kinds
    cycle through ``kinds``. With ``probe`` (the model's colours, :func:`probe_colors`)
    recolouring parameters are redrawn (up to ``max_draws``) until the variant's mean
    colour differs from every earlier one's (the original's included) by
    ``min_difference`` in some sRGB channel, so no two targets of a scene look alike.
    ``baked`` variants (a new texture, :mod:`.texture_bake`; pattern scaled to
    ``diameter`` m on ``texture_size``² images) are redrawn the same way, their mean
    colour taken as the mean of the pattern's two colours."""
    kinds = list(kinds)
    out: list[dict] = [{"variant": 0, "obj_id": variant_obj_id(obj_id, 0), "kind": None, "params": {}}]
    means = [] if probe is None else [np.asarray(probe, dtype=np.float64).mean(axis=0)]
    for i in range(int(n_variants)):
        v = int(first_variant) + i
        kind = kinds[i % len(kinds)]
        rng = rng_for(v)
        if kind == "baked":
            for _ in range(int(max_draws)):
                params = {**variant_params(kind, rng, diameter), "texture_size": int(texture_size)}
                # the pattern's mean colour is about the mean of its two colours
                mean = (np.asarray(params["color_a"]) + np.asarray(params["color_b"])) / 2.0
                if all(np.abs(mean - m).max() >= min_difference for m in means):
                    break
            means.append(mean)
            out.append({"variant": v, "obj_id": variant_obj_id(obj_id, v), "kind": kind, "params": params})
            continue
        for _ in range(int(max_draws)):
            params = variant_params(kind, rng)
            if probe is None:
                break
            mean = recolor(probe, kind, params).mean(axis=0)
            if all(np.abs(mean - m).max() >= min_difference for m in means):
                break
        if probe is not None:
            means.append(mean)
        out.append({"variant": v, "obj_id": variant_obj_id(obj_id, v), "kind": kind, "params": params})
    return out


def variant_files(root: str | Path, obj_id: int) -> tuple:
    """``(glb, ply)`` paths of BOP object ``obj_id``'s textured model under ``root``."""
    root = Path(root)
    return root / f"obj_{int(obj_id):06d}.glb", root / f"obj_{int(obj_id):06d}.ply"


def ensure_variant(src_glb: str | Path, record: dict, root: str | Path) -> tuple:
    """Write one variant record's files under ``root`` unless they exist with the same
    parameters (a ``.json`` beside them holds what they were made from). Returns
    ``(glb, ply)``."""
    from ..core.io_utils import read_json, sha256_file, write_json

    glb, ply = variant_files(root, record["obj_id"])
    stamp_path = glb.with_suffix(".json")
    stamp = {"source": str(src_glb), "source_sha256": sha256_file(src_glb), "kind": record["kind"],
             "params": record["params"], "variant": int(record["variant"])}
    if record["kind"] == EXTERNAL_KIND:
        stamp["external_sha256"] = sha256_file(record["params"]["source"])
    if glb.is_file() and ply.is_file() and stamp_path.is_file():
        try:
            if read_json(stamp_path) == stamp:
                return glb, ply
        except InputError:
            pass
    write_variant(src_glb, record["kind"], record["params"], glb, ply)
    write_json(stamp_path, stamp)
    return glb, ply
