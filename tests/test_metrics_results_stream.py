"""The streamed results reader: equal to parsing the whole file, hostile files refused in one
line, batch RLE checks equal to one-by-one checks, and memory that does not grow with the file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is import masks as mask_ops
from labglass_is.errors import LabglassError
from labglass_is.masks import rle_counts_problem
from labglass_is.metrics.results import GtIndex, load_results, validate_results
from labglass_is.metrics.rle_check import rle_counts_ok
from tests.conftest import ROOT, fixture_path

GT = GtIndex({1: (30, 40), 2: (30, 40), 3: (10, 20)}, frozenset({1, 5}))


def rle(h: int = 30, w: int = 40, y0: int = 5, x0: int = 5) -> dict:
    m = np.zeros((h, w), np.uint8)
    m[y0 : y0 + 8, x0 : x0 + 10] = 1
    return mask_ops.mask_to_rle(m)


def generated(n: int, seed: int = 0) -> list[dict]:
    """Masks, polygons, uncompressed RLE, bboxes and some duplicates, in one array."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        img = int(rng.integers(1, 4))
        h, w = GT.sizes[img]
        e = {"image_id": img, "category_id": int(rng.choice([1, 5])), "score": float(rng.random())}
        kind = k % 5
        if kind == 0:
            e["segmentation"] = rle(h, w, int(rng.integers(0, 2)), int(rng.integers(0, 5)))
        elif kind == 1:
            e["segmentation"] = [[1, 1, 8, 1, 8, 7, 1, 7]]
        elif kind == 2:
            e["segmentation"] = {"size": [h, w], "counts": [3, 5, h * w - 8]}
        elif kind == 3:
            e["segmentation"] = rle(h, w)
            e["bbox"] = [5.0, 5.0, 10.0, 8.0]
        else:
            e = dict(out[-2]) if out else e  # an exact duplicate
        out.append(e)
    return out


def test_fixture_streamed_equals_whole_file() -> None:
    gt = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    path = fixture_path("coco_val2014_100", "instances_val2014_fakesegm100_results.json")
    streamed = load_results(path, gt, chunk_size=1000)
    whole = load_results(json.loads(path.read_text()), gt)
    assert streamed.entries == whole.entries and len(streamed.entries) == 734
    assert streamed.positions == whole.positions
    table = streamed.table
    assert table.counts == [e["segmentation"]["counts"] for e in whole.entries]


@pytest.mark.parametrize("chunk", [7, 100, 1 << 20])
def test_generated_file_streamed_equals_whole_file(tmp_path: Path, chunk: int) -> None:
    entries = generated(400)
    p = tmp_path / "r.json"
    p.write_text(json.dumps(entries, indent=1))
    streamed = validate_results(p, GT, chunk_size=chunk)
    whole = validate_results(json.loads(p.read_text()), GT)
    assert streamed.entries == whole.entries
    assert [f.to_dict() for f in streamed.findings] == [f.to_dict() for f in whole.findings]
    assert streamed.finding_counts == whole.finding_counts
    assert streamed.finding_counts["error:duplicate"] == 80


def _one_line_error(path: Path, gt=GT) -> str:
    with pytest.raises(LabglassError) as exc:
        load_results(path, gt)
    text = str(exc.value)
    assert "\n" not in text and str(path) in text
    return text


HOSTILE = {
    "nan_score": (
        '[{"image_id": 1, "category_id": 1, "score": NaN, "bbox": [0, 0, 1, 1]}]',
        "results[0]",
        "bad_score",
    ),
    "infinite_box": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, "bbox": [0, Infinity, 1, 1]}]',
        "results[0]",
        "bad_bbox",
    ),
    "string_score": (
        '[{"image_id": 1, "category_id": 1, "score": "0.9", "bbox": [0, 0, 1, 1]}]',
        "results[0]",
        "bad_score",
    ),
    "string_coordinates": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, '
        '"segmentation": [["1", "2", "3", "4", "5", "6"]]}]',
        "results[0]",
        "bad_polygon",
    ),
    "huge_integer_score": (
        '[{"image_id": 1, "category_id": 1, "score": 1' + "0" * 400 + ', "bbox": [0, 0, 1, 1]}]',
        "results[0]",
        "bad_score",
    ),
    "huge_integer_box": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1' + "0" * 400 + ", 1]}]",
        "results[0]",
        "bad_bbox",
    ),
    "far_polygon": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, '
        '"segmentation": [[0, 0, 1e300, 0, 5, 5]]}]',
        "results[0]",
        "bad_polygon",
    ),
    "garbage_rle": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, '
        '"segmentation": {"size": [30, 40], "counts": "\\u00e9\\u0001zz"}}]',
        "results[0]",
        "undecodable_rle",
    ),
    "unknown_image": (
        '[{"image_id": 99, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]}]',
        "results[0] image_id 99",
        "unknown_image_id",
    ),
    "unknown_category": (
        '[{"image_id": 1, "category_id": 7, "score": 0.5, "bbox": [0,0,1,1]}]',
        "results[0] image_id 1 category_id 7",
        "unknown_category_id",
    ),
    "deep_nesting": ("[" + "[" * 100_000 + "]" * 100_000 + "]", "results[0]", "nested"),
    "truncated": (
        '[{"image_id": 1, "category_id": 1, "score": 0.5, "bbox": [0, 0,',
        "results[0]",
        "truncated",
    ),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_records_are_refused_in_one_line(tmp_path: Path, name: str) -> None:
    text, record, what = HOSTILE[name]
    p = tmp_path / f"{name}.json"
    p.write_text(text)
    message = _one_line_error(p)
    assert record in message and what in message, message


def test_latin1_bytes_name_the_element(tmp_path: Path) -> None:
    good = json.dumps({"image_id": 1, "category_id": 1, "score": 0.5, "bbox": [0, 0, 1, 1]})
    p = tmp_path / "latin1.json"
    p.write_bytes(f"[{good}, ".encode() + '{"note": "b\xe9cher"}]'.encode("latin-1"))
    message = _one_line_error(p)
    assert "not UTF-8" in message and "0xe9" in message and "results[1]" in message


def test_a_folder_and_a_missing_file(tmp_path: Path) -> None:
    assert "folder" in _one_line_error(tmp_path)
    assert "not found" in _one_line_error(tmp_path / "none.json")


def test_own_rle_size_is_bounded(tmp_path: Path) -> None:
    """Without a GT the RLE's own size is decoded later: an absurd one is refused first."""
    e = {"image_id": 1, "category_id": 1, "score": 0.5}
    e["segmentation"] = {"size": [100_000, 100_000], "counts": "0"}
    v = validate_results([e], None)
    assert [f.code for f in v.errors] == ["undecodable_rle"] and "exceeds" in v.errors[0].message


alphabet = st.text(st.sampled_from([chr(c) for c in range(40, 116)] + ["é"]), max_size=12)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 12), st.integers(1, 12), st.booleans(), alphabet),
        min_size=1,
        max_size=12,
    )
)
def test_batch_rle_check_equals_one_by_one(items) -> None:
    counts, pixels = [], []
    for h, w, real, junk in items:
        if real:
            rng = np.random.default_rng(h * 100 + w)
            junk = mask_ops.mask_to_rle((rng.random((h, w)) < 0.4).astype(np.uint8))["counts"]
        counts.append(junk)
        pixels.append(h * w)
    fast = rle_counts_ok(counts, pixels)
    slow = [rle_counts_problem(c, p, 1) is None for c, p in zip(counts, pixels)]
    assert fast.tolist() == slow


_SCALE_SCRIPT = """
import json, resource, sys, time
from labglass_is.metrics.results import GtIndex, validate_results
path, mode = sys.argv[1], sys.argv[2]
gt = GtIndex({i: (30, 40) for i in range(1, 201)}, frozenset({1}))
vm = int([l for l in open('/proc/self/status') if l.startswith('VmSize')][0].split()[1]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + 160 * 2**20, resource.RLIM_INFINITY))
t0 = time.perf_counter()
try:
    if mode == 'whole':
        n = len(validate_results(json.loads(open(path).read()), gt).table)
    else:
        n = len(validate_results(path, gt).table)
except MemoryError:
    print('memory'); sys.exit(3)
print(n, time.perf_counter() - t0)
"""


def test_twenty_thousand_predictions_stream_in_bounded_memory(tmp_path: Path) -> None:
    """20,000 predictions, each padded with a 4 KB field (an 85 MB file): the streamed reader
    stays within 160 MB of address space beyond the interpreter's; reading the file whole
    (the regression this guards against) does not."""
    m = np.zeros((30, 40), np.uint8)
    m[3:9, 4:12] = 1
    counts = mask_ops.mask_to_rle(m)["counts"]
    pad = "x" * 4096
    p = tmp_path / "big.json"
    with p.open("w") as fh:
        fh.write("[")
        for k in range(20_000):
            e = {
                "image_id": k % 200 + 1,
                "category_id": 1,
                "score": round((k % 997) / 997, 6),
                "segmentation": {"size": [30, 40], "counts": counts},
                "note": pad,
            }
            fh.write(("," if k else "") + json.dumps(e))
        fh.write("]")
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def run(mode: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-c", _SCALE_SCRIPT, str(p), mode]
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)

    t0 = time.perf_counter()
    streamed = run("stream")
    assert streamed.returncode == 0, streamed.stdout + streamed.stderr[-2000:]
    n, seconds = streamed.stdout.split()
    # (image, score) pairs repeat only every 199,400 entries: no duplicates
    assert int(n) == 20_000
    assert float(seconds) < 30 and time.perf_counter() - t0 < 60
    whole = run("whole")
    assert whole.returncode != 0  # the cap is tight enough to catch whole-file reading
