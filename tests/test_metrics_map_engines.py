"""Both mAP engines give pycocotools' numbers to the last bit, whole or a block at a time."""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from tests.conftest import fixture_path

# the module (the package re-exports its function under the same name)
cm = importlib.import_module("labglass_is.metrics.coco_map")

ENGINES = [
    pytest.param(
        e,
        marks=pytest.mark.skipif(not cm.engine_available(e), reason=f"{e} is not installed"),
    )
    for e in cm.ENGINES
]
OFFICIAL = {  # the figures printed by the official COCO evaluation of the fixture
    "segm": {"AP": 0.3195452758576433, "AP50": 0.5622883972521636, "AP75": 0.29892653412086784},
    "bbox": {"AP": 0.5045806987249628},
}


def _fixture(kind: str) -> tuple[dict, list[dict]]:
    gt = json.loads(fixture_path("coco_val2014_100", "instances_val2014_100.json").read_text())
    name = f"instances_val2014_fake{kind}100_results.json"
    return gt, json.loads(fixture_path("coco_val2014_100", name).read_text())


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("kind", ["segm", "bbox"])
def test_official_fixture_to_the_last_digit(engine: str, kind: str) -> None:
    gt, results = _fixture(kind)
    res = cm.coco_map(gt, results, kind, engine=engine)
    assert res.engine == engine
    for name, value in OFFICIAL[kind].items():
        assert res.stats[name] == value, (engine, kind, name)


@pytest.mark.skipif(not cm.engine_available("faster_coco_eval"), reason="needs both engines")
@pytest.mark.parametrize("kind", ["segm", "bbox"])
def test_engines_agree_on_every_array(kind: str) -> None:
    gt, results = _fixture(kind)
    fast = cm.coco_map(gt, results, kind, engine="faster_coco_eval")
    ref = cm.coco_map(gt, results, kind, engine="pycocotools")
    assert np.array_equal(fast.precision, ref.precision)
    assert np.array_equal(fast.recall, ref.recall)
    assert np.array_equal(fast.scores, ref.scores)
    assert fast.stats == ref.stats and fast.per_category == ref.per_category


def _synthetic(seed: int, n_images: int = 60) -> tuple[dict, list[dict]]:
    """Many GT per class (so recall thresholds skip 1/npig..2/npig), crowds, tied scores, tiny
    and large objects: every branch of the precision correction."""
    rng = np.random.default_rng(seed)
    h, w = 60, 80
    images, anns, dets = [], [], []
    for i in range(1, n_images + 1):
        images.append({"id": i, "file_name": f"{i}.png", "height": h, "width": w})
        for _ in range(int(rng.integers(1, 6))):
            m = np.zeros((h, w), np.uint8)
            y, x = int(rng.integers(0, h - 4)), int(rng.integers(0, w - 4))
            m[y : y + int(rng.integers(2, 40)), x : x + int(rng.integers(2, 50))] = 1
            rle = mask_ops.mask_to_rle(m)
            cat = int(rng.integers(1, 4))
            crowd = int(rng.random() < 0.1)
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": cat,
                    "segmentation": rle,
                    "area": float(m.sum()),
                    "bbox": mask_ops.rle_bbox(rle),
                    "iscrowd": crowd,
                }
            )
            for _ in range(int(rng.integers(0, 3))):
                shifted = np.roll(m, (int(rng.integers(-3, 4)), int(rng.integers(-3, 4))), (0, 1))
                d_rle = mask_ops.mask_to_rle(shifted)
                score = float(np.round(rng.random(), 1))  # ties on purpose
                dets.append(
                    {"image_id": i, "category_id": cat, "segmentation": d_rle, "score": score}
                )
    cats = [{"id": c, "name": f"c{c}"} for c in (1, 2, 3)]
    return {"images": images, "annotations": anns, "categories": cats}, dets


@pytest.mark.skipif(not cm.engine_available("faster_coco_eval"), reason="needs both engines")
@pytest.mark.parametrize("seed,n_images", [(0, 60), (1, 60), (2, 300)])  # 300: npig > 100
def test_engines_agree_on_synthetic_sets(seed: int, n_images: int, monkeypatch) -> None:
    gt, dets = _synthetic(seed, n_images)
    ref = cm.coco_map(gt, dets, "segm", engine="pycocotools")
    fast = cm.coco_map(gt, dets, "segm", engine="faster_coco_eval")
    assert np.array_equal(fast.precision, ref.precision)
    assert fast.stats == ref.stats
    # a block of a few images at a time: the same numbers
    monkeypatch.setattr(cm, "CHUNK_DETECTIONS", 7)
    for engine in ("pycocotools", "faster_coco_eval"):
        blocks = cm.coco_map(gt, dets, "segm", engine=engine)
        assert np.array_equal(blocks.precision, ref.precision), engine
        assert blocks.stats == ref.stats


def test_precision_correction_is_needed() -> None:
    """Without the correction the C++ accumulation differs from pycocotools (so the test above
    can fail): the fixture has cells where one true positive opens the ranking."""
    if not cm.engine_available("faster_coco_eval"):
        pytest.skip("faster-coco-eval is not installed")
    gt, results = _fixture("segm")
    ref = cm.coco_map(gt, results, "segm", engine="pycocotools")
    original = cm._pycocotools_precision
    try:
        cm._pycocotools_precision = lambda ev, gt: None  # type: ignore[assignment]
        raw = cm.coco_map(gt, results, "segm", engine="faster_coco_eval")
    finally:
        cm._pycocotools_precision = original  # type: ignore[assignment]
    assert not np.array_equal(raw.precision, ref.precision)


def test_engine_choice(monkeypatch) -> None:
    monkeypatch.setenv(cm.ENV_ENGINE, "pycocotools")
    assert cm.default_engine() == "pycocotools"
    monkeypatch.setenv(cm.ENV_ENGINE, "nonsense")
    with pytest.raises(Exception, match="must be one of"):
        cm.default_engine()
