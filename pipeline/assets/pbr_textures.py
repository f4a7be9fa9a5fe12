"""A folder of CC0 PBR material sets in the CC-Textures / ambientCG layout, for floors
and walls (``--textures-from DIR``).

Layout (ambientCG downloads unpacked; BlenderProc's ``cc_textures`` folder)::

    DIR/<Material>/<Material>_2K_Color.jpg          # base colour (sRGB)       required
    DIR/<Material>/<Material>_2K_Roughness.jpg      # roughness (non-colour)   required
    DIR/<Material>/<Material>_2K_NormalGL.jpg       # OpenGL (+y) normal map   required*
    DIR/<Material>/<Material>_2K_Displacement.jpg   # height (non-colour)      optional
    DIR/<Material>/<Material>_2K_AmbientOcclusion.jpg                          optional
    DIR/<Material>/<Material>_2K_Metalness.jpg                                 optional

Any prefix before the ``_<Map>`` suffix and ``.jpg`` / ``.jpeg`` / ``.png`` work.
(*) A set with only ``_NormalDX`` (DirectX, -y) is used with its green channel
flipped. A folder missing a required map is reported (never silently used).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
#: map key → file-name suffix (case-insensitive) of the ambientCG layout
MAP_SUFFIXES = {"color": "Color", "roughness": "Roughness", "normal_gl": "NormalGL", "normal_dx": "NormalDX",
                "displacement": "Displacement", "ao": "AmbientOcclusion", "metalness": "Metalness"}
REQUIRED_MAPS = ("color", "roughness")


def _maps_of(folder: Path) -> dict[str, str]:
    found: dict[str, str] = {}
    for p in sorted(folder.iterdir()):
        if not p.is_file() or p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        for key, suffix in MAP_SUFFIXES.items():
            if re.search(rf"(^|_){suffix}$", p.stem, flags=re.IGNORECASE):
                found.setdefault(key, str(p.resolve()))
    return found


@dataclass(frozen=True)
class TextureSet:
    """One PBR material set of a texture folder: its folder ``name`` and the absolute paths
    of its maps; ``normal_convention``: ``"GL"`` (+y) or ``"DX"`` (-y, flipped when
    used); the optional maps are ``None`` when the set has none."""

    name: str
    color: str
    roughness: str
    normal: str
    normal_convention: str
    displacement: str | None = None
    ao: str | None = None
    metalness: str | None = None


def scan_texture_library(root: str | Path) -> tuple[list[TextureSet], list[dict]]:
    """``(materials, problems)`` of a texture folder: the usable :class:`TextureSet` s,
    sorted by name, and ``[{"path", "reason"}]`` of folders that cannot be used.
    Raises :class:`InputError` when ``root`` is not a folder or holds no usable set."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("texture folder not found", root)
    materials: list[TextureSet] = []
    problems: list[dict] = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        maps = _maps_of(folder)
        missing = [MAP_SUFFIXES[k] for k in REQUIRED_MAPS if k not in maps]
        if "normal_gl" not in maps and "normal_dx" not in maps:
            missing.append("NormalGL")
        if missing:
            problems.append({"path": str(folder), "reason": f"missing *_{', *_'.join(missing)} image(s)"})
            continue
        gl = "normal_gl" in maps
        materials.append(TextureSet(name=folder.name, color=maps["color"], roughness=maps["roughness"],
                                    normal=maps["normal_gl" if gl else "normal_dx"],
                                    normal_convention="GL" if gl else "DX", displacement=maps.get("displacement"),
                                    ao=maps.get("ao"), metalness=maps.get("metalness")))
    if not materials:
        reasons = "; ".join(f"{Path(p['path']).name}: {p['reason']}" for p in problems[:3])
        raise InputError(f"no usable PBR material set (CC-Textures layout){': ' + reasons if reasons else ''}", root)
    return materials, problems


def texture_material_params(material: TextureSet, rng, tile_m: tuple[float, float]) -> dict:
    """Params of a ``textured`` :class:`~pipeline.scene.scene_spec.MaterialSpec` (the
    executor's image-texture material; spec JSON): the set's maps plus a tile size drawn
    uniformly from ``tile_m`` (metres one texture repeat covers: the recipe's
    ``textures.tile_m``), ``rotation_deg`` and ``offset`` (texture units)."""
    return {"color": material.color, "roughness": material.roughness, "normal": material.normal,
            "normal_convention": material.normal_convention, "displacement": material.displacement,
            "ao": material.ao, "metalness": material.metalness,
            "tile_m": float(rng.uniform(*tile_m)), "rotation_deg": float(rng.uniform(0.0, 360.0)),
            "offset": [float(rng.uniform()), float(rng.uniform())], "normal_strength": float(rng.uniform(0.6, 1.0)),
            "bump_strength": float(rng.uniform(0.0, 0.3))}
