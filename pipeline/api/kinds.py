"""The kinds of dataset a render run writes: what differs between a benchmark and a
DR fine-tuning set (:class:`DatasetKind`); :func:`pipeline.api.render.render_dataset` does the
rest (timed planning, the render job, the dataset writer, the summary).

* :class:`BenchmarkKind` — :func:`pipeline.planning.benchmark.plan_benchmark` (or a
  re-plan of a recorded dataset), the plan kept as ``<out>/.poseforge/plan.json``,
  :func:`pipeline.bop.writer.write_benchmark_dataset` and the canonical pair list;
* :class:`DRKind` — :func:`pipeline.planning.dr.plan_dr`, only the recipe kept
  (``plan_dr.json``: the specs are re-planned deterministically on resume),
  :func:`pipeline.bop.dr_writer.write_dr_dataset`, rendered in chunks of whole scenes.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from ..core.errors import InputError
from ..core.io_utils import write_json
from ..planning.plan import RecipePlan
from .config import BenchmarkConfig, DRConfig, Log, RecipeConfig

#: ``render dr`` renders in jobs of whole scenes of about this many images (memory: a
#: default DR set holds 40k specs per object).
DR_RENDER_CHUNK_IMAGES = 2000


class DatasetKind(Protocol):
    """One kind of dataset. ``name``: the ``poseforge render`` subcommand; ``config``:
    its :class:`~.config.RecipeConfig`; ``chunk_images``: render in jobs of whole scenes
    of about this many images (``None``: one job).

    ``plan(catalog, out, state, blender)``: the :class:`~pipeline.planning.plan.RecipePlan`
    (``state``: the run's ``.poseforge`` folder; ``blender``: for planning steps that run
    Blender); ``nothing_selected(plan)``: why nothing was planned when no object failed;
    ``keep(plan, state, t_plan, log)``: save what a resume needs and log the plan;
    ``write(plan, raw_root, out, **options)``: the dataset writer; its report
    (``report.json`` as a dict)."""

    name: str
    chunk_images: int | None

    @property
    def config(self) -> RecipeConfig: ...

    def plan(self, catalog: str | Path, out: Path, state: Path, blender: str | None) -> RecipePlan: ...

    def nothing_selected(self, plan: RecipePlan) -> str: ...

    def keep(self, plan: RecipePlan, state: Path, t_plan: float, log: Log) -> None: ...

    def write(self, plan: RecipePlan, raw_root: Path, out: Path, **options: Any) -> dict[str, Any]: ...


class BenchmarkKind:
    """An ObjaversePose-style BOP test set (``poseforge render benchmark``)."""

    name = "benchmark"
    chunk_images: int | None = None

    def __init__(self, config: BenchmarkConfig | None = None) -> None:
        self.config = config or BenchmarkConfig()

    def plan(self, catalog: str | Path, out: Path, state: Path, blender: str | None) -> RecipePlan:
        """The plan, its reproduction record attached (``plan.metadata.reproduce``,
        copied into ``dataset.json``)."""
        from ..assets.catalog import Catalog
        from ..planning.benchmark import (
            DEFAULT_TEMPLATE,
            load_template,
            plan_benchmark,
            read_objects_file,
            reproduction_record,
            template_sha256,
            with_reproduction,
        )

        c = self.config
        if c.from_dataset:
            return self._replan(catalog)
        loaded = Catalog.load(catalog)
        record_ids = c.record_ids()
        if c.objects_file:
            if record_ids is not None:
                raise InputError("give objects or an objects file, not both", c.objects_file)
            record_ids = read_objects_file(c.objects_file, loaded)
        template_path = Path(c.template) if c.template else DEFAULT_TEMPLATE
        template = c.apply_denoiser(load_template(template_path))
        overrides = c.overrides()
        plan = plan_benchmark(loaded, template=template, overrides=overrides, record_ids=record_ids)
        # the shipped recipe is named as shipped (the same in every checkout or install); a user's by its path
        path = str(template_path.resolve()) if c.template else f"scene_templates/{template_path.name}"
        source = {"name": template_path.name, "path": path, "sha256": template_sha256(template_path),
                  "shipped": not c.template}
        set_by_run = {**overrides, **({"render.denoiser": template["render"]["denoiser"]} if c.denoiser else {})}
        with_reproduction(plan, reproduction_record(plan, source, set_by_run))
        return plan

    def _replan(self, catalog: str | Path) -> RecipePlan:
        """The recorded benchmark of ``config.from_dataset``, re-planned from ``catalog``."""
        from ..planning.benchmark import plan_from_dataset, reproduction_record, with_reproduction

        c = self.config
        assert c.from_dataset is not None
        given = c.recipe_fields_set()
        if given:
            raise InputError(f"from_dataset re-renders the recorded recipe and objects; drop {', '.join(given)}",
                             c.from_dataset)
        plan, old = plan_from_dataset(c.from_dataset, catalog)
        record = reproduction_record(plan, old["template"], old["cli_overrides"])
        record["from_dataset"] = str(Path(c.from_dataset).resolve())
        with_reproduction(plan, record)
        return plan

    def nothing_selected(self, plan: RecipePlan) -> str:
        from ..planning.benchmark import benchmark_metadata

        return f"no catalog record in split {benchmark_metadata(plan).selection.split!r}; see --split"

    def keep(self, plan: RecipePlan, state: Path, t_plan: float, log: Log) -> None:
        from ..planning.benchmark import benchmark_metadata

        md = benchmark_metadata(plan)
        selection = md.selection
        plan.save(state / "plan.json")
        log(f"planned {len(plan.specs)} images of {len(plan.objects)} objects in {t_plan:.1f} s"
            + (f" ({len(plan.failures)} objects could not be planned)" if plan.failures else ""))
        if selection.excluded_by_split:
            log(f"warning: {len(selection.excluded_by_split)} requested objects are not in split "
                f"{selection.split!r} and are not rendered: {', '.join(selection.excluded_by_split[:10])} "
                "(see --split)")
        if md.unreviewed:
            log(f"warning: {len(md.unreviewed)} of {len(plan.objects)} models are not reviewed (frame "
                "or symmetry provenance auto); listed in dataset.json and report.md (--require-reviewed refuses them)")

    def write(self, plan: RecipePlan, raw_root: Path, out: Path, **options: Any) -> dict[str, Any]:
        """The benchmark writer and the canonical pair list; its report (``report.json``)."""
        from ..bop.writer import write_benchmark_dataset
        from ..evaluation.references import write_pair_list

        result = write_benchmark_dataset(plan, raw_root, out, **options)
        write_pair_list(out)  # the canonical relative-rotation pairs, for external pairwise methods
        return result


class DRKind:
    """A domain-randomized BOP ``train_pbr`` fine-tuning set (``poseforge render dr``)."""

    name = "dr"
    chunk_images: int | None = DR_RENDER_CHUNK_IMAGES

    def __init__(self, config: DRConfig | None = None) -> None:
        self.config = config or DRConfig()

    def plan(self, catalog: str | Path, out: Path, state: Path, blender: str | None) -> RecipePlan:
        from ..planning.dr import TEXTURED_MODELS_DIR, load_dr_template, plan_dr

        c = self.config
        template = c.apply_denoiser(load_dr_template(c.template))
        return plan_dr(catalog, out / TEXTURED_MODELS_DIR, template=template, overrides=c.overrides(),
                       record_ids=c.record_ids(), variants_from=c.variants_from, distractors_from=c.distractors_from,
                       textures_from=c.textures_from, state_dir=state, blender=blender)

    def nothing_selected(self, plan: RecipePlan) -> str:
        return "no catalog record selected"

    def keep(self, plan: RecipePlan, state: Path, t_plan: float, log: Log) -> None:
        # The specs are re-planned deterministically on resume; only the recipe is kept (a
        # default set holds 40k specs per object).
        write_json(state / "plan_dr.json", {"metadata": plan.metadata.to_dict(), "template": plan.template,
                                            "objects": plan.objects, "failures": plan.failures})
        log(f"planned {len(plan.specs)} images of {plan.metadata.n_objects} objects "
            f"({len(plan.objects)} target models) in {t_plan:.1f} s"
            + (f" ({len(plan.failures)} objects could not be planned)" if plan.failures else ""))

    def write(self, plan: RecipePlan, raw_root: Path, out: Path, **options: Any) -> dict[str, Any]:
        """The DR writer; its report (``report.json``)."""
        from ..bop.dr_writer import write_dr_dataset

        return write_dr_dataset(plan, raw_root, out, **options)
