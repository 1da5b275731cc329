"""The README's lab path on real footage, annotated as a lab would in the plain LabelMe tool:

frames (../shared/fixtures/lab_video) -> LabelMe JSON beside each kept frame, written the way
the LabelMe tool writes it (``imagePath`` relative, ``imageData`` null, a polygon per object, no
provenance of any kind) -> ``convert --manifest`` -> ``validate`` -> ``split --group-by
cluster`` -> ``split --audit`` -> ``stats``. Without the manifest the provenance is simply not
there: ``--group-by video`` must say how to get it, ``--group-by cluster`` computes the clusters
from the images, and ``--group-by image`` warns that near-duplicates may leak.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from labglass_is.frames import read_manifest
from tests.conftest import fixture_path


def _labelme_tool_json(file_name: str, width: int, height: int, k: int) -> dict:
    # A labelme 5.x file as the tool saves it: keys in its order, shape flags/description/mask
    # present and empty, nothing of ours. The outlines only need to be plausible polygons.
    cx = width // 2 + (k % 5) * 7
    shapes = [
        {
            "label": "graduated_cylinder",
            "points": [[cx - 40, 60.5], [cx + 40, 60.5], [cx + 36, 420.25], [cx - 36, 420.25]],
            "group_id": None,
            "description": "",
            "shape_type": "polygon",
            "flags": {},
            "mask": None,
        }
    ]
    if k % 3 == 0:
        shapes.append(
            {
                "label": "beaker",
                "points": [[40, 300], [160, 300], [150, 440], [50, 440]],
                "group_id": None,
                "description": "",
                "shape_type": "polygon",
                "flags": {},
                "mask": None,
            }
        )
    return {
        "version": "5.5.0",
        "flags": {},
        "shapes": shapes,
        "imagePath": file_name,
        "imageData": None,
        "imageHeight": height,
        "imageWidth": width,
    }


@pytest.fixture(scope="module")
def annotated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``labglass frames`` on the real video, then one LabelMe file beside every kept frame."""
    from labglass_is.cli import main

    root = tmp_path_factory.mktemp("lab")
    video = fixture_path("lab_video", "graduated_cylinder_848x464.mp4")
    assert main(["frames", str(video), "--out", str(root / "frames"), "--quiet"]) == 0
    entries = read_manifest(root / "frames")
    assert len(entries) >= 10
    for k, e in enumerate(entries):
        image = root / "frames" / e.file
        doc = _labelme_tool_json(image.name, e.width, e.height, k)
        image.with_suffix(".json").write_text(json.dumps(doc, indent=2))
    return root


def test_labelme_tool_frames_convert_split_stats(annotated: Path, run_cli) -> None:
    root = annotated
    frames, images = root / "frames", root / "frames" / "images"
    n = len(read_manifest(frames))
    code, out, err = run_cli(
        "convert",
        images,
        root / "dataset.json",
        "--from",
        "labelme",
        "--to",
        "coco",
        "--manifest",
        frames / "manifest.jsonl",
    )
    assert code == 0, err
    assert f"{n} of {n} images matched by file name" in out
    doc = json.loads((root / "dataset.json").read_text())
    provs = [im["labglass_provenance"] for im in doc["images"]]
    assert all(p["video_id"] and p["frame_index"] >= 0 for p in provs)
    clusters = {p["cluster_id"] for p in provs}
    assert len(clusters) >= 3

    code, out, err = run_cli("validate", root / "dataset.json", "--images", images)
    assert code == 0, out + err

    code, out, err = run_cli(
        "split",
        root / "dataset.json",
        "--out",
        root / "splits",
        "--group-by",
        "cluster",
        "--images",
        images,
    )
    assert code == 0, out + err
    assert "leak audit: no leaks found" in out
    where: dict[int, set[str]] = {}
    total = 0
    for name in ("train", "val", "test"):
        split = json.loads((root / "splits" / f"{name}.json").read_text())
        total += len(split["images"])
        for im in split["images"]:
            where.setdefault(im["labglass_provenance"]["cluster_id"], set()).add(name)
    assert total == n and all(len(s) == 1 for s in where.values())
    assert len({s for v in where.values() for s in v}) >= 2  # the clusters did spread

    code, out, err = run_cli("split", "--audit", root / "splits", "--images", images)
    assert code == 0 and "no leaks found" in out, err
    code, out, err = run_cli("stats", root / "splits", "--out", root / "card")
    assert code == 0, err
    card = (root / "card" / "dataset_card.md").read_text()
    assert "graduated_cylinder" in card and "## Split balance" in card


def test_without_a_manifest(annotated: Path, run_cli) -> None:
    root = annotated
    images = root / "frames" / "images"
    code, _, err = run_cli(
        "convert", images, root / "plain.json", "--from", "labelme", "--to", "coco"
    )
    assert code == 0, err
    doc = json.loads((root / "plain.json").read_text())
    assert not any("video_id" in im.get("labglass_provenance", {}) for im in doc["images"])

    code, _, err = run_cli("split", root / "plain.json", "--out", root / "s_video")
    assert code == 1 and "has no provenance video_id" in err and "--manifest" in err

    code, out, err = run_cli(
        "split",
        root / "plain.json",
        "--out",
        root / "s_cluster",
        "--group-by",
        "cluster",
        "--images",
        images,
    )
    assert code == 0, out + err
    n = len(doc["images"])
    assert f"{n} image(s) had no cluster id" in out and "leak audit: no leaks found" in out
    report = json.loads((root / "s_cluster" / "split_report.json").read_text())
    assert report["provenance"]["clusters_computed"]["images"] == n
    # hashed from the written JPEGs, the clusters are the frame filter's own (5 on this video)
    computed = {}
    for name in ("train", "val", "test"):
        for im in json.loads((root / "s_cluster" / f"{name}.json").read_text())["images"]:
            computed[im["file_name"]] = im["labglass_provenance"]["cluster_id"]
    recorded = {Path(e.file).name: e.cluster_id for e in read_manifest(root / "frames")}
    assert _partition(computed) == _partition(recorded)

    # no images to hash: say so instead of guessing
    code, _, err = run_cli(
        "split", root / "plain.json", "--out", root / "s_none", "--group-by", "cluster"
    )
    assert code == 1 and "have no cluster id" in err and "--images" in err

    code, out, err = run_cli(
        "split",
        root / "plain.json",
        "--out",
        root / "s_image",
        "--group-by",
        "image",
        "--images",
        images,
    )
    assert "near-duplicate frames" in err and "may land in different splits" in err
    assert code in (0, 1)  # 1 when the audit then finds the neighbouring frames it warned of
    assert (
        sum(json.loads((root / "s_image" / "split_report.json").read_text())["groups"].values())
        == n
    )
    # the splits by image, audited by video through the manifest: the one video is everywhere
    code, out, err = run_cli(
        "split",
        "--audit",
        root / "s_image",
        "--group-by",
        "video",
        "--manifest",
        root / "frames" / "manifest.jsonl",
    )
    assert code == 1 and "images matched by file name" in out and "leak (group)" in err


def _partition(label_of: dict[str, int]) -> set[frozenset[str]]:
    groups: dict[int, set[str]] = {}
    for name, label in label_of.items():
        groups.setdefault(label, set()).add(name)
    return {frozenset(g) for g in groups.values()}


def test_manifest_that_matches_nothing_is_an_error(annotated: Path, run_cli, tmp_path) -> None:
    entries = (annotated / "frames" / "manifest.jsonl").read_text().splitlines()
    wrong = tmp_path / "other.jsonl"
    wrong.write_text(
        "".join(
            json.dumps({**json.loads(line), "file": f"images/other_{k}.jpg"}) + "\n"
            for k, line in enumerate(entries)
        )
    )
    code, _, err = run_cli(
        "convert",
        annotated / "frames" / "images",
        tmp_path / "x.json",
        "--from",
        "labelme",
        "--to",
        "coco",
        "--manifest",
        wrong,
    )
    assert code == 1 and "no image matched the manifest by file name" in err
    assert str(wrong) in err and not (tmp_path / "x.json").exists()
