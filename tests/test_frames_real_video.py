"""The frame filter on real footage: ../shared/fixtures/lab_video (287 frames, 29.9 fps, a still
start of 13 frames, then a hand picks the cylinder up and turns it).

Pinned with the default settings (measured when the defaults were chosen): 34 kept frames in
5 near-duplicate clusters, one of the 13 still frames and 33 of the 274 moving ones; with the
minimum interval off, the content filters alone keep 1 still and 51 moving frames (the temporal
gate drops 198, the global near-duplicate pass 37 more).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from labglass_is import imagehash
from labglass_is.errors import LabglassError
from labglass_is.frames import FrameFilterConfig, analysis, extract_frames, read_manifest
from tests.conftest import fixture_path

STILL_LAST = 12  # frames 0..12 are the still start (checked by eye and by frame differences)


def _video() -> Path:
    return fixture_path("lab_video", "graduated_cylinder_848x464.mp4")


@pytest.fixture(scope="module")
def extracted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lab_video")
    extract_frames([_video()], out, FrameFilterConfig(), progress=False)
    return out


def _split_counts(indices: list[int]) -> tuple[int, int]:
    still = sum(i <= STILL_LAST for i in indices)
    return still, len(indices) - still


def test_keeps_a_small_fraction_of_the_still_part(extracted: Path) -> None:
    entries = read_manifest(extracted)
    still, moving = _split_counts([e.frame_index for e in entries])
    assert 20 <= len(entries) <= 50
    assert still <= 2
    assert still / (STILL_LAST + 1) < moving / (287 - STILL_LAST - 1)


def test_content_filters_alone_prefer_motion(tmp_path: Path) -> None:
    report = extract_frames(
        [_video()], tmp_path, FrameFilterConfig(min_interval_s=0), progress=False
    )
    still, moving = _split_counts([e.frame_index for e in read_manifest(tmp_path)])
    assert still <= 2
    assert 35 <= moving <= 100
    assert still / 13 < 0.5 * moving / 274
    assert report.dropped.get("temporal", 0) > 100


def test_no_two_kept_frames_are_duplicates(extracted: Path) -> None:
    """Re-measured from the written JPEGs, as a user would: no pair within the pHash distance
    is confirmed by SSIM (0.01 of slack for the JPEG round trip)."""
    cfg = FrameFilterConfig()
    entries = read_manifest(extracted)
    hashes, thumbs = [], []
    for e in entries:
        gray = imagehash.analysis_image(cv2.imread(str(extracted / e.file)), cfg.analysis_width)
        hashes.append(imagehash.phash(gray))
        thumbs.append(analysis.thumbnail(gray, cfg.ssim_width))
    for i in range(len(entries)):
        for j in range(i + 1, len(entries)):
            if imagehash.hamming(hashes[i], hashes[j]) <= cfg.dup_hamming:
                assert analysis.ssim(thumbs[i], thumbs[j]) < cfg.dup_ssim + 0.01, (i, j)


def test_manifest_is_consistent_with_the_files(extracted: Path) -> None:
    entries = read_manifest(extracted)
    ts = [e.timestamp_s for e in entries]
    idx = [e.frame_index for e in entries]
    assert ts == sorted(ts) and len(set(ts)) == len(ts)
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    for e in entries:
        assert abs(e.timestamp_s - e.frame_index / 29.895833) < 0.05
        img = cv2.imread(str(extracted / e.file))
        assert img is not None and img.shape[:2] == (e.height, e.width) == (464, 848)
        assert len(e.hash) == 16 and e.sharpness > 0
    on_disk = {f"images/{p.name}" for p in (extracted / "images").iterdir()}
    assert on_disk == {e.file for e in entries}
    clusters = sorted({e.cluster_id for e in entries})
    assert clusters == list(range(len(clusters)))
    # Every frame is accounted for: kept, or dropped before a kept one, or after the last.
    report = json.loads((extracted / "extraction_report.json").read_text())
    video = report["videos"][0]
    dropped = sum(sum(e.dropped_before.values()) for e in entries)
    dropped += sum(video["dropped_after_last_kept"].values())
    assert dropped + len(entries) == video["frames_read"] == 287
    assert sum(video["dropped"].values()) == dropped


def test_rerun_resumes_without_duplicating(extracted: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(extracted, out)
    before = (out / "manifest.jsonl").read_bytes()
    report = extract_frames([_video()], out, FrameFilterConfig(), progress=False)
    assert report.videos[0].resumed
    assert (out / "manifest.jsonl").read_bytes() == before
    # An interrupted run: the video's part is gone and some frames were never written.
    (out / ".labglass_frames" / "parts" / "graduated_cylinder_848x464.json").unlink()
    lost = sorted((out / "images").iterdir())[:3]
    for p in lost:
        p.unlink()
    (out / "images" / ".half_written.jpg.tmp").write_bytes(b"\x00")
    report = extract_frames([_video()], out, FrameFilterConfig(), progress=False)
    assert not report.videos[0].resumed
    assert (out / "manifest.jsonl").read_bytes() == before
    assert all(p.exists() for p in lost)
    assert not (out / "images" / ".half_written.jpg.tmp").exists()
    assert len(list((out / "images").iterdir())) == len(read_manifest(out))


def test_changed_settings_refuse_to_mix(extracted: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(extracted, out)
    before = (out / "manifest.jsonl").read_bytes()
    with pytest.raises(LabglassError, match="different filter settings.*min_interval_s"):
        extract_frames([_video()], out, FrameFilterConfig(min_interval_s=0.5), progress=False)
    assert (out / "manifest.jsonl").read_bytes() == before
    report = extract_frames(
        [_video()], out, FrameFilterConfig(min_interval_s=0.5), progress=False, restart=True
    )
    entries = read_manifest(out)
    gaps = np.diff([e.timestamp_s for e in entries])
    assert report.kept > 0 and gaps.min() >= 0.5 - 1e-6
    # The frames of the forgotten run are gone: the folder holds exactly the new manifest.
    assert {f"images/{p.name}" for p in (out / "images").iterdir()} == {e.file for e in entries}
