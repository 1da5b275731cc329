"""LabelMe reader/writer: the real labelme fixture against labelme's own COCO conversion."""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import fixture_path
from PIL import Image as PILImage
from PIL import ImageDraw

from labglass_is import masks
from labglass_is.conversion import convert
from labglass_is.dataset import IGNORE_ALL_ID, Dataset, Image, Instance
from labglass_is.io.coco import read_coco
from labglass_is.io.labelme import load_labelme, write_labelme
from labglass_is.label_map import apply_categories, load_categories
from labglass_is.taxonomy import default_taxonomy


def labelme_pil_mask(polygons: list[np.ndarray], h: int, w: int) -> np.ndarray:
    """labelme's own rasterisation (``shape_to_mask``): PIL polygon with outline and fill."""
    im = PILImage.new("L", (w, h), 0)
    draw = ImageDraw.Draw(im)
    for p in polygons:
        draw.polygon([(float(x), float(y)) for x, y in p], outline=1, fill=1)
    return np.array(im).astype(bool)


@pytest.fixture(scope="module")
def labelme_vs_reference():
    root = fixture_path("labelme_instance_seg")
    tax = load_categories(root / "reference_voc" / "class_names.txt")
    ds, _ = apply_categories(load_labelme(root / "data_annotated")[0], tax)
    ref = json.loads((root / "reference_coco" / "annotations.json").read_text())
    return ds, ref


def test_labelme_fixture_matches_labelme_reference_coco(labelme_vs_reference) -> None:
    ds, ref = labelme_vs_reference
    ref_img = {im["id"]: Path(im["file_name"]).name for im in ref["images"]}
    ref_by_file: dict[str, list[dict]] = {}
    for a in ref["annotations"]:
        ref_by_file.setdefault(ref_img[a["image_id"]], []).append(a)
    ious, ours_area, their_area = [], [], []
    n = 0
    for img in ds.images:
        insts = [i for i in img.instances if not i.ignore]
        refs = ref_by_file[img.file_name]
        assert len(insts) == len(refs), img.file_name
        for inst, a in zip(insts, refs):
            n += 1
            assert inst.category_id == a["category_id"]
            assert len(inst.polygons) == len(a["segmentation"])
            for p, q in zip(inst.polygons, a["segmentation"]):
                np.testing.assert_allclose(np.asarray(p).reshape(-1), q)
            pil = labelme_pil_mask(inst.polygons, img.height, img.width)
            # our re-implementation of labelme's rasterisation reproduces its areas and boxes
            assert int(pil.sum()) == a["area"]
            assert masks.rle_bbox(masks.mask_to_rle(pil)) == a["bbox"]
            ours = inst.mask(img.height, img.width).astype(bool)
            ious.append(masks.mask_iou(ours, pil))
            ours_area.append(int(ours.sum()))
            their_area.append(a["area"])
    assert n == len(ref["annotations"]) == 12
    # labelme (PIL) is fatter: every instance, and by about a third of a pixel of boundary
    assert all(o < t for o, t in zip(ours_area, their_area))
    # measured: min 0.9336 (the 873-px bottle), mean 0.9776, median 0.9808 (docs/rasterisation.md)
    assert min(ious) >= 0.93
    assert float(np.mean(ious)) >= 0.975
    assert float(np.median(ious)) >= 0.98


def test_ignore_regions_and_groups(labelme_vs_reference) -> None:
    ds, _ = labelme_vs_reference
    img = ds.images[0]
    ignore = [i for i in img.instances if i.ignore]
    # one __ignore__ region, stored once, class-agnostic (only COCO output spells it out per
    # category, the form COCOeval honours for every class)
    assert len(ignore) == 1 and ignore[0].category_id == IGNORE_ALL_ID
    assert ignore[0].attributes["ignore_region"] == 0 and ignore[0].iscrowd
    assert ds.counts()["ignore_regions"] == 2  # the fixture's two files with __ignore__
    person = [i for i in img.instances if not i.ignore and i.category_id == 15]
    assert sorted(len(i.polygons) for i in person) == [1, 2]  # group_id 0 -> one instance


def test_cli_labelme_to_coco_matches_reference(tmp_path, run_cli) -> None:
    root = fixture_path("labelme_instance_seg")
    out = tmp_path / "coco.json"
    code, stdout, _ = run_cli(
        "convert",
        root / "data_annotated",
        out,
        "--from",
        "labelme",
        "--to",
        "coco",
        "--categories",
        root / "reference_voc" / "class_names.txt",
    )
    assert code == 0, stdout
    assert "instances: 12" in stdout and "ignore regions: 2" in stdout
    back = read_coco(out)
    assert sum(not i.ignore for _, i in back.iter_instances()) == 12
    assert [c.name for c in back.taxonomy][:3] == ["aeroplane", "bicycle", "bird"]


def test_unknown_labels_stop_with_counts(tmp_path, run_cli) -> None:
    root = fixture_path("labelme_instance_seg", "data_annotated")
    out = tmp_path / "x.json"
    code, _, err = run_cli("convert", root, out, "--from", "labelme", "--to", "coco")
    assert code == 1
    assert len(err.strip().splitlines()) == 1
    assert "'person' x6" in err and "'sofa' x1" in err
    assert not out.exists()
    code, stdout, _ = run_cli(
        "convert", root, out, "--from", "labelme", "--to", "coco", "--drop-unknown"
    )
    assert code == 0
    assert "unknown label 'person' dropped x6" in stdout
    assert sum(1 for _, i in read_coco(out).iter_instances() if not i.ignore) == 0


def test_label_map_to_glassware(tmp_path, run_cli) -> None:
    root = fixture_path("labelme_instance_seg", "data_annotated")
    lm = tmp_path / "map.yaml"
    lm.write_text(
        "person: beaker\nbottle: glass_dropper_bottle\nchair: null\nsofa: __drop__\n"
        "bus: jar\ncar: __ignore__\n"
    )
    out = tmp_path / "g.json"
    code, stdout, err = run_cli(
        "convert", root, out, "--from", "labelme", "--to", "coco", "--label-map", lm
    )
    assert code == 0, err
    ds = read_coco(out)
    assert ds.taxonomy.names == default_taxonomy().names
    counts = ds.instances_per_category()
    assert counts["beaker"] == 6 and counts["jar"] == 2 and counts["glass_dropper_bottle"] == 1
    assert "dropped by label map: 'chair' x1" in stdout
    # 2 __ignore__ shapes + the car mapped to __ignore__ = 3 class-agnostic regions
    assert "ignore regions: 3" in stdout


def _toy_dataset() -> Dataset:
    tax = default_taxonomy()
    sq = np.array([[10, 10], [60, 10], [60, 50], [10, 50]], dtype=float)
    tri = np.array([[100, 100], [150, 100], [120, 140.5]], dtype=float)
    blob = np.zeros((120, 200), dtype=np.uint8)
    blob[30:80, 120:180] = 1
    blob[45:60, 140:160] = 0  # a hole: only an RLE can hold it
    img = Image(
        id=7,
        file_name="scene_a/frame_000.png",
        width=200,
        height=120,
        instances=[
            Instance(category_id=7, polygons=[sq], id=1, attributes={"occluded": True}),
            Instance(category_id=13, polygons=[tri, sq + 60], id=2),
            Instance(category_id=2, rle=masks.mask_to_rle(blob), id=3),
            Instance(category_id=19, polygons=[tri - 50], iscrowd=True, ignore=True, id=4),
        ],
    )
    img.provenance.video_id = "scene_a"
    img.provenance.frame_index = 0
    return Dataset(images=[img], taxonomy=tax)


def test_write_read_roundtrip_keeps_everything(tmp_path) -> None:
    ds = _toy_dataset()
    paths = write_labelme(ds, tmp_path).paths
    assert paths == [tmp_path / "scene_a" / "frame_000.json"]
    doc = json.loads(paths[0].read_text())
    assert doc["imagePath"] == "frame_000.png"
    back, _ = apply_categories(load_labelme(tmp_path)[0])
    img, orig = back.images[0], ds.images[0]
    assert img.id == 7 and img.provenance.video_id == "scene_a" and img.provenance.frame_index == 0
    assert [i.id for i in img.instances] == [1, 2, 3, 4]
    for a, b in zip(orig.instances, img.instances):
        assert a.category_id == b.category_id and a.iscrowd == b.iscrowd and a.ignore == b.ignore
        assert masks.rle_iou(a.to_rle(120, 200), b.to_rle(120, 200)) == 1.0
    assert img.instances[2].rle is not None  # the hole survives as a labelme mask shape
    assert img.instances[0].attributes["occluded"] is True


def test_image_root_and_embedding(tmp_path) -> None:
    ds = _toy_dataset()
    imgs = tmp_path / "images" / "scene_a"
    imgs.mkdir(parents=True)
    PILImage.new("RGB", (200, 120), (1, 2, 3)).save(imgs / "frame_000.png")
    out = tmp_path / "ann"
    (p,) = write_labelme(ds, out, image_root=tmp_path / "images", embed_images=True).paths
    doc = json.loads(p.read_text())
    assert doc["imagePath"] == "../../images/scene_a/frame_000.png"
    emb = PILImage.open(io.BytesIO(base64.b64decode(doc["imageData"])))
    assert emb.size == (200, 120)
    # embedded data alone is enough to export images, e.g. into YOLO-seg
    (tmp_path / "images" / "scene_a" / "frame_000.png").unlink()
    rep = convert(out, tmp_path / "yolo", "labelme", "yolo_seg")
    assert rep.image_files == {"written_from_embedded": 1}
    # file_name leaves the LabelMe folder ("../images/..."), so YOLO-seg gets the bare name
    assert (tmp_path / "yolo" / "images" / "train" / "frame_000.png").is_file()


def test_rectangles_circles_and_skipped_shapes(tmp_path) -> None:
    doc = {
        "version": "5.4.1",
        "flags": {},
        "imagePath": "a.jpg",
        "imageData": None,
        "imageHeight": 100,
        "imageWidth": 100,
        "shapes": [
            {"label": "beaker", "points": [[60, 50], [10, 20]], "shape_type": "rectangle"},
            {"label": "jar", "points": [[50, 50], [50, 80]], "shape_type": "circle"},
            {"label": "jar", "points": [[5, 5]], "shape_type": "point"},
            {"label": "jar", "points": [[5, 5], [9, 9]], "shape_type": "line"},
        ],
    }
    (tmp_path / "a.json").write_text(json.dumps(doc))
    ds, notes = load_labelme(tmp_path)
    rect, circ = ds.images[0].instances
    assert rect.area(100, 100) == 50 * 30
    # circle of radius 30 approximated within 0.1 px: area within 1% of pi r^2
    assert abs(circ.area(100, 100) - np.pi * 900) / (np.pi * 900) < 0.01
    assert notes["non_area_shapes_skipped:point"] == 1
    assert notes["non_area_shapes_skipped:line"] == 1
