"""Only frames that survive the duplicate pass are encoded, and the output does not depend on
it: a tiny memory budget (frames forgotten, then decoded again) and a kept frame deleted by
hand give the same manifest and the same image bytes as a plain run."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from labglass_is.frames import FrameFilterConfig, extract_frames, read_manifest
from labglass_is.frames import video as video_mod
from labglass_is.frames.synthetic import make_static_video
from tests.conftest import fixture_path

CFG = FrameFilterConfig(min_interval_s=0)


def _images(out: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in (out / "images").iterdir()}


@pytest.fixture(scope="module")
def static(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A still camera with walkers (most candidates are near-duplicates), extracted once."""
    root = tmp_path_factory.mktemp("static")
    path = root / "static.mp4"
    make_static_video(path, seconds=12, size=(256, 192), fps=10.0, walkers=3)
    out = root / "plain"
    extract_frames([path], out, CFG, progress=False)
    return path, out


def test_only_kept_frames_are_written(static: tuple[Path, Path]) -> None:
    _, out = static
    entries = read_manifest(out)
    assert set(_images(out)) == {Path(e.file).name for e in entries}
    parked = out / ".labglass_frames" / "parked"
    # the duplicates were never encoded, so there is nothing to park
    assert not parked.exists() or not any(parked.rglob("*.jpg"))
    report = (out / "extraction_report.json").read_text()
    assert '"duplicate"' in report  # the pass did drop frames


def test_a_tiny_memory_budget_changes_nothing(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, plain = static
    # one frame of 256x192 is 147 kB: the pass runs, forgets and writes again and again
    monkeypatch.setattr(video_mod, "HOLD_BYTES", 400_000)
    out = tmp_path / "tiny"
    extract_frames([path], out, CFG, progress=False)
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)


def test_hold_mb_sets_the_budget_from_the_command_line(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_cli
) -> None:
    """``--hold-mb 1`` (a budget of about seven 256x192 frames): the overflow passes run and
    the output is the plain run's; 0 is a one-line error."""
    path, plain = static
    budgets: list[int | None] = []
    real = video_mod._Overflow.__init__

    def spy(self, config, known, cache, hold_bytes):
        budgets.append(hold_bytes)
        real(self, config, known, cache, hold_bytes)

    monkeypatch.setattr(video_mod._Overflow, "__init__", spy)
    out = tmp_path / "cli"
    code, _, err = run_cli("frames", path, "--out", out, "--min-interval", 0, "--hold-mb", 1)
    assert code == 0, err
    assert budgets == [1 << 20]
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)
    code, _, err = run_cli("frames", path, "--out", tmp_path / "z", "--hold-mb", 0)
    assert code == 1 and "--hold-mb must be at least 1" in err and err.count("\n") == 1


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_a_held_memory_that_is_no_positive_byte_count_is_refused_before_any_output(
    static: tuple[Path, Path], tmp_path: Path, bad: object
) -> None:
    from labglass_is.errors import LabglassError

    out = tmp_path / "out"
    with pytest.raises(LabglassError, match="held-frame memory must be a positive"):
        extract_frames([static[0]], out, CFG, progress=False, hold_bytes=bad)  # type: ignore[arg-type]
    assert not out.exists()


def test_one_video_costs_one_duplicate_pass_and_an_old_part_is_decided_again(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from labglass_is.frames import extract as extract_mod

    path, plain = static
    calls: list[int] = []
    real = extract_mod.duplicate_pass  # the global pass's; the video's own runs in video.py

    def counted(*args, **kwargs):
        calls.append(len(kwargs["subset"]))
        return real(*args, **kwargs)

    monkeypatch.setattr(extract_mod, "duplicate_pass", counted)
    out = tmp_path / "once"
    extract_frames([path], out, CFG, progress=False)
    assert calls == []  # the video's own pass decided; nothing else comes close to it
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    # a part written before parts kept their decision: the global pass decides it again, alike
    (part,) = [p for p in (out / ".labglass_frames").rglob("*.json") if "own_pass" in p.read_text()]
    doc = json.loads(part.read_text())
    del doc["own_pass"]
    part.write_text(json.dumps(doc))
    extract_frames([path], out, CFG, progress=False)
    assert len(calls) == 1 and calls[0] == len(doc["candidates"])
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)


def test_a_lost_kept_frame_is_decoded_again(tmp_path: Path) -> None:
    video = fixture_path("lab_video", "graduated_cylinder_848x464.mp4")
    out = tmp_path / "out"
    extract_frames([video], out, FrameFilterConfig(), progress=False)
    before = _images(out)
    lost = sorted((out / "images").iterdir())[2]
    lost.unlink()
    report = extract_frames([video], out, FrameFilterConfig(), progress=False)
    assert report.videos[0].resumed  # not redone: the one frame was decoded again
    assert _images(out) == before


def test_a_lost_frame_of_a_vanished_video_is_a_one_line_error(tmp_path: Path) -> None:
    from labglass_is.errors import LabglassError

    video = tmp_path / "v.mp4"
    shutil.copy(fixture_path("lab_video", "graduated_cylinder_848x464.mp4"), video)
    out = tmp_path / "out"
    extract_frames([video], out, FrameFilterConfig(), progress=False)
    sorted((out / "images").iterdir())[0].unlink()
    other = tmp_path / "other.mp4"
    make_static_video(other, seconds=2, size=(128, 96), fps=10.0)
    video.unlink()
    with pytest.raises(LabglassError, match="cannot be decoded again"):
        extract_frames([other], out, FrameFilterConfig(), progress=False)


@pytest.mark.parametrize("which", ["late", "several", "landing past the blind grabs"])
def test_far_frames_are_decoded_again_by_seeking_to_the_same_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, which: str
) -> None:
    """Frames far into the real H.264 fixture are found by seeking (checked against the pHash
    and sharpness the first pass measured), and written byte for byte as the first pass did.
    The frames before the nominal position are grabbed unseen; on this stream (29.896 fps, so
    a seek lands a frame or two off) that is enough every time. Where the grabs pass the frame
    (here forced: more of them than the seek went back), the search is made again comparing
    every frame, and the bytes are still right."""
    searches: list[tuple[int, bool]] = []
    real_seek = video_mod._seek_to

    def seek_spy(cap, idx, want, config, blind):
        found = real_seek(cap, idx, want, config, blind)
        searches.append((blind, found is not None))
        return found

    monkeypatch.setattr(video_mod, "_seek_to", seek_spy)
    if which.startswith("landing"):
        monkeypatch.setattr(video_mod, "_SEEK_SLACK", -video_mod._SEEK_BACK // 2)
    video = fixture_path("lab_video", "graduated_cylinder_848x464.mp4")
    out = tmp_path / "out"
    extract_frames([video], out, FrameFilterConfig(), progress=False)
    before = _images(out)
    entries = read_manifest(out)
    lost = [entries[-1]] if which == "late" else [entries[5], entries[-8], entries[-1]]
    assert lost[-1].frame_index > video_mod._SEEK_GAP  # a seek, not grabs from the start
    for e in lost:
        (out / e.file).unlink()
    seeks: list[set[int] | None] = []
    real = video_mod._write_by_seeking

    def spy(*a, **kw):
        seeks.append(real(*a, **kw))
        return seeks[-1]

    monkeypatch.setattr(video_mod, "_write_by_seeking", spy)
    extract_frames([video], out, FrameFilterConfig(), progress=False)
    assert seeks and seeks[0] == {e.frame_index for e in lost}  # the seek path wrote them all
    assert _images(out) == before
    blind = video_mod._SEEK_BACK - video_mod._SEEK_SLACK
    if which.startswith("landing"):
        assert (blind, False) in searches and (0, True) in searches
    else:
        assert searches and all(s == (blind, True) for s in searches), searches


def test_a_seek_that_lands_elsewhere_falls_back_to_grabbing(tmp_path: Path) -> None:
    """A frame that does not match what the first pass measured is not trusted: every frame is
    then grabbed from the start, and the bytes are still right."""
    video = fixture_path("lab_video", "graduated_cylinder_848x464.mp4")
    out = tmp_path / "out"
    extract_frames([video], out, FrameFilterConfig(), progress=False)
    e = read_manifest(out)[-1]
    want = (out / e.file).read_bytes()
    target = tmp_path / "again.jpg"
    cfg = FrameFilterConfig()
    # what the first pass measured, but for a pHash bit: no frame near the seek matches it
    thumb = np.zeros((1, 1), np.uint8)
    wrong = {e.frame_index: video_mod.Measured(int(e.hash, 16) ^ 1, e.sharpness, thumb)}
    assert video_mod._write_by_seeking(video, {e.frame_index: target}, cfg, wrong) is None
    assert video_mod.write_frames_again(video, {e.frame_index: target}, cfg, wrong) == []
    assert target.read_bytes() == want


@pytest.mark.parametrize("budget", [2_000_000, 6_000_000])
def test_overflow_passes_in_the_background_change_nothing(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, budget: int
) -> None:
    path, plain = static
    threads: list[str] = []
    real = video_mod.duplicate_pass

    def spy(*args, **kwargs):
        import threading

        threads.append(threading.current_thread().name)
        return real(*args, **kwargs)

    monkeypatch.setattr(video_mod, "HOLD_BYTES", budget)  # 13 and 40 frames of 256x192
    monkeypatch.setattr(video_mod, "duplicate_pass", spy)
    out = tmp_path / "bg"
    extract_frames([path], out, CFG, progress=False)
    assert any(name.startswith("overflow-pass") for name in threads)  # it did overflow
    assert not threads[-1].startswith("overflow-pass")  # the video's own pass decides
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)


def test_an_error_in_a_background_overflow_pass_is_raised(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, _ = static
    real = video_mod.duplicate_pass

    def broken(*args, **kwargs):
        if len(args) > 5 and args[5] is not None:  # an overflow pass (it names its subset)
            raise RuntimeError("the overflow pass broke")
        return real(*args, **kwargs)

    monkeypatch.setattr(video_mod, "HOLD_BYTES", 2_000_000)
    monkeypatch.setattr(video_mod, "duplicate_pass", broken)
    with pytest.raises(RuntimeError, match="the overflow pass broke"):
        extract_frames([path], tmp_path / "broken", CFG, progress=False)


def _tiny_budget_run(path: Path, out: Path, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """A run with a budget of 2-3 frames; returns the names of the threads that decoded again
    through ``video.write_frames_again`` (the video stage's, not the driver's)."""
    import threading

    from labglass_is.frames import extract as extract_mod

    again: list[str] = []
    real = video_mod.write_frames_again

    def spy(*args, **kwargs):
        again.append(threading.current_thread().name)
        return real(*args, **kwargs)

    monkeypatch.setattr(video_mod, "HOLD_BYTES", 400_000)
    monkeypatch.setattr(video_mod, "write_frames_again", spy)
    driver: list[int] = []
    real_driver = extract_mod.write_frames_again

    def driver_spy(vpath, wanted, *args, **kwargs):
        driver.append(len(wanted))
        return real_driver(vpath, wanted, *args, **kwargs)

    monkeypatch.setattr(extract_mod, "write_frames_again", driver_spy)
    extract_frames([path], out, CFG, progress=False)
    return again + [f"driver:{n}" for n in driver]


def test_forgotten_frames_the_pass_keeps_are_decoded_again_while_it_decides(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, plain = static
    out = tmp_path / "again"
    calls = _tiny_budget_run(path, out, monkeypatch)
    assert calls and set(calls) == {"decode-again"}  # all of it on the thread, none left over
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)


def test_frames_the_thread_cannot_produce_are_left_to_the_driver(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, plain = static
    import threading

    def cannot(video_path, wanted, config, expected=None):
        assert threading.current_thread().name == "decode-again"
        return sorted(wanted)  # produced nothing

    out = tmp_path / "left"
    monkeypatch.setattr(video_mod, "HOLD_BYTES", 400_000)
    monkeypatch.setattr(video_mod, "write_frames_again", cannot)
    extract_frames([path], out, CFG, progress=False)
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)  # the driver decoded them again from the file


def _fails_and_leaves_no_thread(
    video: Path, out: Path, monkeypatch: pytest.MonkeyPatch, name: str, stand_in, error, match
) -> None:
    """With a budget of 2-3 frames and ``video_mod.<name>`` replaced: the run raises ``error``
    and no decode-again thread is left."""
    import threading

    monkeypatch.setattr(video_mod, "HOLD_BYTES", 400_000)
    monkeypatch.setattr(video_mod, name, stand_in)
    with pytest.raises(error, match=match):
        extract_frames([video], out, CFG, progress=False)
    assert not [t for t in threading.enumerate() if t.name == "decode-again"]


def test_an_error_while_decoding_again_is_raised_and_the_thread_ends(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    _fails_and_leaves_no_thread(
        static[0], tmp_path / "full", monkeypatch, "write_frames_again", full, OSError,
        "No space left",
    )  # fmt: skip


def test_a_pass_that_fails_stops_the_thread(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = video_mod.duplicate_pass

    def failing(*args, on_keep=None, **kwargs):
        if on_keep is None:  # an overflow pass
            return real(*args, **kwargs)
        for pos in range(len(args[0])):
            on_keep(pos)
        raise RuntimeError("the pass broke")

    _fails_and_leaves_no_thread(
        static[0], tmp_path / "broke", monkeypatch, "duplicate_pass", failing, RuntimeError,
        "the pass broke",
    )  # fmt: skip


def test_a_full_budget_during_a_pass_writes_kept_frames_instead_of_waiting(
    static: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An overflow pass slowed down: the filters fill the budget while it runs, and write the
    oldest frames the last pass kept rather than wait; the output is the plain run's."""
    import threading
    import time

    path, plain = static
    real = video_mod.duplicate_pass

    def slow(*args, **kwargs):
        if threading.current_thread().name.startswith("overflow-pass"):
            time.sleep(0.05)
        return real(*args, **kwargs)

    written: list[int] = []
    real_write = video_mod._Overflow._write_kept

    def spy(self, held, held_bytes, images_dir):
        after = real_write(self, held, held_bytes, images_dir)
        if after < held_bytes:
            written.append(held_bytes - after)
        return after

    monkeypatch.setattr(video_mod, "HOLD_BYTES", 2_000_000)  # 13 frames of 256x192
    monkeypatch.setattr(video_mod, "duplicate_pass", slow)
    monkeypatch.setattr(video_mod._Overflow, "_write_kept", spy)
    out = tmp_path / "full"
    extract_frames([path], out, CFG, progress=False)
    assert written  # it did write instead of waiting
    assert (out / "manifest.jsonl").read_bytes() == (plain / "manifest.jsonl").read_bytes()
    assert _images(out) == _images(plain)
