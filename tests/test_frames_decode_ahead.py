"""Decoding on a second thread changes nothing: the same reports, candidates and SSIMs as
decoding in line, whatever the range, stride or interval, and no thread outlives a video."""

from __future__ import annotations

import threading
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from labglass_is.frames import FrameFilterConfig
from labglass_is.frames import video as video_mod
from labglass_is.frames.video import process_video
from tests.conftest import fixture_path

VIDEO = fixture_path("lab_video", "graduated_cylinder_848x464.mp4")


def _run(tmp: Path, cfg: FrameFilterConfig, ahead: bool) -> tuple:
    res = process_video(VIDEO, "v", tmp, cfg, write_images=False, decode_ahead=ahead)
    rep = asdict(res.report)
    rep.pop("seconds")
    return rep, [asdict(c) for c in res.candidates], res.thumbnails, res.ssim_pairs


@pytest.mark.parametrize(
    "cfg",
    [
        FrameFilterConfig(),
        FrameFilterConfig(min_interval_s=0),
        FrameFilterConfig(start_s=2.0, end_s=6.5, stride=3),
        FrameFilterConfig(gate="phash", min_interval_s=0.5),
    ],
    ids=["defaults", "no-interval", "range+stride", "phash"],
)
def test_decode_ahead_gives_what_decoding_in_line_gives(tmp_path: Path, cfg) -> None:
    a = _run(tmp_path / "a", cfg, ahead=True)
    b = _run(tmp_path / "b", cfg, ahead=False)
    assert a[0] == b[0] and a[1] == b[1] and a[3] == b[3]
    assert np.array_equal(a[2], b[2])
    assert a[0]["kept"] > 0


@pytest.mark.parametrize(
    "where",
    [(video_mod._Timestamps, "__call__"), (video_mod.analysis, "grey_analysis_image")],
    ids=["reader", "filters"],
)
def test_an_error_on_either_thread_stops_the_decoding_thread(
    tmp_path: Path, monkeypatch, where
) -> None:
    """Frame times are read on the decoding thread, the analysis image is made on the filters'
    one: an error on either is raised to the caller, and no decoding thread is left behind."""
    owner, name = where
    calls = {"n": 0}
    real = getattr(owner, name)

    def failing(*a):
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("boom")
        return real(*a)

    monkeypatch.setattr(owner, name, failing)
    before = {t.name for t in threading.enumerate()}
    with pytest.raises(RuntimeError, match="boom"):
        process_video(VIDEO, "v", tmp_path, FrameFilterConfig(min_interval_s=0),
                      write_images=False)  # fmt: skip
    assert "decode-ahead" not in {t.name for t in threading.enumerate()} - before


def _frames(cap) -> list[bytes]:
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.append(frame.tobytes())
    cap.release()
    return out


def test_ffmpeg_on_fewer_threads_decodes_the_same_pixels() -> None:
    one = video_mod.open_capture(VIDEO, 1)
    import cv2

    assert one.get(cv2.CAP_PROP_N_THREADS) == 1
    assert _frames(one) == _frames(video_mod.open_capture(VIDEO))


def test_a_capture_ffmpeg_will_not_open_with_threads_is_opened_as_opencv_chooses(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cv2

    real = cv2.VideoCapture
    asked: list[tuple] = []

    def refusing(*args):
        asked.append(args)
        if len(args) > 1:
            raise cv2.error("parameter not supported")
        return real(*args)

    monkeypatch.setattr(cv2, "VideoCapture", refusing)
    cap = video_mod.open_capture(VIDEO, 1)
    assert cap.isOpened() and len(asked) == 2 and len(asked[1]) == 1
    cap.release()
