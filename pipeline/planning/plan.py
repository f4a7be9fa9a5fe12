"""The plan both recipes produce and the dataset writers consume: :class:`RecipePlan`.

:func:`.benchmark.plan_benchmark` and :func:`.dr.plan_dr` each return one; the render
job renders its ``specs`` and :func:`pipeline.bop.writer.write_benchmark_dataset` /
:func:`pipeline.bop.dr_writer.write_dr_dataset` annotate and write them. A plan saves
to and loads from JSON (``plan_version`` :data:`PLAN_VERSION`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io_utils import read_json, write_json
from ..scene_spec import SceneSpec

PLAN_VERSION = 1


@dataclass
class RecipePlan:
    """Everything a run needs, in plain data.

    ``specs``: the :class:`SceneSpec` list (scene, then image order); ``camera_plans``:
    catalog id → :func:`.cameras.benchmark_views` dict (empty for DR sets, whose cameras
    are in the specs); ``objects``: per planned target model ``{catalog_id, obj_id,
    scene_ids, category, symmetry, size, diameter, glb_path, ply_path, models_info}``
    (DR adds ``variant``, ``base_obj_id``, ``variant_kind``, ``variant_params``);
    ``template``: the resolved recipe; ``metadata``: protocol, seed, catalog root,
    versions, counts, ``unreachable`` (frames whose visibility target was missed: key,
    target, planned); ``failures``: ``[{catalog_id, obj_id, reason}]`` of objects that
    could not be planned.
    """

    specs: list[SceneSpec]
    camera_plans: dict[str, Any]
    objects: list[dict[str, Any]]
    template: dict[str, Any]
    metadata: dict[str, Any]
    failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def split(self) -> str:
        return str(self.template.get("split", "test"))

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
        return {"plan_version": PLAN_VERSION, "metadata": self.metadata, "template": self.template,
                "objects": self.objects, "failures": self.failures, "camera_plans": self.camera_plans,
                "specs": [s.to_dict() for s in self.specs]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RecipePlan:
        if data.get("plan_version") != PLAN_VERSION:
            raise InputError(f"unsupported benchmark plan version {data.get('plan_version')!r}")
        return cls([SceneSpec.from_dict(s) for s in data["specs"]], data["camera_plans"], data["objects"],
                   data["template"], data["metadata"], data.get("failures", []))

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> RecipePlan:
        try:
            return cls.from_dict(read_json(path))
        except InputError as e:
            raise InputError(e.problem, e.path or path) from None
