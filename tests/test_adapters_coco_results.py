"""The coco-results adapter reads results through the project's results reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from labglass_is.adapters.coco_results import CocoResultsAdapter, dry_run
from labglass_is.errors import LabglassError
from labglass_is.metrics.results import validate_results

H, W = 30, 40
GT = {
    "images": [{"id": 1, "file_name": "a.png", "width": W, "height": H}],
    "categories": [{"id": 1, "name": "beaker"}, {"id": 5, "name": "funnel"}],
    "annotations": [],
}


def _mask(x0: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[5:15, x0 : x0 + 10] = True
    return m


def _entry(x0: int, score: float = 0.9, cat: int = 1) -> dict:
    return {
        "image_id": 1,
        "category_id": cat,
        "segmentation": mask_ops.mask_to_rle(_mask(x0)),
        "score": score,
    }


def _write(tmp_path: Path, entries: list) -> Path:
    p = tmp_path / "r.json"
    p.write_text(json.dumps(entries))
    return p


def test_predictions_are_the_file_s_masks(tmp_path) -> None:
    p = _write(tmp_path, [_entry(2), _entry(20, 0.4, 5)])
    (pred,) = CocoResultsAdapter(p).predict([np.zeros((H, W, 3), np.uint8)], [1])
    assert pred.scores.tolist() == [0.9, 0.4] and pred.category_ids.tolist() == [1, 5]
    assert (pred.masks[0] == _mask(2)).all() and (pred.masks[1] == _mask(20)).all()
    (empty,) = CocoResultsAdapter(p).predict([np.zeros((H, W, 3), np.uint8)], [7])
    assert len(empty) == 0


@pytest.mark.parametrize(
    "mutate",
    [
        lambda e: e[1].update(score=1.5),
        lambda e: e[1].update(score="high"),
        lambda e: e[0].update(category_id="beaker"),
        lambda e: e[1].update(segmentation={"size": [H, W], "counts": "0"}),
        lambda e: e.append(dict(e[0])),
        lambda e: e.insert(1, [1, 2]),
    ],
    ids=["score_range", "score_type", "category_type", "bad_rle", "duplicate", "not_object"],
)
def test_adapter_refuses_what_eval_refuses_with_the_same_message(tmp_path, mutate) -> None:
    entries = [_entry(2), _entry(20)]
    mutate(entries)
    p = _write(tmp_path, entries)
    with pytest.raises(LabglassError) as from_adapter:
        CocoResultsAdapter(p)
    with pytest.raises(LabglassError) as from_eval:
        validate_results(p, GT).raise_for_errors()
    assert str(from_adapter.value) == str(from_eval.value)
    assert "results[" in str(from_adapter.value)
    (check,) = [c for c in dry_run(p) if c.what == "results JSON parses"]
    assert not check.ok and check.detail == from_adapter.value.message


def test_not_an_array_and_box_only_and_wrong_size(tmp_path) -> None:
    p = tmp_path / "r.json"
    p.write_text('{"not": "a list"}')
    with pytest.raises(LabglassError, match="not a JSON array"):
        CocoResultsAdapter(p)
    box = {"image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4], "score": 0.5}
    with pytest.raises(LabglassError, match=r"results\[0\].*needs mask results"):
        CocoResultsAdapter(_write(tmp_path, [box]))
    ad = CocoResultsAdapter(_write(tmp_path, [_entry(2), _entry(20)]))
    with pytest.raises(LabglassError, match=r"results\[0\] image_id 1.*\[mask_size\]"):
        ad.predict([np.zeros((H + 1, W, 3), np.uint8)], [1])
    checks = dry_run(tmp_path / "r.json")
    assert all(c.ok for c in checks) and "2 entries" in checks[-1].detail
