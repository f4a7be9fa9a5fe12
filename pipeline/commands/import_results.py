"""``poseforge import``: a published method's result files → poseforge predictions JSON.

::

    poseforge import foundationpose EXPORT_DIR --dataset D --out predictions.json
    poseforge import foundationpose-yml res.yml --dataset D --out predictions.json
    poseforge import bop-csv RESULTS.csv       --dataset D --out predictions.json
    poseforge import genpose detect_match.pkl  --dataset D --out predictions.json
    poseforge import nocs RESULTS.pkl|DIR ...  --dataset D --out predictions.json [--class-names a,b,...]

The output is scored by ``poseforge eval --dataset D --results predictions.json``.
Invalid entries are reported (each naming its file) and left out; the rest is written;
exit code 1 when anything was reported. Pickles are read with a restricted unpickler
(numpy arrays and builtins only). See :mod:`pipeline.bridges`.
"""
from __future__ import annotations

import argparse
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "import", help="convert FoundationPose / BOP CSV / GenPose++ / NOCS results to poseforge predictions",
        description=__doc__.split("::")[0].strip(),
    )
    sub = p.add_subparsers(dest="bridge", metavar="FORMAT", required=True)

    fp = sub.add_parser("foundationpose", help="ob_in_cam/*.txt poses of a 'poseforge export foundationpose' folder")
    fp.add_argument("source", metavar="EXPORT_DIR", help="the folder 'poseforge export foundationpose' wrote")
    fp.add_argument("--poses-subdir", default=None,
                    help="where each demo folder's poses are (default fp_out/ob_in_cam, as run_foundationpose.sh writes)")
    _common(fp, "foundationpose")

    fy = sub.add_parser("foundationpose-yml", help="the res.yml of FoundationPose's BOP runners (run_linemod.py ...)")
    fy.add_argument("source", metavar="RES_YML", help="res[video_id][id_str][ob_id] = 4x4, BOP model frame, metres")
    _common(fy, "foundationpose")

    csv = sub.add_parser("bop-csv", help="a BOP19 results CSV (SAM-6D, GigaPose, MegaPose ...), size from the model")
    csv.add_argument("source", metavar="RESULTS_CSV")
    _common(csv, None)

    gp = sub.add_parser("genpose", help="GenPose++ detect_match.pkl (Omni6DPose toolkit DetectMatch)")
    gp.add_argument("source", metavar="DETECT_MATCH_PKL")
    _frame_fix(gp)
    _common(gp, "genpose++")

    nocs = sub.add_parser("nocs", help="NOCS-style result pickles (pred_RTs, pred_scales, pred_class_ids)")
    nocs.add_argument("source", metavar="PKL_OR_DIR", nargs="+", help="result pickles or folders of *.pkl")
    nocs.add_argument("--class-names", default=None,
                      help="comma-separated category of each class id (index 0 first, e.g. BG,bottle,bowl,...): "
                           "predictions then match GT instances of that category only")
    _frame_fix(nocs)
    _common(nocs, None)


def _common(p, default_method: str | None) -> None:
    p.add_argument("--dataset", required=True, help="the dataset the method ran on (poseforge / BOP folder)")
    p.add_argument("--split", default=None, help="split folder (default: test, or the only one)")
    p.add_argument("--out", required=True, help="predictions JSON to write")
    p.add_argument("--method", default=default_method, help="method name recorded in the file (tables use it)")
    p.set_defaults(func=run)


def _frame_fix(p) -> None:
    p.add_argument("--frame-fix", default=None, metavar="9 NUMBERS",
                   help="signed axis permutation F (row-major, comma-separated), x_method = F x_canonical, for "
                        "methods whose object axes differ from poseforge's canonical axes (default identity)")


def _parse_frame_fix(text: str | None):
    if text is None:
        return None
    from ..core.errors import PoseforgeError

    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise PoseforgeError(f"--frame-fix: not numbers: {text!r}") from None
    if len(vals) != 9:
        raise PoseforgeError(f"--frame-fix needs 9 numbers, got {len(vals)}")
    return vals


def run(args: argparse.Namespace) -> int:
    from ..api.bridges import import_results

    names = [n.strip() for n in args.class_names.split(",")] if getattr(args, "class_names", None) else None
    result = import_results(args.bridge, args.source, args.dataset, args.out, split=args.split, method=args.method,
                            poses_subdir=getattr(args, "poses_subdir", None),
                            frame_fix=_parse_frame_fix(getattr(args, "frame_fix", None)), class_names=names)
    report = result.report
    for problem in report.problems:
        print(f"poseforge import: error: {problem}", file=sys.stderr)
    print(f"wrote {len(result.predictions)} predictions to {args.out} ({report.n_expected} looked for, "
          f"{len(report.missing)} without a result file, {len(report.problems)} invalid)")
    if report.missing:
        shown = ", ".join(report.missing[:3]) + (" ..." if len(report.missing) > 3 else "")
        print(f"  no result (scored as failures): {shown}")
    return 1 if report.problems else 0
