"""``poseforge predict``: run a pose method on a dataset and write its predictions."""
from __future__ import annotations

import sys

from ..adapters import METHODS, make_method, run_method
from ..bop.reader import BopDataset


def add_parser(sub) -> None:
    p = sub.add_parser(
        "predict",
        help="run a pose method (an external command, or the noisy oracle) and write predictions",
        description="Run a pose method over every image of a BOP dataset and write a predictions JSON "
                    "that `poseforge eval` reads. External methods speak the JSON-lines protocol of "
                    "pipeline/adapters/command.py.",
    )
    p.add_argument("--dataset", required=True, help="BOP dataset folder")
    p.add_argument("--split", default=None, help="split folder (default: test, or the only one)")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--out", required=True, help="predictions JSON to write")
    p.add_argument("--name", default=None, help="method name shown in tables (default: the file stem)")
    p.add_argument("--cmd", default=None, help="command line of an external method (--method command)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds an external method may take per image")
    p.add_argument("--rotation-noise", type=float, default=5.0, help="noisy-oracle: rotation noise, degrees")
    p.add_argument("--translation-noise", type=float, default=0.01, help="noisy-oracle: translation noise, metres")
    p.add_argument("--size-noise", type=float, default=0.05, help="noisy-oracle: relative size noise")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import PoseforgeError

    ds = BopDataset(args.dataset, split=args.split)
    if args.method == "command":
        if not args.cmd:
            raise PoseforgeError("--method command needs --cmd")
        method = make_method("command", cmd=args.cmd, timeout_s=args.timeout, name=args.name)
    else:
        method = make_method("noisy-oracle", rotation_deg=args.rotation_noise, translation_m=args.translation_noise,
                             size_rel=args.size_noise, seed=args.seed)
    preds = run_method(ds, method, args.out, method_name=args.name)
    failures = getattr(method, "failures", [])
    print(f"wrote {len(preds)} predictions to {args.out}" + (f"; {len(failures)} images failed" if failures else ""))
    for f in failures[:20]:
        print(f"  scene {f['scene_id']} image {f['im_id']}: {f['reason']}", file=sys.stderr)
    return 0
