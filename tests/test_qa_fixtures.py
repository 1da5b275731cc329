"""QA recordings of real data: LabelMe polygons with multi-part instances and ignore regions,
real transparent-object frames (ClearGrasp D435) with perturbed predictions, and the official
COCO fake segmentation results."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
from conftest import fixture_path

from labglass_is import masks as M
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.io.coco import read_coco
from labglass_is.metrics.boundary import boundary_f_score
from labglass_is.predictions import InstancePredictions
from labglass_is.qa import build_qa_recording
from labglass_is.qa import entities as E
from labglass_is.qa.readback import read_recording
from labglass_is.taxonomy import default_taxonomy

LABEL = re.compile(r"\| IoU (\d\.\d{3}) \| BF (\d\.\d{3})$")


def test_labelme_multipart_and_ignore_regions(tmp_path):
    from labglass_is.io.labelme import load_labelme
    from labglass_is.label_map import apply_categories

    src = fixture_path("labelme_instance_seg", "data_annotated")
    ds, _ = apply_categories(load_labelme(src)[0], keep_categories=True)
    rep = build_qa_recording(ds, src, tmp_path / "lm.rrd", progress=False)
    c = read_recording(rep.paths[0], keep_pixels=True)
    assert c.frames() == [0, 1, 2]
    names = {k: v[0] for k, v in c.class_descriptions().items() if k}
    assert names == {cat.id: cat.name for cat in ds.taxonomy}
    by_id = ds.image_by_id()
    for times, blob in c.values(E.IMAGE, "EncodedImage:blob"):
        img = by_id[times[E.IMAGE_ID]]
        assert bytes(blob[0]) == (src / img.file_name).read_bytes()
    outlines = {t[E.IMAGE_ID]: v for t, v in c.values(E.GT_OUTLINES, "LineStrips2D:strips")}
    boxes = {t[E.IMAGE_ID]: v for t, v in c.values(E.GT_BOXES, "Boxes2D:labels")}
    ignores = {t[E.IMAGE_ID]: v for t, v in c.values(E.GT_IGNORE, "LineStrips2D:labels")}
    for img in ds.images:
        regular = [i for i in img.instances if not (i.ignore or i.iscrowd)]
        # one strip per polygon part: multi-part instances keep every part, as one box
        assert len(outlines[img.id]) == sum(len(i.polygons) for i in regular)
        assert len(boxes[img.id]) == len(regular)
        # LabelMe's one __ignore__ region (stored once per category) is drawn once
        n_ignore = len({i.source_ref for i in img.instances if i.ignore})
        assert [x for x in ignores[img.id] if x] == ["ignore: all classes"] * n_ignore
    # the outline vertices are the annotation's own polygon vertices (no re-tracing)
    first = ds.images[0]
    inst = next(i for i in first.instances if not i.ignore)
    strip = np.asarray(outlines[first.id][0])
    assert np.allclose(strip[:-1], inst.polygons[0], atol=1e-4)
    assert np.allclose(strip[-1], strip[0])


def _cleargrasp() -> tuple[Dataset, dict[int, InstancePredictions], object]:
    folder = fixture_path("cleargrasp_real_d435")
    mask = cv2.imread(str(folder / "000000080-mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    n, lab = cv2.connectedComponents(mask.astype(np.uint8))
    h, w = mask.shape
    parts = [lab == k for k in range(1, n)]
    assert len(parts) == 4  # the fixture's README: frame 80 has 4 bottles
    bottle = default_taxonomy().by_name("plastic_wash_bottle").id
    img = Image(
        id=80,
        file_name="000000080-transparent-rgb-img.jpg",
        width=w,
        height=h,
        instances=[Instance(category_id=bottle, rle=M.mask_to_rle(p)) for p in parts],
    )
    k5 = np.ones((5, 5), np.uint8)
    perturbed = [
        cv2.dilate(parts[0].astype(np.uint8), k5, iterations=2) > 0,  # 4 px fatter
        cv2.erode(parts[1].astype(np.uint8), k5) > 0,  # 2 px thinner
        np.roll(parts[2], 3, axis=0),  # 3 px lower
    ]  # parts[3] is missed
    pred = InstancePredictions.from_masks(
        np.stack(perturbed), np.array([0.9, 0.8, 0.7]), np.array([bottle] * 3)
    )
    return Dataset(images=[img], taxonomy=default_taxonomy()), {80: pred}, folder


def test_cleargrasp_real_boundaries(tmp_path):
    ds, preds, folder = _cleargrasp()
    rep = build_qa_recording(ds, folder, tmp_path / "cg.rrd", predictions=preds, progress=False)
    c = read_recording(rep.paths[0], keep_pixels=True)
    labels = c.values(E.PRED_BOXES, "Boxes2D:labels")[0][1]
    img = ds.images[0]
    want = []
    for m, inst in zip(preds[80].masks, img.instances[:3]):
        gt = inst.mask(img.height, img.width).astype(bool)
        want.append((f"{M.mask_iou(m, gt):.3f}", f"{boundary_f_score(m, gt, 2.0).f:.3f}"))
    got = [LABEL.search(x).groups() for x in labels]
    assert got == want
    f = [float(x) for _, x in got]
    # 4 px dilation (square kernel): every boundary pixel moves >= 4 px > 2 px, so F = 0
    assert f[0] == 0.0
    # 2 px square erosion keeps axis-aligned edges within 2 px but moves diagonal ones 2.8 px;
    # a 3 px vertical shift keeps vertical edges and loses horizontal ones: both partial
    assert 0.0 < f[1] < 1.0 and 0.0 < f[2] < 1.0
    assert c.values(E.PRED_MISSES, "Boxes2D:labels")[0][1] == ["MISS plastic_wash_bottle"]
    seg = c.values(E.GT_MASKS, "SegmentationImage:format")[0][1][0]
    assert (seg["width"], seg["height"]) == (1280, 720)
    blob = c.values(E.IMAGE, "EncodedImage:blob")[0][1][0]
    assert bytes(blob) == (folder / img.file_name).read_bytes()


def test_coco_fake_results_without_images(tmp_path):
    gt_path = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    res_path = fixture_path("coco_val2014_100", "instances_val2014_fakesegm100_results.json")
    full = read_coco(gt_path)
    keep = [im.id for im in full.images[:6]]
    ds = full.subset(keep)
    results = [r for r in json.loads(res_path.read_text()) if r["image_id"] in set(keep)]
    rep = build_qa_recording(
        ds, None, tmp_path / "coco.rrd", predictions=results, sort="worst-bf", progress=False
    )
    c = read_recording(rep.paths[0])
    assert len(c.frames()) == 6
    assert len(c.class_descriptions()) == 80 + 1
    shown = {
        iid: sum(1 for r in results if r["image_id"] == iid and r["score"] >= 0.25) for iid in keep
    }
    n_bf = n_fp = 0
    for times, labels in c.values(E.PRED_BOXES, "Boxes2D:labels"):
        assert len(labels) == shown[times[E.IMAGE_ID]]
        n_bf += sum(1 for x in labels if LABEL.search(x))
        n_fp += sum(1 for x in labels if x.startswith("FP "))
    assert n_bf == rep.n_matched > 0
    assert n_fp == rep.n_false_positives
    # crowd regions are drawn as such, never as scored GT
    person = ds.taxonomy.by_name("person").id
    crowd = sum(
        1 for im in ds.images for i in im.instances if i.iscrowd and i.category_id == person
    )
    drawn = sum(
        sum(1 for x in v if x.startswith("crowd: person"))
        for _, v in c.values(E.GT_IGNORE, "LineStrips2D:labels")
    )
    assert drawn == crowd
    bfs = [v[0] for _, v in c.values(E.METRICS_BF, "Scalars:scalars")]
    assert bfs == sorted(bfs)
