"""Categories given by file stem reach the catalog records; malformed maps are named."""
import json

import pytest

from pipeline.assets.catalog import Catalog
from pipeline.assets.ingest import (
    SourceLabels,
    load_category_map,
    load_source_up_map,
    read_categories_file,
)
from pipeline.assets.samples import write_samples
from pipeline.cli import main as poseforge
from pipeline.core.errors import InputError


def test_category_map_formats(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"mug": "mug", "tin": {"category": "tin", "symmetry": "y-quarter"}}))
    assert load_category_map(tmp_path / "a.json") == {"mug": "mug", "tin": "tin"}
    (tmp_path / "b.csv").write_text("stem,category\nmug,mug\n# comment\ncan, can\n")
    assert load_category_map(tmp_path / "b.csv") == {"mug": "mug", "can": "can"}
    (tmp_path / "c.csv").write_text("mug\n")
    with pytest.raises(InputError, match=r"c\.csv: line 1"):
        load_category_map(tmp_path / "c.csv")
    (tmp_path / "d.json").write_text(json.dumps({"mug": 3}))
    with pytest.raises(InputError, match="'mug'"):
        load_category_map(tmp_path / "d.json")


def test_one_reader_gives_categories_and_up_axes(tmp_path):
    (tmp_path / "a.csv").write_text("stem,category,source_up\nmug,mug,z\n# mug,cup\ncan,can\n box , crate , auto \n")
    assert read_categories_file(tmp_path / "a.csv") == {
        "mug": SourceLabels("mug", "z"), "can": SourceLabels("can"), "box": SourceLabels("crate", "auto")}
    assert load_category_map(tmp_path / "a.csv") == {"mug": "mug", "can": "can", "box": "crate"}
    assert load_source_up_map(tmp_path / "a.csv") == {"mug": "z", "box": "auto"}
    (tmp_path / "b.json").write_text(json.dumps({"mug": {"category": "mug", "source_up": "y"}, "tin": "tin"}))
    assert read_categories_file(tmp_path / "b.json") == {"mug": SourceLabels("mug", "y"), "tin": SourceLabels("tin")}
    (tmp_path / "c.json").write_text(json.dumps({"tin": "tin", "mug": {"category": "mug", "source_up": "-z"}}))
    with pytest.raises(InputError, match=r"c\.json: entry 'mug': source_up must be one of y, z, auto, not '-z'"):
        load_category_map(tmp_path / "c.json")  # the file is read (and checked) as a whole
    (tmp_path / "d.csv").write_text("mug,mug\n,can\n")
    with pytest.raises(InputError, match=r"d\.csv: line 2: expected 'stem,category'"):
        load_source_up_map(tmp_path / "d.csv")


def test_ingest_with_categories_file(tmp_path):
    samples = tmp_path / "samples"
    truth = write_samples(samples)
    catalog = tmp_path / "catalog"
    src = [str(samples / "mug.glb"), str(samples / "can.glb")]
    assert poseforge(["ingest", *src, "--catalog", str(catalog), "--categories", str(samples / "samples.json"),
                      "--workers", "1", "-q"]) == 0
    cats = {r.source_path.rsplit("/", 1)[-1]: r.category for r in Catalog.load(catalog)}
    assert cats == {"mug.glb": truth["mug"]["category"], "can.glb": truth["can"]["category"]}
    assert poseforge(["ingest", *src, "--catalog", str(catalog), "--category", "x", "--categories", "y.json"]) == 2


def test_a_malformed_catalog_record_names_the_catalog_file(tmp_path):
    (tmp_path / "catalog.json").write_text(json.dumps({"catalog_version": 1, "records": {"a": {"id": "a"}}}))
    with pytest.raises(InputError, match="malformed catalog record 'a'") as err:
        Catalog.load(tmp_path)
    assert str(tmp_path / "catalog.json") in str(err.value)
