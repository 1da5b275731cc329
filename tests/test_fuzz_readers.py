"""Every registered reader, fed anything: a Dataset or a LabglassError, never another exception.

For each format in :data:`labglass_is.io.formats.FORMATS` the annotation file of a minimal
valid dataset is replaced by arbitrary bytes, by arbitrary JSON (or YAML/XML/PNG) values, and by
mutations of the valid file (one value swapped for an arbitrary one, a key dropped, bytes
flipped). A reader may refuse what it gets, but only in one line (a LabglassError naming the
file): a KeyError, a RecursionError, a numpy error or a crash inside pycocotools is a bug.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from PIL import Image as PILImage

from labglass_is.errors import LabglassError
from labglass_is.io.formats import FORMATS, read_dataset

#: examples per test; a longer hunt: LABGLASS_FUZZ_EXAMPLES=2000 pytest tests/test_fuzz_readers.py
FUZZ = settings(
    max_examples=int(os.environ.get("LABGLASS_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)

#: keys the readers look up, so that random objects reach past the first "missing X" check
KEYS = [
    "images", "annotations", "categories", "id", "image_id", "category_id", "segmentation",
    "area", "bbox", "iscrowd", "ignore", "width", "height", "file_name", "size", "counts",
    "name", "shapes", "points", "label", "shape_type", "group_id", "imageWidth", "imageHeight",
    "imagePath", "imageData", "mask", "filename", "regions", "shape_attributes",
    "region_attributes", "file_attributes", "all_points_x", "all_points_y", "x", "y", "r",
    "Vessels", "MaskFilePath", "VesselType_ClassNames", "IsPart", "labglass_provenance",
    "frame_index", "attributes", "score", "_via_img_metadata",
]  # fmt: skip

SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.sampled_from([0, 1, -1, 10, 10**9, 10**400])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([1e308, -1e308, 1e9, float("nan"), float("inf")])
    | st.text(max_size=8)
)
JSON_VALUES = st.recursive(
    SCALARS,
    lambda kids: (
        st.lists(kids, max_size=4)
        | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=4), kids, max_size=5)
    ),
    max_leaves=24,
)


def _png(w: int = 10, h: int = 10, value: int = 0) -> bytes:
    arr = np.full((h, w), value, dtype=np.uint8)
    arr[2:7, 2:7] = 255
    buf = io.BytesIO()
    PILImage.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


COCO = {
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
        },
        {
            "id": 2,
            "image_id": 1,
            "category_id": 1,
            "segmentation": {"size": [10, 10], "counts": [20, 5, 75]},
            "iscrowd": 1,
        },
    ],
    "categories": [{"id": 1, "name": "beaker"}],
}
LABELME = {
    "version": "5.4.1",
    "flags": {},
    "shapes": [
        {
            "label": "beaker",
            "points": [[1, 1], [8, 1], [8, 8]],
            "group_id": None,
            "shape_type": "polygon",
            "flags": {},
        },
        {"label": "flask", "points": [[1, 1], [5, 5]], "shape_type": "rectangle"},
    ],
    "imagePath": "a.png",
    "imageData": None,
    "imageHeight": 10,
    "imageWidth": 10,
}
VIA = {
    "a.png100": {
        "filename": "a.png",
        "size": 100,
        "regions": [
            {
                "shape_attributes": {
                    "name": "polygon",
                    "all_points_x": [1, 8, 8],
                    "all_points_y": [1, 1, 8],
                },
                "region_attributes": {"label": "beaker"},
            },
            {
                "shape_attributes": {"name": "ellipse", "cx": 5, "cy": 5, "rx": 2, "ry": 3},
                "region_attributes": {"label": "flask"},
            },
        ],
        "file_attributes": {"width": "10", "height": "10"},
    }
}
LABPICS = {
    "Vessels": {
        "1": {"MaskFilePath": "/Vessels/1.png", "VesselType_ClassNames": ["Beaker"]},
    },
    "MaterialsAndParts": {},
}
CVAT = b"""<?xml version="1.0" encoding="utf-8"?>
<annotations><version>1.1</version>
<image id="0" name="a.png" width="10" height="10">
<polygon label="beaker" occluded="0" points="1,1;8,1;8,8" z_order="0"/>
<box label="flask" xtl="1" ytl="1" xbr="5" ybr="5" rotation="10"/>
<mask label="flask" left="2" top="2" width="3" height="2" rle="1,4,1"/>
</image></annotations>
"""
YOLO_YAML = b"names: [beaker, flask]\ntrain: images/train\n"
YOLO_LABELS = b"0 0.1 0.1 0.8 0.1 0.8 0.8\n1 0.5 0.5 0.2 0.2\n"


@pytest.fixture(scope="module")
def workdir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="labglass_fuzz_"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _fresh(workdir: Path) -> Path:
    d = Path(tempfile.mkdtemp(dir=workdir))
    return d


#: reader name -> (the valid annotation file's bytes, how to lay out a dataset around given
#: annotation bytes: returns the path given to the reader)
Layout = Callable[[Path, bytes], Path]


def _coco(d: Path, data: bytes) -> Path:
    (d / "gt.json").write_bytes(data)
    return d / "gt.json"


def _labelme(d: Path, data: bytes) -> Path:
    (d / "a.json").write_bytes(data)
    return d / "a.json"


def _via(d: Path, data: bytes) -> Path:
    (d / "a.png").write_bytes(_png())
    (d / "via.json").write_bytes(data)
    return d / "via.json"


def _cvat(d: Path, data: bytes) -> Path:
    (d / "annotations.xml").write_bytes(data)
    return d / "annotations.xml"


def _yolo_yaml(d: Path, data: bytes) -> Path:
    (d / "images" / "train").mkdir(parents=True)
    (d / "labels" / "train").mkdir(parents=True)
    (d / "images" / "train" / "a.png").write_bytes(_png())
    (d / "labels" / "train" / "a.txt").write_bytes(YOLO_LABELS)
    (d / "data.yaml").write_bytes(data)
    return d


def _yolo_labels(d: Path, data: bytes) -> Path:
    _yolo_yaml(d, YOLO_YAML)
    (d / "labels" / "train" / "a.txt").write_bytes(data)
    return d


def _mask_png(d: Path, data: bytes) -> Path:
    (d / "a.png").write_bytes(_png())
    (d / "a-mask.png").write_bytes(data)
    return d / "a-mask.png"


def _labpics(d: Path, data: bytes) -> Path:
    s = d / "sample"
    (s / "Vessels").mkdir(parents=True)
    PILImage.new("RGB", (10, 10)).save(s / "Image.jpg")
    (s / "Vessels" / "1.png").write_bytes(_png())
    (s / "Data.json").write_bytes(data)
    return d


def _json(doc: Any) -> bytes:
    return json.dumps(doc).encode()


READERS: dict[str, tuple[bytes, Layout]] = {
    "coco": (_json(COCO), _coco),
    "labelme": (_json(LABELME), _labelme),
    "via": (_json(VIA), _via),
    "cvat": (CVAT, _cvat),
    "yolo_seg": (YOLO_YAML, _yolo_yaml),
    "mask_png": (_png(), _mask_png),
    "labpics": (_json(LABPICS), _labpics),
}
JSON_READERS = {"coco": COCO, "labelme": LABELME, "via": VIA, "labpics": LABPICS}


def test_every_registered_reader_is_fuzzed() -> None:
    readable = {name for name, spec in FORMATS.items() if spec.reader is not None}
    assert readable == set(READERS)


def _read(workdir: Path, fmt: str, data: bytes, layout: Layout | None = None) -> None:
    src = (layout or READERS[fmt][1])(_fresh(workdir), data)
    try:
        ds, _ = read_dataset(fmt, src)
    except LabglassError as exc:
        text = exc.one_line()
        assert "\n" not in text and text
        return
    for img in ds.images:  # what came through is safe to rasterise
        assert 0 < img.width * img.height <= 100_000_000
        for inst in img.instances:
            if not inst.box_only:
                inst.area(img.height, img.width)


@pytest.mark.parametrize("fmt", sorted(READERS))
def test_the_valid_minimal_file_reads(workdir: Path, fmt: str) -> None:
    data, layout = READERS[fmt]
    ds, _ = read_dataset(fmt, layout(_fresh(workdir), data))
    assert ds.num_instances >= 1


def _flip(data: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (position, kind, byte) edits: 0 replaces a byte, 1 inserts one, 2 deletes one."""
    buf = bytearray(data)
    for pos, kind, byte in edits:
        if not buf:
            break
        at = pos % len(buf)
        if kind == 0:
            buf[at] = byte
        elif kind == 1:
            buf.insert(at, byte)
        else:
            del buf[at]
    return bytes(buf)


EDITS = st.lists(
    st.tuples(st.integers(0, 10**6), st.integers(0, 2), st.integers(0, 255)), min_size=1, max_size=6
)


@pytest.mark.parametrize("fmt", sorted(READERS))
@FUZZ
@given(data=st.binary(max_size=200) | st.builds(lambda e: e, st.just(b"")), edits=EDITS)
def test_any_bytes_and_flipped_bytes(workdir: Path, fmt: str, data: bytes, edits: list) -> None:
    _read(workdir, fmt, data)
    _read(workdir, fmt, _flip(READERS[fmt][0], edits))


@pytest.mark.parametrize("fmt", sorted(READERS))
@FUZZ
@given(value=JSON_VALUES)
def test_any_json_value(workdir: Path, fmt: str, value: Any) -> None:
    _read(workdir, fmt, json.dumps(value).encode())


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.extend(_paths(v, (*prefix, k)))
    elif isinstance(doc, list):
        for k, v in enumerate(doc):
            out.extend(_paths(v, (*prefix, k)))
    return out


def _replaced(doc: Any, path: tuple, value: Any, drop: bool) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if drop:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


@pytest.mark.parametrize("fmt", sorted(JSON_READERS))
@FUZZ
@given(data=st.data())
def test_mutations_of_a_valid_file(workdir: Path, fmt: str, data: st.DataObject) -> None:
    doc = JSON_READERS[fmt]
    doc_paths = _paths(doc)
    for _ in range(2):
        path = data.draw(st.sampled_from(doc_paths))
        value = data.draw(JSON_VALUES)
        drop = bool(path) and data.draw(st.booleans())
        doc = _replaced(doc, path, value, drop)
        doc_paths = _paths(doc)
    _read(workdir, fmt, json.dumps(doc).encode())


@FUZZ
@given(data=st.data())
def test_validate_reports_any_coco_mutation_as_findings(workdir: Path, data: st.DataObject) -> None:
    """``labglass validate`` reads leniently (bad records become findings): still no exception."""
    from labglass_is.validate import validate_path

    doc: Any = COCO
    for _ in range(2):
        path = data.draw(st.sampled_from(_paths(doc)))
        drop = bool(path) and data.draw(st.booleans())
        doc = _replaced(doc, path, data.draw(JSON_VALUES), drop)
    src = _coco(_fresh(workdir), json.dumps(doc).encode())
    _, findings = validate_path(src)
    assert all("\n" not in f.one_line() for f in findings)


LINE_TOKENS = st.sampled_from(
    ["0", "1", "2", "-1", "0.5", "1e308", "nan", "inf", "-inf", "1e9", "x", "", "9" * 5000]
)


@FUZZ
@given(lines=st.lists(st.lists(LINE_TOKENS, max_size=9), max_size=4))
def test_yolo_label_lines(workdir: Path, lines: list[list[str]]) -> None:
    text = "\n".join(" ".join(tokens) for tokens in lines).encode()
    _read(workdir, "yolo_seg", text, _yolo_labels)


CVAT_VALUES = st.sampled_from(
    ["1", "-1", "0", "1e308", "nan", "inf", "1e9", "x", "", "1,2", "1,2;3", "5,-3,1000", "9" * 50]
)
CVAT_FIELDS = [
    ("image", "width"), ("image", "height"), ("image", "id"), ("polygon", "points"),
    ("box", "xtl"), ("box", "rotation"), ("mask", "left"), ("mask", "width"), ("mask", "rle"),
    ("polygon", "z_order"),
]  # fmt: skip


@FUZZ
@given(changes=st.lists(st.tuples(st.sampled_from(CVAT_FIELDS), CVAT_VALUES), max_size=4))
# found by this test in CI: int(1e308) + int(1e308) is exact, then overflows a float
@example(changes=[(("mask", "left"), "1e308"), (("mask", "width"), "1e308")])
def test_cvat_attribute_mutations(workdir: Path, changes: list) -> None:
    import re

    text = CVAT.decode()
    for (tag, attr), value in changes:
        pattern = re.compile(rf'(<{tag}\b[^>]*?\b{attr}=")[^"]*(")')
        text = pattern.sub(lambda m, v=value: m.group(1) + v + m.group(2), text)
    _read(workdir, "cvat", text.encode())


@pytest.mark.parametrize(
    "prolog",
    [
        b'<?xml version="1.0"?><!DOCTYPE a [<!ENTITY x "xxxxxxxxxx">]>',
        b'<?xml version="1.0"?><!DOCTYPE annotations SYSTEM "file:///etc/passwd">',
        b'<?xml version="1.0" encoding="klingon"?>',
    ],
)
def test_cvat_declarations_and_encodings_are_refused(workdir: Path, prolog: bytes) -> None:
    body = CVAT.split(b"?>", 1)[1]
    with pytest.raises(LabglassError) as exc:
        read_dataset("cvat", _cvat(_fresh(workdir), prolog + body))
    assert "annotations.xml" in str(exc.value)


def test_cvat_latin1_names_the_byte(workdir: Path) -> None:
    body = CVAT.replace(b'encoding="utf-8"', b"").replace(
        b"a.png", "caf\u00e9.png".encode("latin-1")
    )
    with pytest.raises(LabglassError, match="not UTF-8 .*byte 0xe9 at offset"):
        read_dataset("cvat", _cvat(_fresh(workdir), body))
