"""Property-based tests (hypothesis): the mask module and every reader/writer pair."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labglass_is import masks
from labglass_is.dataset import Dataset, Image, Instance
from labglass_is.io.coco import dataset_from_coco, dataset_to_coco
from labglass_is.io.cvat import cvat_rle_decode, cvat_rle_encode, load_cvat, write_cvat
from labglass_is.io.labelme import load_labelme, write_labelme
from labglass_is.io.yolo_seg import bridge_parts, load_yolo_seg, write_yolo_seg
from labglass_is.label_map import apply_categories
from labglass_is.taxonomy import default_taxonomy

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def star_polygon(draw, w: int, h: int) -> np.ndarray:
    """A simple (star-shaped) polygon with 2-decimal vertices inside the image."""
    n = draw(st.integers(3, 12))
    cx = draw(st.floats(5, w - 5))
    cy = draw(st.floats(5, h - 5))
    rmax = min(cx, cy, w - cx, h - cy)
    angles = np.sort(
        np.array(
            draw(st.lists(st.floats(0, 2 * np.pi - 1e-3), min_size=n, max_size=n, unique=True))
        )
    )
    radii = np.array(draw(st.lists(st.floats(1.0, max(1.0, rmax)), min_size=n, max_size=n)))
    pts = np.stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)], axis=1)
    return np.round(np.clip(pts, 0, [w, h]), 2)


@st.composite
def random_mask(draw, w: int, h: int) -> np.ndarray:
    m = np.zeros((h, w), dtype=np.uint8)
    for _ in range(draw(st.integers(1, 3))):
        x0, y0 = draw(st.integers(0, w - 2)), draw(st.integers(0, h - 2))
        x1, y1 = draw(st.integers(x0 + 1, w)), draw(st.integers(y0 + 1, h))
        m[y0:y1, x0:x1] ^= 1  # xor of boxes: holes and odd shapes
    return m


@st.composite
def datasets(draw) -> Dataset:
    tax = default_taxonomy()
    images = []
    for k in range(draw(st.integers(1, 3))):
        w, h = draw(st.integers(24, 120)), draw(st.integers(24, 120))
        insts = []
        for j in range(draw(st.integers(0, 4))):
            cid = draw(st.sampled_from(tax.ids))
            kind = draw(st.sampled_from(["poly", "multi", "rle", "crowd"]))
            if kind in ("poly", "multi"):
                parts = [draw(star_polygon(w, h)) for _ in range(1 if kind == "poly" else 2)]
                insts.append(Instance(category_id=cid, polygons=parts, id=100 * k + j + 1))
            else:
                m = draw(random_mask(w, h))
                if not m.any():
                    continue
                insts.append(
                    Instance(
                        category_id=cid,
                        rle=masks.mask_to_rle(m),
                        iscrowd=kind == "crowd",
                        id=100 * k + j + 1,
                    )
                )
        images.append(Image(id=k + 1, file_name=f"img_{k}.png", width=w, height=h, instances=insts))
    return Dataset(images=images, taxonomy=tax)


def _pairs(a: Dataset, b: Dataset, *, skip_crowd: bool):
    bimg = {im.id: im for im in b.images}
    for img in a.images:
        other = bimg[img.id]
        want = [i for i in img.instances if not (skip_crowd and i.iscrowd)]
        assert len(want) == len(other.instances)
        for x, y in zip(want, other.instances):
            yield img, x, y


def _iou(img: Image, x: Instance, y: Instance) -> float:
    ax, ay = x.to_rle(img.height, img.width), y.to_rle(img.height, img.width)
    if masks.rle_area(ax) == 0 and masks.rle_area(ay) == 0:
        return 1.0
    return masks.rle_iou(ax, ay)


# ---- mask module -------------------------------------------------------------------------


@SETTINGS
@given(st.data())
def test_polygon_rle_mask_consistency(data) -> None:
    w, h = data.draw(st.integers(10, 80)), data.draw(st.integers(10, 80))
    poly = data.draw(star_polygon(w, h))
    rle = masks.polygons_to_rle([poly], h, w)
    m = masks.rle_to_mask(rle)
    assert m.shape == (h, w)
    assert masks.rle_area(rle) == int(m.sum())
    assert masks.mask_to_rle(m) == rle
    if m.any():
        x, y, bw, bh = masks.rle_bbox(rle)
        ys, xs = np.nonzero(m)
        assert (x, y, bw, bh) == (
            xs.min(),
            ys.min(),
            xs.max() - xs.min() + 1,
            ys.max() - ys.min() + 1,
        )


@SETTINGS
@given(st.data())
def test_exact_outlines_rasterise_back_to_the_same_pixels(data) -> None:
    w, h = data.draw(st.integers(8, 60)), data.draw(st.integers(8, 60))
    m = data.draw(random_mask(w, h))
    outers, holes = masks.mask_outlines_exact(m)
    # outers with holes bridged in: one even-odd polygon per outer part is exact
    back = masks.polygons_to_mask([bridge_parts(outers + holes)], h, w) if outers else m * 0
    assert np.array_equal(back, m)


@SETTINGS
@given(st.data())
def test_cvat_rle_roundtrip(data) -> None:
    w, h = data.draw(st.integers(1, 30)), data.draw(st.integers(1, 30))
    m = data.draw(st.lists(st.booleans(), min_size=w * h, max_size=w * h))
    crop = np.array(m, dtype=np.uint8).reshape(h, w)
    runs = cvat_rle_encode(crop)
    assert sum(runs) == w * h
    assert np.array_equal(cvat_rle_decode(runs, w, h), crop)


# ---- reader/writer pairs -----------------------------------------------------------------


@SETTINGS
@given(datasets())
def test_coco_pair(ds: Dataset) -> None:
    back = dataset_from_coco(dataset_to_coco(ds))
    for img, x, y in _pairs(ds, back, skip_crowd=False):
        assert x.id == y.id and x.category_id == y.category_id and x.iscrowd == y.iscrowd
        assert x.area(img.height, img.width) == y.area(img.height, img.width)
        assert _iou(img, x, y) == 1.0


@SETTINGS
@given(datasets())
def test_labelme_pair(ds: Dataset) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        write_labelme(ds, Path(tmp))
        raw, _ = load_labelme(Path(tmp))
        back, _ = apply_categories(raw, default_taxonomy())
    for img, x, y in _pairs(ds, back, skip_crowd=False):
        assert x.category_id == y.category_id and x.iscrowd == y.iscrowd and x.id == y.id
        assert _iou(img, x, y) == 1.0


@SETTINGS
@given(datasets())
def test_cvat_pair(ds: Dataset) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        write_cvat(ds, Path(tmp) / "a.xml")
        raw, _ = load_cvat(Path(tmp) / "a.xml")
        back, _ = apply_categories(raw, default_taxonomy())
    for img, x, y in _pairs(ds, back, skip_crowd=False):
        assert x.category_id == y.category_id and x.iscrowd == y.iscrowd and x.id == y.id
        assert _iou(img, x, y) == 1.0


@SETTINGS
@given(datasets())
def test_yolo_seg_pair(ds: Dataset) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        rep = write_yolo_seg(ds, Path(tmp), labels_only=True)
        back, _ = load_yolo_seg(Path(tmp))
    n_crowd = sum(i.iscrowd for _, i in ds.iter_instances())
    assert rep.lossy["crowd_regions_dropped"] == n_crowd
    for img, x, y in _pairs(ds, back, skip_crowd=True):
        assert x.category_id == y.category_id
        # masks with holes and overlapping parts are bridged/retraced: still pixel-exact here
        # up to the rare pixel whose centre lies on a bridge corridor
        assert _iou(img, x, y) >= 0.97, (img.id, x.id)


# ---- read-only formats: generated files in the tool's layout -------------------------------


@SETTINGS
@given(st.data())
def test_mask_png_components_partition_the_mask(data) -> None:
    from PIL import Image as PILImage

    from labglass_is.io.mask_png import load_mask_png

    w, h = data.draw(st.integers(8, 50)), data.draw(st.integers(8, 50))
    m = data.draw(random_mask(w, h))
    with tempfile.TemporaryDirectory() as tmp:
        PILImage.fromarray(m * 255).save(Path(tmp) / "x-mask.png")
        ds, _ = load_mask_png(Path(tmp))
    parts = [i.mask(h, w) for i in ds.images[0].instances]
    total = np.zeros((h, w), dtype=np.int32)
    for p in parts:
        total += p
    assert np.array_equal(total > 0, m > 0) and total.max() <= 1


@SETTINGS
@given(st.data())
def test_via_polygons_read_back_exactly(data) -> None:
    import json

    from labglass_is.io.via import load_via

    w, h = data.draw(st.integers(24, 120)), data.draw(st.integers(24, 120))
    polys = [data.draw(star_polygon(w, h)) for _ in range(data.draw(st.integers(1, 4)))]
    regions = [
        {
            "shape_attributes": {
                "name": "polygon",
                "all_points_x": p[:, 0].tolist(),
                "all_points_y": p[:, 1].tolist(),
            },
            "region_attributes": {"label": f"c{k % 2}"},
        }
        for k, p in enumerate(polys)
    ]
    doc = {
        "a.png1": {
            "filename": "a.png",
            "size": 1,
            "regions": regions,
            "file_attributes": {"width": w, "height": h},
        }
    }
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "v.json").write_text(json.dumps(doc))
        ds, _ = load_via(Path(tmp) / "v.json")
    got = ds.images[0].instances
    assert len(got) == len(polys)
    for p, inst in zip(polys, got):
        np.testing.assert_array_equal(inst.polygons[0], p)
