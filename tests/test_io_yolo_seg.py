"""YOLO-seg writer/reader: Ultralytics layout, images copied or linked, reading without index."""

from __future__ import annotations

import os

import numpy as np
import pytest
import yaml
from PIL import Image as PILImage

from labglass_is import masks
from labglass_is.conversion import convert
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.io.options import YoloSegWriteOptions
from labglass_is.io.yolo_seg import INDEX_FILE, bridge_parts, load_yolo_seg, write_yolo_seg
from labglass_is.taxonomy import default_taxonomy


def _ds(tmp_path):
    imgs = tmp_path / "src"
    imgs.mkdir()
    images = []
    for k, split in enumerate(["train", "train", "val"]):
        name = f"f{k}.png"
        PILImage.new("RGB", (64, 48), (k, k, k)).save(imgs / name)
        a = np.array([[4, 4], [20, 4], [20, 20], [4, 20]], dtype=float) + k
        b = a + [30, 10]
        images.append(
            Image(
                id=10 + k,
                file_name=name,
                width=64,
                height=48,
                attributes={"split": split},
                instances=[
                    Instance(category_id=13, polygons=[a, b]),
                    Instance(category_id=1, polygons=[a + [2, 20]]),
                ],
            )
        )
    return Dataset(images=images, taxonomy=default_taxonomy()), imgs


def test_layout_data_yaml_and_class_index(tmp_path) -> None:
    ds, imgs = _ds(tmp_path)
    out = tmp_path / "yolo"
    rep = write_yolo_seg(ds, out, image_root=imgs)
    assert rep.images == {"copied": 3}
    assert rep.lossy["parts_bridged"] == 3
    doc = yaml.safe_load((out / "data.yaml").read_text())
    assert doc["train"] == "images/train" and doc["val"] == "images/val"
    assert "path" not in doc  # Ultralytics resolves against the yaml's folder
    assert doc["nc"] == 21 and doc["names"][12] == "glass_rod" and doc["names"][0] == "alcohol_lamp"
    line0 = (out / "labels" / "train" / "f0.txt").read_text().splitlines()
    assert [ln.split()[0] for ln in line0] == ["12", "0"]  # category id - 1
    assert (out / "images" / "val" / "f2.png").is_file()
    # and back: ids, splits, names and masks
    back, _ = load_yolo_seg(out)
    assert [im.id for im in back.images] == [10, 11, 12]
    assert [im.attributes["split"] for im in back.images] == ["train", "train", "val"]
    for a, b in zip(ds.images, back.images):
        for x, y in zip(a.instances, b.instances):
            assert x.category_id == y.category_id
            assert masks.rle_iou(x.to_rle(48, 64), y.to_rle(48, 64)) == 1.0


def test_link_images_and_read_without_index(tmp_path) -> None:
    ds, imgs = _ds(tmp_path)
    out = tmp_path / "yolo"
    rep = write_yolo_seg(ds, out, image_root=imgs, link=True)
    assert rep.images == {"linked": 3}
    assert os.path.islink(out / "images" / "train" / "f0.png")
    (out / INDEX_FILE).unlink()
    back, _ = load_yolo_seg(out)  # sizes from the image files, names from data.yaml
    assert len(back.images) == 3 and back.images[0].width == 64
    assert back.num_instances == 6


def test_missing_source_image_stops_before_writing(tmp_path, run_cli) -> None:
    ds, imgs = _ds(tmp_path)
    from labglass_is.io.coco import write_coco

    write_coco(ds, tmp_path / "c.json")
    (imgs / "f1.png").unlink()
    code, _, err = run_cli(
        "convert", tmp_path / "c.json", tmp_path / "y", "--to", "yolo_seg", "--images", imgs
    )
    assert code == 1 and "f1.png" in err and "image file not found" in err
    assert not (tmp_path / "y").exists()


def test_bridge_of_disjoint_parts_has_the_union_area() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        parts = []
        for k in range(rng.integers(2, 5)):
            c = np.array([20 + 40 * k, 30.0])
            t = np.sort(rng.uniform(0, 2 * np.pi, 7))
            r = rng.uniform(4, 15, 7)
            parts.append(np.round(c + np.stack([r * np.cos(t), r * np.sin(t)], 1), 2))
        one = bridge_parts(parts)
        a = masks.polygons_to_mask(parts, 60, 200)
        b = masks.polygons_to_mask([one], 60, 200)
        assert masks.mask_iou(a, b) >= 0.995


def test_convert_reports_yolo_losses(tmp_path) -> None:
    ds, imgs = _ds(tmp_path)
    blob = np.zeros((48, 64), np.uint8)
    blob[5:30, 5:30] = 1
    blob[10:15, 10:15] = 0
    ds.images[0].instances.append(Instance(category_id=7, rle=masks.mask_to_rle(blob)))
    ds.images[0].instances.append(
        Instance(category_id=7, rle=masks.mask_to_rle(blob), iscrowd=True)
    )
    from labglass_is.io.coco import write_coco

    write_coco(ds, tmp_path / "c.json")
    opts = YoloSegWriteOptions(image_root=imgs)
    rep = convert(tmp_path / "c.json", tmp_path / "y", "coco", "yolo", write_options=opts)
    assert rep.lossy == {
        "crowd_regions_dropped": 1,
        "holes_bridged": 1,
        "parts_bridged": 4,
        "rle_to_polygon": 1,
    }
    s = rep.summary()
    assert "LOSSY: 1 crowd regions left out" in s and "LOSSY: 4 multi-part" in s
    back, _ = load_yolo_seg(tmp_path / "y")
    got = back.images[0].instances[2]
    assert masks.mask_iou(got.mask(48, 64), blob) == 1.0  # the hole survived the bridging


def test_outputs_are_byte_identical_across_runs(tmp_path) -> None:
    from labglass_is.io.cvat import write_cvat
    from labglass_is.io.labelme import write_labelme

    ds, imgs = _ds(tmp_path)
    for run in ("a", "b"):
        write_yolo_seg(ds, tmp_path / run / "yolo", image_root=imgs)
        write_labelme(ds, tmp_path / run / "lm", image_root=imgs)
        write_cvat(ds, tmp_path / run / "c.xml")
    files_a = sorted(
        p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file()
    )
    files_b = sorted(
        p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file()
    )
    assert files_a == files_b and len(files_a) > 10
    for rel in files_a:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel


def test_ultralytics_accepts_the_labels_and_keeps_holes(tmp_path) -> None:
    """Ultralytics' own label check and rasteriser (cv2.fillPoly) on what we wrote."""
    pytest.importorskip("ultralytics")
    from ultralytics.data.utils import polygon2mask, verify_image_label

    (tmp_path / "src").mkdir()
    PILImage.new("RGB", (640, 480)).save(tmp_path / "src" / "a.jpg")
    sq = np.array([[10, 10], [100, 10], [100, 90], [10, 90]], float)
    ring = np.zeros((480, 640), np.uint8)
    ring[200:300, 200:300] = 1
    ring[230:260, 230:260] = 0
    ds = Dataset(
        images=[
            Image(
                1,
                "a.jpg",
                640,
                480,
                [
                    Instance(13, polygons=[sq, sq + 200]),
                    Instance(2, rle=masks.mask_to_rle(ring)),
                ],
            )
        ],
        taxonomy=default_taxonomy(),
    )
    write_yolo_seg(ds, tmp_path / "y", image_root=tmp_path / "src")
    res = verify_image_label(
        (
            str(tmp_path / "y" / "images" / "train" / "a.jpg"),
            str(tmp_path / "y" / "labels" / "train" / "a.txt"),
            "",
            False,
            21,
            0,
            3,
            False,
        )
    )
    labels, segments = res[1], res[3]
    assert res[-5:-1] == (0, 1, 0, 0)  # not missing, found, not empty, not corrupt
    assert labels[:, 0].tolist() == [12, 1]
    got = polygon2mask(
        (480, 640), [(segments[1] * [640, 480]).reshape(-1)], color=1, downsample_ratio=1
    )
    assert masks.mask_iou(got, ring) == 1.0  # the hole survives Ultralytics' rasteriser


def test_rewriting_after_the_output_folder_was_removed(tmp_path) -> None:
    import shutil

    ds, imgs = _ds(tmp_path)
    for _ in range(2):  # the writer caches made folders; a removed one must be made again
        write_yolo_seg(ds, tmp_path / "y", image_root=imgs)
        assert (tmp_path / "y" / "labels" / "val" / "f2.txt").is_file()
        shutil.rmtree(tmp_path / "y")
