"""``make demo``: the main job end to end on the built-in sample objects.

samples → ingest → render a small ObjaversePose benchmark (parametric D415 depth) →
validate → a small domain-randomized fine-tuning set → validate → two noisy-oracle
sanity rows and the CPU baselines (depth-box, model-icp, depth-icp-relative) → evaluate
→ contact sheet. Every step is the
public CLI, so the demo exercises exactly what users run. Re-running resumes: finished
catalog records, rendered frames and written scenes are reused.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .cli import main as poseforge


def _step(title: str, argv: list) -> None:
    print(f"\n== {title}\n$ poseforge {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = poseforge(argv)
    if code != 0:
        print(f"demo: step '{title}' failed (exit {code})", file=sys.stderr)
        sys.exit(code)
    print(f"   ({time.perf_counter() - t0:.1f} s)", flush=True)


def _dr_inputs(root: Path, catalog: Path, record) -> list:
    """Sample external inputs of ``render dr`` written by code (PBR sets, BOP models,
    texture variants of ``record``), as its flags."""
    from .assets.catalog import Catalog
    from .assets.dr_samples import write_bop_models, write_texture_library, write_variant_samples
    from .core.errors import InputError

    flags = []
    if not (root / "textures").is_dir():
        write_texture_library(root / "textures")
    flags += ["--textures-from", str(root / "textures")]
    variants = root / "variants" / record.id
    if not variants.is_dir():
        write_variant_samples(Catalog.load(catalog).glb_path(record.id), variants, float(record.diameter))
    flags += ["--variants-from", str(root / "variants")]
    try:
        if not (root / "bop_models" / "models_info.json").is_file():
            write_bop_models(root / "bop_models")
        flags += ["--distractors-from", str(root / "bop_models")]
    except InputError as e:
        print(f"demo: no BOP distractors ({e}); primitives and catalog objects instead")
    return flags


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.demo", description=__doc__)
    ap.add_argument("--out", default="build/demo", help="demo folder (default build/demo)")
    ap.add_argument("--views", type=int, default=2, help="kept views per object (protocol: 20)")
    ap.add_argument("--visibility", default="1,0.75,0.5,0.25", help="visible fractions rendered per view")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples (protocol default: 16+)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--dr-views", type=int, default=4, help="camera poses of the fine-tuning scene (recipe: 100)")
    args = ap.parse_args(argv)

    out = Path(args.out)
    samples, catalog, dataset = out / "samples", out / "catalog", out / "dataset"
    results = out / "results"
    t0 = time.perf_counter()
    _step("write the built-in sample objects", ["samples", "--out", str(samples)])
    _step("ingest them into a catalog", ["ingest", str(samples), "--catalog", str(catalog),
                                        "--categories", str(samples / "samples.json"), "--workers", str(args.workers)])
    _step("render an ObjaversePose-protocol benchmark", [
        "render", "benchmark", "--catalog", str(catalog), "--out", str(dataset),
        "--views", str(args.views), "--visibility", args.visibility, "--resolution", args.resolution,
        "--samples", str(args.samples), "--depth", "parametric", "--workers", str(args.workers),
    ])
    _step("validate it against the models", ["validate", str(dataset)])
    from .assets.catalog import Catalog

    first = next(iter(Catalog.load(catalog)))
    dr_inputs = _dr_inputs(out / "dr_inputs", catalog, first)
    _step("render a small domain-randomized fine-tuning set (external variants, BOP distractors, PBR room, physics)", [
        "render", "dr", "--catalog", str(catalog), "--out", str(out / "dr"), "--objects", first.id,
        "--scenes", "1", "--views", str(args.dr_views), "--resolution", args.resolution,
        "--samples", str(args.samples), "--depth", "parametric", "--workers", str(args.workers), *dr_inputs,
    ])
    _step("validate the fine-tuning set", ["validate", str(out / "dr")])
    results.mkdir(parents=True, exist_ok=True)
    for name, rot, trans in (("oracle-5deg-1cm", 5.0, 0.01), ("oracle-20deg-3cm", 20.0, 0.03)):
        _step(f"baseline predictions: {name}", [
            "predict", "--dataset", str(dataset), "--method", "noisy-oracle", "--name", name,
            "--rotation-noise", str(rot), "--translation-noise", str(trans), "--out", str(results / f"{name}.json"),
        ])
    # CPU baselines (no weights): the real rows a learned method must beat
    baselines = (("depth-box", ["--method", "depth-box"]), ("model-icp", ["--method", "model-icp"]),
                 ("depth-icp-relative", ["--method", "depth-icp-relative"]))
    for name, flags in baselines:
        _step(f"baseline predictions: {name}", ["predict", "--dataset", str(dataset), *flags, "--name", name,
                                                "--out", str(results / f"{name}.json")])
    _step("evaluate (ObjaversePose and relative-rotation tables)", [
        "eval", "--dataset", str(dataset), "--results", str(results / "oracle-5deg-1cm.json"),
        str(results / "oracle-20deg-3cm.json"), *(str(results / f"{name}.json") for name, _ in baselines),
        "--out", str(out / "eval"),
    ])
    from .review.contact_sheet import make_contact_sheet

    sheet = make_contact_sheet(dataset, out / "contact_sheet.png")
    dr_sheet = make_contact_sheet(out / "dr", out / "contact_sheet_dr.png", max_images=4)
    print(f"\ndemo finished in {time.perf_counter() - t0:.0f} s")
    print(f"  catalog:       {catalog / 'catalog.json'}")
    print(f"  dataset:       {dataset}  (report: {dataset / 'report.md'})")
    print(f"  fine-tuning:   {out / 'dr'}")
    print(f"  evaluation:    {out / 'eval'}")
    print(f"  contact sheet: {sheet}")
    print(f"  DR sheet:      {dr_sheet}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
