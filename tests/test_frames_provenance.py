"""Joining the frames manifest onto annotated images by file name (frames/provenance.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from labglass_is.dataset import Dataset, Image, Provenance
from labglass_is.errors import LabglassError
from labglass_is.frames import ManifestEntry, join_manifest, write_manifest
from labglass_is.taxonomy import default_taxonomy


def _entry(file: str, video: str, frame: int, cluster: int) -> ManifestEntry:
    return ManifestEntry(
        video_id=video,
        video_path=f"videos/{video}.mp4",
        frame_index=frame,
        timestamp_s=frame / 30,
        sharpness=100.0,
        hash="00ff00ff00ff00ff",
        cluster_id=cluster,
        file=file,
        width=64,
        height=48,
    )


def _ds(*names: str) -> Dataset:
    images = [
        Image(
            id=k + 1,
            file_name=n,
            width=64,
            height=48,
            provenance=Provenance(source_file=n.rsplit(".", 1)[0] + ".json"),
        )
        for k, n in enumerate(names)
    ]
    return Dataset(images, default_taxonomy())


def test_matches_by_base_name_and_keeps_the_annotation_file(tmp_path: Path) -> None:
    path = write_manifest(
        [_entry("images/v1_000010.jpg", "v1", 10, 0), _entry("images/v1_000040.jpg", "v1", 40, 1)],
        tmp_path / "manifest.jsonl",
    )
    ds = _ds("v1_000040.jpg", "../frames/images/v1_000010.jpg", "extra.jpg")
    rep = join_manifest(ds, path)
    assert (rep.images, rep.matched, rep.unmatched, rep.ambiguous) == (3, 2, ["extra.jpg"], [])
    a, b, c = (im.provenance for im in ds.images)
    assert (a.video_id, a.frame_index, a.cluster_id) == ("v1", 40, 1)
    assert (b.video_id, b.frame_index, b.cluster_id) == ("v1", 10, 0)
    assert abs(b.timestamp_s - 10 / 30) < 1e-12
    assert a.source_file == "v1_000040.json" and a.extra["video_path"] == "videos/v1.mp4"
    assert c.video_id is None
    assert rep.summary() == (
        f"provenance from {path}: 2 of 3 images matched by file name; not matched: extra.jpg"
    )


def test_shared_base_names_go_by_the_longest_common_folder_suffix() -> None:
    entries = [_entry("day1/images/f.jpg", "d1", 1, 0), _entry("day2/images/f.jpg", "d2", 1, 1)]
    ds = _ds("day2/images/f.jpg", "images/f.jpg", "g.jpg")
    ds.images[2].file_name = "day1/f.jpg"  # day1 shares only the name: still ambiguous
    rep = join_manifest(ds, entries)
    assert ds.images[0].provenance.video_id == "d2"
    assert rep.ambiguous == ["images/f.jpg", "day1/f.jpg"]
    assert rep.matched == 1 and "(2 ambiguous)" in rep.summary()


def test_a_manifest_matching_nothing_is_refused(tmp_path: Path) -> None:
    path = write_manifest([_entry("images/v_1.jpg", "v", 1, 0)], tmp_path / "m.jsonl")
    with pytest.raises(LabglassError) as exc:
        join_manifest(_ds("a.jpg", "b.jpg"), path)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and "no image matched" in msg and "'a.jpg'" in msg
