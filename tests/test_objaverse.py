"""Local Objaverse cache: object paths, LVIS / LGM filters, min per category, held-out split."""
from __future__ import annotations

import argparse
import gzip
import json

import pytest
import trimesh
from asset_fixtures import glb_bytes

from pipeline.assets import objaverse
from pipeline.assets.catalog import Catalog
from pipeline.commands import ingest as ingest_cmd
from pipeline.core.errors import InputError
from pipeline.core.io_utils import read_json

CATEGORIES = {"mug": 5, "bottle": 4, "chair": 3, "drill": 2, "can": 1}


def _uid(cat, i):
    return f"{cat[:3]}{i:02d}" + "0" * 27


@pytest.fixture()
def cache(tmp_path):
    """A fake cache: tiny boxes as GLBs, ``object-paths.json.gz``, an LVIS file (.json.gz)
    and an LGM csv; one listed uid has no GLB; two uids are not in LVIS."""
    root = tmp_path / "objaverse"
    paths, lvis = {}, {}
    for k, (cat, n) in enumerate(CATEGORIES.items()):
        for i in range(n):
            uid = _uid(cat, i)
            # "normalized" Objaverse-style size (2 units), distinct content per uid
            box = glb_bytes(trimesh.creation.box((2.0, 1.0, 0.5 + 0.01 * i + 0.1 * k)))
            rel = f"glbs/000-{i:03d}/{uid}.glb"
            paths[uid] = rel
            lvis.setdefault(cat, []).append(uid)
            if uid != _uid("mug", 4):  # listed but missing from the cache
                (root / rel).parent.mkdir(parents=True, exist_ok=True)
                (root / rel).write_bytes(box)
    for extra in ("x" * 32, "y" * 32):
        paths[extra] = f"glbs/000-099/{extra}.glb"
        (root / paths[extra]).parent.mkdir(parents=True, exist_ok=True)
        (root / paths[extra]).write_bytes(glb_bytes(trimesh.creation.box((1.0, 0.2 + len(paths) * 0.01, 0.3))))
    with gzip.open(root / "object-paths.json.gz", "wt") as f:
        json.dump(paths, f)
    with gzip.open(tmp_path / "lvis.json.gz", "wt") as f:
        json.dump(lvis, f)
    uids = sorted(paths)
    lgm = ["dir_id,uid"] + [f"{i % 7},{u}" for i, u in enumerate(uids) if u != _uid("bottle", 3)]
    (tmp_path / "lgm.csv").write_text("\n".join(lgm) + "\n")
    return root, tmp_path / "lvis.json.gz", tmp_path / "lgm.csv"


def test_object_paths_and_lists(cache):
    root, lvis_path, lgm_path = cache
    paths = objaverse.load_object_paths(root)
    assert len(paths) == sum(CATEGORIES.values()) + 2
    lvis = objaverse.load_lvis_annotations(lvis_path)
    assert {c: len(u) for c, u in lvis.items()} == CATEGORIES
    lgm = objaverse.load_lgm_list(lgm_path)
    assert len(lgm) == len(paths) - 1 and _uid("bottle", 3) not in lgm


def test_no_filters_takes_every_cached_object(cache):
    root, _, _ = cache
    sel = objaverse.select_objects(root)
    assert len(sel.items) == sum(CATEGORIES.values()) + 2 - 1
    assert all(it.category is None and it.split == "test" for it in sel.items)
    assert [m["file"].endswith(f"{_uid('mug', 4)}.glb") for m in sel.missing] == [True]
    assert [it.record_id for it in sel.items] == sorted(it.record_id for it in sel.items)


def test_lvis_lgm_min_per_category(cache):
    root, lvis_path, lgm_path = cache
    lvis, lgm = objaverse.load_lvis_annotations(lvis_path), objaverse.load_lgm_list(lgm_path)
    sel = objaverse.select_objects(root, lvis=lvis, lgm=lgm, min_per_category=3)
    # mug: 5 listed, 1 missing → 4; bottle: 4, 1 not in LGM → 3; chair 3; drill 2 and can 1 dropped
    assert sel.categories == {"bottle": 3, "chair": 3, "mug": 4}
    assert sel.dropped_categories == {"can": 1, "drill": 2}
    assert {it.category for it in sel.items} == {"bottle", "chair", "mug"}
    assert all(it.record_id in it.path for it in sel.items)
    assert len(objaverse.select_objects(root, lvis=lvis).items) == 0  # default 15 per category


def test_held_out_split_is_deterministic(cache):
    root, lvis_path, _ = cache
    lvis = objaverse.load_lvis_annotations(lvis_path)
    a = objaverse.select_objects(root, lvis=lvis, min_per_category=1, test_categories=2)
    shuffled = dict(reversed(list(lvis.items())))
    b = objaverse.select_objects(root, lvis=shuffled, min_per_category=1, test_categories=2)
    assert a.test_categories == b.test_categories and len(a.test_categories) == 2
    assert [(i.record_id, i.split) for i in a.items] == [(i.record_id, i.split) for i in b.items]
    for it in a.items:
        assert it.split == ("test" if it.category in a.test_categories else "train")
    # a different seed may choose differently, but always deterministically
    c1 = objaverse.choose_test_categories(CATEGORIES, 2, seed="other")
    assert c1 == objaverse.choose_test_categories(list(CATEGORIES)[::-1], 2, seed="other")
    explicit = objaverse.select_objects(root, lvis=lvis, min_per_category=1, test_categories=["can", "mug"])
    assert {i.category for i in explicit.items if i.split == "test"} == {"can", "mug"}
    with pytest.raises(InputError, match="unknown categories sofa"):
        objaverse.select_objects(root, lvis=lvis, min_per_category=1, test_categories=["sofa"])
    with pytest.raises(InputError, match="needs category annotations"):
        objaverse.select_objects(root, test_categories=1)
    assert objaverse.parse_test_categories("3") == 3
    assert objaverse.parse_test_categories("mug, can") == ["mug", "can"]


def test_bad_cache_files_name_the_file(tmp_path):
    (tmp_path / "object-paths.json.gz").write_bytes(b"not gzip")
    with pytest.raises(InputError) as err:
        objaverse.load_object_paths(tmp_path)
    assert "object-paths.json.gz" in str(err.value)
    (tmp_path / "bad.csv").write_text("a,b,c\n")
    with pytest.raises(InputError, match="line 1"):
        objaverse.load_lgm_list(tmp_path / "bad.csv")


def test_ingest_from_objaverse_cli(cache, tmp_path):
    root, lvis_path, lgm_path = cache
    parser = argparse.ArgumentParser()
    ingest_cmd.add_parser(parser.add_subparsers())
    cat_dir = tmp_path / "cat"
    args = parser.parse_args(["ingest", "--catalog", str(cat_dir), "--objaverse-root", str(root), "--lvis", str(lvis_path),
                              "--lgm", str(lgm_path), "--min-per-category", "3", "--test-categories", "chair",
                              "--limit", "4", "--workers", "1", "-q"])
    assert args.func(args) == 0
    cat = Catalog.load(cat_dir)
    recs = list(cat)
    assert len(recs) == 4 and all(len(r.id) == 32 for r in recs)  # ids are the uids
    for r in recs:
        assert r.split == ("test" if r.category == "chair" else "train")
        if r.category == "chair":  # 2 m is plausible for a chair (prior 0.9 m): metres kept
            assert r.scale["method"] == "declared-metres" and abs(max(r.size) - 2.0) < 1e-6
        else:  # a 2-unit "metres" bottle is scaled to its category prior
            assert r.scale["method"] == "category-prior", r.scale
            assert abs(max(r.size) - r.scale["prior_m"]) < 1e-9
    failures = read_json(cat_dir / "failures.json")
    assert [f["file"].endswith(f"{_uid('mug', 4)}.glb") for f in failures] == [True]
