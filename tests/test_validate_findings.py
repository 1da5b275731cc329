"""``validate_dataset`` and ``labglass validate``: each check fires on its crafted case only."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import fixture_path
from PIL import Image as PILImage

from labglass_is.io.labelme import load_labelme
from labglass_is.label_map import apply_categories
from labglass_is.validate import validate_dataset, validate_path


def _shape(label, pts):
    return {"label": label, "points": pts, "group_id": None, "shape_type": "polygon", "flags": {}}


def _write(d: Path, name: str, shapes, w=64, h=48, image=True, image_size=None, truncate=False):
    doc = {
        "version": "5.4.1",
        "flags": {},
        "imagePath": f"{name}.png",
        "imageData": None,
        "imageHeight": h,
        "imageWidth": w,
        "shapes": shapes,
    }
    (d / f"{name}.json").write_text(json.dumps(doc))
    if image:
        PILImage.new("RGB", image_size or (w, h), (9, 9, 9)).save(d / f"{name}.png")
        if truncate:
            data = (d / f"{name}.png").read_bytes()
            (d / f"{name}.png").write_bytes(data[: len(data) // 2])


SQUARE = [[5, 5], [30, 5], [30, 30], [5, 30]]


def _crafted(tmp_path: Path) -> Path:
    d = tmp_path / "lm"
    d.mkdir()
    _write(d, "ok", [_shape("beaker", SQUARE)])
    _write(
        d,
        "degenerate",
        [_shape("beaker", [[1, 1], [9, 9]]), _shape("beaker", [[1, 1], [5, 5], [9, 9]])],
    )
    _write(d, "bowtie", [_shape("beaker", [[5, 5], [30, 30], [30, 5], [5, 30]])])
    _write(d, "outside", [_shape("beaker", [[-3, 5], [30, 5], [30, 52], [5, 30]])])
    _write(d, "wrongsize", [_shape("beaker", SQUARE)], image_size=(60, 48))
    _write(d, "missing", [_shape("beaker", SQUARE)], image=False)
    _write(d, "truncated", [_shape("beaker", SQUARE)], w=200, h=150, truncate=True)
    _write(d, "empty", [])
    _write(
        d,
        "overlap",
        [_shape("beaker", SQUARE), _shape("jar", [[6, 6], [30, 6], [30, 30], [6, 30]])],
    )
    return d


def test_each_check_fires_where_expected(tmp_path) -> None:
    ds, _ = apply_categories(load_labelme(_crafted(tmp_path))[0], keep_categories=True)
    found = validate_dataset(ds, overlap_threshold=0.5)
    by_file: dict[str, set[str]] = {}
    for f in found:
        by_file.setdefault(f.file_name, set()).add(f.code)
    assert by_file == {
        "degenerate.png": {"degenerate_polygon", "empty_mask"},
        "bowtie.png": {"self_intersection"},
        "outside.png": {"points_outside_image"},
        "wrongsize.png": {"image_size_mismatch"},
        "missing.png": {"image_missing"},
        "truncated.png": {"image_unreadable"},
        "empty.png": {"empty_image"},
        "overlap.png": {"overlap"},
    }
    sev = {f.code: f.severity for f in found}
    assert sev["degenerate_polygon"] == sev["image_missing"] == "error"
    assert sev["overlap"] == sev["self_intersection"] == "warning"
    degenerate = [f for f in found if f.code == "degenerate_polygon"]
    assert len(degenerate) == 2 and {"2 vertices" in f.message for f in degenerate} == {True, False}
    assert all(f.image_id is not None and f.record for f in found)


def test_cli_exit_codes_and_json(tmp_path, run_cli) -> None:
    d = _crafted(tmp_path)
    out = tmp_path / "findings.json"
    code, stdout, _ = run_cli("validate", d, "--report", out)
    assert code == 1
    assert "error(s)" in stdout.splitlines()[-1]
    doc = json.loads(out.read_text())
    assert doc["summary"]["errors"] >= 5
    assert all("image_id" in f and "file_name" in f for f in doc["findings"])
    # warnings only: exit 0
    w = tmp_path / "warn"
    w.mkdir()
    _write(w, "a", [_shape("beaker", SQUARE)])
    _write(w, "b", [])
    code, stdout, _ = run_cli("validate", w)
    assert code == 0 and "0 error(s), 1 warning(s)" in stdout


def test_coco_duplicates_and_degenerates_are_findings(tmp_path) -> None:
    doc = {
        "images": [
            {"id": 1, "file_name": "a.jpg", "width": 50, "height": 40},
            {"id": 1, "file_name": "b.jpg", "width": 50, "height": 40},
        ],
        "annotations": [
            {"id": 3, "image_id": 1, "category_id": 1, "segmentation": [[1, 1, 20, 1, 20, 20]]},
            {"id": 3, "image_id": 1, "category_id": 1, "segmentation": [[1, 1, 20, 1, 9, 1]]},
            {"id": 4, "image_id": 1, "category_id": 1, "segmentation": [[1, 1, 20, 1]]},
        ],
        "categories": [{"id": 1, "name": "beaker"}],
    }
    p = tmp_path / "c.json"
    p.write_text(json.dumps(doc))
    ds, found = validate_path(p)
    codes = sorted(f.code for f in found)
    assert codes.count("duplicate_image_id") == 1 and codes.count("duplicate_annotation_id") == 1
    assert "degenerate_polygon" in codes  # the 2-vertex part, kept for reporting
    assert ds is not None and len(ds.images) == 1


def test_real_fixtures_validate_without_errors() -> None:
    coco = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    _, found = validate_path(coco)
    assert not [f for f in found if f.severity == "error"]
    lm = fixture_path("labelme_instance_seg", "data_annotated")
    _, found = validate_path(lm)
    assert not [f for f in found if f.severity == "error"]  # images present and of the right size
    # two hand-drawn person outlines really do cross themselves
    assert sum(f.code == "self_intersection" for f in found) == 2


def test_unreadable_file_is_one_error(tmp_path, run_cli) -> None:
    p = tmp_path / "c.json"
    p.write_text('{"images": [}')
    code, stdout, _ = run_cli("validate", p)
    assert code == 1 and "unreadable_annotations" in stdout and "c.json" in stdout
