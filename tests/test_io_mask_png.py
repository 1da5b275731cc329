"""Mask PNG reader: ClearGrasp binary masks and labelme's VOC instance/class rasters."""

from __future__ import annotations

import numpy as np
from conftest import fixture_path
from PIL import Image as PILImage

from labglass_is import masks
from labglass_is.io.labelme import load_labelme
from labglass_is.io.mask_png import load_mask_png
from labglass_is.label_map import apply_categories, load_categories


def test_cleargrasp_components_are_instances() -> None:
    root = fixture_path("cleargrasp_real_d435")
    ds, _ = apply_categories(
        load_mask_png(root, label="transparent_object")[0], keep_categories=True
    )
    assert ds.taxonomy.names == ["transparent_object"]
    counts = {img.file_name: len(img.instances) for img in ds.images}
    # frame 80 has 4 bottles (fixture README); the others counted from their masks
    assert counts == {
        "000000080-transparent-rgb-img.jpg": 4,
        "000000123-transparent-rgb-img.jpg": 3,
        "000000130-transparent-rgb-img.jpg": 2,
        "000000153-transparent-rgb-img.jpg": 2,
    }
    for img in ds.images:
        assert (img.width, img.height) == (1280, 720)
        raw = np.array(PILImage.open(root / img.provenance.source_file)) > 0
        union = np.zeros_like(raw)
        for inst in img.instances:
            m = inst.mask(img.height, img.width).astype(bool)
            assert not (union & m).any()  # components are disjoint
            union |= m
        assert np.array_equal(union, raw)  # and cover the mask exactly


def test_min_area_and_connectivity(tmp_path) -> None:
    m = np.zeros((20, 20), dtype=np.uint8)
    m[2:6, 2:6] = 255
    m[6, 6] = 255  # touches the square diagonally only
    m[15, 15] = 255  # an isolated speck
    PILImage.fromarray(m).save(tmp_path / "a-mask.png")
    PILImage.new("RGB", (20, 20)).save(tmp_path / "a-rgb.jpg")
    ds8, _ = load_mask_png(tmp_path)
    ds4, _ = load_mask_png(tmp_path, connectivity=4)
    big, notes = load_mask_png(tmp_path, min_area=2)
    assert len(ds8.images[0].instances) == 2
    assert len(ds4.images[0].instances) == 3
    assert len(big.images[0].instances) == 1 and notes["small_components_dropped"] == 1
    assert ds8.images[0].file_name == "a-rgb.jpg"


def test_voc_rasters_agree_with_labelme_polygons() -> None:
    """labelme's VOC rasters vs its polygons: same instances, classes, and labelme-fat masks."""
    root = fixture_path("labelme_instance_seg")
    ds, _ = apply_categories(load_mask_png(root / "reference_voc")[0], keep_categories=True)
    tax = load_categories(root / "reference_voc" / "class_names.txt")
    polys, _ = apply_categories(load_labelme(root / "data_annotated")[0], tax)
    by_stem = {img.file_name.rsplit(".", 1)[0]: img for img in polys.images}
    n = 0
    for img in ds.images:
        other = by_stem[img.provenance.source_file.split("/")[-1].rsplit(".", 1)[0]]
        rast = [i for i in img.instances if not i.ignore]
        poly = [i for i in other.instances if not i.ignore]
        assert len(rast) == len(poly)
        for r in rast:
            name = ds.taxonomy.by_id(r.category_id).name
            # best polygon instance of the same class; VOC rasters are occlusion-resolved
            cands = [p for p in poly if tax.by_id(p.category_id).name == name]
            best = max(masks.rle_iou(r.rle, p.to_rle(img.height, img.width)) for p in cands)
            assert best > 0.9
            n += 1
        # the void colour became an ignore region exactly where labelme had an __ignore__ shape
        assert any(i.ignore for i in img.instances) == any(i.ignore for i in other.instances)
    assert n == 12
