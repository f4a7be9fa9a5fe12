"""Paper-style tables (text and CSV), JSON output and PNG plots of evaluation results.

``results``: ``{method: EvaluationResult}`` (:mod:`.results`; methods in display order). Tables
have one row per method (and per category in the per-category tables); percentages
have one decimal, BOP scores three, as papers print them.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.io_utils import atomic_path, write_json
from .protocols import OCCLUSION_LEVELS, level_key
from .results import (
    BopResult,
    EvaluationResult,
    IouBlock,
    ObjaversePoseBlock,
    ObjaversePoseCurves,
    ObjaversePoseResult,
    RelativeRotationCurves,
    RelativeRotationResult,
    RotationSummary,
)


@dataclass
class Table:
    name: str  # file stem of its CSV
    title: str
    headers: list[str]
    rows: list[list[Any]]

    def text(self) -> str:
        cells = [[_fmt(v) for v in row] for row in self.rows]
        widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(self.headers)]
        # names (method, category) left-aligned, numbers right-aligned
        left = [all(isinstance(r[i], str) for r in self.rows) for i in range(len(self.headers))]

        def fmt_line(vals: Sequence[str]) -> str:
            return "  ".join(v.ljust(w) if lft else v.rjust(w) for v, w, lft in zip(vals, widths, left))

        line = fmt_line(self.headers)
        return "\n".join([self.title, line, "-" * len(line)] + [fmt_line(r) for r in cells])


class Pct(float):
    """A fraction shown as a percentage."""


class Score(float):
    """A BOP score shown with three decimals."""


def _fmt(v: object) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, Pct):
        return f"{100.0 * v:.1f}"
    if isinstance(v, Score):
        return f"{v:.3f}"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def _iou_columns() -> list[tuple[float, str]]:
    return [(thr, level_key(lv)) for thr in (0.25, 0.5) for lv in OCCLUSION_LEVELS]


def _iou_header() -> list[str]:
    """``"<occlusion>@<IoU threshold>"``: ``25%@.50`` = success at IoU >= 0.50 under 25 % occlusion."""
    return [f"{lv}@{thr:.2f}".replace("@0.", "@.") for thr, lv in _iou_columns()] + ["all@.25", "all@.50", "all@.75"]


def _iou_row(block: ObjaversePoseBlock) -> list[Any]:
    iou: dict[str, IouBlock] = block.iou
    return [Pct(iou[lv].success(thr)) for thr, lv in _iou_columns()] + [Pct(iou["all"].success(t)) for t in (0.25, 0.5, 0.75)]


_ROT_HEADER = ["Mean err (deg)", "Median (deg)", "Acc@15 (%)", "Acc@30 (%)"]


def _rot_row(rot: RotationSummary) -> list[Any]:
    return [rot.mean_rot_err_deg, rot.median_rot_err_deg, Pct(rot.acc_15deg), Pct(rot.acc_30deg)]


_REL_HEADER = ["Mean Error (deg)", "Acc@30 (%)", "Acc@15 (%)"]  # the seed's column order


def _rel_row(rot: RotationSummary) -> list[Any]:
    return [rot.mean_rot_err_deg, Pct(rot.acc_30deg), Pct(rot.acc_15deg)]


def build_tables(results: dict[str, EvaluationResult]) -> list[Table]:
    """The tables of every protocol present in ``results``."""
    ov = {m: r for m, r in results.items() if isinstance(r, ObjaversePoseResult)}
    bop = {m: r for m, r in results.items() if isinstance(r, BopResult)}
    rel = {m: r for m, r in results.items() if isinstance(r, RelativeRotationResult)}
    tables: list[Table] = []
    if ov:
        tables.append(Table("iou_success", "3D IoU success rate (%) per occlusion level (ObjaversePose: IoU >= tau)",
                            ["Method"] + _iou_header(), [[m] + _iou_row(r.summary) for m, r in ov.items()]))
        tables.append(Table("rotation", "Rotation error (symmetry-aware; Acc per category, then averaged) and pose accuracy",
                            ["Method"] + _ROT_HEADER + ["Trans err (cm)", "5deg5cm (%)", "10deg5cm (%)", "10deg10cm (%)", "Coverage (%)"],
                            [[m] + _rot_row(r.summary.rotation) + [r.summary.mean_trans_err_cm, Pct(r.summary.acc_5deg5cm),
                             Pct(r.summary.acc_10deg5cm), Pct(r.summary.acc_10deg10cm), Pct(r.summary.coverage)]
                             for m, r in ov.items()]))
        tables.append(Table("adds_shape", "ADD-S and ADD AUC up to 0.1 m (FoundationPose trapezoid; VOC) and shape Chamfer",
                            ["Method", "ADD-S AUC (%)", "ADD AUC (%)", "ADD-S AUC VOC (%)", "CD L2-mean (mm)", "CD sq-sum (mm^2)"],
                            [[m, Pct(r.summary.adds_auc), Pct(r.summary.add_auc), Pct(r.summary.adds_auc_voc),
                              r.summary.chamfer_l2_mean_m * 1e3, r.summary.chamfer_sq_sum_m2 * 1e6] for m, r in ov.items()]))
        tables.append(Table("predictions", "Predictions: targets scored, unmatched predictions (no GT instance left), "
                            "predictions without a size (IoU 0 unless --oracle-size), time",
                            ["Method", "Mode", "Targets", "Predictions", "Unmatched", "Without size", "GT size given",
                             "Time/img (s)"],
                            [[m, r.query_mode or "-", r.n_targets, r.n_predictions, r.n_unassigned_predictions,
                              r.n_without_size, r.n_sizes_from_gt, r.summary.mean_time_per_image_s]
                             for m, r in ov.items()]))
        tables.append(Table("iou_success_per_category", "3D IoU success rate (%) per category",
                            ["Method", "Category", "n"] + _iou_header(),
                            [[m, c, b.iou["all"].n] + _iou_row(b) for m, r in ov.items() for c, b in r.per_category.items()]))
        tables.append(Table("rotation_per_category", "Rotation error per category",
                            ["Method", "Category"] + _ROT_HEADER + ["ADD-S AUC (%)"],
                            [[m, c] + _rot_row(b.rotation) + [Pct(b.adds_auc)] for m, r in ov.items()
                             for c, b in r.per_category.items()]))
    if bop:
        tables.append(Table("bop", "BOP19 average recall",
                            ["Method", "AR", "AR_VSD", "AR_MSSD", "AR_MSPD", "ADD-S AUC (%)", "Time/img (s)", "Targets"],
                            [[m, Score(r.summary.ar), Score(r.summary.ar_vsd), Score(r.summary.ar_mssd),
                              Score(r.summary.ar_mspd), Pct(r.summary.adds_auc), r.summary.mean_time_per_image_s,
                              r.summary.n_targets] for m, r in bop.items()]))
        tables.append(Table("bop_per_object", "BOP19 average recall per object",
                            ["Method", "Object", "AR", "AR_VSD", "AR_MSSD", "AR_MSPD", "ADD-S AUC (%)", "Targets"],
                            [[m, o, Score(b.ar), Score(b.ar_vsd), Score(b.ar_mssd), Score(b.ar_mspd), Pct(b.adds_auc), b.n_targets]
                             for m, r in bop.items() for o, b in r.per_category.items()]))
    if rel:
        tables.append(Table("relative_rotation", "Relative rotation error (symmetry-aware; Acc per category, then averaged; "
                            "missing pairs of the canonical list fail)",
                            ["Method"] + _REL_HEADER + ["Median (deg)", "Coverage (%)", "Pairs", "Not in list", "Time/pair (s)"],
                            [[m] + _rel_row(r.summary.rotation) + [r.summary.rotation.median_rot_err_deg,
                                                                   Pct(r.summary.coverage), r.summary.n_pairs,
                                                                   r.n_pairs_not_in_list, r.summary.mean_time_per_pair_s]
                             for m, r in rel.items()]))
        tables.append(Table("relative_rotation_per_category", "Relative rotation error per category",
                            ["Method", "Category"] + _REL_HEADER + ["Pairs"],
                            [[m, c] + _rel_row(b.rotation) + [b.n_pairs] for m, r in rel.items() for c, b in r.per_category.items()]))
    return tables


def _csv_value(v: object) -> object:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, Pct):
        return f"{100.0 * v:.4f}"
    if isinstance(v, float):
        return f"{float(v):.6g}"
    return v


def write_outputs(out_dir: str | Path, results: dict[str, EvaluationResult], tables: list[Table],
                  plots: bool = True) -> list[Path]:
    """Write ``results.json`` (everything but per-instance records), ``instances_<method>.json``,
    one CSV per table, ``tables.txt`` and the PNG plots. Returns the written paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    write_json(out_dir / "results.json", {m: r.to_dict(instances=False) for m, r in results.items()})
    written.append(out_dir / "results.json")
    for m, r in results.items():
        if isinstance(r, (ObjaversePoseResult, RelativeRotationResult)):
            p = out_dir / f"instances_{_safe(m)}.json"
            write_json(p, [rec.to_dict() for rec in r.instances], indent=None)
            written.append(p)
    for t in tables:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(t.headers)
        for row in t.rows:
            w.writerow([_csv_value(v) for v in row])
        p = out_dir / f"{t.name}.csv"
        with atomic_path(p) as tmp:
            tmp.write_text(buf.getvalue(), encoding="utf-8")
        written.append(p)
    p = out_dir / "tables.txt"
    with atomic_path(p) as tmp:
        tmp.write_text("\n\n".join(t.text() for t in tables) + "\n", encoding="utf-8")
    written.append(p)
    if plots:
        written.extend(draw_plots(out_dir, results))
    return written


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def draw_plots(out_dir: Path, results: dict[str, EvaluationResult]) -> list[Path]:
    """``iou_success.png`` (success rate against IoU threshold, one panel per occlusion
    level, one line per method) and ``rotation_cdf.png`` (fraction of instances with
    rotation error <= x, per method)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    ov = {m: r for m, r in results.items() if isinstance(r, ObjaversePoseResult)}
    if ov:
        fig, axes = plt.subplots(1, len(OCCLUSION_LEVELS), figsize=(4 * len(OCCLUSION_LEVELS), 3.4), sharey=True)
        for ax, lv in zip(axes, OCCLUSION_LEVELS):
            key = level_key(lv)
            for m, r in ov.items():
                ys = r.curves.iou_success[key]
                if ys and ys[0] is not None:
                    ax.plot(r.curves.iou_thresholds, [100 * y for y in ys if y is not None], label=m)
            ax.set_title(f"occlusion {key}")
            ax.set_xlabel("IoU threshold")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 100)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("success rate (%)")
        axes[-1].legend(fontsize=8)
        fig.tight_layout()
        written.append(_save(fig, out_dir / "iou_success.png"))
        plt.close(fig)
    rot = {m: r.curves.rotation_errors_deg for m, r in results.items()
           if isinstance(r.curves, (ObjaversePoseCurves, RelativeRotationCurves))}
    if rot:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        xs = np.linspace(0, 180, 361)
        for m, errs in rot.items():
            e = np.asarray([np.nan if v is None else v for v in errs], dtype=np.float64)
            if len(e):
                ax.plot(xs, [100 * np.mean(e <= x) for x in xs], label=m)
        ax.set_xlabel("rotation error (deg)")
        ax.set_ylabel("instances with error <= x (%)")
        ax.set_xlim(0, 180)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        written.append(_save(fig, out_dir / "rotation_cdf.png"))
        plt.close(fig)
    return written


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return path
