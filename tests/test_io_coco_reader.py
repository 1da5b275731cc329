"""The COCO reader's checks on what COCO files hold in bulk: RLE strings, polygons, ids."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from labglass_is.errors import LabglassError
from labglass_is.io.coco import dataset_from_coco, read_coco

H, W = 20, 30


def _doc(segmentation) -> dict:
    return {
        "images": [{"id": 1, "file_name": "a.png", "width": W, "height": H}],
        "annotations": [{"id": 4, "image_id": 1, "category_id": 2, "segmentation": segmentation}],
        "categories": [{"id": 2, "name": "beaker"}],
    }


def test_compressed_rle_is_kept_as_it_is() -> None:
    m = np.zeros((H, W), bool)
    m[3:9, 4:20] = True
    rle = mask_ops.mask_to_rle(m)
    (inst,) = dataset_from_coco(_doc(rle)).images[0].instances
    assert inst.rle == {"size": [H, W], "counts": rle["counts"]}


@pytest.mark.parametrize(
    "segmentation, words",
    [
        ({"size": [H, W], "counts": "0"}, "RLE runs cover 0 pixels"),
        ({"size": [H, W], "counts": "\x7f"}, "undecodable RLE counts"),
        ({"size": [H, W], "counts": [5, 5]}, "uncompressed RLE counts do not cover"),
        ({"size": [H + 1, W], "counts": [(H + 1) * W]}, "disagrees with image size"),
        ([[1, 2, 3, float("nan"), 5, 6]], "not a finite number"),
        ([[1, 2, 3, "x", 5, 6]], "not a finite number"),
        ([[[1, 2], [3, 4, 5], [6], [7], [8], [9]]], "not a finite number"),  # ragged
        ([[1, 2, 3, 4]], "even number (>= 6)"),
    ],
)
def test_bad_geometry_is_named(tmp_path, segmentation, words: str) -> None:
    p = tmp_path / "gt.json"
    p.write_text(json.dumps(_doc(segmentation)))
    with pytest.raises(LabglassError, match="annotations\\[0\\] \\(id 4\\)") as exc:
        read_coco(p)
    assert words in str(exc.value)


def test_ids_must_be_integers() -> None:
    doc = _doc([[1, 1, 10, 1, 10, 10]])
    doc["annotations"][0]["image_id"] = 1.0  # an integral float is an integer
    assert dataset_from_coco(doc).images[0].instances[0].category_id == 2
    doc["annotations"][0]["category_id"] = 2.5
    with pytest.raises(LabglassError, match="category_id must be an integer, got 2.5"):
        dataset_from_coco(doc)
