"""The COCO fixture through every writer and back: instances, categories and masks survive."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import fixture_path

from labglass_is import masks
from labglass_is.conversion import convert
from labglass_is.io.coco import dataset_to_coco, read_coco
from labglass_is.io.options import YoloSegWriteOptions


@pytest.fixture(scope="module")
def coco_path():
    return fixture_path("coco_val2014_100", "instances_val2014_100.json")


def test_coco_canonical_coco_is_identical(coco_path) -> None:
    doc = json.loads(coco_path.read_text())
    out = dataset_to_coco(read_coco(coco_path))
    assert [c["id"] for c in out["categories"]] == [c["id"] for c in doc["categories"]]
    assert len(out["annotations"]) == len(doc["annotations"]) == 839
    n_crowd = 0
    out_by_id = {b["id"]: b for b in out["annotations"]}
    for a in doc["annotations"]:
        b = out_by_id[a["id"]]
        assert a["id"] == b["id"] and a["image_id"] == b["image_id"]
        assert a["category_id"] == b["category_id"] and a["iscrowd"] == b["iscrowd"]
        assert a["area"] == b["area"] and a["bbox"] == b["bbox"]
        if a["iscrowd"]:
            n_crowd += 1
            # the fixture's crowd RLEs are uncompressed; ours compressed: same pixels
            assert b["segmentation"]["size"] == a["segmentation"]["size"]
            ra = masks.uncompressed_to_rle(a["segmentation"])
            assert ra == b["segmentation"]
            assert _uncompressed_counts(b["segmentation"]) == a["segmentation"]["counts"]
        else:
            assert a["segmentation"] == b["segmentation"]
    assert n_crowd == 9
    for a, b in zip(doc["images"], out["images"]):
        assert {k: a[k] for k in ("id", "file_name", "width", "height")} == {
            k: b[k] for k in ("id", "file_name", "width", "height")
        }


def _uncompressed_counts(rle: dict) -> list[int]:
    """Run lengths of an RLE in COCO's column-major order, background first."""
    flat = masks.rle_to_mask(rle).reshape(-1, order="F")
    change = np.flatnonzero(np.diff(flat)) + 1
    runs = np.diff(np.concatenate([[0], change, [flat.size]])).tolist()
    return ([0] if flat[0] else []) + runs


def _by_image(ds):
    return {img.id: img for img in ds.images}


def _compare(orig, back, *, crowd_kept: bool, min_iou: float) -> list[float]:
    """Instances per image in order: category, crowd flag and mask IoU; returns polygon IoUs."""
    a_imgs, b_imgs = _by_image(orig), _by_image(back)
    assert set(a_imgs) == set(b_imgs)
    ious = []
    for iid, a in a_imgs.items():
        b = b_imgs[iid]
        assert (a.width, a.height, a.file_name) == (b.width, b.height, b.file_name)
        want = [i for i in a.instances if crowd_kept or not i.iscrowd]
        assert len(want) == len(b.instances), iid
        for x, y in zip(want, b.instances):
            assert x.category_id == y.category_id and x.iscrowd == y.iscrowd
            iou = masks.rle_iou(x.to_rle(a.height, a.width), y.to_rle(b.height, b.width))
            if x.is_polygonal:
                ious.append(iou)
                assert iou >= min_iou, (iid, x.id, iou)
            else:
                assert iou == 1.0
    return ious


def test_coco_yolo_coco(coco_path, tmp_path) -> None:
    # the fixture has no images: labels only, asked for (without it, an error naming them)
    rep = convert(
        coco_path,
        tmp_path / "yolo",
        "coco",
        "yolo_seg",
        keep_categories=True,
        write_options=YoloSegWriteOptions(labels_only=True),
    )
    assert rep.image_files == {"not_written": 100}
    # YOLO-seg cannot hold crowd RLE: reported loudly, with the count
    assert rep.lossy["crowd_regions_dropped"] == 9
    assert "LOSSY: 9 crowd regions left out" in rep.summary()
    assert rep.lossy["parts_bridged"] > 0
    assert (tmp_path / "yolo" / "data.yaml").is_file()
    back_rep = convert(
        tmp_path / "yolo", tmp_path / "back.json", "yolo_seg", "coco", keep_categories=True
    )
    assert back_rep.instances == 830
    orig, back = read_coco(coco_path), read_coco(tmp_path / "back.json")
    assert [c.id for c in back.taxonomy] == [c.id for c in orig.taxonomy]
    ious = _compare(orig, back, crowd_kept=False, min_iou=0.99)
    assert len(ious) == 830
    # bridged multi-part instances included; 6-decimal normalised coordinates
    assert float(np.mean(ious)) > 0.999


@pytest.mark.parametrize("fmt", ["cvat", "labelme"])
def test_coco_fmt_coco_is_lossless(coco_path, tmp_path, fmt) -> None:
    mid = tmp_path / fmt
    rep = convert(coco_path, mid, "coco", fmt, keep_categories=True)
    if fmt == "labelme":
        # every annotation kept; the fixture has no images, which the report says (labelme
        # could not open these files), so it is not called lossless
        assert rep.lossy == {"images_unresolved": 100} and rep.image_files == {"missing": 100}
        assert "LOSSY: 100 images found nowhere" in rep.summary()
    else:
        assert rep.lossless, rep.summary()
    # CVAT and LabelMe carry label names only; the COCO file as category set restores the ids
    convert(mid, tmp_path / "back.json", fmt, "coco", categories=coco_path)
    orig, back = read_coco(coco_path), read_coco(tmp_path / "back.json")
    ious = _compare(orig, back, crowd_kept=True, min_iou=1.0)
    assert len(ious) == 830
    # ids come back too, and polygons vertex for vertex
    back_imgs = _by_image(back)
    for img in orig.images:
        for a, b in zip(img.instances, back_imgs[img.id].instances):
            assert a.id == b.id
            for p, q in zip(a.polygons, b.polygons):
                np.testing.assert_array_equal(p, q)
