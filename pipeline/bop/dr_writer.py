"""BOP ``train_pbr``-style writer of DR fine-tuning sets: :func:`write_dr_dataset`.

The scene folders, models, ``camera.json``, resume and report are the benchmark
writer's (:func:`pipeline.bop.writer.write_benchmark_dataset`, layout there), on the
split ``train_pbr``; this adds what a render-and-compare refiner needs to tell the
texture variants apart::

    models/models_info.json          # one entry per target model: original + variants
    models/obj_XXXXXX.ply            # coloured BOP PLY (mm, x y z nx ny nz rgba) per model
    models_textured/obj_XXXXXX.glb   # the textured model (canonical frame, metres)
    models_textured/obj_XXXXXX.json  # what it was made from (source, sha256, kind, params)
    models/models_variants.json      # {"<obj_id>": {base_obj_id, catalog_id, variant,
                                     #   kind, params, glb}}  (variant 0 = the original)
    dataset.json                     # + "variants" (the same) and "textured_models_dir"

In the sidecar ``scene_objaversepose.json`` ``occlusion_level`` is 0 (no occlusion is
planned in DR sets; ``visib_fract_measured`` is the measured one) and
``test_targets_bop19.json`` lists the annotated instances with visib_fract >= 0.1.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..io_utils import read_json, write_json
from ..planning.dr import TEXTURED_MODELS_DIR
from .writer import write_benchmark_dataset

VARIANTS_FILE = "models/models_variants.json"


def variants_table(plan, out_dir: str | Path) -> dict:
    """``{"<obj_id>": {base_obj_id, catalog_id, variant, kind, params, glb}}`` of the
    plan's target models (``glb`` relative to ``out_dir`` when inside it)."""
    out_dir = Path(out_dir).resolve()
    table = {}
    for o in sorted(plan.objects, key=lambda o: int(o["obj_id"])):
        glb = Path(o["glb_path"]).resolve()
        try:
            glb_rel = str(glb.relative_to(out_dir))
        except ValueError:
            glb_rel = str(glb)
        table[str(int(o["obj_id"]))] = {"base_obj_id": int(o["base_obj_id"]), "catalog_id": o["catalog_id"],
                                        "variant": int(o["variant"]), "kind": o["variant_kind"],
                                        "params": o["variant_params"], "glb": glb_rel}
    return table


def write_dr_dataset(plan, raw_root: str | Path, out_dir: str | Path, depth_model=None, depth_profile=None,
                     depth_scale_mm: float | None = None, render_failures: list | None = None,
                     progress: Callable[[int, int], None] | None = None) -> dict:
    """Annotate the raw frames of a :func:`pipeline.planning.dr.plan_dr` plan and write
    the BOP dataset (layout in the module docstring; arguments as
    :func:`~pipeline.bop.writer.write_benchmark_dataset`). Returns the report dict."""
    out_dir = Path(out_dir)
    report = write_benchmark_dataset(plan, raw_root, out_dir, depth_model=depth_model, depth_profile=depth_profile,
                                     depth_scale_mm=depth_scale_mm, render_failures=render_failures,
                                     progress=progress, report_title="DR fine-tuning")
    table = variants_table(plan, out_dir)
    write_json(out_dir / VARIANTS_FILE, table)
    dataset = read_json(out_dir / "dataset.json")
    dataset.update(format="bop-scenewise", variants=table, textured_models_dir=TEXTURED_MODELS_DIR,
                   n_novel_objects=int(plan.metadata.get("n_objects", 0)))
    write_json(out_dir / "dataset.json", dataset)
    return report
