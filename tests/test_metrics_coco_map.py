"""mAP through pycocotools: the official COCO fixture must come out to the last digit."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from labglass_is.metrics.coco_map import STAT_NAMES, coco_map
from labglass_is.metrics.evaluate import evaluate
from tests.conftest import fixture_path


def _official(kind: str) -> list[float]:
    text = fixture_path("coco_val2014_100", "val2014_fake_eval_res.txt").read_text()
    block = text.split(f"type={kind}")[1].split("-----")[0]
    vals = [float(v) for v in re.findall(r"\] = (-?\d\.\d+)", block)]
    assert len(vals) == 12
    return vals


@pytest.fixture(scope="module")
def gt_doc() -> dict:
    return json.loads(fixture_path("coco_val2014_100", "instances_val2014_100.json").read_text())


def _results(kind: str) -> list[dict]:
    name = f"instances_val2014_fake{kind}100_results.json"
    return json.loads(fixture_path("coco_val2014_100", name).read_text())


@pytest.mark.parametrize("kind", ["segm", "bbox"])
def test_reproduces_official_output(gt_doc, kind: str, capsys) -> None:
    res = coco_map(gt_doc, _results(kind), kind)
    printed = _official(kind)
    assert [round(res.stats[n], 3) for n in STAT_NAMES] == printed
    exact = {
        "segm": {
            "AP": 0.3195452758576433,
            "AP50": 0.5622883972521636,
            "AP75": 0.29892653412086784,
        },
        "bbox": {"AP": 0.5045806987249628},
    }[kind]
    for k, v in exact.items():
        assert res.stats[k] == v  # exactly, not approximately
    # nothing printed by the library; pycocotools' own text is kept instead
    assert capsys.readouterr().out == ""
    assert "Average Precision" in res.summary_text
    # every number available: per-category AP averages back to the headline AP
    aps = [c["AP"] for c in res.per_category if c["AP"] is not None]
    assert np.mean(aps) == pytest.approx(res.stats["AP"], abs=1e-12)
    assert res.precision.shape == (10, 101, 80, 4, 3)


def test_evaluate_reproduces_segm_and_box(gt_doc) -> None:
    seg = evaluate(gt_doc, _results("segm"), score_sweep=None)
    assert seg.segm.stats["AP"] == 0.3195452758576433
    assert seg.headline().mAP50 == pytest.approx(56.22883972521636)
    box = evaluate(
        fixture_path("coco_val2014_100", "instances_val2014_100.json"),
        fixture_path("coco_val2014_100", "instances_val2014_fakebbox100_results.json"),
    )
    assert box.segm is None and box.scores is None
    assert [round(box.bbox.stats[n], 3) for n in STAT_NAMES] == _official("bbox")
    assert box.headline().box_mAP50_95 == pytest.approx(50.45806987249628)


def test_gt_document_not_modified(gt_doc) -> None:
    before = json.dumps(gt_doc, sort_keys=True)
    coco_map(gt_doc, _results("segm")[:50], "segm")
    assert json.dumps(gt_doc, sort_keys=True) == before


def _doc_with_ignore() -> tuple[dict, list[dict]]:
    h, w = 50, 60
    a = np.zeros((h, w), np.uint8)
    a[5:20, 5:20] = 1
    region = np.zeros((h, w), np.uint8)
    region[25:50, 30:60] = 1
    inside = np.zeros((h, w), np.uint8)
    inside[30:40, 35:45] = 1
    doc = {
        "images": [{"id": 1, "file_name": "a.png", "width": w, "height": h}],
        "categories": [{"id": 1, "name": "beaker"}, {"id": 2, "name": "funnel"}],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "segmentation": mask_ops.mask_to_rle(a),
                "area": 225.0,
                "bbox": [5, 5, 15, 15],
                "iscrowd": 0,
            },
            {
                "id": 2,
                "image_id": 1,
                "category_id": 1,
                "segmentation": mask_ops.mask_to_rle(region),
                "area": 750.0,
                "bbox": [30, 25, 30, 25],
                "iscrowd": 0,
                "ignore": 1,
            },
        ],
    }
    res = [
        {"image_id": 1, "category_id": 1, "segmentation": mask_ops.mask_to_rle(a), "score": 0.5},
        {
            "image_id": 1,
            "category_id": 2,
            "segmentation": mask_ops.mask_to_rle(inside),
            "score": 0.9,
        },
        {
            "image_id": 1,
            "category_id": 1,
            "segmentation": mask_ops.mask_to_rle(inside),
            "score": 0.8,
        },
    ]
    return doc, res


def test_ignore_regions_are_honoured_in_map_and_bf() -> None:
    """pycocotools alone would score the ignore region as a GT and the two detections inside it
    as false positives; here they are neither, for mAP and for BF alike."""
    doc, res = _doc_with_ignore()
    seg = coco_map(doc, res, "segm")
    assert seg.stats["AP"] == pytest.approx(1.0)
    rep = evaluate(doc, res, score_threshold=0.25)
    o = rep.scores.overall
    assert (o["tp"], o["fp"], o["fn"], o["ignored"]) == (1, 0, 0, 2)
    assert rep.headline().BF == pytest.approx(100.0)


def test_empty_results_give_zero_ap(gt_doc) -> None:
    res = coco_map(gt_doc, [], "segm")
    assert res.stats["AP"] == 0.0


def test_gt_without_optional_fields_is_scored() -> None:
    """A valid COCO GT may omit iscrowd, area, bbox and ids; COCOeval needs them."""
    doc, res = _doc_with_ignore()
    full = coco_map(doc, res, "segm").stats
    for a in doc["annotations"]:
        for k in ("iscrowd", "area", "bbox", "id"):
            a.pop(k, None)
    assert coco_map(doc, res, "segm").stats == full
    assert coco_map(doc, res, "bbox").stats["AP"] == pytest.approx(1.0)


def test_boundary_ap_on_a_shifted_square() -> None:
    """Boundary IoU = min(mask IoU, band IoU); the band of a square is the ring of pixels within
    d = round(0.02 * diagonal) = 6 px (Chebyshev) of the outside, for a 200x200 image."""
    from labglass_is.metrics.boundary_iou import band_width

    h = w = 200
    assert band_width(h, w) == 6

    def square(x0: int) -> np.ndarray:
        m = np.zeros((h, w), np.uint8)
        m[50:150, x0 : x0 + 100] = 1
        return m

    def ring(x0: int) -> np.ndarray:
        m = square(x0).astype(bool)
        m[56:144, x0 + 6 : x0 + 94] = False
        return m

    gt, pred = square(50), square(52)  # shift 2 px: band IoU 5/7, not on a COCO threshold
    mask_iou = (98 * 100) / (102 * 100)
    band_iou = (ring(50) & ring(52)).sum() / (ring(50) | ring(52)).sum()
    biou = min(mask_iou, band_iou)
    doc = {
        "images": [{"id": 1, "file_name": "a.png", "width": w, "height": h}],
        "categories": [{"id": 1, "name": "beaker"}],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "segmentation": mask_ops.mask_to_rle(gt),
                "area": 10000.0,
                "bbox": [50, 50, 100, 100],
                "iscrowd": 0,
            }
        ],
    }
    res = [
        {"image_id": 1, "category_id": 1, "segmentation": mask_ops.mask_to_rle(pred), "score": 1}
    ]
    thresholds = np.linspace(0.5, 0.95, 10)
    # a single detection: AP at a threshold is 1 if it matches there, else 0
    expected_boundary = float(np.mean(thresholds <= biou))
    expected_mask = float(np.mean(thresholds <= mask_iou))
    assert coco_map(doc, res, "boundary").stats["AP"] == pytest.approx(expected_boundary)
    assert coco_map(doc, res, "segm").stats["AP"] == pytest.approx(expected_mask)
    assert expected_boundary < expected_mask
    # a perfect prediction has Boundary AP 1
    res[0]["segmentation"] = mask_ops.mask_to_rle(gt)
    assert coco_map(doc, res, "boundary").stats["AP"] == pytest.approx(1.0)


def test_sparse_evaluation_equals_stock_cocoeval(gt_doc) -> None:
    """Skipping empty (image, category) pairs changes nothing: same accumulated arrays."""
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    res = _results("segm")
    with contextlib.redirect_stdout(io.StringIO()):
        coco = COCO()
        coco.dataset = json.loads(json.dumps(gt_doc))
        coco.createIndex()
        stock = COCOeval(coco, coco.loadRes(json.loads(json.dumps(res))), "segm")
        stock.evaluate()
        stock.accumulate()
    ours = coco_map(gt_doc, res, "segm")
    assert np.array_equal(stock.eval["precision"], ours.precision)
    assert np.array_equal(stock.eval["recall"], ours.recall)
    assert np.array_equal(stock.eval["scores"], ours.scores)
