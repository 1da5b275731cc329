"""``evaluate`` and ``labglass eval`` on small synthetic splits with known outcomes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.errors import LabglassError
from labglass_is.io.coco import dataset_to_coco, write_coco
from labglass_is.metrics.boundary import boundary_f_score
from labglass_is.metrics.evaluate import evaluate
from labglass_is.taxonomy import default_taxonomy
from tests.conftest import fixture_path

H, W = 120, 160
TAX = default_taxonomy()
BEAKER = TAX.by_name("beaker").id
ROD = TAX.by_name("glass_rod").id
DROPPER = TAX.by_name("dropper").id


def box(y0: int, x0: int, y1: int, x1: int) -> np.ndarray:
    m = np.zeros((H, W), dtype=bool)
    m[y0:y1, x0:x1] = True
    return m


def det(image_id: int, cat: int, m: np.ndarray, score: float) -> dict:
    return {
        "image_id": image_id,
        "category_id": cat,
        "segmentation": mask_ops.mask_to_rle(m),
        "score": score,
    }


BEAKER_1 = box(20, 20, 70, 60)
ROD_1 = box(10, 100, 110, 106)  # 6 px wide, 100 px long
ROD_1_PRED = box(10, 103, 110, 109)  # shifted 3 px: IoU 3/9 < 0.5 -> would be a miss
ROD_1_PRED_NEAR = box(10, 101, 110, 107)  # shifted 1 px: IoU 5/7
BEAKER_2 = box(30, 30, 80, 90)
DROPPER_FP = box(90, 10, 110, 20)


def make_split() -> tuple[Dataset, list[dict]]:
    images = [
        Image(
            1,
            "1.png",
            W,
            H,
            [
                Instance(BEAKER, rle=mask_ops.mask_to_rle(BEAKER_1)),
                Instance(ROD, rle=mask_ops.mask_to_rle(ROD_1)),
            ],
        ),
        Image(2, "2.png", W, H, [Instance(BEAKER, rle=mask_ops.mask_to_rle(BEAKER_2))]),
        Image(3, "3.png", W, H, []),
    ]
    results = [
        det(1, BEAKER, BEAKER_1, 0.9),
        det(1, ROD, ROD_1_PRED_NEAR, 0.8),
        det(1, ROD, ROD_1_PRED, 0.1),  # below the threshold
        det(2, DROPPER, DROPPER_FP, 0.7),
        det(3, BEAKER, box(5, 5, 25, 25), 0.6),
    ]
    return Dataset(images, TAX), results


def test_known_outcome() -> None:
    ds, results = make_split()
    rep = evaluate(ds, results, score_threshold=0.25)
    f_rod = boundary_f_score(ROD_1_PRED_NEAR, ROD_1, 2).f
    assert f_rod == 1.0  # a 1-px shift is within the tolerance
    iou_rod = 5 / 7
    o = rep.scores.overall
    # TP: beaker + rod; FP: dropper (image 2) + beaker (image 3); FN: beaker of image 2
    assert (o["tp"], o["fp"], o["fn"]) == (2, 2, 1)
    assert o["bf"] == pytest.approx((1.0 + f_rod) / (2 + 0.5 * 2 + 0.5 * 1))
    assert o["bf_matched"] == pytest.approx((1.0 + f_rod) / 2)
    # slender = glass_rod, dropper: TP rod, FP dropper, FN none
    s = rep.scores.slender
    assert (s["tp"], s["fp"], s["fn"]) == (1, 1, 0)
    assert s["bf"] == pytest.approx(f_rod / 1.5)
    assert rep.settings["slender_categories"] == ["dropper", "glass_rod"]
    # strict mIoU over the 3 GT instances; the missed beaker counts 0
    assert o["miou"] == pytest.approx((1.0 + iou_rod + 0.0) / 3)
    # reference mIoU: best IoU of any same-class prediction, the missed beaker (IoU 0) left out
    assert o["miou_reference"] == pytest.approx((1.0 + iou_rod) / 2)
    h = rep.headline()
    assert h.BF == pytest.approx(100 * o["bf"])
    assert h.slender_BF == pytest.approx(100 * s["bf"])
    assert (h.n_images, h.n_gt, h.n_pred) == (3, 3, 5)
    per = {c["name"]: c for c in rep.scores.per_category}
    assert per["beaker"]["tp"] == 1 and per["beaker"]["fn"] == 1 and per["beaker"]["fp"] == 1
    assert per["glass_rod"]["bf"] == pytest.approx(f_rod)
    # BF against the tolerance: monotone, and the 2-px point is the headline
    curve = rep.scores.bf_curve
    assert [c["tolerance"] for c in curve] == [1, 2, 3, 4, 5]
    assert curve[1]["bf"] == pytest.approx(o["bf"])
    assert [c["bf"] for c in curve] == sorted(c["bf"] for c in curve)
    # score sweep: at 0.05 the low-score rod joins as a false positive (its GT is taken)
    sweep = {row["score_threshold"]: row for row in rep.score_sweep}
    assert sweep[0.05]["fp"] == 3 and sweep[0.25]["fp"] == 2 and sweep[0.8]["tp"] == 2
    assert sweep[0.25]["bf"] == pytest.approx(o["bf"])
    per_image = {r["image_id"]: r for r in rep.per_image}
    assert per_image[3]["fp"] == 1 and per_image[3]["bf"] == 0.0
    json.dumps(rep.to_dict(), allow_nan=False)


def test_many_to_one_reference_miou_is_optimistic() -> None:
    """One big prediction over two GTs: strict mIoU 0 (no match), reference counts it twice."""
    a, b = box(20, 20, 60, 60), box(20, 62, 60, 102)
    both = box(20, 20, 60, 102)
    ds = Dataset(
        [
            Image(
                1,
                "1.png",
                W,
                H,
                [
                    Instance(BEAKER, rle=mask_ops.mask_to_rle(a)),
                    Instance(BEAKER, rle=mask_ops.mask_to_rle(b)),
                ],
            )
        ],
        TAX,
    )
    rep = evaluate(ds, [det(1, BEAKER, both, 0.9)])
    assert rep.scores.overall["miou"] == 0.0
    iou = a.sum() / both.sum()
    assert rep.scores.overall["miou_reference"] == pytest.approx(iou)
    assert rep.scores.overall["bf"] == 0.0


def test_inputs_path_dict_dataset_agree(tmp_path) -> None:
    ds, results = make_split()
    gt_path = write_coco(ds, tmp_path / "gt.json")
    res_path = tmp_path / "res.json"
    res_path.write_text(json.dumps(results))
    a = evaluate(gt_path, res_path).headline()
    b = evaluate(dataset_to_coco(ds), results).headline()
    c = evaluate(ds, results).headline()
    assert a == b == c


def test_slender_override_and_unknown_name() -> None:
    ds, results = make_split()
    rep = evaluate(ds, results, slender=["beaker"])
    assert rep.settings["slender_categories"] == ["beaker"]
    assert rep.scores.slender["tp"] == 1 and rep.scores.slender["fn"] == 1
    with pytest.raises(LabglassError, match="not GT categories"):
        evaluate(ds, results, slender=["pipette"])


def test_any_coco_dataset_without_slender_classes() -> None:
    doc = dataset_to_coco(make_split()[0])
    doc["categories"] = [dict(c, name=f"class_{c['id']}") for c in doc["categories"]]
    rep = evaluate(doc, make_split()[1])
    assert rep.settings["slender_categories"] == []
    assert rep.headline().slender_BF is None
    assert rep.headline().BF is not None


def test_invalid_results_stop_scoring() -> None:
    ds, results = make_split()
    results[2]["score"] = float("nan")
    with pytest.raises(LabglassError, match=r"results\[2\].*image_id 1.*outside \[0, 1\]"):
        evaluate(ds, results)


def test_fraction_tolerance_is_stated() -> None:
    ds, results = make_split()
    rep = evaluate(ds, results, bf_tolerance=0.01)
    assert rep.settings["bf_tolerance_unit"] == "fraction of image diagonal"
    assert rep.settings["bf_tolerance_pixels_by_image_size"] == {"160x120": 2.0}
    assert rep.headline().BF == pytest.approx(evaluate(ds, results).headline().BF)


def test_cli_eval(tmp_path, run_cli) -> None:
    ds, results = make_split()
    gt = write_coco(ds, tmp_path / "gt.json")
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps(results))
    out = tmp_path / "out" / "eval.json"
    code, stdout, stderr = run_cli(
        "eval", "--gt", gt, "--pred", pred, "--report", out, "--plots", tmp_path / "plots"
    )
    assert code == 0, stderr
    assert "BF@2px" in stdout and "slender BF" in stdout and "mAP50" in stdout
    rec = json.loads(out.read_text())
    assert rec["headline_percent"]["TP"] == 2
    assert rec["settings"]["bf_tolerance_unit"] == "pixels"
    assert {p.name for p in (tmp_path / "plots").iterdir()} == {
        "per_category.png",
        "bf_vs_tolerance.png",
        "pr_curves.png",
    }
    # bad input: one line, exit 1, the earlier record untouched
    results[0]["image_id"] = 99
    pred.write_text(json.dumps(results))
    before = out.read_text()
    code, stdout, stderr = run_cli("eval", "--gt", gt, "--pred", pred, "--report", out)
    assert code == 1
    assert stderr.count("\n") == 1 and "results[0]" in stderr and "unknown_image_id" in stderr
    assert out.read_text() == before
    results[0]["image_id"] = 1
    pred.write_text(json.dumps(results))
    code, _, stderr = run_cli("eval", "--gt", gt, "--pred", pred, "--slender", "pipette")
    assert code == 1 and "pipette" in stderr
    code, _, stderr = run_cli("eval", "--gt", tmp_path / "nope.json", "--pred", pred)
    assert code == 1 and "not found" in stderr


def test_empty_results() -> None:
    ds, _ = make_split()
    rep = evaluate(ds, [])
    assert rep.headline().BF == 0.0 and rep.headline().mAP50_95 == 0.0
    assert rep.scores.overall["fn"] == 3
    assert [f["code"] for f in rep.validation["findings"]] == ["empty"]


def test_ground_truth_regions_equal_pycocotools_rasterisation() -> None:
    """The GT is read once, by io.coco; its regions are what pycocotools makes of the raw file."""
    import contextlib
    import io

    from pycocotools.coco import COCO

    from labglass_is.metrics.gt import load_ground_truth

    path = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    doc = json.loads(path.read_text())
    truth = load_ground_truth(path)
    with contextlib.redirect_stdout(io.StringIO()):
        coco = COCO()
        coco.dataset = doc
        coco.createIndex()
    assert len(truth.images) == 100 and truth.source == str(path)
    for img in truth.images:
        anns = coco.imgToAnns[img.id]
        assert [(r.category_id, r.crowd, r.rle["counts"]) for r in img.regions] == [
            (a["category_id"], bool(a["iscrowd"]), coco.annToRLE(a)["counts"]) for a in anns
        ]
    assert truth.n_regions == 839 and truth.n_regular == 830


@pytest.mark.parametrize(
    "mutate,message",
    [
        (
            lambda d: d["annotations"][0].update(image_id=999),
            "annotations[0] (id 1): unknown image_id 999",
        ),
        (
            lambda d: d["annotations"][1].update(segmentation=[[1, 2, 3, "x", 5, 6]]),
            "annotations[1] (id 2): polygon part 0 has a coordinate",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation=[[1, 2, 3, 4]]),
            "annotations[0] (id 1): poly",
        ),
        (
            lambda d: d["annotations"][0].update(segmentation={"size": [5, 5], "counts": "0"}),
            "annotations[0] (id 1): RLE size",
        ),
        (lambda d: d["images"].append(dict(d["images"][0])), "duplicate image id"),
        (lambda d: d.pop("categories"), "missing or non-list 'categories'"),
    ],
)
def test_bad_gt_is_named(tmp_path, mutate, message: str) -> None:
    ds, results = make_split()
    doc = dataset_to_coco(ds)
    doc["annotations"][1]["segmentation"] = [[100, 10, 106, 10, 106, 110, 100, 110]]
    mutate(doc)
    p = tmp_path / "gt.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(LabglassError) as exc:
        evaluate(p, results)
    assert str(exc.value).startswith(str(p)) and message in str(exc.value)


def test_box_only_results_say_so_instead_of_printing_none(run_cli):
    from conftest import fixture_path

    d = fixture_path("coco_val2014_100")
    code, out, _ = run_cli(
        "eval",
        "--gt",
        d / "instances_val2014_100.json",
        "--pred",
        d / "instances_val2014_fakebbox100_results.json",
    )
    assert code == 0
    assert "None" not in out
    assert "box-only results" in out and "box mAP50:95  50.46" in out
