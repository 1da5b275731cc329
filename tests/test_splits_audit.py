"""The leak audit finds a planted near-duplicate across splits, and nothing in clean splits."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from labglass_is.dataset import Dataset, Image, Instance, Provenance
from labglass_is.errors import LabglassError
from labglass_is.frames.synthetic import photo_mosaic
from labglass_is.io.coco import write_coco
from labglass_is.splits import audit_leaks, split_dataset, write_split
from labglass_is.taxonomy import default_taxonomy

W, H = 160, 120


def _images(root: Path, n_videos: int = 6, per_video: int = 3) -> Dataset:
    """Distinct views of a photo mosaic: far apart between videos, close within one."""
    canvas = photo_mosaic()
    tax = default_taxonomy()
    images, iid = [], 0
    for v in range(n_videos):
        for f in range(per_video):
            iid += 1
            y = (v // 3) * 540 + 100
            x = (v % 3) * 640 + 100 + 25 * f
            name = f"v{v}_{f}.jpg"
            cv2.imwrite(str(root / name), canvas[y : y + H, x : x + W])
            images.append(
                Image(
                    id=iid,
                    file_name=name,
                    width=W,
                    height=H,
                    instances=[
                        Instance(
                            category_id=1 + v % 3,
                            polygons=[[[5.0, 5.0], [50.0, 5.0], [50.0, 50.0]]],
                        )
                    ],
                    provenance=Provenance(video_id=f"v{v}", frame_index=f),
                )
            )
    return Dataset(images, tax)


@pytest.fixture
def clean(tmp_path: Path) -> tuple[Path, Dataset]:
    root = tmp_path / "images"
    root.mkdir()
    return root, _images(root)


def test_clean_group_split_has_no_leaks(clean: tuple[Path, Dataset]) -> None:
    root, ds = clean
    res = split_dataset(ds, ratios=(0.5, 0.5), group_by="video", seed=0)
    assert audit_leaks(res.splits, root, threshold=6, group_by="video") == []


def test_planted_duplicate_is_found(clean: tuple[Path, Dataset]) -> None:
    root, ds = clean
    res = split_dataset(ds, ratios=(0.5, 0.5), group_by="video", seed=0)
    victim = res.splits["train"].images[0]
    # The same frame exported again: re-encoded at another quality, a little noise.
    pixels = cv2.imread(str(root / victim.file_name)).astype(np.float32)
    pixels += np.random.default_rng(0).normal(0, 2, pixels.shape)
    cv2.imwrite(
        str(root / "copy.jpg"),
        np.clip(pixels, 0, 255).astype(np.uint8),
        [cv2.IMWRITE_JPEG_QUALITY, 70],
    )
    planted = Image(
        id=999, file_name="copy.jpg", width=W, height=H, provenance=Provenance(video_id="elsewhere")
    )
    res.splits["test"].images.append(planted)
    leaks = audit_leaks(res.splits, root, threshold=6)
    assert [(lk.kind, lk.file_a, lk.file_b) for lk in leaks] == [
        ("near_duplicate", victim.file_name, "copy.jpg")
    ]
    assert leaks[0].distance is not None and leaks[0].distance <= 6


def test_group_and_same_file_leaks(clean: tuple[Path, Dataset]) -> None:
    root, ds = clean
    splits = {"train": ds.subset({1, 2, 4}), "test": ds.subset({3, 4})}
    kinds = sorted(lk.kind for lk in audit_leaks(splits, None, group_by="video"))
    # image 3 shares video v0 with 1 and 2; image 4 is in both splits (and its video too).
    assert kinds == ["group", "group", "same_file"]


def test_missing_image_names_the_file(clean: tuple[Path, Dataset]) -> None:
    root, ds = clean
    (root / ds.images[0].file_name).unlink()
    splits = {"train": ds.subset({1}), "test": ds.subset({4})}
    with pytest.raises(LabglassError, match="v0_0.jpg.*split train"):
        audit_leaks(splits, root)


def test_cli_split_then_audit(clean: tuple[Path, Dataset], tmp_path: Path, run_cli) -> None:
    root, ds = clean
    src = tmp_path / "ds.json"
    write_coco(ds, src)
    out = tmp_path / "splits"
    code, stdout, err = run_cli(
        "split", src, "--out", out, "--ratios", "0.5", "0.5", "--images", root
    )
    assert code == 0, err
    assert "leak audit: no leaks found" in stdout
    code, stdout, _ = run_cli("split", "--audit", out, "--images", root)
    assert code == 0 and "no leaks found" in stdout
    # Plant a duplicate of a train image into test.json and audit again: exit 1, listed.
    test_doc = json.loads((out / "test.json").read_text())
    train_doc = json.loads((out / "train.json").read_text())
    dup = dict(train_doc["images"][0], id=12345)
    test_doc["images"].append(dup)
    (out / "test.json").write_text(json.dumps(test_doc))
    code, stdout, err = run_cli("split", "--audit", out, "--images", root)
    assert code == 1
    assert dup["file_name"] in err and "same_file" in stdout


def test_write_split_report_records_audit(clean: tuple[Path, Dataset], tmp_path: Path) -> None:
    root, ds = clean
    res = split_dataset(ds, ratios=(0.7, 0.1, 0.2), group_by="video", seed=2)
    paths = write_split(res, tmp_path / "s")
    assert {"train", "val", "test", "report_json", "report_md"} <= set(paths)
    rep = json.loads(paths["report_json"].read_text())
    assert sum(rep["images"].values()) == len(ds.images)


def test_a_category_in_fewer_groups_than_splits_is_named():
    """A slender class found in one scene cannot be spread over three splits that keep scenes
    whole: the report says so instead of claiming balance."""
    tax = default_taxonomy()
    beaker, dropper = tax.by_name("beaker").id, tax.by_name("dropper").id
    square = [np.array([[1.0, 1.0], [8.0, 1.0], [8.0, 8.0], [1.0, 8.0]])]
    images = []
    for k in range(12):
        cats = [beaker] + ([dropper] if k < 3 else [])  # droppers only in scene 0
        images.append(
            Image(
                id=k + 1,
                file_name=f"f{k}.png",
                width=10,
                height=10,
                instances=[Instance(category_id=c, polygons=square) for c in cats],
                provenance=Provenance(scene_id=f"s{k // 3}"),
            )
        )
    res = split_dataset(Dataset(images=images, taxonomy=tax), (0.5, 0.25, 0.25), group_by="scene")
    warnings = res.report.warnings
    assert any(
        w.startswith("dropper (slender): all 3 instances are in 1 scene group") for w in warnings
    ), warnings
    assert not any(w.startswith("beaker") for w in warnings)
