"""Broken input is reported per video and the run goes on; the CLI fails only when nothing
could be read at all."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from labglass_is.errors import LabglassError
from labglass_is.frames import FrameFilterConfig, extract_frames, read_manifest
from labglass_is.frames.synthetic import make_redundancy_video


def _noise_video(path: Path, n: int = 60) -> None:
    rng = np.random.default_rng(0)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for _ in range(n):
        w.write(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
    w.release()


@pytest.fixture
def videos(tmp_path: Path) -> dict[str, Path]:
    good = tmp_path / "good.avi"
    make_redundancy_video(good, n_views=10, size=(160, 120), step=40)
    full = tmp_path / "full.avi"
    _noise_video(full)
    truncated = tmp_path / "truncated.avi"
    data = full.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])  # the stream stops part way
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"this is not a video\n" * 50)
    return {
        "good": good,
        "truncated": truncated,
        "empty": empty,
        "garbage": garbage,
        "missing": tmp_path / "missing.mp4",
    }


def test_each_broken_video_is_reported_and_the_rest_extracted(
    videos: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    report = extract_frames(list(videos.values()), out, progress=False)
    by_id = {v.video_id: v for v in report.videos}
    assert by_id["good"].status == "ok" and by_id["good"].kept > 0
    trunc = by_id["truncated"]
    assert trunc.status == "truncated"
    assert 0 < trunc.frames_read < trunc.frames_announced == 60
    assert "stopped decoding at frame" in trunc.message and trunc.kept > 0
    assert by_id["empty"].status == "empty"
    assert by_id["garbage"].status == "unreadable"
    assert by_id["missing"].status == "missing"
    entries = read_manifest(out)
    assert {e.video_id for e in entries} == {"good", "truncated"}
    assert report.any_readable
    assert sorted(v.video_id for v in report.problems) == [
        "empty",
        "garbage",
        "missing",
        "truncated",
    ]
    written = json.loads((out / "extraction_report.json").read_text())
    assert {v["video_id"]: v["status"] for v in written["videos"]}["truncated"] == "truncated"


def test_cli_warns_per_video_and_exits_zero_when_something_was_read(
    videos: dict[str, Path], tmp_path: Path, run_cli
) -> None:
    code, out, err = run_cli("frames", *videos.values(), "--out", tmp_path / "o", "--quiet")
    assert code == 0
    for name in ("truncated", "empty", "garbage", "missing"):
        assert str(videos[name]) in err
    assert "kept" in out and "manifest:" in out


def test_cli_exits_non_zero_when_nothing_could_be_read(
    videos: dict[str, Path], tmp_path: Path, run_cli
) -> None:
    code, _, err = run_cli("frames", videos["empty"], videos["garbage"], "--out", tmp_path / "o")
    assert code == 1
    assert "not a single frame" in err


def test_bad_settings_are_one_line_errors(tmp_path: Path, run_cli) -> None:
    with pytest.raises(LabglassError, match="stride"):
        FrameFilterConfig(stride=0)
    with pytest.raises(LabglassError, match="name_template"):
        FrameFilterConfig(name_template="{video_id}.{ext}")
    code, _, err = run_cli("frames", tmp_path / "x.mp4", "--out", tmp_path / "o", "--dup-ssim", "3")
    assert code == 1 and err.count("\n") == 1 and "dup_ssim" in err


def test_stride_and_time_range(videos: dict[str, Path], tmp_path: Path) -> None:
    cfg = FrameFilterConfig(
        stride=2, start_s=0.2, end_s=1.0, min_interval_s=0, gate="off", relative_sharpness=0
    )
    report = extract_frames([videos["good"]], tmp_path, cfg, progress=False)
    entries = read_manifest(tmp_path)
    assert entries and all(e.frame_index % 2 == 0 for e in entries)
    assert all(0.2 - 1e-6 <= e.timestamp_s <= 1.0 + 1e-6 for e in entries)
    assert report.videos[0].dropped["stride"] > 0
    assert report.videos[0].dropped["out_of_range"] > 0
    assert report.videos[0].status == "ok"  # stopping at end_s is not truncation


def test_cli_json_report_and_manifest_reader(
    videos: dict[str, Path], tmp_path: Path, run_cli
) -> None:
    code, out, _ = run_cli(
        "frames",
        videos["good"],
        "--out",
        tmp_path / "o",
        "--json",
        "--format",
        "png",
        "--min-interval",
        "0",
    )
    assert code == 0
    report = json.loads(out)
    entries = read_manifest(tmp_path / "o" / "manifest.jsonl")
    assert report["kept"] == len(entries) > 0
    assert all(e.file.endswith(".png") and (tmp_path / "o" / e.file).is_file() for e in entries)
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"video_id": "a"}\n')
    with pytest.raises(LabglassError, match=r"bad.jsonl: line 1: missing video_path"):
        read_manifest(bad)


def test_a_truncated_video_gets_our_line_not_ffmpegs(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from conftest import fixture_path

    real = fixture_path("lab_video", "graduated_cylinder_848x464.mp4").read_bytes()
    broken = tmp_path / "cut.mp4"
    broken.write_bytes(real[2000:5000])  # no moov atom
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"}
    run = subprocess.run(
        [sys.executable, "-m", "labglass_is", "frames", broken, "--out", tmp_path / "o", "--quiet"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 1
    assert "moov atom" not in run.stderr
    assert "cut" in run.stderr and "could not open it as a video" in run.stderr
