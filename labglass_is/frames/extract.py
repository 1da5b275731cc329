"""The extraction driver: many videos -> ``images/`` + ``manifest.jsonl`` + a JSON report.

Layout of an output folder::

    images/<video_id>_<frame>.jpg      kept frames
    manifest.jsonl                     one line per kept frame (see ManifestEntry)
    extraction_report.json             per-video status, drop reasons, duplicates, settings
    .labglass_frames/                  resume state: settings, one part per finished video,
                                       SSIM thumbnails, frames parked by the duplicate pass

Resumption: a video is the unit. A finished video (its part file exists, same settings, same
file size and modification time) is never decoded again; an interrupted one is redone from its
start and rewrites the same file names with the same bytes, so nothing is duplicated or lost.
The output folder accumulates: every video ever extracted into it stays in its manifest. The
global near-duplicate pass is recomputed over all parts at the end of every run; a frame it
drops is parked (renamed) under the state folder rather than deleted, so a later run that
changes its mind can bring it back. A frame that its own video's duplicate pass already drops
is never encoded (most of a still camera's frames); should the global pass keep it after all,
it is decoded from the video again, to the same bytes (``_write_missing``).
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import re
import signal
import sys
import threading
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from multiprocessing.managers import SyncManager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..atomic import write_bytes, write_json
from ..errors import LabglassError
from .config import FrameFilterConfig
from .dedup import DuplicateDecision, cluster_ids, groups_apart
from .manifest import MANIFEST_NAME, ManifestEntry, write_manifest
from .video import (
    DROP_REASONS,
    Candidate,
    Measured,
    VideoReport,
    VideoResult,
    duplicate_pass,
    open_capture,
    process_video,
    write_frames_again,
)

STATE_DIR = ".labglass_frames"
IMAGES_DIR = "images"
REPORT_NAME = "extraction_report.json"


@dataclass
class DuplicateRecord:
    file: str
    duplicate_of: str
    ssim: float


@dataclass
class ExtractionReport:
    """The result of :func:`extract_frames` (also written as ``extraction_report.json``)."""

    out_dir: str
    manifest_path: str
    videos: list[VideoReport]
    kept: int
    clusters: int
    dropped: dict[str, int]
    duplicates: list[DuplicateRecord] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def any_readable(self) -> bool:
        """False only where not a single frame could be read from any video (exit non-zero)."""
        return any(v.readable for v in self.videos)

    @property
    def problems(self) -> list[VideoReport]:
        return [v for v in self.videos if v.status != "ok"]

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": self.out_dir,
            "manifest_path": self.manifest_path,
            "kept": self.kept,
            "clusters": self.clusters,
            "dropped": self.dropped,
            "seconds": self.seconds,
            "videos": [v.to_dict() for v in self.videos],
            "duplicates": [d.__dict__ for d in self.duplicates],
            "config": self.config,
        }


def _safe_stem(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem).strip("._") or "video"
    return stem


def _video_signature(path: Path) -> dict[str, Any]:
    try:
        st = path.stat()
        return {"path": str(path.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    except OSError:
        return {"path": str(path.resolve()), "size": None, "mtime_ns": None}


def assign_video_ids(videos: list[Path], existing: dict[str, str] | None = None) -> list[str]:
    """A readable id per video: its file stem, plus a short path digest where stems collide
    with each other or with an id already used for a different file in the output folder."""
    existing = existing or {}
    stems = [_safe_stem(v) for v in videos]
    counts = Counter(stems)
    ids = []
    for v, stem in zip(videos, stems):
        resolved = str(v.resolve())
        clash = counts[stem] > 1 or (stem in existing and existing[stem] != resolved)
        if clash:
            stem = f"{stem}-{hashlib.sha1(resolved.encode()).hexdigest()[:8]}"
        ids.append(stem)
    return ids


class _State:
    """The hidden resume folder of one output folder."""

    def __init__(self, out_dir: Path):
        self.root = out_dir / STATE_DIR
        self.parts = self.root / "parts"
        self.parked = self.root / "parked"

    def part_path(self, video_id: str) -> Path:
        return self.parts / f"{video_id}.json"

    def thumbs_path(self, video_id: str) -> Path:
        return self.parts / f"{video_id}.thumbs.npy"

    def load_parts(self) -> dict[str, dict[str, Any]]:
        out = {}
        if self.parts.is_dir():
            for p in sorted(self.parts.glob("*.json")):
                try:
                    d = json.loads(p.read_text(encoding="utf-8"))
                    vid = d["report"]["video_id"]
                except (OSError, json.JSONDecodeError, KeyError, TypeError):
                    continue  # a damaged part is simply redone
                if not self.thumbs_path(vid).is_file():
                    continue  # so is one whose thumbnails are gone
                out[vid] = d
        return out

    def forget(self, out_dir: Path) -> None:
        """Remove every frame the recorded parts wrote (live or parked), then the parts."""
        for d in self.load_parts().values():
            for c in d.get("candidates", []):
                (out_dir / c["file"]).unlink(missing_ok=True)
                (self.parked / c["file"]).unlink(missing_ok=True)
        if self.parts.is_dir():
            for p in self.parts.iterdir():
                p.unlink()

    def check_config(self, config: FrameFilterConfig, restart: bool) -> None:
        path = self.root / "config.json"
        if path.exists() and not restart:
            old = json.loads(path.read_text(encoding="utf-8"))
            if old.get("fingerprint") != config.fingerprint():
                changed = sorted(
                    k for k, v in config.to_dict().items() if old.get("settings", {}).get(k) != v
                )
                raise LabglassError(
                    "this output folder was made with different filter settings "
                    f"({', '.join(changed) or 'unknown'}); use a new folder or --restart",
                    path=path.parent.parent,
                )
        write_json(path, {"fingerprint": config.fingerprint(), "settings": config.to_dict()})


def _save_part(state: _State, result: VideoResult, signature: dict[str, Any], fp: str) -> None:
    """Commit a finished video. Its frames were renamed into place without fsync; one flush
    here makes them durable before the part that says they exist."""
    if hasattr(os, "sync"):
        os.sync()
    buf = _npy_bytes(result.thumbnails)
    write_bytes(state.thumbs_path(result.report.video_id), buf)
    write_json(
        state.part_path(result.report.video_id),
        {
            "fingerprint": fp,
            "signature": signature,
            "report": result.report.to_dict(),
            "candidates": [c.to_dict() for c in result.candidates],
            "ssim_pairs": [list(p) for p in result.ssim_pairs],
            "own_pass": _decision_to_dict(result.own_decision),
        },
        indent=None,
    )


def _decision_to_dict(d: DuplicateDecision | None) -> dict[str, Any] | None:
    if d is None:
        return None
    return {
        "kept": np.flatnonzero(d.keep).tolist(),
        "duplicates": [[i, j, d.ssim_of[i]] for i, j in sorted(d.duplicate_of.items())],
    }


def _own_decision(part: dict[str, Any], n: int) -> DuplicateDecision | None:
    """A part's own-pass decision over its ``n`` candidates; None where it has none (a part
    of an older version) or it does not cover them all."""
    d = part.get("own_pass")
    if not isinstance(d, dict):
        return None
    keep = np.zeros(n, dtype=bool)
    try:
        kept = [int(k) for k in d["kept"]]
        dups = {int(i): (int(j), float(v)) for i, j, v in d["duplicates"]}
    except (KeyError, TypeError, ValueError):
        return None
    if any(not 0 <= k < n for k in [*kept, *dups]) or len(kept) + len(dups) != n:
        return None
    keep[kept] = True
    if keep[list(dups)].any():
        return None
    return DuplicateDecision(
        keep, {i: j for i, (j, _) in dups.items()}, {i: v for i, (_, v) in dups.items()}
    )


def _npy_bytes(arr: np.ndarray) -> bytes:
    import io

    bio = io.BytesIO()
    np.save(bio, arr, allow_pickle=False)
    return bio.getvalue()


def _worker(
    video: str,
    video_id: str,
    out_dir: str,
    config: dict[str, Any],
    progress_q: Any,
    hold_bytes: int | None = None,
) -> dict[str, Any]:
    """Process one video in a worker process and store its part; returns its report."""
    cfg = FrameFilterConfig.from_dict(config)
    out = Path(out_dir)
    path = Path(video)

    def progress(n: int) -> None:
        if progress_q is not None:
            progress_q.put((video_id, n))

    # one video per core already: no decode-ahead thread beside each
    result = process_video(
        path, video_id, out / IMAGES_DIR, cfg, image_prefix=IMAGES_DIR, progress=progress,
        decode_ahead=False, hold_bytes=hold_bytes,
    )  # fmt: skip
    _save_part(_State(out), result, _video_signature(path), cfg.fingerprint())
    return result.report.to_dict()


def _announced_frames(path: Path) -> int:
    cap = open_capture(path) if path.is_file() and path.stat().st_size else None
    try:
        if cap is None or not cap.isOpened():
            return 0
        n = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        return int(n) if np.isfinite(n) and n > 0 else 0
    finally:
        if cap is not None:
            cap.release()


class _Bars:
    """On a terminal, an overall bar plus one bar per video in flight (tqdm, on stderr);
    elsewhere one timed line every ~10 s for all videos (:class:`~labglass_is.progress.Progress`),
    as a stack of redrawn bars in a log file is unreadable."""

    def __init__(self, enabled: bool, totals: dict[str, int]):
        import sys

        from ..progress import Progress

        self.totals = totals
        self.bars: dict[str, Any] = {}
        self.overall = None
        self.lines: Progress | None = None
        terminal = sys.stderr.isatty()
        if enabled and not terminal:
            self.lines = Progress(
                sum(totals.values()) or None, "frames", unit="frame", silent_if_quick=True
            )
        self.enabled = enabled and terminal
        if self.enabled:
            from tqdm import tqdm

            self._tqdm = tqdm
            self.overall = tqdm(
                total=sum(totals.values()) or None,
                desc="frames (all videos)",
                unit="frame",
                position=0,
                dynamic_ncols=True,
            )

    def advance(self, video_id: str, n: int) -> None:
        if self.lines is not None:
            self.lines.update(n)
        if not self.enabled:
            return
        if video_id not in self.bars:
            self.bars[video_id] = self._tqdm(
                total=self.totals.get(video_id) or None,
                desc=video_id[:28],
                unit="frame",
                position=len(self.bars) + 1,
                leave=False,
                dynamic_ncols=True,
            )
        self.bars[video_id].update(n)
        self.overall.update(n)  # type: ignore[union-attr]

    def done(self, video_id: str) -> None:
        bar = self.bars.pop(video_id, None)
        if bar is not None:
            bar.close()

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        if self.overall is not None:
            self.overall.close()
        if self.lines is not None:
            self.lines.close()


def _clean_temp_files(folder: Path) -> None:
    if folder.is_dir():
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


def extract_frames(
    videos: list[Path],
    out_dir: Path,
    config: FrameFilterConfig | None = None,
    *,
    workers: int = 1,
    progress: bool = True,
    restart: bool = False,
    hold_bytes: int | None = None,
) -> ExtractionReport:
    """Extract the non-redundant frames of ``videos`` into ``out_dir`` (see module docstring).

    Videos run in ``workers`` parallel processes (1: in this process). ``hold_bytes``: memory
    for the candidate frames held per video being decoded (default ``video.HOLD_BYTES``); more
    means fewer overflow passes (faster on long still footage), never a different result.
    Broken videos are reported in the result, never raised;
    :attr:`ExtractionReport.any_readable` tells whether anything at all could be read. A
    changed filter setting on an existing output raises :class:`LabglassError` unless
    ``restart`` (which forgets the previous parts).
    """
    t0 = time.perf_counter()
    config = config or FrameFilterConfig()
    out_dir = Path(out_dir)
    unique: dict[str, Path] = {}
    for v in videos:
        unique.setdefault(str(Path(v).resolve()), Path(v))  # the same file twice is one video
    videos = list(unique.values())
    if not videos:
        raise LabglassError("no videos given")
    if hold_bytes is not None and (
        isinstance(hold_bytes, bool) or int(hold_bytes) != hold_bytes or hold_bytes < 1
    ):
        # a zero or negative budget would overflow on every frame and never hold one
        raise LabglassError(
            f"the held-frame memory must be a positive number of bytes, not {hold_bytes!r}"
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise LabglassError("the output path exists and is not a folder", path=out_dir)
    state = _State(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if restart:
        state.forget(out_dir)
    state.check_config(config, restart)
    images_dir = out_dir / IMAGES_DIR
    images_dir.mkdir(parents=True, exist_ok=True)
    _clean_temp_files(images_dir)

    parts = state.load_parts()
    existing_ids = {vid: d["signature"]["path"] for vid, d in parts.items()}
    ids = assign_video_ids(videos, existing_ids)
    todo: list[tuple[Path, str]] = []
    fp = config.fingerprint()
    for path, vid in zip(videos, ids):
        part = parts.get(vid)
        if part and part.get("fingerprint") == fp and part["signature"] == _video_signature(path):
            continue
        todo.append((path, vid))

    totals = {vid: _announced_frames(path) for path, vid in todo}
    bars = _Bars(progress, totals)
    try:
        if workers <= 1 or len(todo) <= 1:
            for path, vid in todo:
                result = process_video(
                    path,
                    vid,
                    images_dir,
                    config,
                    image_prefix=IMAGES_DIR,
                    progress=lambda n, vid=vid: bars.advance(vid, n),
                    hold_bytes=hold_bytes,
                )
                _save_part(state, result, _video_signature(path), fp)
                bars.done(vid)
        else:
            _run_pool(todo, out_dir, config, workers, bars, hold_bytes)
    finally:
        bars.close()

    ran = {vid for _, vid in todo}
    parts = state.load_parts()
    report = _global_pass(out_dir, state, parts, config, ran)
    report.seconds = round(time.perf_counter() - t0, 3)
    write_json(out_dir / REPORT_NAME, report.to_dict())
    return report


def _run_pool(
    todo: list[tuple[Path, str]],
    out_dir: Path,
    config: FrameFilterConfig,
    workers: int,
    bars: _Bars,
    hold_bytes: int | None = None,
) -> None:
    ctx = get_context("spawn")  # never fork a process that may hold OpenCV/torch threads
    # Workers (and the queue's manager) die with this process: a kill -9 of the command must
    # not leave orphans writing frames into the output folder.
    watch = (os.getpid(),)
    manager = SyncManager(ctx=ctx)
    manager.start(die_with_parent, watch)
    with manager:
        q = manager.Queue()
        with ProcessPoolExecutor(
            max_workers=min(workers, len(todo)),
            mp_context=ctx,
            initializer=_worker_init,
            initargs=watch,
        ) as pool:
            futures: dict[Future, str] = {
                pool.submit(
                    _worker, str(p), vid, str(out_dir), config.to_dict(), q, hold_bytes
                ): vid
                for p, vid in todo
            }
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                _drain(q, bars)
                for f in finished:
                    f.result()  # a crash in a worker is a bug: let it surface
                    bars.done(futures[f])
            _drain(q, bars)


def _worker_init(parent_pid: int) -> None:
    """A video worker: dies with its parent, and runs OpenCV on one thread, as the workers
    themselves are the parallelism (``workers`` processes x the default one thread per core
    would oversubscribe the cores; docs/conventions.md "Threads")."""
    die_with_parent(parent_pid)
    cv2.setNumThreads(1)


def die_with_parent(parent_pid: int) -> None:
    """Child-process initializer: end this process as soon as ``parent_pid`` is gone.

    On Linux the kernel does it (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); everywhere a daemon
    thread also polls ``os.getppid()``, which changes when the parent dies and the child is
    re-parented.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the thread below still does it
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _drain(q: Any, bars: _Bars) -> None:
    while True:
        try:
            vid, n = q.get_nowait()
        except queue.Empty:
            return
        bars.advance(vid, n)


def _global_pass(
    out_dir: Path,
    state: _State,
    parts: dict[str, dict[str, Any]],
    config: FrameFilterConfig,
    ran: set[str],
) -> ExtractionReport:
    reports: list[VideoReport] = []
    items: list[tuple[str, str, Candidate]] = []
    thumbs: list[np.ndarray] = []
    known_ssim: dict[tuple[int, int], float | None] = {}
    bounds: list[tuple[int, int]] = []  # each video's items
    own: list[DuplicateDecision | None] = []
    for vid in sorted(parts):
        d = parts[vid]
        rep = VideoReport.from_dict(d["report"])
        rep.resumed = vid not in ran
        reports.append(rep)
        cands = [Candidate.from_dict(c) for c in d["candidates"]]
        if cands:
            arr = np.load(state.thumbs_path(vid), allow_pickle=False)
            if len(arr) != len(cands):
                raise LabglassError(
                    "resume state is damaged (thumbnail count); use --restart",
                    path=state.thumbs_path(vid),
                )
            thumbs.extend(arr)
        # the video's own pass compared its frames already: the same pairs, the same values
        off = len(items)
        for a, b, v in d.get("ssim_pairs", []):
            known_ssim[off + int(a), off + int(b)] = None if v is None else float(v)
        items.extend((vid, rep.video_path, c) for c in cands)
        bounds.append((off, len(items)))
        own.append(_own_decision(d, len(cands)))

    hashes = np.array([c.hash for _, _, c in items], dtype=np.uint64)
    decision = _decide_duplicates(hashes, thumbs, items, bounds, own, known_ssim, config)
    kept_idx = np.flatnonzero(decision.keep)
    clusters = cluster_ids(hashes[kept_idx], config.cluster_hamming)

    duplicates = [
        DuplicateRecord(items[i][2].file, items[j][2].file, decision.ssim_of[i])
        for i, j in sorted(decision.duplicate_of.items())
    ]
    _park_and_restore(out_dir, state, items, decision.keep)
    _write_missing(out_dir, state, items, thumbs, decision.keep, config)

    by_video: dict[str, VideoReport] = {r.video_id: r for r in reports}
    entries: list[ManifestEntry] = []
    cluster_of = dict(zip(kept_idx.tolist(), clusters.tolist()))
    # Drops since the last kept frame of the current video: a frame removed by the global
    # pass hands its own ``dropped_before`` (and itself) on to the next kept frame.
    carried: Counter[str] = Counter()
    last_vid: str | None = None

    def flush_trailing() -> None:
        if last_vid is not None and carried:
            trailing = by_video[last_vid].dropped_after_last_kept
            for reason, n in carried.items():
                _add(trailing, reason, n)

    for k, (vid, vpath, c) in enumerate(items):
        if vid != last_vid:
            flush_trailing()
            carried = Counter()
            last_vid = vid
        carried.update(c.dropped_before)
        if not decision.keep[k]:
            carried["duplicate"] += 1
            continue
        entries.append(
            ManifestEntry(
                video_id=vid,
                video_path=vpath,
                frame_index=c.frame_index,
                timestamp_s=c.timestamp_s,
                sharpness=c.sharpness,
                hash=f"{c.hash:016x}",
                cluster_id=int(cluster_of[k]),
                file=c.file,
                width=c.width,
                height=c.height,
                gate_score=c.gate_score,
                dropped_before={r: carried[r] for r in DROP_REASONS if carried[r]},
            )
        )
        carried = Counter()
    flush_trailing()

    kept_per_video = Counter(e.video_id for e in entries)
    dup_per_video = Counter(items[i][0] for i in decision.duplicate_of)
    totals: Counter[str] = Counter()
    for rep in reports:
        rep.kept = kept_per_video[rep.video_id]
        rep.dropped.pop("duplicate", None)
        if dup_per_video[rep.video_id]:
            rep.dropped["duplicate"] = dup_per_video[rep.video_id]
        totals.update(rep.dropped)
    manifest_path = write_manifest(entries, out_dir / MANIFEST_NAME)
    return ExtractionReport(
        out_dir=str(out_dir),
        manifest_path=str(manifest_path),
        videos=reports,
        kept=len(entries),
        clusters=len(set(clusters.tolist())),
        dropped={r: totals[r] for r in DROP_REASONS if totals[r]},
        duplicates=duplicates,
        config=config.to_dict(),
    )


def _decide_duplicates(
    hashes: np.ndarray,
    thumbs: list[np.ndarray],
    items: list[tuple[str, str, Candidate]],
    bounds: list[tuple[int, int]],
    own: list[DuplicateDecision | None],
    known_ssim: dict[tuple[int, int], float | None],
    config: FrameFilterConfig,
) -> DuplicateDecision:
    """The near-duplicate pass over every video's candidates. A video with none of its
    candidates within ``dup_hamming`` of another video's keeps its own pass's decision, which
    is what the pass over everything would decide for it (``groups_apart``); the others are
    decided again together. One long video costs one pass, not two."""
    apart = groups_apart(hashes, bounds, config.dup_hamming)
    standing = {g: d for g, d in enumerate(own) if apart[g] and d is not None}
    redo = [k for g, (a, b) in enumerate(bounds) if g not in standing for k in range(a, b)]
    keep = np.zeros(len(items), dtype=bool)
    duplicate_of: dict[int, int] = {}
    ssim_of: dict[int, float] = {}
    if redo:
        together = duplicate_pass([c for _, _, c in items], thumbs, config, known_ssim, subset=redo)
        keep |= together.keep
        duplicate_of.update(together.duplicate_of)
        ssim_of.update(together.ssim_of)
    for g, d in standing.items():
        a = bounds[g][0]
        keep[a : a + len(d.keep)] = d.keep
        duplicate_of.update({a + i: a + j for i, j in d.duplicate_of.items()})
        ssim_of.update({a + i: v for i, v in d.ssim_of.items()})
    return DuplicateDecision(keep, duplicate_of, ssim_of)


def _add(d: dict[str, int], key: str, n: int) -> None:
    d[key] = d.get(key, 0) + n


def _write_missing(
    out_dir: Path,
    state: _State,
    items: list[tuple[str, str, Candidate]],
    thumbs: list[np.ndarray],
    keep: np.ndarray,
    config: FrameFilterConfig,
) -> None:
    """Write the kept frames that were never written: a video's own duplicate pass dropped
    them, the global pass (over more videos) keeps them. They are decoded again, each checked
    against what the first pass measured of it."""
    wanted: dict[str, dict[int, Path]] = {}
    expected: dict[str, dict[int, Measured]] = {}
    for k, (_, vpath, c) in enumerate(items):
        live = out_dir / c.file
        if keep[k] and not live.exists() and not (state.parked / c.file).exists():
            live.parent.mkdir(parents=True, exist_ok=True)
            wanted.setdefault(vpath, {})[c.frame_index] = live
            expected.setdefault(vpath, {})[c.frame_index] = Measured(c.hash, c.sharpness, thumbs[k])
    for vpath, frames in wanted.items():
        lost = write_frames_again(Path(vpath), frames, config, expected[vpath])
        if lost:
            raise LabglassError(
                f"{len(lost)} kept frame(s) of this video were not stored and it cannot be "
                "decoded again (moved or changed?); give it again or use --restart",
                path=vpath,
            )
    if wanted and hasattr(os, "sync"):
        os.sync()


def _park_and_restore(
    out_dir: Path, state: _State, items: list[tuple[str, str, Candidate]], keep: np.ndarray
) -> None:
    """Move frames dropped by the global pass out of ``images/``; bring back any kept again."""
    for k, (_, _, c) in enumerate(items):
        live = out_dir / c.file
        parked = state.parked / c.file
        if keep[k]:
            if not live.exists() and parked.exists():
                live.parent.mkdir(parents=True, exist_ok=True)
                os.replace(parked, live)
        elif live.exists():
            parked.parent.mkdir(parents=True, exist_ok=True)
            os.replace(live, parked)
