"""Regenerate ``pins.json``: the byte-level fingerprint of outputs that refactors must not change.

Run from the repository root only when an output change is intended and reviewed:
``python tests/pinned/make_pins.py``. The test ``tests/test_pinned_outputs.py`` recomputes the
same fingerprints and compares.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
FIXTURES = ROOT.parent / "shared" / "fixtures"

#: (name, argv after ``labglass convert``, with {fx} = fixtures root and {out} = output path)
#: the flag that makes `labglass eval` write its full record to a file
REPORT_FLAG = "--report"

CONVERSIONS: list[tuple[str, list[str]]] = [
    (
        "coco_to_coco",
        [
            "{fx}/coco_val2014_100/instances_val2014_100.json",
            "{out}/a.json",
            "--to",
            "coco",
            "--keep-categories",
        ],
    ),
    (
        "coco_to_cvat",
        [
            "{fx}/coco_val2014_100/instances_val2014_100.json",
            "{out}/a.xml",
            "--to",
            "cvat",
            "--keep-categories",
        ],
    ),
    (
        "coco_to_labelme",
        [
            "{fx}/coco_val2014_100/instances_val2014_100.json",
            "{out}/lm",
            "--to",
            "labelme",
            "--keep-categories",
        ],
    ),
    (
        "labelme_to_coco",
        [
            "{fx}/labelme_instance_seg/data_annotated",
            "{out}/b.json",
            "--to",
            "coco",
            "--keep-categories",
        ],
    ),
    (
        "labelme_to_yolo",
        [
            "{fx}/labelme_instance_seg/data_annotated",
            "{out}/y",
            "--to",
            "yolo_seg",
            "--keep-categories",
        ],
    ),
    (
        "labelme_to_cvat",
        [
            "{fx}/labelme_instance_seg/data_annotated",
            "{out}/c.xml",
            "--to",
            "cvat",
            "--keep-categories",
        ],
    ),
    (
        "masks_to_coco",
        [
            "{fx}/cleargrasp_real_d435",
            "{out}/m.json",
            "--from",
            "mask_png",
            "--to",
            "coco",
            "--keep-categories",
        ],
    ),
]


def fingerprint(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder``, by relative path."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run_conversion(argv: list[str], out: Path) -> dict[str, str]:
    from labglass_is.cli import main

    args = [a.format(fx=FIXTURES, out=out) for a in argv]
    code = main(["convert", *args, "--json"])
    if code != 0:
        raise SystemExit(f"convert {args} exited {code}")
    return fingerprint(out)


def eval_record(results: str, out: Path) -> dict:
    """``labglass eval`` of the official COCO fixture, without timings and input paths."""
    from labglass_is.cli import main

    d = FIXTURES / "coco_val2014_100"
    report = out / "eval.json"
    code = main(
        [
            "eval",
            "--gt",
            str(d / "instances_val2014_100.json"),
            "--pred",
            str(d / results),
            REPORT_FLAG,
            str(report),
        ]
    )
    if code != 0:
        raise SystemExit(f"eval {results} exited {code}")
    rec = json.loads(report.read_text())
    rec.pop("seconds", None)
    for key in ("gt", "results"):
        rec["settings"].pop(key, None)
    rec["validation"].pop("source", None)
    return _without(rec, "summary_text")  # pycocotools' printout carries its own timings


def _without(obj, key: str):
    if isinstance(obj, dict):
        return {k: _without(v, key) for k, v in obj.items() if k != key}
    if isinstance(obj, list):
        return [_without(v, key) for v in obj]
    return obj


def compute() -> dict:
    pins: dict = {"conversions": {}}
    for name, argv in CONVERSIONS:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out"
            out.mkdir()
            pins["conversions"][name] = run_conversion(argv, out)
    pins["eval"] = {}
    for name in (
        "instances_val2014_fakesegm100_results.json",
        "instances_val2014_fakebbox100_results.json",
    ):
        with tempfile.TemporaryDirectory() as tmp:
            pins["eval"][name] = eval_record(name, Path(tmp))
    return pins


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    (HERE / "pins.json").write_text(json.dumps(compute(), indent=1, sort_keys=True) + "\n")
    print("wrote", HERE / "pins.json")
