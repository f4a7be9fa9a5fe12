"""Blender node trees for the material kinds of a scene spec.

* ``asset`` — keep the model's own materials: :func:`build_material` returns ``None``.
* ``principled`` — flat Principled BSDF values (``params``: ``base_color`` linear RGB,
  ``roughness``, ``metallic``, ``specular`` (IOR level), ``alpha``...).
* ``procedural`` — a CC-Textures-like preset (:data:`PRESETS`) made only of Blender's
  procedural texture nodes, nothing downloaded. The recipes and the ``params`` schema
  are the planner's (:mod:`pipeline.planning.materials`, followed here node for node):
  Object coordinates (metres) plus ``offset`` times ``scale``, a pattern factor ``f``
  mixing ``color_a``/``color_b`` and ``roughness``/``roughness_b`` and driving the bump.
  Every key has a default here so a partial ``params`` still renders.

* ``textured`` — a CC0 PBR image set (CC-Textures / ambientCG layout, found by
  :mod:`pipeline.assets.pbr_textures`): Image Texture nodes for ``color`` (sRGB),
  ``roughness``, ``normal``, ``displacement``, ``ao``, ``metalness`` (all non-colour
  data), a Normal Map node in tangent space (OpenGL convention; a DirectX map gets its
  green channel inverted), AO multiplied into the base colour, displacement as bump.
  Texture coordinates are the UV map :func:`add_projected_uvs` writes: object
  coordinates in metres projected along each face's dominant axis, scaled by
  1 / ``tile_m``, turned by ``rotation_deg`` and moved by ``offset``.

Everything is decided by ``params``: nothing random happens here.
"""
import math

import bpy
import numpy as np

#: custom property marking a material whose objects need :func:`add_projected_uvs`
PROP_PROJECTED_UVS = "pf_projected_uvs"
PROJECTED_UV_MAP = "pf_projected"

#: preset name → builder; see the builders' docstrings for their params.
PRESETS = ("wood", "metal", "fabric", "tiles", "concrete", "marble", "plastic", "paper")

#: Principled BSDF inputs a ``principled`` material's params may set (param → socket).
_PRINCIPLED_SOCKETS = {
    "base_color": "Base Color",
    "roughness": "Roughness",
    "metallic": "Metallic",
    "specular": "Specular IOR Level",
    "ior": "IOR",
    "alpha": "Alpha",
    "coat": "Coat Weight",
    "coat_roughness": "Coat Roughness",
    "sheen": "Sheen Weight",
    "transmission": "Transmission Weight",
    "subsurface": "Subsurface Weight",
    "anisotropic": "Anisotropic",
    "emission_color": "Emission Color",
    "emission_strength": "Emission Strength",
}


def _rgba(value, default):
    v = list(default if value is None else value)
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]) if len(v) > 3 else 1.0)


def _get(params, key, default):
    value = params.get(key, default)
    return default if value is None else value


class _Tree:
    """Helper over one material's node tree: the Principled BSDF wired to the output,
    and the conventions every preset shares (:mod:`pipeline.planning.materials`)."""

    def __init__(self, mat, params):
        self.p = params
        self.nt = mat.node_tree
        self.nt.nodes.clear()
        self.out = self.nt.nodes.new("ShaderNodeOutputMaterial")
        self.bsdf = self.nt.nodes.new("ShaderNodeBsdfPrincipled")
        self.link(self.bsdf.outputs["BSDF"], self.out.inputs["Surface"])
        self.texcoord = self.nt.nodes.new("ShaderNodeTexCoord")

    def f(self, key, default=0.0):
        return float(_get(self.p, key, default))

    def link(self, a, b):
        self.nt.links.new(a, b)

    def set(self, socket, value):
        self.bsdf.inputs[socket].default_value = value

    def node(self, kind, **props):
        n = self.nt.nodes.new(kind)
        for k, v in props.items():
            setattr(n, k, v)
        return n

    def coords(self, stretch=(1.0, 1.0, 1.0)):
        """(Object coordinates + ``offset``) × ``scale`` × ``stretch`` per axis."""
        off = self.node("ShaderNodeVectorMath", operation="ADD")
        off.inputs[1].default_value = tuple(float(v) for v in _get(self.p, "offset", (0.0, 0.0, 0.0)))
        self.link(self.texcoord.outputs["Object"], off.inputs[0])
        mul = self.node("ShaderNodeVectorMath", operation="MULTIPLY")
        scale = self.f("scale", 1.0)
        mul.inputs[1].default_value = tuple(scale * float(s) for s in stretch)
        self.link(off.outputs["Vector"], mul.inputs[0])
        return mul.outputs["Vector"]

    def noise(self, vector, scale=1.0):
        n = self.node("ShaderNodeTexNoise", noise_dimensions="3D")
        n.inputs["Scale"].default_value = float(scale)
        n.inputs["Detail"].default_value = self.f("detail", 2.0)
        n.inputs["Distortion"].default_value = self.f("distortion", 0.0)
        self.link(vector, n.inputs["Vector"])
        return n.outputs["Fac"]

    def wave(self, vector, wave_type, direction, scale, profile="SIN"):
        w = self.node("ShaderNodeTexWave", wave_type=wave_type, wave_profile=profile)
        if wave_type == "RINGS":
            w.rings_direction = direction
        else:
            w.bands_direction = direction
        w.inputs["Scale"].default_value = float(scale)
        w.inputs["Distortion"].default_value = self.f("distortion", 0.0)
        w.inputs["Detail"].default_value = self.f("detail", 2.0)
        self.link(vector, w.inputs["Vector"])
        return w.outputs["Fac"]

    def ramp(self, factor, pos_a, pos_b, interpolation="LINEAR"):
        r = self.node("ShaderNodeValToRGB")
        r.color_ramp.interpolation = interpolation
        r.color_ramp.elements[0].position = float(pos_a)
        r.color_ramp.elements[0].color = (0.0, 0.0, 0.0, 1.0)
        r.color_ramp.elements[1].position = float(pos_b)
        r.color_ramp.elements[1].color = (1.0, 1.0, 1.0, 1.0)
        self.link(factor, r.inputs["Fac"])
        return r.outputs["Color"]  # grey: read as a factor

    def math(self, operation, a, b):
        m = self.node("ShaderNodeMath", operation=operation)
        for i, v in enumerate((a, b)):
            if isinstance(v, (int, float)):
                m.inputs[i].default_value = float(v)
            else:
                self.link(v, m.inputs[i])
        return m.outputs["Value"]

    def finish(self, f, base_color=None, height=None):
        """The shared tail: ``f`` mixes the colours and roughnesses, drives the bump."""
        if base_color is None:
            mix = self.node("ShaderNodeMix", data_type="RGBA", blend_type="MIX")
            mix.inputs["A"].default_value = _rgba(_get(self.p, "color_a", None), (0.5, 0.5, 0.5))
            mix.inputs["B"].default_value = _rgba(_get(self.p, "color_b", None), (0.3, 0.3, 0.3))
            self.link(f, mix.inputs["Factor"])
            base_color = mix.outputs["Result"]
        self.link(base_color, self.bsdf.inputs["Base Color"])
        mr = self.node("ShaderNodeMapRange", data_type="FLOAT", clamp=True)
        mr.inputs["To Min"].default_value = self.f("roughness", 0.5)
        mr.inputs["To Max"].default_value = self.f("roughness_b", self.f("roughness", 0.5))
        self.link(f, mr.inputs["Value"])
        self.link(mr.outputs["Result"], self.bsdf.inputs["Roughness"])
        self.bsdf.inputs["Metallic"].default_value = self.f("metallic", 0.0)
        self.bsdf.inputs["Specular IOR Level"].default_value = self.f("specular", 0.5)
        bump = self.node("ShaderNodeBump")
        bump.inputs["Strength"].default_value = self.f("bump_strength", 0.0)
        bump.inputs["Distance"].default_value = self.f("bump_distance", 0.001)
        self.link(f if height is None else height, bump.inputs["Height"])
        self.link(bump.outputs["Normal"], self.bsdf.inputs["Normal"])


# --- presets (recipes documented in pipeline/planning/materials.py) ---------------------------
def _wood(t):
    # The planner's recipe says rings direction Z, but also that the grain runs along x;
    # rings around x are what makes long grain along x on a horizontal board (Blender
    # object coordinates are z up), so the rings turn about x.
    vec = t.coords((1.0, 1.0, t.f("grain_stretch", 0.15)))
    fac = t.wave(vec, "RINGS", "X", t.f("ring_scale", 40.0) / max(t.f("scale", 1.0), 1e-6))
    t.finish(t.ramp(fac, 0.2, 0.8))


def _metal(t):
    s = t.f("brush_stretch", 40.0)
    t.bsdf.inputs["Anisotropic"].default_value = t.f("anisotropic", 0.0)
    t.finish(t.noise(t.coords((1.0, s, s))))


def _fabric(t):
    scale = t.f("weave_scale", 300.0) / max(t.f("scale", 1.0), 1e-6)
    vec = t.coords()
    warp = t.wave(vec, "BANDS", "X", scale)
    weft = t.wave(vec, "BANDS", "Y", scale)
    f = t.math("MULTIPLY", t.math("MULTIPLY", warp, weft), t.f("thread_contrast", 0.5))
    t.bsdf.inputs["Sheen Weight"].default_value = t.f("sheen", 0.0)
    t.finish(f)


def _tiles(t):
    size = t.f("tile_size", 0.15)
    brick = t.node("ShaderNodeTexBrick", offset=t.f("row_offset", 0.0), offset_frequency=2)
    brick.inputs["Scale"].default_value = 1.0
    brick.inputs["Brick Width"].default_value = size * t.f("tile_aspect", 1.0)
    brick.inputs["Row Height"].default_value = size
    brick.inputs["Mortar Size"].default_value = t.f("grout_width", 0.004)
    c = _rgba(_get(t.p, "color_a", None), (0.85, 0.85, 0.82))
    k = 1.0 - t.f("color_variation", 0.0)
    brick.inputs["Color1"].default_value = c
    brick.inputs["Color2"].default_value = (c[0] * k, c[1] * k, c[2] * k, 1.0)
    brick.inputs["Mortar"].default_value = _rgba(_get(t.p, "color_b", None), (0.3, 0.3, 0.3))
    t.link(t.texcoord.outputs["Object"], brick.inputs["Vector"])  # raw metres: scale unused
    f = brick.outputs["Fac"]  # 1 in the grout
    # Base colour straight from the bricks (tile shades + grout); the bump sinks the grout.
    t.finish(f, base_color=brick.outputs["Color"], height=t.math("SUBTRACT", 1.0, f))


def _concrete(t):
    vec = t.coords()
    noise = t.noise(vec)
    vor = t.node("ShaderNodeTexVoronoi", feature="F1")
    vor.inputs["Scale"].default_value = t.f("pore_scale", 150.0) / max(t.f("scale", 1.0), 1e-6)
    t.link(vec, vor.inputs["Vector"])
    pores = t.ramp(vor.outputs["Distance"], 0.05, 0.0500001, interpolation="CONSTANT")
    # MULTIPLY mix with factor k, written out (float Mix nodes have no blend modes):
    # (1 - k)·noise + k·noise·pores.
    k = t.f("pore_density", 0.5)
    f = t.math("ADD", t.math("MULTIPLY", noise, 1.0 - k), t.math("MULTIPLY", t.math("MULTIPLY", noise, pores), k))
    t.finish(f)


def _marble(t):
    vec = t.coords()
    w = t.node("ShaderNodeTexWave", wave_type="BANDS")
    w.inputs["Scale"].default_value = 1.0
    w.inputs["Distortion"].default_value = t.f("distortion", 6.0)
    w.inputs["Detail"].default_value = t.f("detail", 2.0)
    t.link(vec, w.inputs["Vector"])
    half = 0.5 / max(t.f("vein_sharpness", 2.0), 1e-6)
    t.finish(t.ramp(w.outputs["Fac"], 0.5 - half, 0.5 + half))


def _plastic(t):
    thr = 1.0 - t.f("speckle", 0.0)
    t.finish(t.ramp(t.noise(t.coords()), thr, min(thr + 1e-6, 1.0), interpolation="CONSTANT"))


def _paper(t):
    t.finish(t.noise(t.coords(), t.f("fiber_scale", 400.0) / max(t.f("scale", 1.0), 1e-6)))


_BUILDERS = {
    "wood": _wood, "metal": _metal, "fabric": _fabric, "tiles": _tiles,
    "concrete": _concrete, "marble": _marble, "plastic": _plastic, "paper": _paper,
}


def _image_node(t, path, non_color, vector):
    img = bpy.data.images.load(str(path), check_existing=True)
    if non_color:
        img.colorspace_settings.name = "Non-Color"
    n = t.node("ShaderNodeTexImage", interpolation="Linear", extension="REPEAT")
    n.image = img
    t.link(vector, n.inputs["Vector"])
    return n


def _textured(t):
    """The PBR image-set material (see the module docstring)."""
    p = t.p
    uv = t.node("ShaderNodeUVMap", uv_map=PROJECTED_UV_MAP)
    mapping = t.node("ShaderNodeMapping", vector_type="POINT")
    tile = max(t.f("tile_m", 1.0), 1e-6)
    mapping.inputs["Scale"].default_value = (1.0 / tile, 1.0 / tile, 1.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(t.f("rotation_deg", 0.0)))
    off = list(_get(p, "offset", (0.0, 0.0)))
    mapping.inputs["Location"].default_value = (float(off[0]), float(off[1]), 0.0)
    t.link(uv.outputs["UV"], mapping.inputs["Vector"])
    vec = mapping.outputs["Vector"]
    color = _image_node(t, p["color"], False, vec).outputs["Color"]
    if p.get("ao"):
        mix = t.node("ShaderNodeMix", data_type="RGBA", blend_type="MULTIPLY")
        mix.inputs["Factor"].default_value = 1.0
        t.link(color, mix.inputs["A"])
        t.link(_image_node(t, p["ao"], True, vec).outputs["Color"], mix.inputs["B"])
        color = mix.outputs["Result"]
    t.link(color, t.bsdf.inputs["Base Color"])
    t.link(_image_node(t, p["roughness"], True, vec).outputs["Color"], t.bsdf.inputs["Roughness"])
    if p.get("metalness"):
        t.link(_image_node(t, p["metalness"], True, vec).outputs["Color"], t.bsdf.inputs["Metallic"])
    else:
        t.bsdf.inputs["Metallic"].default_value = 0.0
    normal = _image_node(t, p["normal"], True, vec).outputs["Color"]
    if str(_get(p, "normal_convention", "GL")).upper() == "DX":  # DirectX: -y; flip green to OpenGL's +y
        sep = t.node("ShaderNodeSeparateColor")
        comb = t.node("ShaderNodeCombineColor")
        t.link(normal, sep.inputs["Color"])
        inv = t.math("SUBTRACT", 1.0, sep.outputs["Green"])
        t.link(sep.outputs["Red"], comb.inputs["Red"])
        t.link(inv, comb.inputs["Green"])
        t.link(sep.outputs["Blue"], comb.inputs["Blue"])
        normal = comb.outputs["Color"]
    nmap = t.node("ShaderNodeNormalMap", space="TANGENT", uv_map=PROJECTED_UV_MAP)
    nmap.inputs["Strength"].default_value = t.f("normal_strength", 1.0)
    t.link(normal, nmap.inputs["Color"])
    surface_normal = nmap.outputs["Normal"]
    if p.get("displacement") and t.f("bump_strength", 0.0) > 0:
        bump = t.node("ShaderNodeBump")
        bump.inputs["Strength"].default_value = t.f("bump_strength", 0.0)
        bump.inputs["Distance"].default_value = 0.002 * tile
        t.link(_image_node(t, p["displacement"], True, vec).outputs["Color"], bump.inputs["Height"])
        t.link(surface_normal, bump.inputs["Normal"])
        surface_normal = bump.outputs["Normal"]
    t.link(surface_normal, t.bsdf.inputs["Normal"])


def add_projected_uvs(obj) -> None:
    """Give a (per-spec, unshared) mesh object a UV map: each face's object-space
    corners projected along the face's dominant normal axis, in metres (box mapping,
    so walls and floor tiles keep their real size). Library meshes (fake user) are left
    alone."""
    me = obj.data
    if me is None or me.use_fake_user or len(me.polygons) == 0:
        return
    co = np.zeros(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    loop_vert = np.zeros(len(me.loops), dtype=np.int64)
    me.loops.foreach_get("vertex_index", loop_vert)
    normals = np.zeros(len(me.polygons) * 3)
    me.polygons.foreach_get("normal", normals)
    axis = np.abs(normals.reshape(-1, 3)).argmax(axis=1)
    totals = np.zeros(len(me.polygons), dtype=np.int64)
    me.polygons.foreach_get("loop_total", totals)
    loop_axis = np.repeat(axis, totals)
    p = co[loop_vert]
    # drop the dominant axis: x → (y, z), y → (x, z), z → (x, y)
    u = np.where(loop_axis == 0, p[:, 1], p[:, 0])
    v = np.where(loop_axis == 2, p[:, 1], p[:, 2])
    layer = me.uv_layers.get(PROJECTED_UV_MAP) or me.uv_layers.new(name=PROJECTED_UV_MAP)
    layer.data.foreach_set("uv", np.column_stack([u, v]).ravel())
    me.uv_layers.active = layer
    layer.active_render = True


def build_material(material, name: str):
    """A new ``bpy.types.Material`` for a spec material (a ``MaterialSpec`` or its dict),
    or ``None`` for ``kind == "asset"`` (the model keeps its own materials).

    Raises ``ValueError`` naming the unknown kind or preset.
    """
    kind = material["kind"] if isinstance(material, dict) else material.kind
    preset = material.get("preset") if isinstance(material, dict) else material.preset
    params = dict((material.get("params") if isinstance(material, dict) else material.params) or {})
    if kind == "asset":
        return None
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # node trees are the default (and use_nodes deprecated) from 5.0
        mat.use_nodes = True
    tree = _Tree(mat, params)
    if kind == "principled":
        for key, value in params.items():
            socket = _PRINCIPLED_SOCKETS.get(key)
            if socket is None:
                continue
            if key in ("base_color", "emission_color"):
                value = _rgba(value, (0.8, 0.8, 0.8))
            tree.set(socket, value if isinstance(value, tuple) else float(value))
        return mat
    if kind == "textured":
        for key in ("color", "roughness", "normal"):
            if not params.get(key):
                bpy.data.materials.remove(mat)
                raise ValueError(f"textured material {preset!r} needs a {key} image")
        _textured(tree)
        mat[PROP_PROJECTED_UVS] = True
        return mat
    if kind == "procedural":
        builder = _BUILDERS.get(preset)
        if builder is None:
            bpy.data.materials.remove(mat)
            raise ValueError(f"unknown procedural material preset {preset!r} (known: {', '.join(PRESETS)})")
        builder(tree)
        return mat
    bpy.data.materials.remove(mat)
    raise ValueError(f"unknown material kind {kind!r} (asset | principled | procedural | textured)")
