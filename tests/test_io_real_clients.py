"""What we write, opened by the real tools: pycocotools, Ultralytics and labelme (#14).

* pycocotools loads every COCO file a conversion writes and evaluates it: perfect detections
  built from the file itself score AP 1, so areas, boxes, masks and crowd flags agree;
* Ultralytics trains one epoch (imgsz 64, CPU) on every YOLO-seg layout the writer makes, flat
  and nested file names, and its label cache finds every label (no "backgrounds");
* labelme's own ``LabelFile`` opens every LabelMe file we write, and an independent check of what
  it checks (``imagePath`` relative to the JSON, else ``imageData`` decoding to an image of
  ``imageHeight`` x ``imageWidth``) runs even where labelme is not installed.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import fixture_path
from PIL import Image as PILImage
from test_io_real_exports import (
    NAMES,
    cvat_coco_export,
    exif_jpeg,
    two_classes,
    ultralytics_label_path,
)

from labglass_is import masks
from labglass_is.conversion import convert
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.io.coco import write_coco
from labglass_is.io.options import LabelmeWriteOptions, YoloSegWriteOptions
from labglass_is.io.yolo_seg import write_yolo_seg

LM = ("labelme_instance_seg", "data_annotated")
VOC_CLASSES = ("labelme_instance_seg", "reference_voc", "class_names.txt")


# ---- pycocotools ----------------------------------------------------------------------------


def _coco_sources(tmp: Path) -> dict[str, tuple[Path, str, dict]]:
    """name -> (source, its format, convert keywords): one of every kind we read."""
    cvat = tmp / "cvat_export" / "instances_default.json"
    cvat.parent.mkdir()
    cvat.write_text(json.dumps(cvat_coco_export()))
    yolo = tmp / "yolo_in"
    convert(fixture_path(*LM), yolo, "labelme", "yolo_seg", keep_categories=True)
    lm_out = tmp / "labelme_in"
    convert(fixture_path(*LM), lm_out, "labelme", "labelme", keep_categories=True)
    cvat_xml = tmp / "cvat_in.xml"
    convert(fixture_path(*LM), cvat_xml, "labelme", "cvat", keep_categories=True)
    return {
        "labelme_with_ignore": (fixture_path(*LM), "labelme", {}),
        "coco_val2014": (
            fixture_path("coco_val2014_100", "instances_val2014_100.json"),
            "coco",
            {},
        ),
        "cvat_coco_box_only": (cvat, "coco", {}),
        "labelme2coco_background": (
            fixture_path("labelme_instance_seg", "reference_coco", "annotations.json"),
            "coco",
            {},
        ),
        "mask_png": (fixture_path("cleargrasp_real_d435"), "mask_png", {}),
        "yolo_seg": (yolo, "yolo_seg", {}),
        "labelme_written": (lm_out, "labelme", {}),
        "cvat_xml": (cvat_xml, "cvat", {}),
    }


def _perfect_results(coco) -> tuple[list[dict], list[dict]]:
    """Detections equal to every non-crowd GT: segm results (masks) and bbox results."""
    from pycocotools import mask as mask_utils

    segm, bbox = [], []
    for ann in coco.dataset["annotations"]:
        if ann.get("iscrowd"):
            continue
        base = {"image_id": ann["image_id"], "category_id": ann["category_id"], "score": 0.9}
        bbox.append(dict(base, bbox=list(ann["bbox"])))
        if ann["segmentation"]:  # box-only annotations have no mask to predict
            rle = coco.annToRLE(ann)
            rle = (
                mask_utils.frPyObjects(rle, *rle["size"])
                if isinstance(rle["counts"], list)
                else rle
            )
            segm.append(dict(base, segmentation={"size": rle["size"], "counts": rle["counts"]}))
    return segm, bbox


def _stock_eval(gt, results: list[dict], iou_type: str) -> list[float]:
    """Per-category AP (classes with GT) from stock pycocotools, printing swallowed."""
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        ev = COCOeval(gt, gt.loadRes(results), iou_type)
        ev.evaluate()
        ev.accumulate()
    p = ev.eval["precision"][:, :, :, 0, -1]  # (iou thresholds, recall points, classes)
    return [float(p[:, :, k].mean()) for k in range(p.shape[2]) if (p[:, :, k] > -1).any()]


def test_pycocotools_loads_and_evaluates_every_coco_we_write(tmp_path) -> None:
    from pycocotools.coco import COCO

    for name, (src, fmt, kw) in _coco_sources(tmp_path).items():
        out = tmp_path / f"{name}.json"
        rep = convert(src, out, fmt, "coco", keep_categories=True, **kw)
        with contextlib.redirect_stdout(io.StringIO()):
            gt = COCO(str(out))
        assert len(gt.getImgIds()) == rep.images, name
        segm, bbox = _perfect_results(gt)
        assert segm or bbox, name
        # every class with GT scores AP 1 on its own file: boxes, areas, masks, crowd all agree
        assert np.allclose(_stock_eval(gt, bbox, "bbox"), 1.0), name
        box_only = [a for a in gt.dataset["annotations"] if a["segmentation"] == []]
        assert len(box_only) == rep.box_only, name
        if box_only:
            # pycocotools' segm mode cannot rasterise CVAT's [] (IndexError in annToRLE, on
            # CVAT's own export too): box-only GT is bbox-only, as `labglass eval` scores it
            with contextlib.redirect_stdout(io.StringIO()):
                gt = COCO()
                gt.dataset = dict(
                    gt_doc := json.loads(out.read_text()),
                    annotations=[a for a in gt_doc["annotations"] if a["segmentation"] != []],
                )
                gt.createIndex()
        assert np.allclose(_stock_eval(gt, segm, "segm"), 1.0), name


# ---- Ultralytics ------------------------------------------------------------------------------


LAYOUTS = {
    "flat": ["a.jpg", "b.jpg", "c.png", "d.jpg", "e.jpg", "f.jpg"],
    "nested": [*NAMES, "val/images/f.jpg"],
}


def _layout_dataset(tmp_path: Path, names: list[str]) -> tuple[Dataset, Path]:
    src = tmp_path / "src"
    rng = np.random.default_rng(0)
    images = []
    for k, name in enumerate(names):
        p = src / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if k == 1 and p.suffix == ".jpg":
            # a phone photo: stored 48x64, shown 64x48, as every other image here
            exif_jpeg(p, (48, 64), 6)
        else:
            PILImage.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(p)
        poly = np.array([[10, 8], [40, 10], [35, 40], [12, 30]], float) + k
        split = "val" if k >= len(names) - 2 else "train"
        images.append(
            Image(
                k + 1,
                name,
                64,
                48,
                [Instance(1 + k % 2, polygons=[poly])],
                attributes={"split": split},
            )
        )
    return Dataset(images, two_classes()), src


@pytest.mark.slow
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_ultralytics_trains_on_every_layout_we_write(tmp_path, capfd, monkeypatch, layout) -> None:
    monkeypatch.setenv("YOLO_OFFLINE", "1")
    pytest.importorskip("ultralytics")
    from ultralytics import YOLO
    from ultralytics.data.utils import load_dataset_cache_file

    names = LAYOUTS[layout]
    ds, src = _layout_dataset(tmp_path, names)
    out = tmp_path / "yolo"
    rep = write_yolo_seg(ds, out, image_root=src)
    assert rep.images == {"copied": len(names)}
    model = YOLO("yolov8n-seg.yaml")
    capfd.readouterr()
    model.train(
        data=str(out / "data.yaml"),
        epochs=1,
        imgsz=64,
        batch=4,
        device="cpu",
        workers=0,
        pretrained=False,
        amp=False,
        plots=False,
        project=str(tmp_path / "runs"),
        name="t",
        exist_ok=True,
        verbose=False,
    )
    text = "".join(capfd.readouterr())
    scans = {
        m["split"]: (int(m["n"]), int(m["bg"]), int(m["bad"]))
        for m in re.finditer(
            r"(?P<split>train|val): \S*Scanning .*? (?P<n>\d+) images, (?P<bg>\d+) backgrounds, "
            r"(?P<bad>\d+) corrupt",
            text,
        )
    }
    n_val = sum(img.attributes["split"] == "val" for img in ds.images)
    # every image found its label: none is a "background", none corrupt
    assert scans == {"train": (len(names) - n_val, 0, 0), "val": (n_val, 0, 0)}, text[-2000:]
    caches = sorted(out.rglob("*.cache"))
    assert caches
    for cache in caches:
        found, missing, empty, corrupt, total = load_dataset_cache_file(cache)["results"]
        assert (missing, empty, corrupt) == (0, 0, 0) and found == total
    for img in (out / "images").rglob("*"):
        if img.suffix in (".jpg", ".png"):
            assert ultralytics_label_path(img).is_file(), img


# ---- labelme ----------------------------------------------------------------------------------


def _labelme_outputs(tmp: Path) -> list[Path]:
    """LabelMe files written every way: from LabelMe elsewhere, from COCO with an image folder
    (RLE mask shapes), with embedded EXIF-turned images, and from embedded bytes alone."""
    outs: list[Path] = []
    convert(fixture_path(*LM), tmp / "a" / "lm", "labelme", "labelme", keep_categories=True)
    outs += sorted((tmp / "a" / "lm").glob("*.json"))

    imgs = tmp / "imgs"
    imgs.mkdir()
    PILImage.new("RGB", (40, 30), (5, 6, 7)).save(imgs / "r.png")
    exif_jpeg(imgs / "phone.jpg", (30, 40), 6)  # shown 40x30
    ring = np.zeros((30, 40), bool)
    ring[5:25, 5:35] = True
    ring[10:20, 12:28] = False
    images = [
        Image(1, "r.png", 40, 30, [Instance(1, rle=masks.mask_to_rle(ring))]),
        Image(
            2, "phone.jpg", 40, 30, [Instance(2, polygons=[np.array([[2, 2], [30, 3], [9, 25]])])]
        ),
    ]
    write_coco(Dataset(images, two_classes()), tmp / "c.json")
    for embed in (False, True):
        d = tmp / f"c{int(embed)}"
        convert(
            tmp / "c.json",
            d,
            "coco",
            "labelme",
            keep_categories=True,
            write_options=LabelmeWriteOptions(image_root=imgs, embed_images=embed),
        )
        outs += sorted(d.glob("*.json"))
    # the source's embedded bytes are the only copy of the image: its imagePath leads nowhere
    lonely = tmp / "x" / "y" / "embedded_only"
    lonely.mkdir(parents=True)
    for p in (tmp / "c1").glob("*.json"):
        (lonely / p.name).write_text(p.read_text())
    rep = convert(lonely, tmp / "only", "labelme", "labelme", keep_categories=True)
    assert rep.image_files == {"embedded_from_source": 2}
    outs += sorted((tmp / "only").glob("*.json"))
    return outs


def _what_labelfile_checks(path: Path) -> tuple[int, int]:
    """labelme's own rules, restated: the image is imageData, else imagePath relative to the
    JSON (EXIF orientation applied to a file, not to data); its size must be the declared one."""
    doc = json.loads(path.read_text())
    if doc["imageData"] is not None:
        im = PILImage.open(io.BytesIO(base64.b64decode(doc["imageData"])))
        size = im.size
    else:
        file = path.parent / Path(doc["imagePath"].replace("\\", "/"))
        assert file.is_file(), f"{path}: imagePath {doc['imagePath']} does not resolve"
        from PIL import ImageOps

        with PILImage.open(file) as im:
            size = ImageOps.exif_transpose(im).size
    assert size == (doc["imageWidth"], doc["imageHeight"]), path
    for s in doc["shapes"]:
        assert isinstance(s["label"], str) and s["points"]
        assert s["group_id"] is None or isinstance(s["group_id"], int)
        assert all(isinstance(k, str) and isinstance(v, bool) for k, v in s["flags"].items())
    return size


def test_labelme_opens_every_labelme_file_we_write(tmp_path) -> None:
    outs = _labelme_outputs(tmp_path)
    assert len(outs) == 3 + 2 + 2 + 2
    sizes = [_what_labelfile_checks(p) for p in outs]
    assert sizes[3:] == [(40, 30)] * 6  # the phone photo as displayed, file or embedded
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    labelme = pytest.importorskip(
        "labelme", reason="labelme not installed: only the restated checks ran"
    )
    for p in outs:
        lf = labelme.LabelFile(str(p))
        doc = json.loads(p.read_text())
        assert len(lf.shapes) == len(doc["shapes"])
        with PILImage.open(io.BytesIO(lf.image_data)) as im:
            assert im.size == (doc["imageWidth"], doc["imageHeight"])
    # the RLE ring comes back as labelme's own mask, hole included
    (ring_json,) = [p for p in outs if p.name == "r.json" and p.parent.name == "c0"]
    (shape,) = labelme.LabelFile(str(ring_json)).shapes
    assert shape["shape_type"] == "mask" and not shape["mask"].all()


def test_labelme_cannot_open_what_we_report_as_missing(tmp_path) -> None:
    rep = convert(
        fixture_path("coco_val2014_100", "instances_val2014_100.json"),
        tmp_path / "lm",
        "coco",
        "labelme",
        keep_categories=True,
    )
    assert rep.lossy["images_unresolved"] == rep.images == 100
    p = sorted((tmp_path / "lm").glob("*.json"))[0]
    with pytest.raises(AssertionError, match="does not resolve"):
        _what_labelfile_checks(p)
    labelme = pytest.importorskip("labelme")
    with pytest.raises(Exception, match="No such file") as exc:
        labelme.LabelFile(str(p))
    assert type(exc.value).__module__.startswith("labelme")  # its own read error, not ours


def test_yolo_labels_only_layout_still_matches_ultralytics_rule(tmp_path) -> None:
    ds, _ = _layout_dataset(tmp_path, LAYOUTS["nested"])
    out = tmp_path / "y"
    rep = write_yolo_seg(ds, out, **vars(YoloSegWriteOptions(labels_only=True)))
    assert rep.images == {"not_written": len(ds.images)}
    for img in ds.images:
        image_at = out / "images" / img.attributes["split"] / img.file_name
        assert ultralytics_label_path(image_at).is_file(), img.file_name
