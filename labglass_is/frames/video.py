"""One video -> the frames that pass the per-video stages (interval, sharpness, temporal gate).

Decoding uses ``grab()`` for every frame and ``retrieve()`` only for frames a stage will look
at, so frames skipped by stride, time range or minimum interval cost only the decode.
Broken input (missing, zero-length, unopenable, a stream that stops part way) never raises:
it is described in the returned :class:`VideoReport` and the caller carries on.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .. import imagehash
from ..atomic import write_bytes
from . import analysis
from .config import FrameFilterConfig
from .dedup import DedupCache, DuplicateDecision, remove_near_duplicates


def open_capture(path: Path, threads: int | None = None) -> cv2.VideoCapture:
    """``cv2.VideoCapture`` of ``path`` with FFmpeg's own log silenced: a broken file is
    reported in the video's one-line status, not by FFmpeg lines such as "moov atom not
    found" on the terminal (the user may still set OPENCV_FFMPEG_LOGLEVEL to see them).

    ``threads`` sets FFmpeg's decoding threads (:func:`decoding_threads`); a file FFmpeg
    will not open that way is opened as OpenCV chooses, as without it."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET, read at each open
    if threads is not None:
        try:
            cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads])
        except cv2.error:  # a build whose FFmpeg backend refuses the parameter
            cap = None
        if cap is not None and cap.isOpened():
            return cap
        if cap is not None:
            cap.release()
    return cv2.VideoCapture(str(path))


def decoding_threads() -> int:
    """FFmpeg's decoding threads for a video whose frames this process filters as they come:
    the threads OpenCV may use less one, for the filters, and at least one (FFmpeg's own
    default is one per core).

    Frame threading bought no speed where the cores are shared with the filters: on 2 cores,
    decoding alone the 10-minute still video (mp4v) took 4.6-5.0 s and 4.7-5.0 CPU-s on one
    thread against 4.8-5.1 s and 5.9-6.3 CPU-s on two, and the real H.264 fixture 0.44 s
    (0.53 CPU-s) against 0.46 s (0.64); the extra CPU time is the filters'. Frames decode to
    the same pixels whatever the thread count."""
    return max(1, cv2.getNumThreads() - 1)


ProgressFn = Callable[[int], None]

# Reasons a frame is not kept, in stage order.
DROP_REASONS = (
    "stride",
    "out_of_range",
    "min_interval",
    "decode_error",
    "blur",
    "temporal",
    "duplicate",
)

# The frame-count property comes from the container and is often approximate; a stream that
# ends more than this far short of it is reported as truncated.
_TRUNCATION_SLACK_FRAMES = 2
_TRUNCATION_SLACK_FRAC = 0.01
# Give up on a stream after this many consecutive frames that grab but will not decode.
_MAX_CONSECUTIVE_DECODE_ERRORS = 25


@dataclass
class Candidate:
    """A frame of one video that passed the per-video stages (the global pass comes later)."""

    frame_index: int
    timestamp_s: float
    sharpness: float
    hash: int
    file: str
    width: int
    height: int
    gate_score: float | None
    dropped_before: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # asdict deep-copies
        d["hash"] = imagehash.hash_hex(self.hash)
        d["dropped_before"] = dict(self.dropped_before)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Candidate:
        d = dict(d)
        d["hash"] = imagehash.hash_from_hex(d["hash"])
        return cls(**d)


@dataclass
class VideoReport:
    """What happened to one video. ``status``: ok, truncated, empty, missing or unreadable."""

    video_id: str
    video_path: str
    status: str = "ok"
    message: str = ""
    fps: float = 0.0
    frames_announced: int = 0
    frames_read: int = 0
    kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    dropped_after_last_kept: dict[str, int] = field(default_factory=dict)
    width: int = 0
    height: int = 0
    seconds: float = 0.0
    resumed: bool = False

    @property
    def readable(self) -> bool:
        return self.frames_read > 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> VideoReport:
        return cls(**d)

    def one_line(self) -> str:
        drops = ", ".join(f"{k} {v}" for k, v in self.dropped.items() if v)
        text = (
            f"{self.video_path}: {self.status}; read {self.frames_read} frame(s)"
            f" (announced {self.frames_announced}), kept {self.kept}"
        )
        if drops:
            text += f"; dropped {drops}"
        if self.message:
            text += f"; {self.message}"
        return text


@dataclass
class VideoResult:
    report: VideoReport
    candidates: list[Candidate]
    thumbnails: np.ndarray  # (N, h, w) uint8, the SSIM thumbnails of the candidates
    # SSIMs the video's own duplicate pass computed, (i, j, ssim) over candidate positions
    ssim_pairs: list[tuple[int, int, float | None]] = field(default_factory=list)
    # that pass's decision over all the candidates; None when there were none
    own_decision: DuplicateDecision | None = None


# Candidate frames are held in memory, not encoded, until the video's own near-duplicate pass
# has run (on a static camera it drops most of them); beyond this many bytes the oldest held
# frame is written at once, as every frame used to be.
HOLD_BYTES = 768 << 20


def _encode(frame: np.ndarray, config: FrameFilterConfig) -> bytes:
    if config.image_format == "jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality]
    elif config.image_format == "webp":
        params = [cv2.IMWRITE_WEBP_QUALITY, config.jpeg_quality]
    else:
        params = [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, buf = cv2.imencode("." + config.image_format, frame, params)
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {config.image_format} image")
    return buf.tobytes()


def _write_frames(items: list[tuple[Path, np.ndarray]], config: FrameFilterConfig) -> None:
    """Encode and write ``(path, frame)`` in order. Encoding releases the GIL, so it runs on
    as many threads as OpenCV may use: the cores in process, one in a pool worker (whose
    processes are the parallelism); the files are written in order on this thread."""
    workers = min(len(items), max(1, cv2.getNumThreads()))
    if workers <= 1:
        for path, frame in items:
            write_bytes(path, _encode(frame, config))
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="encode") as pool:
        encoded = pool.map(lambda f: _encode(f, config), (frame for _, frame in items))
        for (path, _), data in zip(items, encoded):
            write_bytes(path, data)


class _Timestamps:
    """Monotonic timestamps: the container's, else ``index / fps`` when it has none or runs back."""

    def __init__(self, fps: float):
        self.fps = fps if fps > 0 and math.isfinite(fps) else 30.0
        self.last = -math.inf

    def __call__(self, cap: cv2.VideoCapture, index: int) -> float:
        ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        t = ms / 1000.0 if math.isfinite(ms) and ms >= 0 else index / self.fps
        if t <= self.last:
            t = max(index / self.fps, self.last + 1e-6)
        self.last = t
        return t


def _empty_result(report: VideoReport, thumb_h: int, config: FrameFilterConfig) -> VideoResult:
    return VideoResult(report, [], np.zeros((0, thumb_h, config.ssim_width), np.uint8))


def process_video(
    video_path: Path,
    video_id: str,
    images_dir: Path,
    config: FrameFilterConfig,
    *,
    image_prefix: str = "images",
    progress: ProgressFn | None = None,
    write_images: bool = True,
    hold_bytes: int | None = None,
    decode_ahead: bool = True,
) -> VideoResult:
    """Decode one video, apply stages 1-4 of :class:`FrameFilterConfig`, write kept frames.

    ``file`` of each candidate is ``image_prefix/<name>``; images are written atomically to
    ``images_dir``. ``progress`` is called with the number of frames grabbed since its last call.

    A candidate that the near-duplicate pass over this video's own candidates drops is not
    written (most are dropped by the global pass too, and JPEG encoding was the largest cost
    after decoding); should the global pass keep it after all, the driver decodes it again
    (:func:`write_frames_again`). Beyond ``hold_bytes`` (default :data:`HOLD_BYTES`) of held
    pixels, the held frames that pass drops so far are forgotten and the oldest others written.

    ``decode_ahead`` decodes on a second thread while this one filters (:class:`_FrameSource`);
    a pool that runs one video per core turns it off.
    """
    hold_bytes = HOLD_BYTES if hold_bytes is None else hold_bytes
    t0 = time.perf_counter()
    report = VideoReport(video_id=video_id, video_path=str(video_path))
    if not video_path.exists():
        report.status, report.message = "missing", "file not found"
        return _empty_result(report, 1, config)
    if video_path.is_dir():
        report.status, report.message = "unreadable", "is a folder, not a video"
        return _empty_result(report, 1, config)
    if video_path.stat().st_size == 0:
        report.status, report.message = "empty", "zero-length file"
        return _empty_result(report, 1, config)
    refused = _oversized(video_path, None)
    if refused:
        report.status, report.message = "unreadable", refused
        return _empty_result(report, 1, config)
    cap = open_capture(video_path, decoding_threads())
    if not cap.isOpened():
        report.status, report.message = "unreadable", "OpenCV could not open it as a video"
        return _empty_result(report, 1, config)
    refused = _oversized(video_path, cap)
    if refused:
        cap.release()
        report.status, report.message = "unreadable", refused
        return _empty_result(report, 1, config)
    try:
        return _decode_and_filter(
            cap, report, images_dir, config, image_prefix, progress, write_images, hold_bytes, t0,
            decode_ahead,
        )  # fmt: skip
    finally:
        cap.release()


def _oversized(path: Path, cap: cv2.VideoCapture | None) -> str | None:
    """Why the frames of ``path`` are too large to decode (None when they are not).

    Before opening, a still image given as a video (OpenCV opens one as a one-frame video) is
    checked by its header; once open, the frame size the container declares. Either way nothing
    beyond :func:`labglass_is.limits.check_image_size` is decoded.
    """
    from ..errors import LabglassError
    from ..io.image_files import HEAD_BYTES, ImageFileError, image_kind, probe_image_file
    from ..limits import check_image_size

    try:
        if cap is None:
            with open(path, "rb") as fh:
                head = fh.read(HEAD_BYTES)
            if image_kind(head) is not None:
                probe_image_file(path, exif=False)
            return None
        w = cap.get(cv2.CAP_PROP_FRAME_WIDTH)
        h = cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
        if math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0:
            check_image_size(int(w), int(h))
    except ImageFileError as exc:
        return exc.message
    except LabglassError as exc:
        return f"frame {exc.message}"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    return None


# Frames a decode-ahead thread may hold converted before the filters take them.
_AHEAD = 8


class _FrameSource:
    """The grabbed frames of a capture as ``(index, t, skip, retrieved, frame)``, in order.

    ``skip`` names the stage that rejects a frame before it is converted (range, stride,
    minimum interval), as the filters would; otherwise the frame is retrieved. With ``ahead``,
    grabbing and converting run on a thread of their own, up to ``_AHEAD`` frames ahead of the
    filters (OpenCV releases the GIL in both). The minimum-interval check then reads a
    ``last_kept_t`` that may lag behind the filters' own; a lagging value is older, so the
    thread skips no frame the filters would convert (it converts some they then skip, which
    the caller checks again).

    The grey analysis image is the filters' to make, after their own minimum-interval check:
    made here, ahead, it was made for every frame converted, and on a 10-minute 10 fps still
    video that was 5,607 frames where the filters look at 3,277 (the frame after each kept one
    is inside the interval, and the thread has not yet heard of the keeping).
    """

    def __init__(
        self, cap: cv2.VideoCapture, config: FrameFilterConfig, stamp: _Timestamps, ahead: bool
    ) -> None:
        self.cap, self.config, self.stamp = cap, config, stamp
        self.last_kept_t = -math.inf  # set by the caller when it keeps a frame
        self._stop = False
        self._ahead = ahead
        self._queue: Any = None
        self._thread: Any = None

    def _frames(self) -> Any:
        cfg, index = self.config, -1
        while not self._stop and self.cap.grab():
            index += 1
            t = self.stamp(self.cap, index)
            if t < cfg.start_s:
                yield index, t, "out_of_range", False, None
                continue
            if cfg.end_s is not None and t > cfg.end_s:
                yield index, t, "out_of_range", False, None
                return
            if index % cfg.stride:
                yield index, t, "stride", False, None
                continue
            if t - self.last_kept_t < cfg.min_interval_s - 1e-9:
                yield index, t, "min_interval", False, None
                continue
            ok, frame = self.cap.retrieve()
            yield index, t, None, bool(ok) and frame is not None, frame

    def _run(self) -> None:
        try:
            for item in self._frames():
                self._queue.put(item)
            self._queue.put(None)
        except BaseException as exc:  # handed to the consumer, raised there
            self._queue.put(exc)

    def __iter__(self) -> Any:
        if not self._ahead:
            yield from self._frames()
            return
        import queue
        import threading

        self._queue = queue.Queue(maxsize=_AHEAD)
        self._thread = threading.Thread(target=self._run, name="decode-ahead", daemon=True)
        self._thread.start()
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, BaseException):
                raise item
            yield item

    def close(self) -> None:
        """Stop the thread (the caller may stop early) and wait for it: the capture is
        released after this."""
        self._stop = True
        if self._thread is not None:
            while self._thread.is_alive():
                try:
                    self._queue.get(timeout=0.05)  # unblock a full queue
                except Exception:
                    pass
            self._thread.join()


def _decode_and_filter(
    cap: cv2.VideoCapture,
    report: VideoReport,
    images_dir: Path,
    config: FrameFilterConfig,
    image_prefix: str,
    progress: ProgressFn | None,
    write_images: bool,
    hold_bytes: int,
    t0: float,
    decode_ahead: bool = True,
) -> VideoResult:
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    report.fps = fps if math.isfinite(fps) else 0.0
    announced = cap.get(cv2.CAP_PROP_FRAME_COUNT)
    report.frames_announced = int(announced) if math.isfinite(announced) and announced > 0 else 0
    stamp = _Timestamps(report.fps)

    drops: Counter[str] = Counter()
    since_kept: Counter[str] = Counter()
    candidates: list[Candidate] = []
    thumbs: list[np.ndarray] = []
    recent_sharpness: deque[tuple[float, float]] = deque()
    last_kept_gray: np.ndarray | None = None
    last_kept_hash = 0
    last_kept_t = -math.inf
    last_sample_t = -math.inf
    pending = 0
    decode_errors_in_row = 0
    stopped_by_range = False
    held: deque[tuple[int, str, np.ndarray]] = deque()  # (candidate position, name, frame)
    held_bytes = 0
    known: dict[tuple[int, int], float | None] = {}  # this video's SSIMs, computed once
    cache = DedupCache()  # and its thumbnails' statistics, from one pass to the next
    overflow = _Overflow(config, known, cache, hold_bytes)

    def drop(reason: str) -> None:
        drops[reason] += 1
        since_kept[reason] += 1

    frames = _FrameSource(cap, config, stamp, ahead=decode_ahead)
    try:
        for index, t, skip, retrieved, frame in frames:
            report.frames_read = index + 1
            pending += 1
            if progress is not None and pending >= 16:
                progress(pending)
                pending = 0
            if skip is not None:
                drop(skip)
                if skip == "out_of_range" and config.end_s is not None and t > config.end_s:
                    stopped_by_range = True
                continue
            # the source may have converted a frame ahead of the last kept one it had been told of
            if t - last_kept_t < config.min_interval_s - 1e-9:
                drop("min_interval")
                continue
            if not retrieved or frame is None:
                drop("decode_error")
                decode_errors_in_row += 1
                if decode_errors_in_row >= _MAX_CONSECUTIVE_DECODE_ERRORS:
                    report.message = f"gave up after {decode_errors_in_row} undecodable frames"
                    break
                continue
            decode_errors_in_row = 0
            gray = analysis.grey_analysis_image(frame, config.analysis_width)
            h: int | None = None  # the pHash costs as much as the block gate: only when needed
            gate_score: float | None = None
            if last_kept_gray is not None and last_kept_gray.shape != gray.shape:
                last_kept_gray = None  # the stream changed resolution: nothing to compare with
            if last_kept_gray is not None and config.gate != "off":
                if config.gate == "block":
                    diffs = analysis.block_differences(gray, last_kept_gray)
                    gate_score = float(diffs.max()) if diffs.size else 0.0
                    similar = analysis.mpdecimate_similar(
                        diffs, config.gate_hi, config.gate_lo, config.gate_frac
                    )
                else:
                    h = imagehash.phash(gray)
                    gate_score = float(imagehash.hamming(h, last_kept_hash))
                    similar = gate_score <= config.gate_hamming
                if similar:
                    drop("temporal")
                    # Keep the sharpness reference fresh through pauses, at a few samples a second.
                    if t - last_sample_t >= config.sharpness_window_s / 4:
                        recent_sharpness.append((t, analysis.sharpness(gray)))
                        last_sample_t = t
                    continue
            # Sharpness after the gate: frames of a still camera never pay for it. The reference is
            # the median over the window of frames accepted as sharp (blurred ones would drag it
            # down); with none in the window the frame is its own reference, so a scene that is
            # simply less textured is accepted after at most one window.
            sharp = analysis.sharpness(gray)
            while recent_sharpness and t - recent_sharpness[0][0] > config.sharpness_window_s:
                recent_sharpness.popleft()
            reference = (
                float(np.median([s for _, s in recent_sharpness])) if recent_sharpness else sharp
            )
            if sharp < config.min_sharpness or sharp < config.relative_sharpness * reference:
                drop("blur")
                continue
            recent_sharpness.append((t, sharp))
            last_sample_t = t
            if h is None:
                h = imagehash.phash(gray)
            name = config.file_name(report.video_id, index)
            if write_images:
                held.append((len(candidates), name, frame))
                held_bytes += frame.nbytes
            report.height, report.width = frame.shape[:2]
            candidates.append(
                Candidate(
                    frame_index=index,
                    timestamp_s=round(t, 6),
                    sharpness=round(sharp, 4),
                    hash=h,
                    file=f"{image_prefix}/{name}" if image_prefix else name,
                    width=report.width,
                    height=report.height,
                    gate_score=None if gate_score is None else round(gate_score, 4),
                    dropped_before={k: v for k, v in since_kept.items() if v},
                )
            )
            thumb = analysis.thumbnail(gray, config.ssim_width)
            if thumbs and thumb.shape != thumbs[0].shape:
                thumb = cv2.resize(thumb, thumbs[0].shape[::-1], interpolation=cv2.INTER_AREA)
            thumbs.append(thumb)
            held_bytes = overflow.step(held, held_bytes, candidates, thumbs, images_dir)
            since_kept.clear()
            last_kept_gray, last_kept_hash, last_kept_t = gray, h, t
            frames.last_kept_t = t
    finally:
        frames.close()
        overflow.close()  # the pass at the end reads and extends what an overflow pass uses
    if progress is not None and pending:
        progress(pending)

    report.kept = len(candidates)
    report.dropped = {r: drops[r] for r in DROP_REASONS if drops[r]}
    report.dropped_after_last_kept = {k: v for k, v in since_kept.items() if v}
    if report.frames_read == 0:
        report.status = "unreadable"
        report.message = report.message or "opened, but not a single frame could be decoded"
    elif not stopped_by_range and report.frames_announced:
        short = report.frames_announced - report.frames_read
        slack = max(_TRUNCATION_SLACK_FRAMES, _TRUNCATION_SLACK_FRAC * report.frames_announced)
        if short > slack:
            report.status = "truncated"
            report.message = (
                f"stream stopped decoding at frame {report.frames_read} of "
                f"{report.frames_announced} announced by the container"
            )
    if report.message and report.status == "ok":
        report.status = "truncated"
    thumb_arr = np.stack(thumbs) if thumbs else np.zeros((0, 1, config.ssim_width), np.uint8)
    again = None
    if decode_ahead and overflow.forgotten:  # a core to spare: decode again while deciding
        again = _AgainWhileDeciding(Path(report.video_path), images_dir, config, overflow.forgotten)
    decision = _write_held(held, candidates, thumbs, images_dir, config, known, cache, again)
    pairs = [(a, b, v) for (a, b), v in sorted(known.items())]
    report.seconds = round(time.perf_counter() - t0, 4)
    return VideoResult(report, candidates, thumb_arr, pairs, decision)


def duplicate_pass(
    candidates: Sequence[Candidate],
    thumbs: list[np.ndarray],
    config: FrameFilterConfig,
    known: dict[tuple[int, int], float | None],
    cache: DedupCache | None = None,
    subset: Sequence[int] | None = None,
    on_keep: Callable[[int], None] | None = None,
) -> DuplicateDecision:
    """The near-duplicate pass of ``config`` over ``candidates`` (or ``subset`` of them):
    a video's own pass and the global pass over every video's."""
    return remove_near_duplicates(
        np.array([c.hash for c in candidates], dtype=np.uint64),
        np.array([c.sharpness for c in candidates], dtype=np.float64),
        thumbs,
        max_hamming=config.dup_hamming,
        min_ssim=config.dup_ssim,
        neighbours=config.dup_neighbours,
        known_ssim=known,
        cache=cache,
        subset=subset,
        on_keep=on_keep,
    )


# Kept neighbours an overflow pass compares a frame with (the final pass: ``dup_neighbours``).
# On the 10-minute still video, 4 instead of 8 cost the passes 3.1-3.5 CPU-s instead of
# 4.4-5.2, and the final pass, which reuses their SSIMs, about as much as before.
_GUESS_NEIGHBOURS = 4


class _Overflow:
    """What happens to the held frames past the memory budget, on a thread of its own.

    From three quarters of ``hold_bytes`` a near-duplicate pass runs in the background over the
    candidates the last such pass kept plus those added since (not over all of them again: a
    long still video overflowed eight times, and each full pass cost as much as the first).
    When it is done, the held frames it dropped are forgotten and the oldest others written
    until half the budget is held. Should the held frames reach the budget while it runs, the
    filters write the oldest frame the last pass kept (:meth:`_write_kept`), and wait for the
    pass only when none is held. On a 10-minute 768x576 still video these passes took 4.7 s,
    during which the filters, and so the decoding, stood still.

    The pass only chooses what stays in memory: the pass over every candidate at the end
    decides, a frame forgotten here that it keeps is decoded again while that pass runs
    (:class:`_AgainWhileDeciding`) or by the driver (:func:`write_frames_again`), one written
    here that it drops is parked. Which frames an
    overflow pass sees depends on when it starts, so what is forgotten or written early may
    vary from run to run; what the video's result holds does not."""

    def __init__(
        self,
        config: FrameFilterConfig,
        known: dict[tuple[int, int], float | None],
        cache: DedupCache,
        hold_bytes: int,
    ) -> None:
        self.known, self.cache, self.hold_bytes = known, cache, hold_bytes
        # compared with fewer kept neighbours than the final pass: the most alike are where the
        # duplicates are, and the pass only guesses what to forget
        k = config.dup_neighbours
        self.config = replace(config, dup_neighbours=min(k, _GUESS_NEIGHBOURS) or _GUESS_NEIGHBOURS)
        self.kept: list[int] = []  # what the last pass kept ...
        self.seen = 0  # ... out of the first ``seen`` candidates
        self.forgotten: dict[int, str] = {}  # candidate position -> file name, never written
        self._pool: Any = None
        self._future: Any = None
        self._subset: list[int] = []
        self._kept_set: set[int] = set()

    def step(
        self,
        held: deque[tuple[int, str, np.ndarray]],
        held_bytes: int,
        candidates: list[Candidate],
        thumbs: list[np.ndarray],
        images_dir: Path,
    ) -> int:
        """Called after each new candidate; returns the bytes still held."""
        if self._future is not None and not self._future.done() and held_bytes > self.hold_bytes:
            held_bytes = self._write_kept(held, held_bytes, images_dir)
        if self._future is not None and (self._future.done() or held_bytes > self.hold_bytes):
            held_bytes = self._release(held, images_dir)
        if self._future is None and held_bytes > self.hold_bytes * 3 // 4:
            self._start(candidates, thumbs)
            if held_bytes > self.hold_bytes:  # a budget of a frame or two: nothing to overlap
                held_bytes = self._release(held, images_dir)
        return held_bytes

    def _start(self, candidates: list[Candidate], thumbs: list[np.ndarray]) -> None:
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(1, thread_name_prefix="overflow-pass")
        n = len(candidates)
        self._subset = self.kept + list(range(self.seen, n))
        self.seen = n
        # snapshots: the filters append to both lists while the pass runs
        self._future = self._pool.submit(
            duplicate_pass, candidates[:n], thumbs[:n], self.config, self.known, self.cache,
            self._subset,
        )  # fmt: skip

    def _write_kept(
        self, held: deque[tuple[int, str, np.ndarray]], held_bytes: int, images_dir: Path
    ) -> int:
        """While a pass runs and the budget is full: write the oldest held frame the last pass
        kept rather than wait for the pass (on the 10-minute still video the filters waited
        1.2-1.4 s in all); such a frame is mostly kept at the end, and then written anyway."""
        for k, (pos, name, frame) in enumerate(held):
            if pos in self._kept_set:
                del held[k]
                write_bytes(images_dir / name, _encode(frame, self.config))
                return held_bytes - frame.nbytes
        return held_bytes

    def _release(self, held: deque[tuple[int, str, np.ndarray]], images_dir: Path) -> int:
        keep = self._future.result()
        self._future = None
        self.kept = [k for k in self._subset if keep.keep[k]]
        self._kept_set = set(self.kept)
        dropped = {k for k in self._subset if not keep.keep[k]}
        self.forgotten.update((pos, name) for pos, name, _ in held if pos in dropped)
        stay = [h for h in held if h[0] not in dropped]
        held.clear()
        held.extend(stay)
        total = sum(f.nbytes for _, _, f in held)
        while held and total > self.hold_bytes // 2:
            _, name, frame = held.popleft()
            total -= frame.nbytes
            write_bytes(images_dir / name, _encode(frame, self.config))
        return total

    def close(self) -> None:
        """Wait for a pass still running (its result is not needed any more) and end the
        thread."""
        if self._future is not None:
            self._future.exception()  # waits; an error of a pass not applied changes nothing
            self._future = None
        if self._pool is not None:
            self._pool.shutdown(wait=True)


def _write_held(
    held: deque[tuple[int, str, np.ndarray]],
    candidates: list[Candidate],
    thumbs: list[np.ndarray],
    images_dir: Path,
    config: FrameFilterConfig,
    known: dict[tuple[int, int], float | None],
    cache: DedupCache,
    again: _AgainWhileDeciding | None = None,
) -> DuplicateDecision | None:
    """Run the near-duplicate pass over all this video's candidates and write the held frames
    it keeps (temp file + rename, no fsync per frame: it cost as much as the filters together;
    the driver flushes once before it records the video as finished). Returns the decision,
    which stands in the global pass where no other video comes close (``groups_apart``); the
    SSIMs it computed stay in ``known`` for the global pass to reuse.

    With ``again``, the forgotten frames the pass keeps are decoded again while it runs."""
    if not candidates:
        if again is not None:
            again.finish()
        return None
    on_keep = None
    if again is not None:

        def on_keep(pos: int) -> None:
            again.want(pos, candidates[pos], thumbs[pos])

    try:
        decision = duplicate_pass(candidates, thumbs, config, known, cache, on_keep=on_keep)
    except BaseException:
        if again is not None:
            again.cancel()
        raise
    if again is not None:
        again.finish()
    _write_frames([(images_dir / n, f) for pos, n, f in held if decision.keep[pos]], config)
    return decision


class _AgainWhileDeciding:
    """Decodes again, on a thread of its own, the forgotten frames (:class:`_Overflow`) that the
    video's final near-duplicate pass keeps, while the pass goes on: a frame once kept stays
    kept, and the pass (Python, the GIL) and decoding (OpenCV, which releases it) overlap. On
    the 10-minute still video both took 1.6-1.9 s one after the other.

    The frames asked for since the last batch go to :func:`write_frames_again` together, in
    frame order. A frame it cannot produce is left unwritten: the driver, which writes every
    kept frame missing after the global pass, decodes it again from the start or says why it
    cannot."""

    def __init__(
        self, video_path: Path, images_dir: Path, config: FrameFilterConfig,
        forgotten: dict[int, str],
    ) -> None:  # fmt: skip
        import threading

        self.video_path, self.images_dir, self.config = video_path, images_dir, config
        self.forgotten = forgotten
        self._wanted: dict[int, tuple[Path, Measured]] = {}
        self._closed = self._cancelled = False
        self._error: BaseException | None = None
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="decode-again", daemon=True)
        self._thread.start()

    def want(self, pos: int, candidate: Candidate, thumb: np.ndarray) -> None:
        """Candidate ``pos`` is kept: decode it again if it was forgotten."""
        name = self.forgotten.get(pos)
        if name is None:
            return
        measured = Measured(candidate.hash, candidate.sharpness, thumb)
        with self._cv:
            self._wanted[candidate.frame_index] = (self.images_dir / name, measured)
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._wanted and not self._closed:
                    self._cv.wait()
                if self._cancelled or not self._wanted:
                    return
                batch, self._wanted = self._wanted, {}
            try:
                write_frames_again(
                    self.video_path, {i: p for i, (p, _) in batch.items()}, self.config,
                    {i: m for i, (_, m) in batch.items()},
                )  # fmt: skip
            except BaseException as exc:  # raised on the pass's thread by finish()
                self._error = exc
                return

    def finish(self) -> None:
        """Wait until every frame asked for is written (or left to the driver)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join()
        if self._error is not None:
            raise self._error

    def cancel(self) -> None:
        """Stop after the batch being decoded; what it wrote stays (each file is whole)."""
        with self._cv:
            self._closed = self._cancelled = True
            self._cv.notify()
        self._thread.join()


# Past this many frames to the next wanted one, decoding again seeks rather than grabs on; a
# seek goes _SEEK_BACK frames short and searches, because a stream whose timestamps do not
# count frames exactly (the fixture's 29.896 fps) lands a frame or two off (the fixture: 0 or 1
# late). The search grabs without converting up to _SEEK_SLACK frames before the nominal
# position, converts the frames from there to the nominal one and compares them from it
# backwards (each comparison measures the frame again), then the later ones; should the
# landing be later than that, the search is made again comparing every frame.
_SEEK_GAP = 64
_SEEK_BACK = 6
_SEEK_SLACK = 4


@dataclass(frozen=True)
class Measured:
    """What the first pass measured of a candidate: a frame decoded again must match it."""

    hash: int
    sharpness: float  # rounded as the manifest stores it
    thumbnail: np.ndarray

    def matches(self, frame: np.ndarray, config: FrameFilterConfig) -> bool:
        gray = analysis.grey_analysis_image(frame, config.analysis_width)
        if imagehash.phash(gray) != self.hash or round(analysis.sharpness(gray), 4) != (
            self.sharpness
        ):
            return False
        thumb = analysis.thumbnail(gray, config.ssim_width)
        if thumb.shape != self.thumbnail.shape:
            thumb = cv2.resize(thumb, self.thumbnail.shape[::-1], interpolation=cv2.INTER_AREA)
        return bool(np.array_equal(thumb, self.thumbnail))


def write_frames_again(
    video_path: Path,
    wanted: dict[int, Path],
    config: FrameFilterConfig,
    expected: dict[int, Measured] | None = None,
) -> list[int]:
    """Decode ``video_path`` again and write the frames ``wanted`` (grab index -> file), the
    same bytes the first pass would have written; returns the indices it could not produce.

    With ``expected`` (index -> what the first pass measured) it seeks across long gaps: to a
    little before the frame, then forward to the one frame that matches the measurements
    (pHash, sharpness and the SSIM thumbnail, pixel for pixel). Where none matches, it grabs
    every frame from the start, which is always right. Without ``expected``, it only grabs."""
    if not wanted:
        return []
    if expected:
        done = _write_by_seeking(video_path, wanted, config, expected)
        if done is not None:
            return sorted(set(wanted) - done)
    cap = open_capture(video_path, decoding_threads()) if video_path.is_file() else None
    try:
        if cap is None or not cap.isOpened():
            return sorted(wanted)
        index = -1
        last = max(wanted)
        done = set()
        while index < last and cap.grab():
            index += 1
            if index in wanted:
                ok, frame = cap.retrieve()
                if ok and frame is not None:
                    write_bytes(wanted[index], _encode(frame, config))
                    done.add(index)
        return sorted(set(wanted) - done)
    finally:
        if cap is not None:
            cap.release()


def _write_by_seeking(
    video_path: Path,
    wanted: dict[int, Path],
    config: FrameFilterConfig,
    expected: dict[int, Measured],
) -> set[int] | None:
    """The wanted frames, seeking across long gaps; None (nothing more trusted) where a wanted
    frame is not found where it should be."""
    if not video_path.is_file() or not set(wanted) <= set(expected):
        return None
    cap = open_capture(video_path, decoding_threads())
    try:
        if not cap.isOpened():
            return None
        position = 0  # index of the frame the next grab returns
        done: set[int] = set()
        for idx in sorted(wanted):
            want = expected[idx]
            past = 0  # frames the capture has read beyond this one
            if idx - position > _SEEK_GAP:
                found = _seek_to(cap, idx, want, config, _SEEK_BACK - _SEEK_SLACK)
                if found is None:
                    found = _seek_to(cap, idx, want, config, 0)
                if found is None:
                    return None
                frame, past = found
            else:
                while position < idx:
                    if not cap.grab():
                        return None
                    position += 1
                ok, frame = cap.read()
                if not ok or frame is None or not want.matches(frame, config):
                    return None
            position = idx + 1 + past
            write_bytes(wanted[idx], _encode(frame, config))
            done.add(idx)
        return done
    finally:
        cap.release()


def _seek_to(
    cap: cv2.VideoCapture, idx: int, want: Measured, config: FrameFilterConfig, blind: int
) -> tuple[np.ndarray, int] | None:
    """Frame ``idx`` after a seek to ``_SEEK_BACK`` frames before it: ``blind`` frames grabbed
    unseen, then up to ``3 * _SEEK_BACK`` frames in all read and compared with ``want``.

    The frames up to the nominal position are read first and compared from it backwards,
    then the later ones in turn: a stream whose timestamps count frames lands exactly, and one
    comparison then suffices (each is a measurement, 1.5-2 ms at 768x576, against 0.3 ms to
    convert a frame; comparing from the first frame read cost five on the 10-minute still
    video). Returns the frame and how many frames the capture has read past it."""
    if not cap.set(cv2.CAP_PROP_POS_FRAMES, idx - _SEEK_BACK):
        return None
    for _ in range(blind):
        if not cap.grab():
            return None
    window = 3 * _SEEK_BACK - blind
    before: list[np.ndarray] = []
    for _ in range(min(window, _SEEK_BACK - blind + 1)):  # up to the nominal frame
        ok, frame = cap.read()
        if not ok or frame is None:
            break
        before.append(frame)
    for past, frame in enumerate(reversed(before)):
        if want.matches(frame, config):
            return frame, past
    if len(before) < min(window, _SEEK_BACK - blind + 1):
        return None  # the stream ended
    for _ in range(window - len(before)):
        ok, frame = cap.read()
        if not ok or frame is None:
            return None
        if want.matches(frame, config):
            return frame, 0
    return None
