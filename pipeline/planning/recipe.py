"""What both recipes (:mod:`.benchmark`, :mod:`.dr`) share: reading a template, its
changes to the shipped one and the run's overrides (:func:`resolve_template`), typed
(:mod:`.recipe_schema`); the seeded generators, the camera intrinsics and the sensor
passes a depth model asks for.

The shipped YAML (``scene_templates/*.yaml``) is the one source of every recipe value:
a recipe of one's own (``--template``), a recorded one and the overrides change keys of
it, and the typed recipe classes hold no defaults.

Frame keys (``<split>/<scene:06d>/<im:06d>``) and raw frame folders are
:mod:`pipeline.scene.frame_key`'s: the render job and the dataset writers name frames by them
without importing planning.
"""
from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from ..core.errors import InputError
from .recipe_schema import (
    RECIPES,
    SHIPPED_TEMPLATES,
    CameraSettings,
    OutputSettings,
    Recipe,
    RecipeSource,
    parse_recipe,
)

R = TypeVar("R", bound=Recipe)


def read_template(path: str | Path) -> dict:
    """The recipe YAML at ``path`` as a dict; :class:`InputError` naming the file when it
    is missing, not YAML or not a mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("template not found", path) from None
    except yaml.YAMLError as e:
        raise InputError(f"invalid YAML: {e}".splitlines()[0], path) from None
    if not isinstance(data, dict):
        raise InputError("template must be a mapping", path)
    return data


def apply_overrides(template: dict, overrides: Mapping[str, Any] | None) -> dict:
    """A copy of ``template`` with ``overrides`` applied: nested dicts merge, dotted keys
    (``"views.n_views": 4``) set one leaf. Unknown top-level sections are refused."""
    out = copy.deepcopy(template)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        parts = key.split(".")
        if parts[0] not in out:
            raise InputError(f"unknown template key {key!r}")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise InputError(f"unknown template key {key!r}")
        if isinstance(value, dict) and isinstance(node.get(parts[-1]), dict):
            node[parts[-1]] = apply_overrides(node[parts[-1]], value) if value else node[parts[-1]]
        else:
            node[parts[-1]] = value
    return out


def merge_template(base: dict, changes: Mapping[str, Any], path: str | Path | None = None, where: str = "") -> dict:
    """A copy of ``base`` with the values of ``changes`` (a recipe of one's own or a
    recorded one: any subset of ``base``'s keys) in place of its own; mappings merge key
    by key, other values (lists too) replace. A key ``base`` does not have is an
    :class:`InputError` naming ``path`` and the dotted key."""
    out = copy.deepcopy(base)
    for k, v in changes.items():
        dotted = f"{where}.{k}" if where else str(k)
        if k not in out:
            raise InputError(f"{dotted}: unknown key (known: {', '.join(map(str, out))})", path)
        if isinstance(out[k], dict) and isinstance(v, Mapping):
            out[k] = merge_template(out[k], v, path, dotted)
        else:
            out[k] = copy.deepcopy(v)
    return out


def overridden_keys(overrides: Mapping[str, Any] | None, where: str = "") -> set[str]:
    """The dotted keys an overrides mapping sets (nested mappings flattened, ``None``
    values skipped as :func:`apply_overrides` skips them)."""
    out: set[str] = set()
    for k, v in (overrides or {}).items():
        dotted = f"{where}.{k}" if where else str(k)
        if isinstance(v, Mapping) and v:
            out |= overridden_keys(v, dotted)
        elif v is not None:
            out.add(dotted)
    return out


def load_template_file(kind: type[R], shipped: str | Path, path: str | Path | None = None) -> dict:
    """The recipe template of ``path`` (default: the shipped one): the shipped YAML with
    the keys the file at ``path`` sets in place of its own, checked against ``kind``
    (:class:`InputError` naming the file and the first bad key)."""
    template = read_template(shipped)
    if path is not None and Path(path).resolve() != Path(shipped).resolve():
        template = merge_template(template, read_template(path), path)
    parse_recipe(template, RecipeSource(path or shipped), kind)
    return template


def resolve_template(kind: type[R], shipped: str | Path, template: Mapping[str, Any] | None,
                     overrides: Mapping[str, Any] | None, source: RecipeSource | None = None) -> tuple[dict, R]:
    """``(template, typed recipe)`` of a run: ``template`` (a loaded one, a recorded one,
    any subset of keys; ``None``: the shipped file) in place of the shipped YAML's values,
    then ``overrides`` (:func:`apply_overrides`). The template is what the plan records;
    errors name ``source`` (or the override) and the key."""
    source = source or RecipeSource()
    base = read_template(shipped)
    if template is not None:
        base = merge_template(base, template, source.path, source.prefix)
    resolved = apply_overrides(base, overrides)
    recipe = parse_recipe(resolved, RecipeSource(source.path, source.prefix, overridden_keys(overrides)), kind)
    return resolved, recipe


def recipe_of(template: Mapping[str, Any], source: RecipeSource | None = None) -> Recipe:
    """The typed recipe of a recorded ``template`` (a plan's, any subset of the shipped
    keys), by its ``protocol``: :func:`resolve_template` over that protocol's shipped
    template."""
    protocol = str(template.get("protocol"))
    if protocol not in RECIPES:
        raise (source or RecipeSource()).error("protocol", f"expected one of {', '.join(RECIPES)}, got {protocol!r}")
    return resolve_template(RECIPES[protocol], SHIPPED_TEMPLATES[protocol], template, None, source)[1]


def camera_intrinsics(cam: CameraSettings) -> tuple:
    """``(K (3, 3) float64 px, width, height)`` of a recipe's ``camera`` section
    (``fx``/``fy``/``cx``/``cy`` when given, else from ``hfov_deg``; principal point at
    the image centre, pixel centres at integers)."""
    width, height = cam.resolution
    fx = cam.fx or (width / 2.0) / np.tan(np.radians(cam.hfov_deg) / 2.0)
    fy = cam.fy or fx
    cx = cam.cx if cam.cx is not None else (width - 1) / 2.0
    cy = cam.cy if cam.cy is not None else (height - 1) / 2.0
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
    return K, width, height


def derive_rng(seed: int, *keys: int) -> np.random.Generator:
    """A generator for one purpose, independent of planning order (so any subset or
    worker count draws the same values): ``SeedSequence([seed & 0xFFFFFFFF, *keys])``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, *[int(k) for k in keys]]))


def add_sensor_passes(specs: list, output: OutputSettings) -> None:
    """Ask for the IR pair where the recipe's ``output`` depth model needs one (active
    stereo): sets ``spec.ir`` and adds the ``ir`` pass of every spec, in place."""
    from ..sensors import get_depth_model

    model = get_depth_model(output.depth_model, output.depth_profile)
    if "ir" not in getattr(model, "needs_passes", ()):
        return
    for spec in specs:
        spec.ir = model.ir_spec(spec)
        if "ir" not in spec.passes:
            spec.passes.append("ir")
