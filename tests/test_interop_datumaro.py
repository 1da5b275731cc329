"""Our CVAT XML and COCO JSON as another real client reads them: Datumaro's importers.

Optional: skipped unless Datumaro is installed (``pip install -e ".[interop]"``). Each check
counts what Datumaro finds (items, and instances: the shapes of one CVAT group or the parts of
one COCO annotation are one instance) against what we wrote, on the real fixtures: the
LabelMe example (polygons, multi-part instances, ignore regions) and the ClearGrasp masks (RLE
instances, so CVAT ``<mask>`` elements).
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from labglass_is.conversion import convert
from labglass_is.io.formats import read_dataset, write_dataset
from tests.conftest import fixture_path

pytest.importorskip("datumaro", reason="Datumaro is not installed (pip install -e '.[interop]')")

from datumaro.components.annotation import AnnotationType  # noqa: E402
from datumaro.components.dataset import Dataset as DmDataset  # noqa: E402

LABELME = ("labelme_instance_seg", "data_annotated")
CLEARGRASP = ("cleargrasp_real_d435",)
_SHAPES = (AnnotationType.polygon, AnnotationType.mask, AnnotationType.bbox)


def _copy_images(src: Path, dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for p in sorted(src.glob("*.jpg")):
        shutil.copy(p, dst / p.name)


def _dm_instances(item) -> list[tuple[int, int | None]]:
    """(label, group) per instance: grouped shapes count once, as in CVAT."""
    seen: dict[tuple, tuple[int, int | None]] = {}
    for k, a in enumerate(a for a in item.annotations if a.type in _SHAPES):
        key = ("g", a.label, a.group) if a.group else ("s", k)
        seen.setdefault(key, (a.label, a.group))
    return list(seen.values())


def _ours_per_image(path: Path) -> dict[str, Counter]:
    """Label names per image stem, as our own reader reads the written CVAT file back."""
    ds, _ = read_dataset("cvat", path)
    names = {c.id: c.name for c in ds.taxonomy}
    return {
        Path(im.file_name).stem: Counter(
            names.get(i.category_id, "__ignore__") for i in im.instances
        )
        for im in ds.images
    }


def _dm_per_item(dm: DmDataset) -> dict[str, Counter]:
    labels = dm.categories()[AnnotationType.label]
    return {it.id: Counter(labels[lab].name for lab, _ in _dm_instances(it)) for it in dm}


@pytest.mark.parametrize("fixture, fmt", [(LABELME, "labelme"), (CLEARGRASP, "mask_png")])
def test_datumaro_reads_every_item_and_instance_of_our_cvat(tmp_path, fixture, fmt) -> None:
    src = fixture_path(*fixture)
    out = tmp_path / "cvat"
    rep = convert(src, out, fmt, "cvat", keep_categories=True)
    _copy_images(src, out / "images")  # CVAT's "with images" export: annotations.xml + images/
    dm = DmDataset.import_from(str(out), "cvat")
    assert len(dm) == rep.images
    ours = _ours_per_image(out / "annotations.xml")
    assert _dm_per_item(dm) == ours
    assert sum(sum(c.values()) for c in ours.values()) == rep.instances + rep.ignore_regions


def test_datumaro_decodes_our_cvat_masks_pixel_for_pixel(tmp_path) -> None:
    src = fixture_path(*CLEARGRASP)
    out = tmp_path / "cvat"
    convert(src, out, "mask_png", "cvat", keep_categories=True)
    _copy_images(src, out / "images")
    ours, _ = read_dataset("cvat", out)
    dm = {it.id: it for it in DmDataset.import_from(str(out), "cvat")}
    n = 0
    for img in ours.images:
        theirs = [
            a for a in dm[Path(img.file_name).stem].annotations if a.type == AnnotationType.mask
        ]
        assert len(theirs) == len(img.instances)
        for inst, a in zip(img.instances, theirs):
            assert np.array_equal(inst.mask(img.height, img.width), a.image.astype(np.uint8))
            n += 1
    assert n >= 4


@pytest.mark.parametrize(
    "subsets, expect",
    [
        (["train", "val", "train"], ["train", "val", "train"]),
        # images on CVAT's "default" subset: a task export, which Datumaro names by the file
        # (it read 0 items when such images carried subset="default" under a <task>)
        (["default"] * 3, ["annotations"] * 3),
    ],
)
def test_datumaro_reads_our_images_by_subset(tmp_path, subsets, expect) -> None:
    src = fixture_path(*LABELME)
    ds, _ = read_dataset("labelme", src)
    for img, subset in zip(ds.images, subsets):
        img.attributes["subset"] = subset
    out = tmp_path / "cvat"
    write_dataset("cvat", ds, out)
    _copy_images(src, out / "images")
    dm = DmDataset.import_from(str(out), "cvat")
    assert sorted((it.id, it.subset) for it in dm) == sorted(
        (Path(im.file_name).stem, e) for im, e in zip(ds.images, expect)
    )
    assert _dm_per_item(dm) == _ours_per_image(out / "annotations.xml")


def test_short_cvat_masks_agree_with_datumaro_where_it_decodes_them(tmp_path) -> None:
    """Datumaro hands a short RLE to pycocotools, which decodes the runs and leaves the rest of
    the box unset (a 2 was seen there): where the runs reach, the two masks agree; past them
    ours is background, as in CVAT's own decoder."""
    from PIL import Image as PILImage

    from labglass_is.io.cvat import cvat_rle_encode
    from tests.test_io_cvat_via import CVAT_EXPORT

    crop = np.zeros((4, 5), dtype=np.uint8)
    crop[0, 1:4] = 1
    crop[1, :] = 1
    crop[2, 2] = 1
    runs = cvat_rle_encode(crop)[:-1]  # the trailing background run left out, as CVAT does
    xml = CVAT_EXPORT.replace("{rle}", ", ".join(map(str, runs)))
    (tmp_path / "annotations.xml").write_text(xml)
    (tmp_path / "images").mkdir()
    PILImage.new("RGB", (20, 10)).save(tmp_path / "images" / "a.jpg")
    ours, notes = read_dataset("cvat", tmp_path)
    assert notes["short_masks_padded"] == 1
    (item,) = DmDataset.import_from(str(tmp_path), "cvat")
    (mask,) = [a for a in item.annotations if a.type == AnnotationType.mask]
    covered = sum(runs)
    box_ours = ours.images[0].instances[0].mask(10, 20)[2:6, 3:8].reshape(-1)
    box_theirs = mask.image[2:6, 3:8].reshape(-1)
    assert np.array_equal(box_ours[:covered], box_theirs[:covered])
    assert not box_ours[covered:].any()


def test_datumaro_reads_every_annotation_of_our_coco(tmp_path) -> None:
    src = fixture_path(*LABELME)
    # Datumaro's COCO layout: annotations/instances_<subset>.json, images/<subset>/
    path = tmp_path / "annotations" / "instances_default.json"
    convert(src, path, "labelme", "coco", keep_categories=True)
    _copy_images(src, tmp_path / "images" / "default")
    doc = json.loads(path.read_text())
    dm = DmDataset.import_from(str(tmp_path), "coco_instances")
    assert len(dm) == len(doc["images"])
    ids: dict[int, bool] = {}
    for it in dm:
        for a in it.annotations:
            if a.type in _SHAPES:
                ids.setdefault(a.id, bool(a.attributes.get("is_crowd")))
    assert sorted(ids) == sorted(a["id"] for a in doc["annotations"])
    assert sum(ids.values()) == sum(bool(a["iscrowd"]) for a in doc["annotations"])
    labels = dm.categories()[AnnotationType.label]
    assert [c.name for c in labels] == [c["name"] for c in doc["categories"]]
