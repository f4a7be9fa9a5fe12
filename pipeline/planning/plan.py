"""The plan both recipes produce and the dataset writers consume: :class:`RecipePlan`,
its :class:`PlanMetadata` (:class:`BenchmarkMetadata`, :class:`DRMetadata`).

:func:`.benchmark.plan_benchmark` and :func:`.dr.plan_dr` each return one; the render
job renders its ``specs`` and :func:`pipeline.bop.writer.write_benchmark_dataset` /
:func:`pipeline.bop.dr_writer.write_dr_dataset` annotate and write them. A plan saves
to and loads from JSON (``plan_version`` :data:`PLAN_VERSION`; the metadata's
``to_dict`` keeps its keys and their order).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from ..core.errors import InputError
from ..core.io_utils import read_json, write_json
from ..scene.scene_spec import SceneSpec
from .recipe import recipe_of
from .recipe_schema import BENCHMARK_PROTOCOL, DR_PROTOCOL, Recipe

PLAN_VERSION = 1


@dataclass(frozen=True)
class PlanMetadata:
    """What every plan says about itself: ``protocol``, ``seed``, the ``catalog`` root,
    the ``poseforge_version`` that planned it, counts (``n_objects``: target objects,
    ``n_images``, ``n_scenes``) and ``unreachable`` (frames whose visibility target was
    missed: ``{key, catalog_id, target, planned}``)."""

    protocol: str
    seed: int
    catalog: str
    poseforge_version: str
    n_objects: int
    n_images: int
    n_scenes: int
    unreachable: list[dict[str, Any]]

    @property
    def unreviewed_models(self) -> list[dict[str, Any]]:
        """Models whose frame or symmetry nobody reviewed (``{catalog_id, obj_id, fields}``)."""
        return []

    @property
    def reproduction(self) -> dict[str, Any] | None:
        """What a re-render of the dataset needs (``dataset.json["reproduce"]``), if recorded."""
        return None

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    @staticmethod
    def from_dict(data: dict[str, Any]) -> PlanMetadata:
        """The metadata of a saved plan (:class:`BenchmarkMetadata` or :class:`DRMetadata`
        by ``protocol``); :class:`InputError` for another protocol or a missing key."""
        kinds: dict[str, Any] = {BENCHMARK_PROTOCOL: BenchmarkMetadata, DR_PROTOCOL: DRMetadata}
        cls = kinds.get(str(data.get("protocol")))
        if cls is None:
            raise InputError(f"plan metadata: unknown protocol {data.get('protocol')!r}")
        try:
            return cls.from_fields(data)
        except KeyError as e:
            raise InputError(f"plan metadata: missing {e.args[0]!r}") from None


def _common(data: dict[str, Any]) -> dict[str, Any]:
    return {k: data[k] for k in ("protocol", "seed", "catalog", "poseforge_version", "n_objects", "n_images",
                                 "n_scenes", "unreachable")}


@dataclass(frozen=True)
class Selection:
    """Which records a benchmark plan chose: the catalog ``split`` (``records.split``),
    the ``requested`` ids (``None``: every record) and those the split left out."""

    split: str
    requested: list[str] | None
    excluded_by_split: list[str]

    def to_dict(self) -> dict[str, Any]:
        return {"split": self.split, "requested": self.requested, "excluded_by_split": self.excluded_by_split}


@dataclass(frozen=True)
class BenchmarkMetadata(PlanMetadata):
    """A benchmark plan's metadata, beside :class:`PlanMetadata`'s: the ``selection``,
    the ``unreviewed`` models, the ``assets`` pinning every model used
    (:func:`.benchmark.asset_entry`) and, once the run attached it, ``reproduce``
    (:func:`.benchmark.reproduction_record`)."""

    selection: Selection
    unreviewed: list[dict[str, Any]]
    assets: list[dict[str, Any]]
    reproduce: dict[str, Any] | None = None

    @property
    def unreviewed_models(self) -> list[dict[str, Any]]:
        return self.unreviewed

    @property
    def reproduction(self) -> dict[str, Any] | None:
        return self.reproduce

    def to_dict(self) -> dict[str, Any]:
        out = {"protocol": self.protocol, "seed": self.seed, "catalog": self.catalog,
               "poseforge_version": self.poseforge_version, "n_objects": self.n_objects, "n_images": self.n_images,
               "n_scenes": self.n_scenes, "unreachable": self.unreachable, "selection": self.selection.to_dict(),
               "unreviewed": self.unreviewed, "assets": self.assets}
        if self.reproduce is not None:
            out["reproduce"] = self.reproduce
        return out

    @classmethod
    def from_fields(cls, data: dict[str, Any]) -> BenchmarkMetadata:
        return cls(**_common(data), selection=Selection(**data["selection"]), unreviewed=data["unreviewed"],
                   assets=data["assets"], reproduce=data.get("reproduce"))


@dataclass(frozen=True)
class PlacementLog:
    """How a DR plan placed its scenes: the recipe's ``mode`` and, for ``physics``, one
    settle-check entry per scene (``None`` where none ran; keys as
    :func:`.dr.plan_dr` writes them: ``ok``, ``attempts``, ``max_penetration_m``,
    ``stacked``, ``fallback`` ...)."""

    mode: str
    scenes: list[dict[str, Any] | None]

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "scenes": self.scenes}


@dataclass(frozen=True)
class Sources:
    """The external inputs of a DR plan (``None``: not given) and what was usable in them."""

    variants_from: str | None
    distractors_from: str | None
    textures_from: str | None
    n_texture_sets: int
    n_bop_distractors: int

    def to_dict(self) -> dict[str, Any]:
        return {"variants_from": self.variants_from, "distractors_from": self.distractors_from,
                "textures_from": self.textures_from, "n_texture_sets": self.n_texture_sets,
                "n_bop_distractors": self.n_bop_distractors}


@dataclass(frozen=True)
class DRMetadata(PlanMetadata):
    """A DR plan's metadata, beside :class:`PlanMetadata`'s (``n_objects``: novel
    objects): ``n_target_models`` (originals and variants), the external variants not
    used (``variant_rejections``), the unusable texture sets and BOP models
    (``texture_problems``, ``distractor_problems``: ``{path, reason}``), the
    ``placement`` log and the ``sources``."""

    n_target_models: int
    variant_rejections: list[dict[str, Any]]
    texture_problems: list[dict[str, Any]]
    distractor_problems: list[dict[str, Any]]
    placement: PlacementLog
    sources: Sources

    def to_dict(self) -> dict[str, Any]:
        return {"protocol": self.protocol, "seed": self.seed, "catalog": self.catalog,
                "poseforge_version": self.poseforge_version, "n_objects": self.n_objects,
                "n_target_models": self.n_target_models, "n_images": self.n_images, "n_scenes": self.n_scenes,
                "unreachable": self.unreachable, "variant_rejections": self.variant_rejections,
                "texture_problems": self.texture_problems, "distractor_problems": self.distractor_problems,
                "placement": self.placement.to_dict(), "sources": self.sources.to_dict()}

    @classmethod
    def from_fields(cls, data: dict[str, Any]) -> DRMetadata:
        return cls(**_common(data), n_target_models=data["n_target_models"],
                   variant_rejections=data["variant_rejections"], texture_problems=data["texture_problems"],
                   distractor_problems=data["distractor_problems"], placement=PlacementLog(**data["placement"]),
                   sources=Sources(**data["sources"]))


@dataclass
class RecipePlan:
    """Everything a run needs, in plain data.

    ``specs``: the :class:`SceneSpec` list (scene, then image order); ``camera_plans``:
    catalog id → :func:`.cameras.benchmark_views` dict (empty for DR sets, whose cameras
    are in the specs); ``objects``: per planned target model ``{catalog_id, obj_id,
    scene_ids, category, symmetry, size, diameter, glb_path, ply_path, models_info}``
    (DR adds ``variant``, ``base_obj_id``, ``variant_kind``, ``variant_params``);
    ``template``: the resolved recipe template (what ``dataset.json["parameters"]``
    records; :attr:`recipe` is it typed); ``metadata``: a :class:`PlanMetadata`;
    ``failures``: ``[{catalog_id, obj_id, reason}]`` of objects that could not be planned.
    """

    specs: list[SceneSpec]
    camera_plans: dict[str, Any]
    objects: list[dict[str, Any]]
    template: dict[str, Any]
    metadata: PlanMetadata
    failures: list[dict[str, Any]] = field(default_factory=list)

    @cached_property
    def recipe(self) -> Recipe:
        """:attr:`template` typed, by its ``protocol`` (:func:`.recipe.recipe_of`: keys a plan
        of an older poseforge lacks are the shipped template's)."""
        return recipe_of(self.template)

    @property
    def split(self) -> str:
        """The BOP split folder the plan's frames go to."""
        return self.recipe.split

    def scenes(self) -> dict[int, list[SceneSpec]]:
        """``scene_id → [SceneSpec]`` in im_id order."""
        out: dict[int, list[SceneSpec]] = {}
        for s in self.specs:
            out.setdefault(int(s.frame["scene_id"]), []).append(s)
        return out

    def object_for(self, obj_id: int) -> dict[str, Any]:
        for o in self.objects:
            if int(o["obj_id"]) == int(obj_id):
                return o
        raise KeyError(obj_id)

    def to_dict(self) -> dict[str, Any]:
        return {"plan_version": PLAN_VERSION, "metadata": self.metadata.to_dict(), "template": self.template,
                "objects": self.objects, "failures": self.failures, "camera_plans": self.camera_plans,
                "specs": [s.to_dict() for s in self.specs]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RecipePlan:
        if data.get("plan_version") != PLAN_VERSION:
            raise InputError(f"unsupported benchmark plan version {data.get('plan_version')!r}")
        return cls([SceneSpec.from_dict(s) for s in data["specs"]], data["camera_plans"], data["objects"],
                   data["template"], PlanMetadata.from_dict(data["metadata"]), data.get("failures", []))

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> RecipePlan:
        try:
            return cls.from_dict(read_json(path))
        except InputError as e:
            raise InputError(e.problem, e.path or path) from None
