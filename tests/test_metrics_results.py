"""Results-file validation and streamed parsing."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is import masks as mask_ops
from labglass_is.errors import LabglassError
from labglass_is.io.coco import rle_run_lengths
from labglass_is.metrics.results import (
    iter_json_array,
    load_results,
    validate_results,
)
from tests.conftest import fixture_path

GT = {
    "images": [
        {"id": 1, "file_name": "a.png", "width": 40, "height": 30},
        {"id": 2, "file_name": "b.png", "width": 40, "height": 30},
        {"id": 3, "file_name": "c.png", "width": 20, "height": 10},
    ],
    "categories": [{"id": 1, "name": "beaker"}, {"id": 5, "name": "funnel"}],
    "annotations": [],
}


def rle(h: int = 30, w: int = 40, y0: int = 5) -> dict:
    m = np.zeros((h, w), np.uint8)
    m[y0 : y0 + 8, 5:15] = 1
    return mask_ops.mask_to_rle(m)


def entry(**kw) -> dict:
    base = {"image_id": 1, "category_id": 1, "segmentation": rle(), "score": 0.5}
    base.update(kw)
    return base


def codes(v) -> list[tuple[int | None, str]]:
    return [(f.index, f.code) for f in v.errors]


def test_each_problem_is_named() -> None:
    good_rle = rle()
    results = [
        entry(),  # 0 fine
        entry(image_id=42),  # 1
        entry(category_id=3),  # 2
        entry(segmentation=rle(10, 20)),  # 3 wrong size for image 1
        entry(segmentation={"size": [30, 40], "counts": "\x01garbage"}),  # 4 bad alphabet
        entry(segmentation={"size": [30, 40], "counts": good_rle["counts"][:-2]}),  # 5 truncated
        entry(score=float("nan")),  # 6
        entry(score=1.5),  # 7
        entry(score="0.5"),  # 8
        entry(),  # 9 exact duplicate of 0
        entry(bbox=[1, 2, -3, 4]),  # 10
        "not an object",  # 11
        entry(image_id=2, segmentation=None),  # 12 no geometry
        entry(image_id=1.0, score=0.25),  # 13 fine: integral float id
        entry(segmentation=[[1, 1, 10, 1]]),  # 14 polygon too short
    ]
    v = validate_results(results, GT)
    assert codes(v) == [
        (1, "unknown_image_id"),
        (2, "unknown_category_id"),
        (3, "mask_size"),
        (4, "undecodable_rle"),
        (5, "undecodable_rle"),
        (6, "bad_score"),
        (7, "bad_score"),
        (8, "bad_score"),
        (9, "duplicate"),
        (10, "bad_bbox"),
        (11, "not_object"),
        (12, "no_geometry"),
        (14, "bad_polygon"),
    ]
    assert len(v.entries) == 2
    assert v.n_entries == len(results)
    # images 2 and 3 received nothing: one warning naming them
    (w,) = [f for f in v.warnings if f.code == "missing_images"]
    assert "2 of 3" in w.message and "image_id 2, 3" in w.message
    with pytest.raises(LabglassError) as exc:
        v.raise_for_errors()
    msg = str(exc.value)
    assert "results[1] image_id 42" in msg and "and 12 more errors" in msg


def test_rle_whose_runs_do_not_cover_the_image_is_rejected() -> None:
    # a valid encoding of a 10x20 mask, relabelled as 30x40: decoding would read past the end
    small = rle(10, 20, 0)
    v = validate_results([entry(segmentation={"size": [30, 40], "counts": small["counts"]})], GT)
    assert codes(v) == [(0, "undecodable_rle")]
    assert "cover 200 pixels" in v.errors[0].message


def test_polygons_and_uncompressed_rle_are_normalised() -> None:
    m = mask_ops.rle_to_mask(rle())
    flat = m.flatten(order="F")
    runs, cur, n = [], 0, 0
    for x in flat:
        if x != cur:
            runs.append(n)
            cur, n = x, 0
        n += 1
    runs.append(n)
    results = [
        entry(segmentation={"size": [30, 40], "counts": runs}),
        entry(segmentation=[[5, 5, 15, 5, 15, 13, 5, 13]], score=0.4),
    ]
    v = validate_results(results, GT)
    assert not v.errors
    assert all(isinstance(e["segmentation"]["counts"], str) for e in v.entries)
    assert v.entries[0]["segmentation"]["counts"] == rle()["counts"]
    assert mask_ops.rle_area(v.entries[1]["segmentation"]) > 0


def test_box_only_and_mixed_files() -> None:
    boxes = [{"image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4], "score": 0.3}]
    v = validate_results(boxes, GT)
    assert not v.errors and not v.has_masks
    v = validate_results(boxes + [entry()], GT)
    assert [f.code for f in v.errors] == ["mixed_kinds"]


def test_too_many_detections_warns() -> None:
    res = [
        entry(segmentation=rle(y0=y % 20), score=(k + 1) / 200) for k, y in enumerate(range(120))
    ]
    v = validate_results(res, GT)
    assert not v.errors
    assert any(f.code == "too_many_detections" and f.image_id == 1 for f in v.warnings)


def test_findings_are_capped_but_counted() -> None:
    res = [entry(image_id=100 + k) for k in range(50)]
    v = validate_results(res, GT, max_findings_per_code=5)
    assert len(v.errors) == 5 and v.finding_counts["error:unknown_image_id"] == 50


def test_official_fixture_validates(tmp_path) -> None:
    gt = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    path = fixture_path("coco_val2014_100", "instances_val2014_fakesegm100_results.json")
    v = load_results(path, gt, chunk_size=4096)  # many chunk boundaries inside entries
    assert len(v.entries) == 734 and not v.errors
    assert [f.code for f in v.warnings] == ["missing_images"]
    assert v.entries == load_results(json.loads(path.read_text()), gt).entries


def test_nan_literal_in_file(tmp_path) -> None:
    p = tmp_path / "r.json"
    p.write_text('[{"image_id": 1, "category_id": 1, "score": NaN, "bbox": [0, 0, 1, 1]}]')
    v = validate_results(p, GT)
    assert codes(v) == [(0, "bad_score")]
    assert v.source == str(p)


@pytest.mark.parametrize(
    "text,what",
    [
        ('{"a": 1}', "expected '['"),
        ("[1, 2", "unterminated"),
        ('[{"a": 1} {"b": 2}]', "expected ','"),
        ("[1, 2] x", "trailing"),
        ('[{"a": ]', "invalid or truncated"),
        ("", "expected '['"),
    ],
)
def test_stream_parser_errors(tmp_path, text: str, what: str) -> None:
    p = tmp_path / "r.json"
    p.write_text(text)
    with pytest.raises(LabglassError, match=re.escape(what)):
        list(iter_json_array(p, chunk_size=3))


def test_missing_file(tmp_path) -> None:
    with pytest.raises(LabglassError, match="not found"):
        list(iter_json_array(tmp_path / "none.json"))


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**12), 10**12)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=4), children, max_size=3)
    ),
    max_leaves=8,
)


@settings(max_examples=60, deadline=None)
@given(st.lists(json_values, max_size=8), st.integers(1, 9), st.sampled_from([None, 0, 2]))
def test_stream_parser_equals_json_loads(tmp_path_factory, values, chunk, indent) -> None:
    p = tmp_path_factory.mktemp("s") / "r.json"
    p.write_text(json.dumps(values, indent=indent))
    assert list(iter_json_array(p, chunk_size=chunk)) == json.loads(p.read_text())


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.integers(1, 30), st.floats(0, 1), st.integers(0, 2**31))
def test_run_lengths_match_the_mask(h, w, density, seed) -> None:
    m = (np.random.default_rng(seed).random((h, w)) < density).astype(np.uint8)
    runs = rle_run_lengths(mask_ops.mask_to_rle(m)["counts"])
    flat = m.flatten(order="F")
    assert runs.sum() == h * w
    # the runs alternate 0s and 1s, starting with 0s
    rebuilt = np.repeat(np.arange(len(runs)) % 2, runs).astype(np.uint8)
    assert (rebuilt == flat).all()
