"""Malformed inputs: one clear line naming file and record, exit 1, no output (half-)written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

LABELME_OK = {
    "version": "5.4.1",
    "flags": {},
    "imagePath": "a.jpg",
    "imageData": None,
    "imageHeight": 40,
    "imageWidth": 50,
    "shapes": [
        {
            "label": "beaker",
            "points": [[1, 1], [20, 1], [20, 20]],
            "group_id": None,
            "shape_type": "polygon",
            "flags": {},
        }
    ],
}


def _labelme(tmp: Path, mutate) -> Path:
    doc = json.loads(json.dumps(LABELME_OK))
    mutate(doc)
    d = tmp / "lm"
    d.mkdir(exist_ok=True)
    (d / "a.json").write_text(json.dumps(doc))
    return d


def _set(path: list, value):
    def f(doc):
        obj = doc
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value

    return f


def _del(key):
    return lambda doc: doc.pop(key)


LABELME_CASES = [
    ("points not numbers", _set(["shapes", 0, "points", 1], ["x", 2]), "shapes[0]", "number"),
    ("negative size", _set(["imageWidth"], -50), "imageWidth", "positive integer"),
    ("missing key", _del("imageHeight"), "", "missing 'imageHeight'"),
    ("wrong type", _set(["shapes"], {"a": 1}), "", "'shapes' must be a list"),
    ("bool coordinate", _set(["shapes", 0, "points", 0], [True, 1]), "shapes[0]", "number"),
    ("bad group", _set(["shapes", 0, "group_id"], [1]), "shapes[0]", "group_id"),
    ("unknown shape", _set(["shapes", 0, "shape_type"], "blob"), "shapes[0]", "shape_type"),
]


@pytest.mark.parametrize(
    "name, mutate, record, expect", LABELME_CASES, ids=[c[0] for c in LABELME_CASES]
)
def test_labelme_malformed(tmp_path, run_cli, name, mutate, record, expect) -> None:
    src = _labelme(tmp_path, mutate)
    dst = tmp_path / "out.json"
    code, out, err = run_cli("convert", src, dst, "--from", "labelme", "--to", "coco")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "a.json" in lines[0] and record in lines[0] and expect in lines[0]
    assert "Traceback" not in err
    assert not dst.exists()


def test_truncated_json_leaves_existing_output_untouched(tmp_path, run_cli) -> None:
    src = tmp_path / "lm"
    src.mkdir()
    (src / "a.json").write_text(json.dumps(LABELME_OK)[:-30])
    dst = tmp_path / "out.json"
    dst.write_text("previous result\n")
    code, _, err = run_cli("convert", src, dst, "--from", "labelme", "--to", "coco")
    assert code == 1 and "not valid JSON (line 1" in err
    assert dst.read_text() == "previous result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lm", "out.json"]  # no temp files


COCO_OK = {
    "images": [{"id": 1, "file_name": "a.jpg", "width": 50, "height": 40}],
    "annotations": [
        {
            "id": 1,
            "image_id": 1,
            "category_id": 7,
            "segmentation": [[1, 1, 20, 1, 20, 20]],
            "iscrowd": 0,
        }
    ],
    "categories": [{"id": 7, "name": "beaker"}],
}

COCO_CASES = [
    ("string coordinate", ["annotations", 0, "segmentation", 0, 2], "20", "annotations[0]"),
    ("negative height", ["images", 0, "height"], -4, "images[0]"),
    ("wrong type", ["annotations"], {"x": 1}, "'annotations'"),
    ("unknown image", ["annotations", 0, "image_id"], 9, "unknown image_id 9"),
    ("odd polygon", ["annotations", 0, "segmentation", 0], [1, 2, 3, 4, 5], "even number"),
]


@pytest.mark.parametrize("name, path, value, expect", COCO_CASES, ids=[c[0] for c in COCO_CASES])
def test_coco_malformed(tmp_path, run_cli, name, path, value, expect) -> None:
    doc = json.loads(json.dumps(COCO_OK))
    _set(path, value)(doc)
    src = tmp_path / "c.json"
    src.write_text(json.dumps(doc))
    for to in ("yolo_seg", "labelme", "cvat"):
        dst = tmp_path / f"out_{to}"
        code, _, err = run_cli(
            "convert", src, dst, "--from", "coco", "--to", to, "--keep-categories"
        )
        assert code == 1 and len(err.strip().splitlines()) == 1
        assert "c.json" in err and expect in err
        assert not dst.exists()


@pytest.mark.parametrize(
    "line, expect",
    [
        ("0 0.1 0.1 0.5 x 0.2 0.9", "not a number"),
        ("3 0.1 0.1 0.5 0.1 0.2 0.9", "class index 3"),
        ("0 0.5 0.5 0.2 0.2", None),
        ("0 0.1 0.1 0.5 0.1 0.2 0.9 0.3", "even number"),
    ],
)
def test_yolo_malformed_lines(tmp_path, run_cli, line, expect) -> None:
    from PIL import Image as PILImage

    root = tmp_path / "y"
    (root / "images" / "train").mkdir(parents=True)
    (root / "labels" / "train").mkdir(parents=True)
    PILImage.new("RGB", (64, 48)).save(root / "images" / "train" / "a.jpg")
    (root / "labels" / "train" / "a.txt").write_text(line + "\n")
    (root / "data.yaml").write_text("train: images/train\nval: images/train\nnames: [a, b, c]\n")
    dst = tmp_path / "o.json"
    code, out, err = run_cli("convert", root, dst, "--to", "coco", "--keep-categories")
    if expect is None:  # a detection line (4 numbers) is a box: accepted, counted
        assert code == 0 and "box_lines_as_polygons = 1" in out
        return
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "a.txt: line 1" in err and expect in err
    assert not dst.exists()


def test_bad_xml_and_unknown_format(tmp_path, run_cli) -> None:
    (tmp_path / "a.xml").write_text("<annotations><image id='1'")
    code, _, err = run_cli("convert", tmp_path / "a.xml", tmp_path / "o.json", "--to", "coco")
    assert code == 1 and "a.xml: not well-formed XML (line 1" in err
    code, _, err = run_cli("convert", tmp_path / "a.xml", tmp_path / "o", "--to", "pascal")
    assert code == 1 and "unknown format 'pascal'" in err
    code, _, err = run_cli("convert", tmp_path / "a.xml", tmp_path / "o", "--to", "via")
    assert code == 1 and "format 'via' cannot be written" in err


def test_atomic_write_failure_keeps_previous_file(tmp_path, monkeypatch) -> None:
    from labglass_is import atomic
    from labglass_is.conversion import convert

    src = tmp_path / "c.json"
    src.write_text(json.dumps(COCO_OK))
    dst = tmp_path / "out.json"
    dst.write_text("old\n")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError):
        convert(src, dst, "coco", "coco", keep_categories=True)
    assert dst.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "out.json"]
