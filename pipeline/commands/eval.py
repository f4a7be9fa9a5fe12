"""``poseforge eval``: score result files on a dataset and print the tables papers print.

::

    poseforge eval --dataset D --results R [R ...] [--protocol objaversepose|bop19|relative-rotation]
                   [--split test] [--out DIR] [--no-vsd] [--depth-dir depth] [--no-plots] [--oracle-size]

Several result files give one row each (method name = the file's ``method``, else its
stem). A prediction without a size fails every IoU threshold; ``--oracle-size`` gives
such predictions (6D-only methods, BOP CSVs) the GT size and marks the method's rows
"[GT size]" in every table. Writes
``results.json``, ``instances_<method>.json``, one CSV per table, ``tables.txt`` and
``iou_success.png`` / ``rotation_cdf.png`` into ``--out`` (default
``./eval-<dataset folder name>``; nothing is written into the dataset).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..api.evaluate import EvalConfig, evaluate
from ..core.errors import PoseforgeError
from ..evaluation.protocols import PROTOCOLS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "eval", help="score results (BOP CSV, predictions or relative-rotation JSON) on a dataset",
        description=__doc__.split("::")[0].strip(),
    )
    p.add_argument("--dataset", required=True, help="BOP dataset folder (official or poseforge)")
    p.add_argument("--results", required=True, nargs="+", help="result files: BOP CSV, predictions JSON or pairs JSON")
    p.add_argument("--protocol", choices=PROTOCOLS, default=None,
                   help="default: objaversepose on datasets with the ObjaversePose sidecar, bop19 for CSV files otherwise, "
                        "relative-rotation for pairs files")
    p.add_argument("--split", default=None, help="split folder (default: test, or the only one)")
    p.add_argument("--out", default=None, help="output folder (default: ./eval-<dataset folder name>)")
    p.add_argument("--depth-dir", default="depth", help="depth folder VSD compares with (poseforge datasets: depth or depth_gt)")
    p.add_argument("--no-vsd", action="store_true", help="skip VSD (BOP AR is then not reported)")
    p.add_argument("--vsd-delta", type=float, default=None, metavar="MM",
                   help="VSD misalignment tolerance delta in mm (BOP19: 15; bop_toolkit uses 5 for ITODD)")
    p.add_argument("--no-plots", action="store_true", help="do not draw PNG plots")
    p.add_argument("--oracle-size", action="store_true",
                   help="give predictions without a size the GT size (rows marked '[GT size]'); default: they fail IoU")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    def on_error(path: Path, err: PoseforgeError) -> None:
        print(f"poseforge eval: error: {err}", file=sys.stderr)

    out = Path(args.out) if args.out else Path(f"eval-{Path(args.dataset).resolve().name}")
    config = EvalConfig(split=args.split, depth_dir=args.depth_dir, vsd=not args.no_vsd, vsd_delta_mm=args.vsd_delta,
                        oracle_size=args.oracle_size, plots=not args.no_plots)
    # files first (written by evaluate): a closed stdout loses nothing
    run = evaluate(args.dataset, args.results, args.protocol, config, out=out, on_error=on_error)
    print("\n\n".join(t.text() for t in run.tables))
    for name, notes in run.notes().items():
        print(f"note: {name}: " + "; ".join(notes), file=sys.stderr)
    print(f"\nwrote {out}/ (results.json, {len(run.tables)} CSV tables, tables.txt{'' if args.no_plots else ', plots'})")
    return 1 if run.errors else 0
