"""Category co-alignment on held-out real meshes: one reviewed member per category, the rest aligned.

    .venv/bin/python bench/bench_align.py [--members 8] [--seed 0] [--categories duck,mug,...]

Categories are made from pybullet_data's meshes and Blender's Suzanne
(``tests/heldout_categories.py``; needs the ``pybullet`` test extra): each member is the
mesh stretched per canonical axis (x0.8-1.25), tapered along up (up to ±25 %) and turned
by a random rotation, written as an OBJ (declares no axes) and ingested with the real
``poseforge ingest``. One member per category is reviewed (its manual frame set to the
truth, its label the hand label), then ``poseforge align`` aligns the rest. Printed per
category: members within 10° of the truth modulo the exemplar's symmetry, the median and
worst angle, the residual and confidence of the failures against the least confidence
of a success (what flags the failures), and the time per aligned model.

The second table measures up on the tall categories (domino, traffic cone, Kiva shelf) — up right or not,
with and without a declared axis: random rotations as OBJ without the category prior,
with it (the category's vertical prior: what a reviewed member shows), and upright
members (a random turn about up) declared y-up.

Figures go to stdout and ``bench/out/align.json``. These are held-out figures; the
samples' agreement is in ``tests/test_canonicalize.py``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from heldout_categories import (
    CATEGORIES,
    TALL,
    canonical_base,
    heldout_item,
    make_member,
    up_is_right,
)
from heldout_meshes import pybullet_data_path

from pipeline.assets import align
from pipeline.assets.catalog import Catalog
from pipeline.assets.edits import EditProvenance, apply_edit
from pipeline.assets.ingest import SourceItem, ingest
from pipeline.core.frames import make_similarity, similarity_scale

TOL_DEG = 10.0


def rotation_of(record) -> np.ndarray:
    return record.T[:3, :3] / similarity_scale(record.T)


def build(work: Path, names: list[str], n: int, seed: int) -> tuple[Path, dict]:
    """Ingest ``n`` members of each category; returns the catalog and id → truth."""
    rng = np.random.default_rng(seed)
    src = work / "src"
    src.mkdir(parents=True)
    items, truth = [], {}
    for name in names:
        item = heldout_item(name)
        base = canonical_base(item, work)
        for k in range(n):
            m = make_member(base, rng)
            path = src / f"{name}_{k:02d}.obj"
            m.mesh.export(path)
            items.append(SourceItem(str(path), category=CATEGORIES[name]))
            truth[path.name] = (name, m.R_true, item.symmetry or "none")
    root = work / "catalog"
    report = ingest(items, root, workers=2)
    assert not report.failures, report.failures
    return root, {r.id: truth[Path(r.source_path).name] for r in Catalog.load(root)}


def review_first(root: Path, truth: dict) -> dict:
    """Set the first member of each category to its true frame and label (a person's review)."""
    exemplars = {}
    for rid, (name, R_true, label) in truth.items():
        if name in exemplars:
            continue
        exemplars[name] = rid
        rec = Catalog.load(root).get(rid)
        delta = make_similarity(R_true @ rotation_of(rec).T)
        apply_edit(root, rid, delta, symmetry=label, confirm_pose=True,
                   provenance=EditProvenance(request={"delta": delta.tolist()}))
    return exemplars


def align_table(root: Path, truth: dict, exemplars: dict) -> list[dict]:
    t0 = time.perf_counter()
    report = align.align_catalog(root)
    seconds = time.perf_counter() - t0
    n_aligned = max(1, report.count("aligned"))
    cat = Catalog.load(root)
    rows = []
    for name in dict.fromkeys(t[0] for t in truth.values()):
        errs, res, conf = [], [], []
        for rid, (nm, R_true, label) in truth.items():
            if nm != name or rid == exemplars[name]:
                continue
            rec = cat.get(rid)
            errs.append(align.angle_mod_symmetry(rotation_of(rec), R_true, label))
            res.append(rec.orientation.get("residual", float("nan")))
            conf.append(rec.orientation.get("up_confidence", float("nan")))
        errs_a, conf_a, res_a = np.array(errs), np.array(conf), np.array(res)
        ok = errs_a < TOL_DEG
        rows.append({"category": name, "n": len(errs), "within": int(ok.sum()), "median_deg": float(np.median(errs_a)),
                     "worst_deg": float(errs_a.max()),
                     "fail_residual": [round(float(v), 3) for v in res_a[~ok]],
                     "fail_confidence": [round(float(v), 2) for v in conf_a[~ok]],
                     "min_ok_confidence": float(conf_a[ok].min()) if ok.any() else None,
                     "flagged_ok": int((ok & (conf_a < align.LOW_CONFIDENCE)).sum()),
                     "median_residual": float(np.median(res_a))})
    rows.append({"seconds_per_model": seconds / n_aligned})
    return rows


def up_table(work: Path, n: int, seed: int) -> list[dict]:
    """Up right on the tall categories: no declaration (with / without the category's
    vertical prior) and a declared y-up."""
    from pipeline.assets.canonicalize import propose_canonical
    from pipeline.assets.ingest import declared_axes
    from pipeline.assets.loading import load_model
    from pipeline.assets.scale import VerticalPrior, vertical_prior

    rng = np.random.default_rng(seed + 1)
    rows = []
    for name in TALL:
        base = canonical_base(heldout_item(name), work)
        # the table's prior, else what one reviewed (upright) member shows
        vertical = vertical_prior(CATEGORIES[name], [np.ptp(base.vertices, axis=0)]) or VerticalPrior("tall", "bench")
        counts = {"auto": 0, "auto+prior": 0, "declared": 0}
        low_when_down = []
        for k in range(n):
            for form in ("free", "upright"):
                m = make_member(base, rng, upright=form == "upright")
                path = work / f"tall_{name}_{k}_{form}.obj"
                m.mesh.export(path)
                loaded = load_model(path)
                true_up = m.R_true.T @ np.array([0.0, 1.0, 0.0])  # canonical +y in file axes
                modes = [("auto", None, None), ("auto+prior", None, vertical)] if form == "free" else \
                    [("declared", "y", vertical)]
                for mode, source_up, vert in modes:
                    prop = propose_canonical(loaded.mesh, up_prior=vert,
                                             **declared_axes(loaded, source_up).as_kwargs())
                    right = up_is_right(prop.up_source, true_up, heldout_item(name).symmetry, TOL_DEG)
                    counts[mode] += right
                    if not right and vert is not None:
                        low_when_down.append(prop.scores["up_confidence"])
        rows.append({"category": name, "n": n, **counts,
                     "confidence_when_wrong_with_prior": [round(c, 2) for c in low_when_down]})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out" / "align.json"))
    args = ap.parse_args()
    if pybullet_data_path() is None:
        print("bench_align: needs pybullet (pip install '.[test]') for pybullet_data")
        return 0
    names = [n for n in args.categories.split(",") if n]
    with tempfile.TemporaryDirectory(prefix="bench-align-") as tmp:
        work = Path(tmp)
        root, truth = build(work, names, args.members, args.seed)
        exemplars = review_first(root, truth)
        rows = align_table(root, truth, exemplars)
        ups = up_table(work, args.members, args.seed)
    per_cat = [r for r in rows if "category" in r]
    total = sum(r["n"] for r in per_cat)
    within = sum(r["within"] for r in per_cat)
    print(f"co-alignment, held out: {len(per_cat)} categories x {args.members} members, 1 reviewed each "
          f"(within {TOL_DEG:.0f} deg of the truth, mod symmetry)")
    print(f"{'category':10s} {'within':>8s} {'median':>7s} {'worst':>7s}  failures: residual / confidence   "
          f"least confidence of a success")
    for r in per_cat:
        fails = ", ".join(f"{a} / {b}" for a, b in zip(r["fail_residual"], r["fail_confidence"])) or "-"
        least = "-" if r["min_ok_confidence"] is None else f"{r['min_ok_confidence']:.2f}"
        print(f"{r['category']:10s} {r['within']:>3d} / {r['n']:<2d} {r['median_deg']:6.1f}° {r['worst_deg']:6.1f}°  "
              f"{fails:34s} {least}")
    flagged_fail = sum(sum(c < align.LOW_CONFIDENCE for c in r["fail_confidence"]) for r in per_cat)
    print(f"{'all':10s} {within:>3d} / {total:<2d} ({100.0 * within / max(total, 1):.1f} %); "
          f"{rows[-1]['seconds_per_model']:.2f} s per aligned model")
    print(f"flagged (confidence < {align.LOW_CONFIDENCE}): {flagged_fail} of {total - within} failures, "
          f"{sum(r['flagged_ok'] for r in per_cat)} of {within} successes")
    print("\nup on tall categories (right within 10 deg), random rotations unless declared")
    print(f"{'category':10s} {'no prior':>9s} {'prior':>9s} {'declared y':>11s}  confidence when wrong (prior)")
    for r in ups:
        print(f"{r['category']:10s} {r['auto']:>4d} / {r['n']:<3d} {r['auto+prior']:>4d} / {r['n']:<3d} "
              f"{r['declared']:>5d} / {r['n']:<3d}  {r['confidence_when_wrong_with_prior'] or '-'}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"align": rows, "tall_up": ups, "members": args.members, "seed": args.seed}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
