"""The one way in: read_dataset / write_dataset over typed per-format options, the run-only
image fields every transform keeps, and the one box-from-mask computation."""

from __future__ import annotations

import dataclasses
import inspect
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import fixture_path

from labglass_is import io as lgio
from labglass_is import masks
from labglass_is.conversion import convert, sanitize
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.errors import LabglassError
from labglass_is.geometry.centroids import mask_box, mask_box_centre
from labglass_is.io.coco import dataset_to_coco, load_coco
from labglass_is.io.formats import FORMATS, read_dataset, write_dataset
from labglass_is.io.labelme import load_labelme
from labglass_is.io.mask_png import load_mask_png
from labglass_is.io.options import (
    CocoWriteOptions,
    LabelmeWriteOptions,
    MaskPngReadOptions,
    ViaReadOptions,
    YoloSegWriteOptions,
)
from labglass_is.label_map import IGNORE_ALL_ID, apply_categories
from labglass_is.masks import mask_box_xyxy
from labglass_is.predictions import InstancePredictions
from labglass_is.taxonomy import default_taxonomy

LM = ("labelme_instance_seg", "data_annotated")


def _doc(ds: Dataset) -> dict:
    """Everything a dataset serialises to, plus where its images were found."""
    return {
        "coco": json.loads(json.dumps(dataset_to_coco(ds))),
        "source_images": [img.source_image for img in ds.images],
        "embedded": [img.image_bytes is not None for img in ds.images],
    }


# --------------------------------------------------------------------------- the entry points


@pytest.mark.parametrize(
    ("fmt", "parts", "direct", "options"),
    [
        ("labelme", LM, lambda p: load_labelme(p), None),
        (
            "coco",
            ("coco_val2014_100", "instances_val2014_100.json"),
            lambda p: load_coco(p),
            None,
        ),
        (
            "mask_png",
            ("cleargrasp_real_d435",),
            lambda p: load_mask_png(p, label="bottle", min_area=50, connectivity=4),
            MaskPngReadOptions(label="bottle", min_area=50, connectivity=4),
        ),
        (
            "voc",  # an alias of mask_png, in the VOC layout
            ("labelme_instance_seg", "reference_voc"),
            lambda p: load_mask_png(p),
            None,
        ),
    ],
)
def test_read_dataset_equals_the_format_reader_on_real_files(fmt, parts, direct, options) -> None:
    src = fixture_path(*parts)
    ds, notes = read_dataset(fmt, src, options)
    want, want_notes = direct(src)
    assert len(ds.images) > 0 and ds.num_instances > 0
    assert _doc(ds) == _doc(want)
    assert notes == want_notes


def test_detected_format_and_str_paths(tmp_path) -> None:
    src = fixture_path(*LM)
    ds, _ = read_dataset(None, str(src))
    assert ds.info["source_format"] == "labelme" and len(ds.images) == 3
    rep = write_dataset("yolo-seg", ds, str(tmp_path / "y"), YoloSegWriteOptions(image_root=None))
    assert (tmp_path / "y" / "data.yaml") in rep.paths
    assert rep.images == {"copied": 3}  # the LabelMe reader located the images


def test_readers_return_the_sources_own_labels() -> None:
    ds, _ = read_dataset("labelme", fixture_path(*LM))
    # VOC class names as the files spell them, in first-seen order: no glassware mapping
    assert "person" in ds.taxonomy.names and not set(ds.taxonomy.names) & set(
        default_taxonomy().names
    )
    # the __ignore__ region stays class-agnostic until apply_categories expands it
    assert any(i.category_id == IGNORE_ALL_ID for _, i in ds.iter_instances())
    mapped, rep = apply_categories(ds, keep_categories=True)
    assert rep.ignore_regions >= 1
    # each region stays one class-agnostic instance after mapping, counted once everywhere
    regions = [i for _, i in mapped.iter_instances() if i.category_id == IGNORE_ALL_ID]
    assert len(regions) == rep.ignore_regions == mapped.counts()["ignore_regions"]
    assert all(i.ignore and i.iscrowd for i in regions)


def test_unknown_and_one_way_formats() -> None:
    with pytest.raises(LabglassError, match="unknown format 'pascal'; known: coco, labelme"):
        read_dataset("pascal", "x")
    with pytest.raises(LabglassError, match="unknown format"):
        write_dataset("pascal", Dataset([], default_taxonomy()), "x")
    with pytest.raises(LabglassError, match="'via' cannot be written; formats that can: coco"):
        write_dataset("via", Dataset([], default_taxonomy()), "x")


def test_wrong_options_type_is_refused_before_anything_is_opened(tmp_path) -> None:
    missing = tmp_path / "not_there.json"
    with pytest.raises(LabglassError, match="'via' takes ViaReadOptions to read, got Mask"):
        read_dataset("via", missing, MaskPngReadOptions())
    with pytest.raises(LabglassError, match="'coco' takes CocoReadOptions to read, got dict"):
        read_dataset("coco", missing, {"images_dir": tmp_path})  # type: ignore[arg-type]
    ds = Dataset([], default_taxonomy())
    with pytest.raises(LabglassError, match="takes LabelmeWriteOptions to write, got CocoWrite"):
        write_dataset("labelme", ds, tmp_path / "out", CocoWriteOptions(indent=2))
    with pytest.raises(LabglassError, match="takes YoloSegWriteOptions to write, got ViaRead"):
        write_dataset("yolo", ds, tmp_path / "out", ViaReadOptions())
    assert not (tmp_path / "out").exists()


def test_convert_refuses_the_wrong_options_before_reading(tmp_path) -> None:
    src = fixture_path(*LM)
    with pytest.raises(LabglassError, match="takes CocoWriteOptions to write, got LabelmeWrite"):
        convert(src, tmp_path / "a.json", "labelme", "coco", write_options=LabelmeWriteOptions())
    with pytest.raises(LabglassError, match="takes LabelmeReadOptions to read, got ViaRead"):
        convert(src, tmp_path / "a.json", None, "coco", read_options=ViaReadOptions())
    assert not (tmp_path / "a.json").exists()


def test_every_option_is_a_keyword_of_its_reader_or_writer() -> None:
    # read_dataset passes option fields as keywords: a renamed keyword must fail here
    for spec in FORMATS.values():
        for fn, cls in ((spec.reader, spec.read_options), (spec.writer, spec.write_options)):
            if fn is None:
                assert cls is None
                continue
            params = inspect.signature(fn).parameters
            for f in dataclasses.fields(cls):
                assert f.name in params, (spec.name, cls.__name__, f.name)
                assert params[f.name].kind is inspect.Parameter.KEYWORD_ONLY
                assert params[f.name].default == f.default, (spec.name, f.name)


def test_options_are_frozen_and_store_paths() -> None:
    opts = MaskPngReadOptions(images_dir="imgs", class_names="c.txt")  # type: ignore[arg-type]
    assert opts.images_dir == Path("imgs") and opts.class_names == Path("c.txt")
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.label = "x"  # type: ignore[misc]
    assert lgio.read_dataset is read_dataset and lgio.ViaReadOptions is ViaReadOptions


def test_coco_images_dir_locates_the_images(tmp_path) -> None:
    src = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    ds, _ = read_dataset("coco", src, lgio.CocoReadOptions(images_dir=tmp_path))
    assert ds.images[0].source_image == tmp_path / ds.images[0].file_name
    plain, _ = read_dataset("coco", src)
    assert plain.images[0].source_image is None
    assert _doc(ds)["coco"] == _doc(plain)["coco"]  # nothing of it is written out


# --------------------------------------------------------------------------- run-only image fields


def _image() -> Image:
    tri = np.array([[1.0, 1.0], [9.0, 1.0], [5.0, 8.0]])
    return Image(
        id=3,
        file_name="a.png",
        width=12,
        height=10,
        instances=[
            Instance(category_id=1, polygons=[tri]),
            Instance(category_id=1, polygons=[tri, np.array([[0, 0], [1, 1], [2, 2.0]])]),
        ],
        source_image=Path("/data/a.png"),
        image_bytes=b"\x89PNG...",
    )


def test_transforms_keep_the_located_image_and_its_bytes() -> None:
    tax = default_taxonomy()
    ds = Dataset([_image()], tax)
    copies = [
        apply_categories(ds, keep_categories=True)[0].images[0],
        ds.subset([3]).images[0],
        sanitize(apply_categories(ds, keep_categories=True)[0])[0].images[0],
        dataclasses.replace(ds.images[0], instances=[]),
    ]
    for img in copies:
        assert img.source_image == Path("/data/a.png")
        assert img.image_bytes == b"\x89PNG..."
    # sanitize did drop the collinear part: the copy is a real transform, not the same object
    assert len(copies[2].instances[1].polygons) == 1


def test_run_only_fields_stay_out_of_equality_repr_and_outputs() -> None:
    a = dataclasses.replace(_image(), instances=[])  # numpy polygons have no plain ==
    assert a == dataclasses.replace(a, source_image=None, image_bytes=None)
    assert "source_image" not in repr(a) and "PNG" not in repr(a)
    doc = json.dumps(dataset_to_coco(Dataset([a], default_taxonomy())))
    assert "/data/a.png" not in doc and "source_image" not in doc and "image_bytes" not in doc


# --------------------------------------------------------------------------- boxes from masks


def test_one_box_computation_two_stated_conventions() -> None:
    m = np.zeros((7, 10), dtype=bool)
    m[2:5, 3:9] = True  # rows 2..4, columns 3..8
    assert masks.mask_pixel_bounds(m) == (3, 2, 8, 4)
    assert masks.mask_box_xyxy(m).tolist() == [3.0, 2.0, 9.0, 5.0]  # pixel edges
    assert mask_box_xyxy(m).tolist() == [3.0, 2.0, 9.0, 5.0]
    assert mask_box(m).tolist() == [3.0, 2.0, 8.0, 4.0]  # the authors' inclusive indices
    assert mask_box_centre(m).tolist() == [5.5, 3.0]
    # the predictions' box and COCO's bbox of the same pixels agree on the width and height
    x0, y0, x1, y1 = InstancePredictions.from_masks(m[None], [0.9], [1]).boxes[0]
    assert [x0, y0, x1 - x0, y1 - y0] == masks.rle_bbox(masks.mask_to_rle(m))
    empty = np.zeros((4, 4), dtype=np.uint8)
    assert masks.mask_pixel_bounds(empty) is None
    assert masks.mask_box_xyxy(empty).tolist() == [0.0, 0.0, 0.0, 0.0]
    with pytest.raises(LabglassError, match="empty"):
        mask_box(empty)


def test_mask_shapes_crop_exactly_the_pixels(tmp_path) -> None:
    bitmap = np.zeros((20, 30), dtype=np.uint8)
    bitmap[4:9, 10:13] = 1
    bitmap[8, 20] = 1  # a second part: the crop spans both
    img = Image(
        id=1,
        file_name="a.png",
        width=30,
        height=20,
        instances=[Instance(category_id=1, rle=masks.mask_to_rle(bitmap))],
    )
    ds = Dataset([img], default_taxonomy())
    write_dataset("labelme", ds, tmp_path / "lm")
    shape = json.loads((tmp_path / "lm" / "a.json").read_text())["shapes"][0]
    assert shape["points"] == [[10.0, 4.0], [20.0, 8.0]]
    write_dataset("cvat", ds, tmp_path / "c.xml")
    xml = (tmp_path / "c.xml").read_text()
    assert 'left="10" top="4" width="11" height="5"' in xml
    for fmt, path in (("labelme", tmp_path / "lm"), ("cvat", tmp_path / "c.xml")):
        back, _ = read_dataset(fmt, path)
        assert np.array_equal(back.images[0].instances[0].mask(20, 30), bitmap), fmt
