"""`labglass bench run` end to end on a tiny split: record, resume, bad results files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from labglass_is import masks as mask_ops
from labglass_is.bench.records import read_record
from labglass_is.bench.runner import BenchRun, partial_path_for, predict_split, run_benchmark
from labglass_is.bench.tiny import make_tiny_split, shifted_results
from labglass_is.errors import LabglassError
from labglass_is.io.coco import read_coco
from labglass_is.predictions import InstancePredictions


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    gt, images = make_tiny_split(d, n_images=4, seed=3)
    return gt, images


def _results_from_gt(gt, shift: int = 1, score: float = 0.9) -> list[dict]:
    return shifted_results(gt, shift=shift, score=score)


def _run_shifted(run_cli, split, tmp_path, store_gt: Path) -> tuple[int, str, str, Path]:
    """``bench run`` of the GT shifted by 1 px as COCO results, into a board under tmp_path."""
    gt, images = split
    res = tmp_path / "res.json"
    res.write_text(json.dumps(_results_from_gt(gt)))
    out = tmp_path / "lb" / "results" / "shifted.json"
    code, stdout, err = run_cli(
        "bench", "run", "--adapter", "coco-results", "--weights", res, "--data", gt,
        "--images", images, "--out", out, "--store-gt", store_gt,
    )  # fmt: skip
    return code, stdout, err, out


def test_coco_results_end_to_end_record(split, tmp_path, run_cli):
    code, stdout, err, out = _run_shifted(
        run_cli, split, tmp_path, tmp_path / "lb" / "data" / "gt.json"
    )
    assert code == 0, err
    rec = read_record(out)
    assert rec["headline"]["BF"] == pytest.approx(100.0)  # 1 px shift is within θ = 2 px
    assert 0 < rec["headline"]["mAP75"] <= 100 and rec["headline"]["mAP50"] == pytest.approx(100.0)
    # the record's headline is the evaluator's, under the same names
    assert rec["headline"] == rec["metrics"]["headline_percent"]
    assert rec["data"]["gt"] == "../data/gt.json" and rec["predictions"]["n"] == 10
    assert rec["timing"]["end_to_end_ms"] is None  # precomputed: nothing to time
    assert "--store-gt" in rec["command"] and "coco-results" in rec["command"]
    assert not partial_path_for(out).exists()
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code == 0 and "all 1 records reproduce" in stdout


def test_a_gt_stored_compressed_verifies(split, tmp_path, run_cli) -> None:
    """``--store-gt NAME.json.gz`` keeps a board's GT small; verify reads it as the plain file
    (its sha256 is the plain JSON's) and fails when it changes."""
    import gzip

    gt, _ = split
    stored = tmp_path / "lb" / "data" / "gt.json.gz"
    code, _, err, out = _run_shifted(run_cli, split, tmp_path, stored)
    assert code == 0, err
    assert read_record(out)["data"]["gt"] == "../data/gt.json.gz"
    assert gzip.decompress(stored.read_bytes()) == Path(gt).read_bytes()
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code == 0 and "all 1 records reproduce" in stdout
    doc = json.loads(Path(gt).read_text())
    doc["annotations"][0]["iscrowd"] = 1
    stored.write_bytes(gzip.compress(json.dumps(doc).encode()))
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code != 0 and "changed" in stdout


def test_large_predictions_are_packed_and_still_verify(split, tmp_path, run_cli) -> None:
    """A board is committed: :func:`pack_predictions` stores a large prediction file as .gz
    (record names it, sha256 stays the plain JSON's); verify reads it and catches a change."""
    import gzip

    from labglass_is.bench.records import LoadedRecord, pack_predictions

    code, _, err, out = _run_shifted(run_cli, split, tmp_path, tmp_path / "lb" / "data" / "gt.json")
    assert code == 0, err
    plain = out.with_name("shifted.predictions.json")
    size = plain.stat().st_size
    assert pack_predictions(out, min_bytes=size) is None  # small enough: left as it is
    packed = pack_predictions(out, min_bytes=size - 1)
    assert packed == plain.with_name(plain.name + ".gz") and not plain.exists()
    rec = read_record(out)
    assert rec["predictions"]["path"] == "shifted.predictions.json.gz"
    assert LoadedRecord(out, rec).predictions_path.read_bytes() == gzip.decompress(
        packed.read_bytes()
    )
    assert pack_predictions(out, min_bytes=0) is None  # packed already
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code == 0 and "all 1 records reproduce" in stdout
    entries = json.loads(gzip.decompress(packed.read_bytes()))
    entries[0]["score"] = 0.5
    packed.write_bytes(gzip.compress(json.dumps(entries).encode()))
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code != 0 and "changed" in stdout


@pytest.mark.parametrize(
    "corrupt, needle",
    [
        (lambda e: e[2].__setitem__("image_id", 999), "results[2]"),
        (lambda e: e[1].__setitem__("score", math.nan), "results[1]"),
        (
            lambda e: e[0].__setitem__(
                "segmentation", mask_ops.mask_to_rle(np.ones((10, 10), bool))
            ),
            "results[0]",
        ),
    ],
    ids=["wrong-image-id", "nan-score", "wrong-mask-size"],
)
def test_bad_results_files_are_rejected_naming_the_entry(split, tmp_path, run_cli, corrupt, needle):
    gt, images = split
    entries = _results_from_gt(gt)
    corrupt(entries)
    res = tmp_path / "bad.json"
    res.write_text(json.dumps(entries))  # json writes NaN as a bare NaN token
    out = tmp_path / "r.json"
    out.write_text("previous record\n")
    code, _, err = run_cli(
        "bench",
        "run",
        "--adapter",
        "coco-results",
        "--weights",
        res,
        "--data",
        gt,
        "--images",
        images,
        "--out",
        out,
    )
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert needle in err, err
    assert out.read_text() == "previous record\n"  # nothing already written is damaged


class _CountingAdapter:
    """Predicts each GT instance back; can be told to die after n images."""

    name = "counting"

    def __init__(self, gt, die_after: int | None = None):
        self.ds = read_coco(gt)
        self.by_id = {im.id: im for im in self.ds.images}
        self.calls: list[int] = []
        self.die_after = die_after

    def predict(self, images, image_ids=None):
        if self.die_after is not None and len(self.calls) >= self.die_after:
            raise KeyboardInterrupt
        out = []
        for _, i in zip(images, image_ids):
            self.calls.append(i)
            im = self.by_id[i]
            ms = np.stack([x.mask(im.height, im.width).astype(bool) for x in im.instances])
            out.append(
                InstancePredictions.from_masks(
                    ms, np.full(len(ms), 0.8), np.array([x.category_id for x in im.instances])
                )
            )
        return out

    def forward_only(self, image):
        return lambda: None

    def metadata(self):
        from labglass_is.adapters import AdapterMetadata

        return AdapterMetadata(adapter=self.name, framework="test", params=0)


def test_interrupted_run_resumes_where_it_stopped(split, tmp_path):
    gt, images = split
    ds = read_coco(gt)
    partial = tmp_path / "p.partial.jsonl"
    header = {"adapter": "counting", "gt": "x"}
    with pytest.raises(KeyboardInterrupt):
        predict_split(_CountingAdapter(gt, die_after=2), ds, images, gt, partial, header)
    assert len(partial.read_text().strip().splitlines()) == 1 + 2
    with partial.open("a") as fh:
        fh.write('{"image_id": 3, "resu')  # the line being written when the process died
    again = _CountingAdapter(gt)
    entries, resumed = predict_split(again, ds, images, gt, partial, header)
    assert resumed == 2 and again.calls == [3, 4]
    fresh, _ = predict_split(
        _CountingAdapter(gt), ds, images, gt, tmp_path / "f.jsonl", header, resume=False
    )
    assert entries == fresh
    with pytest.raises(LabglassError, match="different model, data or settings"):
        predict_split(_CountingAdapter(gt), ds, images, gt, partial, {"adapter": "other"})


def test_timed_run_with_an_in_memory_adapter(split, tmp_path):
    gt, images = split
    rec = run_benchmark(
        BenchRun(
            gt=gt,
            images=images,
            out=tmp_path / "r.json",
            warmup=1,
            repeats=3,
            timing_images=2,
            name="oracle",
        ),
        adapter=_CountingAdapter(gt),
    )
    assert rec["headline"]["BF"] == pytest.approx(100.0)
    assert rec["headline"]["mAP50_95"] == pytest.approx(100.0)
    t = rec["timing"]
    assert t["end_to_end_ms"]["median"] > 0 and t["model_only_ms"]["median"] >= 0
    assert t["end_to_end_ms"]["protocol_ok"] is False  # 1 + 3 calls is not the protocol
    assert t["conf"] is None  # this adapter cannot change its threshold; the record says so
    assert rec["environment"]["torch_threads"] >= 1 and rec["hardware"]


def test_missing_image_is_named(split, tmp_path, run_cli):
    gt, _ = split
    empty = tmp_path / "imgs"
    empty.mkdir()
    res = tmp_path / "res.json"
    res.write_text("[]")
    code, _, err = run_cli(
        "bench",
        "run",
        "--adapter",
        "coco-results",
        "--weights",
        res,
        "--data",
        gt,
        "--images",
        empty,
        "--out",
        tmp_path / "r.json",
    )
    assert code == 1 and "image 1" in err and "tiny_000.png" in err


def test_exact_duplicate_detections_are_kept_once():
    from labglass_is.metrics.results import drop_exact_duplicates

    rle = mask_ops.mask_to_rle(np.eye(4, dtype=bool))
    a = {"image_id": 1, "category_id": 2, "segmentation": rle, "score": 0.5}
    b = dict(a, score=0.4)
    kept, n = drop_exact_duplicates([a, dict(a), b])
    assert n == 1 and kept == [a, b]


def test_precomputed_results_need_no_image_files(split, tmp_path, run_cli):
    gt, _ = split
    res = tmp_path / "res.json"
    res.write_text(json.dumps(_results_from_gt(gt)))
    out = tmp_path / "lb" / "results" / "no-images.json"
    args = ["bench", "run", "--adapter", "coco-results", "--weights", res, "--data", gt]
    code, _, err = run_cli(*args, "--out", out, "--store-gt", tmp_path / "lb" / "data" / "g.json")
    assert code == 0, err
    rec = read_record(out)
    assert rec["data"]["images"] is None and rec["data"]["images_sha256"] is None
    assert rec["headline"]["mAP50"] == pytest.approx(100.0)
    assert "--images" not in rec["command"]
    code, stdout, _ = run_cli("leaderboard", "verify", tmp_path / "lb")
    assert code == 0 and "all 1 records reproduce" in stdout


def test_unknown_adapter_is_named_first_and_predicting_adapters_need_images(split, run_cli):
    gt, _ = split
    code, _, err = run_cli("bench", "run", "--adapter", "no-such", "--data", gt, "--out", "x.json")
    assert code == 1 and "unknown adapter 'no-such'" in err and "--images" not in err
    code, _, err = run_cli(
        "bench", "run", "--adapter", "edge-yolo", "--weights", gt, "--data", gt, "--out", "x.json"
    )
    assert code == 1 and "--images is required" in err


@pytest.mark.parametrize("score", [0.1, None])
def test_a_run_with_nothing_at_the_threshold_fails_loudly(split, tmp_path, run_cli, score):
    gt, _ = split
    entries = [] if score is None else _results_from_gt(gt, score=score)
    res = tmp_path / "res.json"
    res.write_text(json.dumps(entries))
    out = tmp_path / "results" / "empty.json"
    args = ["bench", "run", "--adapter", "coco-results", "--weights", res, "--data", gt]
    code, _, err = run_cli(*args, "--out", out, "--no-timing")
    assert code == 1
    assert "measures nothing" in err and "--allow-empty" in err and "Traceback" not in err
    assert ("no predictions" if score is None else f"none of its {len(entries)}") in err
    rec = read_record(out)  # the record is the truth and is kept
    assert rec["predictions"]["n_at_threshold"] == 0 and rec["headline"]["BF"] == 0
    code, _, err = run_cli(*args, "--out", out, "--no-timing", "--allow-empty", "--restart")
    assert code == 0 and "warning:" in err


def test_a_run_with_predictions_at_the_threshold_counts_them(split, tmp_path, run_cli):
    gt, _ = split
    entries = _results_from_gt(gt, score=0.9) + _results_from_gt(gt, shift=3, score=0.2)
    res = tmp_path / "res.json"
    res.write_text(json.dumps(entries))
    out = tmp_path / "results" / "mixed.json"
    args = ["bench", "run", "--adapter", "coco-results", "--weights", res, "--data", gt]
    code, _, err = run_cli(*args, "--out", out, "--no-timing")
    assert code == 0, err
    assert read_record(out)["predictions"]["n_at_threshold"] == len(entries) // 2
