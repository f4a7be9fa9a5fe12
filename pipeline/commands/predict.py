"""``poseforge predict``: run a pose method on a dataset in one query mode and write its results.

::

    poseforge predict --dataset D --method depth-box|model-icp|depth-icp-relative|command|noisy-oracle
                      --out preds.json [--mode MODE] [--cmd "python my_method.py"]
                      [--generator-cmd "python image_to_3d.py"] [--generator-cache DIR]

Image modes write a predictions JSON, ``relative-rotation`` a pairs JSON on the
dataset's canonical pair list; ``poseforge eval`` reads both.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..adapters import REGISTRY, make_method, method_entry, resolve_mode, run_method
from ..adapters.queries import GENERATED_MODEL, QUERY_MODES
from ..bop.reader import BopDataset


def add_parser(sub) -> None:
    methods = "; ".join(f"{e.name}: {e.summary} [{', '.join(e.modes)}]" for e in REGISTRY.values())
    p = sub.add_parser(
        "predict",
        help="run a pose method (a CPU baseline, an external command, the noisy oracle) and write predictions",
        description="Run a pose method over every query of a BOP dataset in one query mode (what the setting gives "
                    "a method: see pipeline/adapters/queries.py) and write a predictions (or pairs) JSON that "
                    "`poseforge eval` reads. External methods speak the JSON-lines protocol of "
                    "pipeline/adapters/command.py. Methods: " + methods,
    )
    p.add_argument("--dataset", required=True, help="BOP dataset folder")
    p.add_argument("--split", default=None, help="split folder (default: test, or the only one)")
    p.add_argument("--method", required=True, choices=tuple(REGISTRY))
    p.add_argument("--mode", choices=QUERY_MODES, default=None,
                   help="query mode (default: the method's first; generated-model when --generator-cmd is given)")
    p.add_argument("--out", required=True, help="predictions (or pairs) JSON to write")
    p.add_argument("--name", default=None,
                   help="method name shown in tables (default: the method's, plus the mode when not its default)")
    p.add_argument("--cmd", default=None, help="command line of an external method (--method command)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds an external method may take per query")
    p.add_argument("--generator-cmd", default=None,
                   help="generated-model mode: image-to-3D command run once per object as CMD ANCHOR_JSON OUT_DIR "
                        "(see pipeline/adapters/generator.py)")
    p.add_argument("--generator-cache", default=None, help="generated meshes cache (default: <out>.generated/)")
    p.add_argument("--generator-timeout", type=float, default=3600.0, help="seconds the generator may take per object")
    p.add_argument("--templates", type=int, default=None,
                   help="model-icp / depth-icp-relative: template viewpoints (default 60 / 40)")
    p.add_argument("--verify", type=int, default=None,
                   help="model-icp: coarse hypotheses re-ranked by a short ICP and render-and-compare (default 48; 0: none)")
    p.add_argument("--rotation-noise", type=float, default=5.0, help="noisy-oracle: rotation noise, degrees")
    p.add_argument("--translation-noise", type=float, default=0.01, help="noisy-oracle: translation noise, metres")
    p.add_argument("--size-noise", type=float, default=0.05, help="noisy-oracle: relative size noise")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..adapters.generator import generate_models
    from ..errors import PoseforgeError

    entry = method_entry(args.method)
    mode = args.mode or (GENERATED_MODEL if args.generator_cmd and GENERATED_MODEL in entry.modes else None)
    mode = resolve_mode(args.method, mode)
    if args.method == "command" and not args.cmd:
        raise PoseforgeError("--method command needs --cmd")
    if (mode == GENERATED_MODEL) != bool(args.generator_cmd):
        raise PoseforgeError("--generator-cmd goes with --mode generated-model (and that mode needs it)")
    ds = BopDataset(args.dataset, split=args.split)
    options = entry.cli_options(args)
    if args.method == "command":
        options["query_mode"] = mode
    method = make_method(args.method, **options)
    generated, gen_failures = None, []
    if mode == GENERATED_MODEL:
        cache = Path(args.generator_cache) if args.generator_cache else Path(str(args.out) + ".generated")
        generated, gen_failures = generate_models(ds, args.generator_cmd, cache, args.generator_timeout)
        print(f"generated models: {len(generated)} ready in {cache}" + (f"; {len(gen_failures)} failed" if gen_failures else ""))
        for f in gen_failures:
            print(f"  scene {f['scene_id']} obj_id {f['obj_id']}: {f['reason']}", file=sys.stderr)
    # default row name: the method's, with the mode when it is not the method's usual one
    name = args.name or (method.name if mode == entry.modes[0] else f"{method.name} ({mode})")
    results = run_method(ds, method, args.out, method_name=name, mode=mode, generated_models=generated)
    failures = getattr(method, "failures", [])
    times = [r.time for r in results if r.time >= 0]
    what = "pairs" if mode == "relative-rotation" else "predictions"
    per = f"; {sum(times) / len(times):.3f} s per query" if times and mode == "relative-rotation" else ""
    if times and mode != "relative-rotation":
        per_image = {(r.scene_id, r.im_id): r.time for r in results if r.time >= 0}
        per = f"; {sum(per_image.values()) / len(per_image):.3f} s per image"
    print(f"wrote {len(results)} {what} ({mode}) to {args.out}{per}" + (f"; {len(failures)} queries failed" if failures else ""))
    for f in failures[:20]:
        print(f"  scene {f['scene_id']} image {f['im_id']}: {f['reason']}", file=sys.stderr)
    return 0
