"""The review walk opens the models the proposer is least sure of first."""
from __future__ import annotations

import numpy as np
import trimesh

from pipeline import review
from pipeline.assets.catalog import Catalog, CatalogRecord
from pipeline.assets.export import write_model_files

#: id → (up_confidence, forward_confidence, provenance of pose) ; None: no orientation
RECORDS = {
    "sure": (0.95, 0.9, "auto"),
    "unsure-forward": (1.0, 0.2, "auto"),
    "old-catalog": None,
    "unsure-up": (0.3, 0.8, "auto"),
    "reviewed": (0.1, 0.1, "manual"),
    "tie-a": (0.5, 0.6, "auto"),
    "tie-b": (0.6, 0.5, "auto"),
}


def _catalog(root) -> Catalog:
    cat = Catalog(root)
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    for obj_id, (rid, conf) in enumerate(RECORDS.items(), start=1):
        files = write_model_files(cat.model_dir(rid), [box])
        orientation = {} if conf is None else {"up_source": "stability", "up_confidence": conf[0],
                                               "forward_confidence": conf[1], "forward_sign_guess": True}
        prov = "auto" if conf is None else conf[2]
        cat.records[rid] = CatalogRecord(
            id=rid, obj_id=obj_id, source_path=f"/src/{rid}.obj", source_sha256=f"{obj_id:064x}",
            T_canonical=np.eye(4).tolist(), size=[0.1, 0.2, 0.3], diameter=0.374, orientation=orientation,
            provenance={"pose": prov, "symmetry": prov, "scale": "auto"}, files=files)
    cat.save()
    return cat


def test_confidence_is_the_weaker_of_up_and_forward(tmp_path):
    cat = _catalog(tmp_path)
    got = {r.id: review.review_confidence(r) for r in cat}
    assert got == {"sure": 0.9, "unsure-forward": 0.2, "old-catalog": 0.0, "unsure-up": 0.3, "reviewed": 1.0,
                   "tie-a": 0.5, "tie-b": 0.5}


def test_walk_least_confident_first_and_back_to_catalog_order(tmp_path):
    cat = _catalog(tmp_path)
    session = review.ReviewSession(cat.root)
    assert session.order == ["old-catalog", "unsure-forward", "unsure-up", "tie-a", "tie-b", "sure", "reviewed"]
    assert session.current_id == "old-catalog"
    session.set_filter(review.RecordFilter(unreviewed=True))
    assert session.order == ["old-catalog", "unsure-forward", "unsure-up", "tie-a", "tie-b", "sure"]
    session.set_filter(review.RecordFilter(least_confident_first=False))
    assert session.order == list(RECORDS)
    # the order survives the UI's autosave round trip
    session.set_filter(review.RecordFilter(unreviewed=True))
    again = review.ReviewSession.from_dict(session.to_dict())
    assert again.order == session.order and again.filter == session.filter
    assert review.ReviewSession.from_dict({**session.to_dict(), "filter": {"unreviewed": True}}).order == session.order
