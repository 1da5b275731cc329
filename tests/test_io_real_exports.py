"""Real exports from real tools, read right and written so that real tools read them (#14).

Every input here is built in the exact layout the tool writes: phone JPEGs with an EXIF
orientation tag, Roboflow-style nested ``train/images/`` file names, CVAT's COCO export with
``"segmentation": []`` rectangles, labelme2coco's ``_background_`` category (the real file in
the fixtures), LabelMe files with embedded ``imageData``, and LabelMe ``__ignore__`` regions.
"""

from __future__ import annotations

import base64
import io
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import fixture_path
from PIL import Image as PILImage

from labglass_is.conversion import convert
from labglass_is.dataset import IGNORE_ALL_ID, Dataset, Image, Instance
from labglass_is.errors import LabglassError
from labglass_is.io._common import image_size
from labglass_is.io.coco import dataset_from_coco, read_coco
from labglass_is.io.formats import read_dataset, write_dataset
from labglass_is.io.labelme import load_labelme, write_labelme
from labglass_is.io.options import YoloSegWriteOptions
from labglass_is.io.yolo_seg import label_path_for, load_yolo_seg, write_yolo_seg
from labglass_is.label_map import apply_categories
from labglass_is.stats import compute_stats
from labglass_is.taxonomy import Category, Taxonomy
from labglass_is.validate import validate_path

ORIENTATION = 0x0112
LM = ("labelme_instance_seg", "data_annotated")


def exif_jpeg(path: Path, stored: tuple[int, int], orientation: int) -> Path:
    """A JPEG stored ``stored`` (w, h) whose EXIF says how to turn it, as phones write them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.zeros((stored[1], stored[0], 3), np.uint8)
    arr[: stored[1] // 2, : stored[0] // 2] = (220, 40, 40)  # a marked corner: turning shows
    exif = PILImage.Exif()
    exif[ORIENTATION] = orientation
    PILImage.fromarray(arr).save(path, format="JPEG", exif=exif, quality=95)
    return path


def two_classes() -> Taxonomy:
    return Taxonomy(
        (Category(id=1, name="beaker", supercategory=""), Category(2, "funnel", supercategory=""))
    )


# ---- 1. EXIF orientation ---------------------------------------------------------------------


@pytest.mark.parametrize("orientation, shown", [(1, (40, 24)), (3, (40, 24)), (6, (24, 40))])
def test_image_size_is_the_displayed_size(tmp_path, orientation, shown) -> None:
    cv2 = pytest.importorskip("cv2")
    p = exif_jpeg(tmp_path / "p.jpg", (40, 24), orientation)
    assert image_size(p) == shown
    # the frame OpenCV (and so Ultralytics' loader) decodes the pixels into
    h, w = cv2.imread(str(p)).shape[:2]
    assert (w, h) == shown


def test_yolo_reader_places_labels_in_the_exif_turned_frame(tmp_path) -> None:
    # a phone export: stored landscape 40x24, orientation 6, shown portrait 24x40
    exif_jpeg(tmp_path / "images" / "train" / "p.jpg", (40, 24), 6)
    exif_jpeg(tmp_path / "images" / "train" / "q.jpg", (40, 24), 1)
    for stem in ("p", "q"):
        lbl = tmp_path / "labels" / "train" / f"{stem}.txt"
        lbl.parent.mkdir(parents=True, exist_ok=True)
        lbl.write_text("0 0.25 0.1 0.75 0.1 0.75 0.5\n")
    (tmp_path / "data.yaml").write_text("train: images/train\nval: images/train\nnames: [a]\n")
    ds, _ = load_yolo_seg(tmp_path)
    turned, plain = ds.images
    assert (turned.width, turned.height) == (24, 40)
    assert (plain.width, plain.height) == (40, 24)
    np.testing.assert_allclose(turned.instances[0].polygons[0], [[6, 4], [18, 4], [18, 20]])
    ul = pytest.importorskip("ultralytics.data.utils")
    with PILImage.open(tmp_path / "images" / "train" / "p.jpg") as im:
        assert ul.exif_size(im) == (turned.width, turned.height)


def _coco_for(image: str, w: int, h: int) -> dict:
    return {
        "images": [{"id": 1, "file_name": image, "width": w, "height": h}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 1, "segmentation": [[2, 2, 10, 2, 10, 9]]}
        ],
        "categories": [{"id": 1, "name": "beaker"}],
    }


def test_validate_flags_a_size_taken_without_exif(tmp_path) -> None:
    exif_jpeg(tmp_path / "img" / "p.jpg", (40, 24), 6)
    stored = tmp_path / "stored.json"
    stored.write_text(json.dumps(_coco_for("p.jpg", 40, 24)))
    _, found = validate_path(stored, images_dir=tmp_path / "img")
    codes = {f.code: f for f in found}
    assert codes["image_size_mismatch"].severity == "error"
    assert "the stored size, without the EXIF orientation" in codes["image_size_mismatch"].message
    assert "24x40 as displayed" in codes["image_size_mismatch"].message
    assert codes["exif_orientation"].severity == "warning"
    assert "stored 40x24, displayed 24x40" in codes["exif_orientation"].message
    shown = tmp_path / "shown.json"
    shown.write_text(json.dumps(_coco_for("p.jpg", 24, 40)))
    _, found = validate_path(shown, images_dir=tmp_path / "img")
    assert [f.code for f in found if f.severity == "error"] == []
    assert "exif_orientation" in {f.code for f in found}


# ---- 2. YOLO-seg labels where Ultralytics looks ------------------------------------------------


NAMES = ["a.jpg", "sub/b.jpg", "train/images/c.jpg", "images/d.jpg", "x/images/y/images/e.png"]


def _nested_dataset(tmp_path: Path) -> tuple[Dataset, Path]:
    src = tmp_path / "src"
    images = []
    for k, name in enumerate(NAMES):
        p = src / name
        p.parent.mkdir(parents=True, exist_ok=True)
        PILImage.new("RGB", (64, 48), (k * 40, 90, 30)).save(p)
        poly = np.array([[10, 8], [40, 10], [35, 40], [12, 30]], float) + k
        insts = [Instance(category_id=1 + k % 2, polygons=[poly], id=k + 1)]
        images.append(Image(k + 1, name, 64, 48, insts, attributes={"split": "train"}))
    return Dataset(images, two_classes()), src


def ultralytics_label_path(image: Path) -> Path:
    """Ultralytics' ``img2label_paths`` rule, restated: the last /images/ becomes /labels/."""
    s = str(image)
    head, sep, tail = s.rpartition("/images/")
    return Path((head + "/labels/" + tail) if sep else s).with_suffix(".txt")


def test_every_label_is_where_ultralytics_looks(tmp_path) -> None:
    ds, src = _nested_dataset(tmp_path)
    out = tmp_path / "yolo"
    rep = write_yolo_seg(ds, out, image_root=src)
    assert rep.images == {"copied": len(NAMES)}
    imgs = sorted(p for p in (out / "images").rglob("*") if p.suffix in (".jpg", ".png"))
    assert len(imgs) == len(NAMES)
    for img in imgs:
        lbl = ultralytics_label_path(img)
        assert lbl == label_path_for(img)
        assert lbl.is_file() and len(lbl.read_text().splitlines()) == 1, img
    # the old layout put this one at labels/train/train/images/c.txt, where nothing looks
    assert (out / "images" / "train" / "train" / "labels" / "c.txt").is_file()
    assert not (out / "labels" / "train" / "train").exists()
    ul = pytest.importorskip("ultralytics.data.utils")
    assert [Path(p) for p in ul.img2label_paths([str(p) for p in imgs])] == [
        ultralytics_label_path(p) for p in imgs
    ]
    # read back with the index and without it (sizes and names from the files)
    back, _ = load_yolo_seg(out)
    assert [i.file_name for i in back.images] == NAMES
    assert [len(i.instances) for i in back.images] == [1] * len(NAMES)
    (out / "labglass_index.json").unlink()
    bare, _ = load_yolo_seg(out)
    assert sorted(len(i.instances) for i in bare.images) == [1] * len(NAMES)


def test_two_images_that_would_share_a_label_are_refused(tmp_path) -> None:
    ds, src = _nested_dataset(tmp_path)
    ds.images.append(Image(99, "sub/b.png", 64, 48, [], attributes={"split": "train"}))
    with pytest.raises(LabglassError, match="share the label file labels/train/sub/b.txt"):
        write_yolo_seg(ds, tmp_path / "yolo", image_root=src)
    assert not (tmp_path / "yolo").exists()


# ---- 11. YOLO-seg without images ---------------------------------------------------------------


def test_yolo_output_without_images_is_an_error_unless_labels_only(tmp_path, run_cli) -> None:
    src = tmp_path / "c.json"
    src.write_text(json.dumps(_coco_for("frames/p.jpg", 40, 24)))
    code, out, err = run_cli(
        "convert", src, tmp_path / "y", "--to", "yolo_seg", "--keep-categories"
    )
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "no image file to copy for 1 image(s): frames/p.jpg" in err and "--labels-only" in err
    assert not (tmp_path / "y").exists()
    code, out, err = run_cli(
        "convert",
        src,
        tmp_path / "y",
        "--to",
        "yolo_seg",
        "--keep-categories",
        "--labels-only",
        "--json",
    )
    assert code == 0, err
    rep = json.loads(out)
    assert rep["image_files"] == {"not_written": 1}
    assert any("labels only" in n for n in rep["notes"])
    assert (tmp_path / "y" / "labels" / "train" / "frames" / "p.txt").is_file()


# ---- 4. LabelMe imagePath resolves from the output ---------------------------------------------


def _labelme_source(folder: Path, *, embed: bool, image: bool) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    PILImage.new("RGB", (30, 20), (9, 99, 199)).save(buf, format="PNG")
    if image:
        (folder / "a.png").write_bytes(buf.getvalue())
    doc = {
        "version": "5.4.1",
        "flags": {},
        "shapes": [
            {
                "label": "beaker",
                "points": [[2, 2], [20, 3], [15, 15]],
                "group_id": None,
                "description": "",
                "shape_type": "polygon",
                "flags": {},
                "mask": None,
            }
        ],
        "imagePath": "a.png",
        "imageData": base64.b64encode(buf.getvalue()).decode() if embed else None,
        "imageHeight": 20,
        "imageWidth": 30,
    }
    (folder / "a.json").write_text(json.dumps(doc))
    return folder


def test_labelme_output_points_at_the_real_image(tmp_path) -> None:
    src = _labelme_source(tmp_path / "in", embed=True, image=True)
    rep = convert(src, tmp_path / "elsewhere" / "out", "labelme", "labelme", keep_categories=True)
    doc = json.loads((tmp_path / "elsewhere" / "out" / "a.json").read_text())
    assert doc["imagePath"] == "../../in/a.png" and doc["imageData"] is None
    assert (tmp_path / "elsewhere" / "out" / doc["imagePath"]).resolve() == (src / "a.png")
    assert rep.image_files == {"referenced": 1} and rep.lossless


def test_labelme_output_keeps_embedded_bytes_that_are_the_only_copy(tmp_path) -> None:
    src = _labelme_source(tmp_path / "in", embed=True, image=False)
    rep = convert(src, tmp_path / "out", "labelme", "labelme", keep_categories=True)
    doc = json.loads((tmp_path / "out" / "a.json").read_text())
    with PILImage.open(io.BytesIO(base64.b64decode(doc["imageData"]))) as im:
        assert im.size == (doc["imageWidth"], doc["imageHeight"])
    assert rep.image_files == {"embedded_from_source": 1} and rep.lossless


def test_labelme_output_says_which_images_are_missing(tmp_path, run_cli) -> None:
    src = _labelme_source(tmp_path / "in", embed=False, image=False)
    code, out, err = run_cli(
        "convert", src, tmp_path / "out", "--to", "labelme", "--keep-categories"
    )
    assert code == 0, err
    assert "LOSSY: 1 images found nowhere" in out and "image files: missing 1" in out
    assert "lossless" not in out


def test_embedded_exif_image_is_stored_turned_as_labelme_does(tmp_path) -> None:
    jpg = exif_jpeg(tmp_path / "img" / "p.jpg", (40, 24), 6)
    img = Image(1, "p.jpg", 24, 40, [Instance(1, polygons=[np.array([[1, 1], [9, 2], [5, 20]])])])
    rep = write_labelme(
        Dataset([img], two_classes()), tmp_path / "lm", image_root=jpg.parent, embed_images=True
    )
    doc = json.loads(rep.paths[0].read_text())
    with PILImage.open(io.BytesIO(base64.b64decode(doc["imageData"]))) as im:
        assert im.size == (24, 40) == (doc["imageWidth"], doc["imageHeight"])
        assert im.getexif().get(ORIENTATION, 1) == 1
    assert rep.images["embedded_exif_applied"] == 1


# ---- 6. box-only instances (CVAT's COCO export) -------------------------------------------------


def cvat_coco_export() -> dict:
    """CVAT 'COCO 1.0' export of one task: a rectangle and a polygon, as CVAT writes them."""
    return {
        "licenses": [{"name": "", "id": 0, "url": ""}],
        "info": {
            "contributor": "",
            "date_created": "",
            "description": "",
            "url": "",
            "version": "",
            "year": "",
        },
        "categories": [
            {"id": 1, "name": "beaker", "supercategory": ""},
            {"id": 2, "name": "funnel", "supercategory": ""},
        ],
        "images": [
            {
                "id": 1,
                "width": 64,
                "height": 48,
                "file_name": "frame_000000.jpg",
                "license": 0,
                "flickr_url": "",
                "coco_url": "",
                "date_captured": 0,
            }
        ],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "segmentation": [],
                "area": 300.0,
                "bbox": [4.0, 6.0, 20.0, 15.0],
                "iscrowd": 0,
                "attributes": {"occluded": False, "rotation": 0.0},
            },
            {
                "id": 2,
                "image_id": 1,
                "category_id": 2,
                "segmentation": [[30.0, 10.0, 60.0, 10.0, 60.0, 40.0, 30.0, 40.0]],
                "area": 900.0,
                "bbox": [30.0, 10.0, 30.0, 30.0],
                "iscrowd": 0,
                "attributes": {"occluded": False},
            },
        ],
    }


def test_cvat_coco_rectangles_are_box_only_instances(tmp_path) -> None:
    p = tmp_path / "instances_default.json"
    p.write_text(json.dumps(cvat_coco_export()))
    ds, notes = read_dataset("coco", p)
    box, poly = ds.images[0].instances
    assert box.box_only and not poly.box_only and notes["box_only_instances"] == 1
    assert box.bbox(48, 64) == [4.0, 6.0, 20.0, 15.0] and box.area(48, 64) == 300.0
    with pytest.raises(ValueError, match="box-only instance .* has no mask"):
        box.to_rle(48, 64)
    assert ds.counts() == {"instances": 2, "crowd_regions": 0, "ignore_regions": 0, "box_only": 1}
    # COCO keeps it as CVAT wrote it, and says so
    rep = convert(p, tmp_path / "back.json", "coco", "coco", keep_categories=True)
    assert rep.box_only == 1 and rep.instances == 2 and "box-only instances: 1" in rep.summary()
    back = json.loads((tmp_path / "back.json").read_text())["annotations"][0]
    assert back["segmentation"] == [] and back["bbox"] == [4.0, 6.0, 20.0, 15.0]
    # formats that hold masks only leave it out, counted
    for fmt in ("labelme", "yolo_seg", "cvat"):
        opts = YoloSegWriteOptions(labels_only=True) if fmt == "yolo_seg" else None
        rep = convert(p, tmp_path / fmt, "coco", fmt, keep_categories=True, write_options=opts)
        assert rep.lossy["box_only_dropped"] == 1 and not rep.lossless, fmt
    _, found = validate_path(p)
    assert [f for f in found if f.severity == "error"] == []
    stats = compute_stats(read_coco(p))
    assert stats["instances"] == 2 and stats["box_only_instances"] == 1
    assert len(stats["_measures"]) == 1  # only the polygon has a mask to measure


def test_an_empty_box_only_bbox_is_a_validation_error(tmp_path) -> None:
    doc = cvat_coco_export()
    doc["annotations"][0]["bbox"] = [4.0, 6.0, 0.0, 15.0]
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc))
    _, found = validate_path(p)
    assert [f.code for f in found if f.severity == "error"] == ["degenerate_box"]


def test_box_only_counts_for_box_map_and_no_mask_measure() -> None:
    from pycocotools import mask as mask_utils

    from labglass_is.metrics.evaluate import evaluate

    gt = dataset_from_coco(cvat_coco_export())
    box_mask = np.zeros((48, 64), np.uint8, order="F")
    box_mask[6:21, 4:24] = 1
    poly_mask = np.zeros((48, 64), np.uint8, order="F")
    poly_mask[10:40, 30:60] = 1

    def entry(cat: int, m: np.ndarray, score: float) -> dict:
        rle = mask_utils.encode(m)
        rle["counts"] = rle["counts"].decode()
        return {"image_id": 1, "category_id": cat, "segmentation": rle, "score": score}

    # perfect predictions of both; the box's own prediction fills the box
    results = [entry(2, poly_mask, 0.9), entry(1, box_mask, 0.8)]
    rep = evaluate(gt, results)
    assert rep.bbox.stats["AP"] == pytest.approx(1.0)
    per_cat = {c["name"]: c["AP"] for c in rep.segm.per_category}
    # segm: the funnel polygon is found; the beaker has no mask GT at all (not a missed one)
    assert per_cat["funnel"] == pytest.approx(1.0) and per_cat["beaker"] is None
    assert rep.counts["n_gt"] == 1  # the matching saw the polygon only


# ---- 7. labelme2coco's _background_ (id 0) ----------------------------------------------------


def test_labelme2coco_output_with_background_id_0_is_read(run_cli, tmp_path) -> None:
    ref = fixture_path("labelme_instance_seg", "reference_coco", "annotations.json")
    ds, notes = read_dataset("coco", ref)
    assert "_background_" not in ds.taxonomy.names and len(ds.taxonomy) == 20
    assert ds.taxonomy.ids == list(range(1, 21))  # the VOC ids, unchanged
    assert ds.num_instances == 12
    assert notes["background_category_dropped:_background_ (id 0)"] == 1
    # its annotation ids start at 0, which COCOeval takes for "unmatched": moved up, in order
    assert [i.id for _, i in ds.iter_instances()] == list(range(1, 13))
    assert notes["annotation_ids_shifted_by:+1"] == 12
    code, out, err = run_cli(
        "convert", ref, tmp_path / "o.json", "--to", "coco", "--keep-categories"
    )
    assert code == 0, err
    assert "read: background_category_dropped:_background_ (id 0) = 1" in out
    _, found = validate_path(ref)
    assert "background_category" in {f.code for f in found}
    assert not [f for f in found if f.severity == "error"]


def test_zero_based_category_ids_are_shifted_up(tmp_path) -> None:
    doc = _coco_for("a.jpg", 40, 24)
    doc["categories"] = [{"id": 0, "name": "beaker"}, {"id": 1, "name": "funnel"}]
    doc["annotations"][0]["category_id"] = 0
    doc["annotations"].append(dict(doc["annotations"][0], id=2, category_id=1))
    notes: Counter = Counter()
    ds = dataset_from_coco(doc, tmp_path / "z.json", notes=notes)
    assert [(c.id, c.name) for c in ds.taxonomy] == [(1, "beaker"), (2, "funnel")]
    assert [i.category_id for i in ds.images[0].instances] == [1, 2]
    assert notes["category_ids_shifted_by:+1"] == 2


# ---- 10. ignore regions: stored once, counted once, honoured by pycocotools ------------------


def test_every_command_counts_ignore_regions_the_same(tmp_path, run_cli) -> None:
    src = fixture_path(*LM)
    classes = fixture_path("labelme_instance_seg", "reference_voc", "class_names.txt")
    out = tmp_path / "b.json"
    code, text, err = run_cli(
        "convert", src, out, "--to", "coco", "--categories", classes, "--json"
    )
    assert code == 0, err
    rep = json.loads(text)
    expect = (12, 0, 2)
    assert (rep["instances"], rep["crowd_regions"], rep["ignore_regions"]) == expect
    # COCO holds the two regions once per category (20 VOC classes), marked as one region
    anns = json.loads(out.read_text())["annotations"]
    copies = [a for a in anns if a.get("attributes", {}).get("ignore_scope") == "all"]
    assert len(copies) == 2 * 20 and len(anns) == 12 + 40
    for target in (out, src):
        code, text, err = run_cli("validate", target, "--json")
        v = json.loads(text)
        assert (v["instances"], v["crowd_regions"], v["ignore_regions"]) == expect, target
    code, text, _ = run_cli("validate", out)
    assert "3 images, 12 instances (2 ignore region(s))" in text
    stats = compute_stats(read_coco(out))
    assert (stats["instances"], stats["crowd_regions"], stats["ignore_regions"]) == expect
    ds = read_coco(out)
    regions = [i for _, i in ds.iter_instances() if i.ignore]
    assert len(regions) == 2 and {i.category_id for i in regions} == {IGNORE_ALL_ID}
    # the unknown-label error counts objects, not the region's copies
    code, _, err = run_cli("convert", out, tmp_path / "g.json", "--to", "coco")
    assert code == 1 and "'person' x6" in err and "__ignore__" not in err
    # a file we wrote reads back and writes again unchanged
    run_cli("convert", out, tmp_path / "c.json", "--to", "coco", "--keep-categories")
    assert json.loads((tmp_path / "c.json").read_text()) == json.loads(out.read_text())


def test_pycocotools_honours_a_stored_once_ignore_region_for_every_class(tmp_path) -> None:
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    tri = np.array([[2, 2], [20, 2], [20, 20], [2, 20]], float)
    region = np.array([[40, 2], [62, 2], [62, 40], [40, 40]], float)
    img = Image(
        1,
        "a.png",
        64,
        48,
        [
            Instance(1, polygons=[tri]),
            Instance(2, polygons=[tri + [0, 24]]),
            Instance(
                IGNORE_ALL_ID,
                polygons=[region],
                iscrowd=True,
                ignore=True,
                attributes={"ignore_scope": "all", "ignore_region": 0},
            ),
        ],
    )
    path = tmp_path / "gt.json"
    write_dataset("coco", Dataset([img], two_classes()), path)

    def det(cat: int, poly: np.ndarray, score: float) -> dict:
        m = np.zeros((48, 64), np.uint8, order="F")
        x0, y0 = poly.min(0).astype(int)
        x1, y1 = poly.max(0).astype(int)
        m[y0:y1, x0:x1] = 1
        rle = mask_utils.encode(m)
        rle["counts"] = rle["counts"].decode()
        return {"image_id": 1, "category_id": cat, "segmentation": rle, "score": score}

    # each class: a higher-scored detection inside the ignore region, then the real object
    dets = [
        det(1, region, 0.99),
        det(2, region, 0.98),
        det(1, tri, 0.5),
        det(2, tri + [0, 24], 0.4),
    ]

    def precision(coco: COCO) -> np.ndarray:
        ev = COCOeval(coco, coco.loadRes([dict(d) for d in dets]), "segm")
        ev.params.iouThrs = np.array([0.5])
        ev.evaluate()
        ev.accumulate()
        return ev.eval["precision"][0, :, :, 0, -1]  # (recall points, classes)

    # the in-region detections are ignored for both classes: nothing lowers the precision
    np.testing.assert_allclose(precision(COCO(str(path))), 1.0)
    # the control: the region held once, under one category, is honoured for that one only
    doc = json.loads(path.read_text())
    doc["annotations"] = [
        a for a in doc["annotations"] if not (a.get("ignore") and a["category_id"] == 2)
    ]
    path.write_text(json.dumps(doc))
    once = precision(COCO(str(path)))
    np.testing.assert_allclose(once[:, 0], 1.0)
    assert once[:, 1].max() == pytest.approx(0.5)


def test_label_mapped_to_ignore_is_one_region() -> None:
    img = Image(1, "a.png", 30, 20, [Instance(1, polygons=[np.array([[1, 1], [9, 1], [5, 9]])])])
    ds = Dataset([img], two_classes())
    mapped, rep = apply_categories(ds, keep_categories=True, label_map={"beaker": "__ignore__"})
    assert rep.ignore_regions == 1 and len(mapped.images[0].instances) == 1
    assert mapped.images[0].instances[0].ignore_all
    assert mapped.counts()["ignore_regions"] == 1


def test_labelme_reader_gives_one_region_per_ignore_shape() -> None:
    ds, _ = load_labelme(fixture_path(*LM))
    mapped, rep = apply_categories(ds, keep_categories=True)
    per_image = [sum(i.ignore for i in img.instances) for img in mapped.images]
    assert per_image == [1, 1, 0] and rep.ignore_regions == 2
