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
from collections.abc import Callable
from typing import Any

from ..adapters import REGISTRY
from ..adapters.queries import GENERATED_MODEL, QUERY_MODES
from ..api.predict import RELATIVE_ROTATION, PredictConfig, predict
from ..core.errors import PoseforgeError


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


#: The ``predict`` flags each method takes, as its constructor's keyword arguments.
METHOD_FLAGS: dict[str, Callable[[argparse.Namespace], dict[str, Any]]] = {
    "command": lambda a: {"cmd": a.cmd, "timeout_s": a.timeout, "name": a.name},
    "model-icp": lambda a: {"n_views": a.templates, **({} if a.verify is None else {"n_verify": a.verify})},
    "depth-icp-relative": lambda a: {"n_views": a.templates},
    "noisy-oracle": lambda a: {"rotation_deg": a.rotation_noise, "translation_m": a.translation_noise,
                               "size_rel": a.size_noise, "seed": a.seed},
}


def predict_config(args: argparse.Namespace) -> PredictConfig:
    """The flags as a :class:`~pipeline.api.PredictConfig`."""
    options = METHOD_FLAGS.get(args.method, lambda a: {})(args)
    return PredictConfig(mode=args.mode, split=args.split, name=args.name, options=options,
                         generator_cmd=args.generator_cmd, generator_cache=args.generator_cache,
                         generator_timeout_s=args.generator_timeout)


def run(args: argparse.Namespace) -> int:
    if args.method == "command" and not args.cmd:
        raise PoseforgeError("--method command needs --cmd")
    if args.mode is not None and (args.mode == GENERATED_MODEL) != bool(args.generator_cmd):
        raise PoseforgeError("--generator-cmd goes with --mode generated-model (and that mode needs it)")
    result = predict(args.dataset, args.method, args.out, predict_config(args), log=print)
    for f in result.generation_failures:
        print(f"  scene {f['scene_id']} obj_id {f['obj_id']}: {f['reason']}", file=sys.stderr)
    what = "pairs" if result.mode == RELATIVE_ROTATION else "predictions"
    per_query = result.seconds_per_query
    per = "" if per_query is None else f"; {per_query:.3f} s per {'query' if result.mode == RELATIVE_ROTATION else 'image'}"
    print(f"wrote {len(result.results)} {what} ({result.mode}) to {args.out}{per}"
          + (f"; {len(result.failed)} queries failed" if result.failed else ""))
    for f in result.failed[:20]:
        print(f"  scene {f['scene_id']} image {f['im_id']}: {f['reason']}", file=sys.stderr)
    return 0
