"""``labglass convert``'s format flags reach the format they are for, as typed options."""

from __future__ import annotations

import json
import os

import numpy as np
from PIL import Image as PILImage


def _via(tmp_path):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    PILImage.new("RGB", (80, 60)).save(imgs / "a.jpg")
    region = {
        "shape_attributes": {"name": "rect", "x": 10, "y": 10, "width": 20, "height": 10},
        "region_attributes": {"kind": "beaker", "note": "chipped"},
    }
    src = tmp_path / "v.json"
    src.write_text(json.dumps({"a.jpg1": {"filename": "a.jpg", "size": 1, "regions": [region]}}))
    return src, imgs


def test_via_label_attribute_and_images(tmp_path, run_cli) -> None:
    src, imgs = _via(tmp_path)
    dst = tmp_path / "out.json"
    # without the folder the image (and so its size) is not found beside the JSON
    code, _, err = run_cli("convert", src, dst, "--to", "coco", "--label-attribute", "kind")
    assert code == 1 and "image size unknown" in err
    code, out, err = run_cli(
        "convert", src, dst, "--to", "coco", "--label-attribute", "kind", "--images", imgs, "--json"
    )
    assert code == 0, err
    rep = json.loads(out)
    assert rep["instances_per_category"]["beaker"] == 1
    assert f"image file names are relative to {imgs}" in rep["notes"]
    doc = json.loads(dst.read_text())
    assert (doc["images"][0]["width"], doc["images"][0]["height"]) == (80, 60)


def test_mask_flags(tmp_path, run_cli) -> None:
    m = np.zeros((20, 20), dtype=np.uint8)
    m[2:8, 2:8] = 255
    m[8:10, 8:10] = 255  # touches the square only at a corner: its own part when 4-connected
    m[15, 15] = 255
    PILImage.fromarray(m).save(tmp_path / "x-mask.png")
    dst = tmp_path / "out.json"
    args = ["convert", tmp_path / "x-mask.png", dst, "--to", "coco", "--keep-categories"]
    code, out, err = run_cli(*args, "--mask-label", "bottle", "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["instances_per_category"] == {"bottle": 2}
    code, out, _ = run_cli(*args, "--connectivity", "4", "--min-area", "2", "--json")
    rep = json.loads(out)
    assert rep["instances_per_category"] == {"object": 2}
    assert rep["read_notes"]["small_components_dropped"] == 1


def test_labelme_output_flags(tmp_path, run_cli) -> None:
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    PILImage.new("RGB", (20, 20), (9, 9, 9)).save(imgs / "a.png")
    ring = np.zeros((20, 20), dtype=np.uint8)
    ring[2:12, 2:12] = 1
    ring[5:8, 5:8] = 0
    from labglass_is import masks
    from labglass_is.dataset import Dataset, Image, Instance
    from labglass_is.io.coco import write_coco
    from labglass_is.taxonomy import default_taxonomy

    img = Image(1, "a.png", 20, 20, [Instance(category_id=2, rle=masks.mask_to_rle(ring))])
    write_coco(Dataset([img], default_taxonomy()), tmp_path / "c.json")
    code, out, err = run_cli(
        "convert",
        tmp_path / "c.json",
        tmp_path / "lm",
        "--to",
        "labelme",
        "--images",
        imgs,
        "--rle-as",
        "polygon",
        "--embed-images",
        "--json",
    )
    assert code == 0, err
    assert json.loads(out)["lossy"] == {"holes_dropped": 1, "rle_to_polygon": 1}
    doc = json.loads((tmp_path / "lm" / "a.json").read_text())
    assert doc["shapes"][0]["shape_type"] == "polygon" and doc["imageData"]
    assert doc["imagePath"] == "../imgs/a.png"


def test_link_images_and_missing_images_folder(tmp_path, run_cli) -> None:
    src, imgs = _via(tmp_path)
    args = ["convert", src, tmp_path / "y", "--to", "yolo", "--label-attribute", "kind"]
    code, _, err = run_cli(*args, "--images", tmp_path / "nope")
    assert code == 1 and "images folder not found" in err
    assert not (tmp_path / "y").exists()
    code, out, err = run_cli(*args, "--images", imgs, "--link-images", "--json")
    assert code == 0, err
    assert json.loads(out)["image_files"] == {"linked": 1}
    assert os.path.islink(tmp_path / "y" / "images" / "train" / "a.jpg")
