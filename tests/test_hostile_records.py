"""Hostile annotation records: every reading command refuses each one in one line, exit 1.

One vertex at 1e308 (or 1e9), NaN/Inf coordinates, an image of 1e9 x 1e9 px, garbage RLE
counts, JSON nested 100,000 deep, a Latin-1 file, a directory named ``x.json``, string
coordinates, duplicate annotation ids, ``iscrowd: "yes"`` and a negative area: each used to
exhaust memory, segfault inside pycocotools, print a traceback or pass silently. Every command
that reads a COCO ground truth (validate, convert, stats, split, eval --gt, qa, bench run) must
now exit 1 with one line naming the file and the record, write nothing and leave the input as
it was, quickly. The cases that used to eat memory also run in a child process under an
address-space cap, which must end with exit 1 and not a signal.
"""

from __future__ import annotations

import copy
import json
import os
import resource
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from labglass_is.cli import main

BASE: dict[str, Any] = {
    "images": [{"id": 1, "file_name": "a.png", "width": 10, "height": 10}],
    "annotations": [
        {
            "id": 1,
            "image_id": 1,
            "category_id": 1,
            "segmentation": [[1, 1, 8, 1, 8, 8, 1, 8]],
            "area": 49,
            "bbox": [1, 1, 7, 7],
            "iscrowd": 0,
        }
    ],
    "categories": [{"id": 1, "name": "beaker"}],
}
ANN = "annotations[0]"


def _doc(change: Callable[[dict[str, Any]], None]) -> str:
    d = copy.deepcopy(BASE)
    change(d)
    return json.dumps(d)


def _vertex(text: str) -> str:
    # json.dumps would write NaN/Infinity itself, but not a 1e308 literal as the user has it
    return json.dumps(BASE).replace("[[1, 1, 8, 1", f"[[{text}, 1, 8, 1")


def _ann(**fields: Any) -> Callable[[dict[str, Any]], None]:
    return lambda d: d["annotations"][0].update(fields)


#: name -> (file content as bytes, or None for a directory; the record the message names)
CASES: dict[str, tuple[bytes | None, str | None]] = {
    "vertex_1e308": (_vertex("1e308").encode(), ANN),
    "vertex_1e9": (_vertex("1e9").encode(), ANN),
    "vertex_nan": (_vertex("NaN").encode(), ANN),
    "vertex_inf": (_vertex("-Infinity").encode(), ANN),
    "image_1e9": (
        _doc(lambda d: d["images"][0].update(width=10**9, height=10**9)).encode(),
        "images[0]",
    ),
    "rle_list_garbage": (
        _doc(_ann(segmentation={"size": [10, 10], "counts": [5, -3, 1000]})).encode(),
        ANN,
    ),
    "rle_string_garbage": (
        _doc(_ann(segmentation={"size": [10, 10], "counts": "garbage!!"})).encode(),
        ANN,
    ),
    "rle_string_short": (_doc(_ann(segmentation={"size": [10, 10], "counts": "0"})).encode(), ANN),
    "rle_size_giant": (
        _doc(_ann(segmentation={"size": [10**9, 10**9], "counts": "0"})).encode(),
        ANN,
    ),
    "deep_json": (
        (
            '{"images":' + "[" * 100_000 + "]" * 100_000 + ',"annotations":[],"categories":[]}'
        ).encode(),
        None,
    ),
    "latin1": (
        json.dumps(
            {**BASE, "images": [dict(BASE["images"][0], file_name="caf\u00e9.png")]},
            ensure_ascii=False,
        ).encode("latin-1"),
        None,
    ),
    "directory": (None, None),
    "string_coordinates": (_doc(_ann(segmentation=[["1", "1", "8", "1", "8", "8"]])).encode(), ANN),
    "duplicate_ids": (
        _doc(lambda d: d["annotations"].append(dict(d["annotations"][0]))).encode(),
        "annotations[1]",
    ),
    "iscrowd_yes": (_doc(_ann(iscrowd="yes")).encode(), ANN),
    "negative_area": (_doc(_ann(area=-5)).encode(), ANN),
}
MEMORY_CASES = ("vertex_1e308", "vertex_nan", "image_1e9")


def _write_case(tmp_path: Path, name: str) -> Path:
    data, _ = CASES[name]
    path = tmp_path / "gt.json"
    if data is None:
        path.mkdir()
    else:
        path.write_bytes(data)
    return path


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


def _args(command: str, gt: Path, out: Path, tmp_path: Path) -> list[str]:
    pred = tmp_path / "pred.json"
    pred.write_text("[]")
    return {
        "validate": ["validate", str(gt)],
        "convert": ["convert", str(gt), str(out), "--to", "labelme", "--labels-only"],
        "stats": ["stats", str(gt), "--out", str(out)],
        "split": ["split", str(gt), "--out", str(out)],
        "eval": ["eval", "--gt", str(gt), "--pred", str(pred)],
        "qa": ["qa", str(gt), "--out", str(out), "--no-images"],
        "bench": [
            "bench",
            "run",
            "--adapter",
            "coco-results",
            "--weights",
            str(pred),
            "--data",
            str(gt),
            "--out",
            str(out / "record.json"),
            "--no-timing",
            "--quiet",
        ],
    }[command]


COMMANDS = ("validate", "convert", "stats", "split", "eval", "qa", "bench")


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_every_reading_command_refuses_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, case: str
) -> None:
    gt = _write_case(tmp_path, case)
    out = tmp_path / "out"
    args = _args(command, gt, out, tmp_path)
    before = _snapshot(tmp_path)
    t0 = time.perf_counter()
    rc = main(args)
    elapsed = time.perf_counter() - t0
    captured = capsys.readouterr()
    assert rc == 1
    assert "Traceback" not in captured.err + captured.out
    if command == "validate":
        # validate reports findings on stdout, each one line; the first names the problem
        lines = [ln for ln in captured.out.splitlines() if ln.startswith("error:")]
        assert captured.err == ""
    else:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, captured.err
    _, record = CASES[case]
    assert str(gt) in lines[0]
    if record is not None:
        assert record in lines[0], lines[0]
    assert not out.exists(), "nothing may be written for a refused input"
    assert _snapshot(tmp_path) == before, "the input must stay as it was"
    assert elapsed < 20, f"{command} took {elapsed:.1f} s to refuse {case}"


def test_validate_names_each_bad_value_with_its_own_code(tmp_path: Path) -> None:
    from labglass_is.validate import validate_path

    expected = {
        "vertex_1e308": "coordinates_out_of_bounds",
        "vertex_nan": "invalid_coordinates",
        "rle_list_garbage": "invalid_rle",
        "rle_string_garbage": "invalid_rle",
        "rle_size_giant": "rle_size_mismatch",
        "string_coordinates": "invalid_coordinates",
        "duplicate_ids": "duplicate_annotation_id",
        "iscrowd_yes": "invalid_flag",
        "negative_area": "negative_area",
    }
    for case, code in expected.items():
        folder = tmp_path / case
        folder.mkdir()
        _, findings = validate_path(_write_case(folder, case))
        errors = [f for f in findings if f.severity == "error"]
        assert [f.code for f in errors] == [code], (case, errors)


def test_a_vertex_just_outside_the_image_is_kept(tmp_path: Path) -> None:
    """Within the margin a vertex is a user's click past the border: read, and drawn clipped."""
    from labglass_is.io.coco import read_coco

    p = tmp_path / "gt.json"
    p.write_text(_vertex("-4.5"))
    inst = read_coco(p).images[0].instances[0]
    assert inst.polygons[0][0, 0] == -4.5
    assert inst.area(10, 10) > 0


_CHILD = textwrap.dedent(
    """
    import resource, sys
    cap = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    from labglass_is.cli import main
    sys.exit(main(sys.argv[2:]))
    """
)
#: the CLI with numpy, pycocotools and cv2 loaded starts well below this (checked below)
CAP = 3 * 1024**3


def _run_capped(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-c", _CHILD, str(CAP), *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=env,
    )


@pytest.mark.skipif(not hasattr(resource, "RLIMIT_AS"), reason="no address-space limit here")
@pytest.mark.parametrize("case", MEMORY_CASES)
def test_memory_cases_exit_1_under_a_memory_cap(tmp_path: Path, case: str) -> None:
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(BASE))
    started = _run_capped(["validate", str(ok)], tmp_path)
    assert started.returncode == 0, f"the CLI does not start under the cap: {started.stderr}"
    gt = _write_case(tmp_path, case)
    for command in ("validate", "stats"):
        res = _run_capped(_args(command, gt, tmp_path / "out", tmp_path), tmp_path)
        assert res.returncode == 1, (command, res.returncode, res.stderr[-500:])
        assert "Traceback" not in res.stderr


def _labelme_case(tmp_path: Path, x: str, width: int = 10) -> Path:
    tmp_path.mkdir()
    doc = {
        "shapes": [
            {"label": "beaker", "points": [[1, 1], [8, 1], [8, 8]], "shape_type": "polygon"}
        ],
        "imagePath": "a.png",
        "imageHeight": 10,
        "imageWidth": width,
    }
    path = tmp_path / "a.json"
    path.write_text(json.dumps(doc).replace("[[1, 1]", f"[[{x}, 1]"))
    return path


def _cvat_case(tmp_path: Path, x: str, width: str = "10") -> Path:
    tmp_path.mkdir()
    path = tmp_path / "annotations.xml"
    path.write_text(
        f'<annotations><image id="0" name="a.png" width="{width}" height="10">'
        f'<polygon label="beaker" points="{x},1;8,1;8,8"/></image></annotations>'
    )
    return path


def _yolo_case(tmp_path: Path, x: str) -> Path:
    from PIL import Image as PILImage

    (tmp_path / "images" / "train").mkdir(parents=True)
    (tmp_path / "labels" / "train").mkdir(parents=True)
    PILImage.new("L", (10, 10)).save(tmp_path / "images" / "train" / "a.png")
    (tmp_path / "labels" / "train" / "a.txt").write_text(f"0 {x} 0.1 0.8 0.1 0.8 0.8\n")
    (tmp_path / "data.yaml").write_text("names: [beaker]\ntrain: images/train\n")
    return tmp_path


OTHER_FORMATS: dict[str, tuple[Callable[[Path], Path], str, str]] = {
    "labelme_1e9": (lambda d: _labelme_case(d, "1e9"), "labelme", "shapes[0]"),
    "labelme_nan": (lambda d: _labelme_case(d, "NaN"), "labelme", "shapes[0]"),
    "labelme_string": (lambda d: _labelme_case(d, '"1"'), "labelme", "shapes[0]"),
    "labelme_image_1e9": (lambda d: _labelme_case(d, "1", 10**9), "labelme", "imageWidth"),
    "cvat_1e9": (lambda d: _cvat_case(d, "1e9"), "cvat", "image[0]"),
    "cvat_nan": (lambda d: _cvat_case(d, "nan"), "cvat", "image[0]"),
    "cvat_image_1e9": (lambda d: _cvat_case(d, "1", "1000000000"), "cvat", "image[0]"),
    "yolo_1e308": (lambda d: _yolo_case(d, "1e308"), "yolo_seg", "line 1"),
    "yolo_inf": (lambda d: _yolo_case(d, "inf"), "yolo_seg", "line 1"),
}


@pytest.mark.parametrize("case", sorted(OTHER_FORMATS))
def test_other_readers_refuse_far_and_non_finite_vertices(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    make, fmt, record = OTHER_FORMATS[case]
    src = make(tmp_path / "in")  # type: ignore[operator]
    out = tmp_path / "out"
    rc = main(["convert", str(src), str(out), "--from", fmt, "--to", "coco"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1, err
    assert record in err[0] and "Traceback" not in err[0]
    assert not out.exists()
    rc = main(["validate", str(src), "--format", fmt])
    lines = capsys.readouterr().out.splitlines()
    assert rc == 1 and record in lines[0], lines
