"""Frame-extraction throughput: filtering on vs decode-only on the same 640x480 30 fps video,
and against ``ffmpeg -vf mpdecimate`` where ffmpeg is installed.

    python benchmarks/bench_frames.py [--seconds 20] [--repeats 5] [--keep DIR]
    python benchmarks/bench_frames.py --whole-process [--minutes 10] [--shorts 30] [--repeats 3]
        [--static-size 768x576] [--exhaustive]

The second form times ``labglass frames`` as a user runs it (a fresh process) against a fresh
process that only decodes the same files, on a long static camera, a long moving one, many short
videos and the real fixture video, and prints the ratio.

The video is made here (a camera that pauses and pans over real photographs, with sensor
noise), written with OpenCV's mp4v encoder and, when ffmpeg exists, also as H.264. Every
figure is the median of ``--repeats`` runs, the variants interleaved so that load drift hits
them alike; wall time and CPU time (this process's threads plus finished children) are both
printed, because on a shared machine wall time is noisy. Targets: filtering costs
at most 1.5x decode-only and the whole extraction runs faster than 10x real time. "filters
only" runs every stage but does not encode the kept frames (JPEG encoding is output cost that
decode-only does not pay); "+ jpg" and extract_frames include it.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from labglass_is.frames import FrameFilterConfig, extract_frames, process_video  # noqa: E402
from labglass_is.frames.synthetic import make_paused_video  # noqa: E402


def _cpu() -> float:
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def decode_only(path: Path) -> int:
    """grab + retrieve every frame: what any OpenCV-based extractor pays at least."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n


def grab_only(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.grab():
        n += 1
    cap.release()
    return n


def ffmpeg_frames(args: list[str]) -> int:
    out = subprocess.run(args, capture_output=True, text=True, check=True).stderr
    found = re.findall(r"frame=\s*(\d+)", out)
    return int(found[-1]) if found else -1


def run_interleaved(
    variants: dict[str, Callable[[], object]], repeats: int
) -> dict[str, tuple[float, float, object]]:
    walls: dict[str, list[float]] = {k: [] for k in variants}
    cpus: dict[str, list[float]] = {k: [] for k in variants}
    last: dict[str, object] = {}
    for _ in range(repeats):
        for name, fn in variants.items():
            c0, t0 = _cpu(), time.perf_counter()
            last[name] = fn()
            walls[name].append(time.perf_counter() - t0)
            cpus[name].append(_cpu() - c0)
    return {k: (statistics.median(walls[k]), statistics.median(cpus[k]), last[k]) for k in variants}


def bench_one(path: Path, n_frames: int, fps: float, repeats: int, work: Path) -> None:
    seconds = n_frames / fps
    defaults = FrameFilterConfig()
    every = FrameFilterConfig(min_interval_s=0)

    def per_video(cfg: FrameFilterConfig, tag: str, write: bool = True) -> Callable[[], object]:
        def run() -> object:
            out = work / tag
            shutil.rmtree(out, ignore_errors=True)
            return process_video(path, "bench", out, cfg, write_images=write).report.kept

        return run

    def full() -> object:
        out = work / "full"
        shutil.rmtree(out, ignore_errors=True)
        return extract_frames([path], out, defaults, progress=False).kept

    variants: dict[str, Callable[[], object]] = {
        "decode-only (grab+retrieve)": lambda: decode_only(path),
        "grab-only": lambda: grab_only(path),
        "filters only, defaults": per_video(defaults, "d", write=False),
        "filters only, --min-interval 0": per_video(every, "e", write=False),
        "filters + jpg, defaults": per_video(defaults, "d"),
        "filters + jpg, --min-interval 0": per_video(every, "e"),
        "extract_frames, defaults": full,
    }
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg:
        base = [ffmpeg, "-hide_banner", "-threads", "1", "-i", str(path)]
        mpdecimate = ["-vf", "mpdecimate", "-fps_mode", "vfr", "-f", "null", "-"]
        variants["ffmpeg decode to null"] = lambda: ffmpeg_frames([*base, "-f", "null", "-"])
        variants["ffmpeg -vf mpdecimate"] = lambda: ffmpeg_frames([*base, *mpdecimate])
    res = run_interleaved(variants, repeats)
    dec_wall, dec_cpu, _ = res["decode-only (grab+retrieve)"]
    print(f"\n{path.name}: {n_frames} frames, {seconds:.1f} s of video")
    print(
        f"  {'variant':30s} {'wall s':>7s} {'cpu s':>7s} {'fps':>7s} {'x dec wall':>10s} "
        f"{'x dec cpu':>9s} {'x realtime':>10s} {'kept':>5s}"
    )
    for name, (wall, cpu, kept) in res.items():
        kept_s = "" if name.startswith(("decode", "grab", "ffmpeg decode")) else str(kept)
        print(
            f"  {name:30s} {wall:7.3f} {cpu:7.3f} {n_frames / wall:7.0f} "
            f"{wall / dec_wall:10.2f} {cpu / dec_cpu:9.2f} {seconds / wall:10.1f} {kept_s:>5s}"
        )


REAL_VIDEO = Path(__file__).resolve().parent.parent.parent / "shared/fixtures/lab_video"


def _timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of a fresh process (imports included)."""
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)


_DECODE_ONLY = (
    "import sys, cv2\n"
    "for p in sys.argv[1:]:\n"
    "    cap = cv2.VideoCapture(p)\n"
    "    while cap.read()[0]:\n"
    "        pass\n"
)


def whole_process_suite(
    minutes: float,
    shorts: int,
    repeats: int,
    work: Path,
    static_size: tuple[int, int] = (768, 576),
    exhaustive: bool = False,
) -> None:
    """``labglass frames`` (a fresh process) against a fresh process that only decodes the same
    files with OpenCV, on: a long static camera with walkers (OpenCV's vtest.avi kind, at its
    768x576 by default), a long hand-held moving camera, many short videos in one call, and the
    real fixture. ``exhaustive`` adds the static video with ``--dup-neighbours 0`` (every kept
    frame compared with every other: the rule before the bound)."""
    from labglass_is.frames.synthetic import make_moving_video, make_static_video

    static = work / "static_long.mp4"
    moving = work / "moving_long.mp4"
    n_static = make_static_video(static, seconds=60 * minutes, size=static_size, fps=10.0)
    n_moving = make_moving_video(moving, seconds=60 * minutes, size=(320, 240), fps=15.0)
    short_dir = work / "shorts"
    short_dir.mkdir(exist_ok=True)
    short_paths = []
    for k in range(shorts):
        p = short_dir / f"short_{k:03d}.mp4"
        make_paused_video(p, seconds=4.0, size=(320, 240), fps=15.0, seed=k)
        short_paths.append(p)
    sw, sh = static_size
    suites: list[tuple[str, list[Path], int, list[str]]] = [
        (f"static camera {minutes:g} min {sw}x{sh}", [static], n_static, []),
        (f"moving camera {minutes:g} min 320x240", [moving], n_moving, []),
        (f"{shorts} short videos 4 s 320x240", short_paths, 60 * shorts, []),
    ]
    if exhaustive:
        suites.insert(1, ("  same, --dup-neighbours 0", [static], n_static,
                          ["--dup-neighbours", "0"]))  # fmt: skip
    real = REAL_VIDEO / "graduated_cylinder_848x464.mp4"
    if real.is_file():
        suites.append(("real fixture 848x464 (287 frames)", [real], 287, []))
    print(f"\nwhole process, median of {repeats}: labglass frames vs OpenCV decode-only")
    print(
        f"  {'footage':36s} {'frames':>6s} {'decode s':>9s} {'frames s':>9s} "
        f"{'dec fps':>8s} {'frames fps':>10s} {'ratio':>6s} {'cpu ratio':>9s} {'kept':>5s}"
    )
    for name, paths, n, extra in suites:
        if not paths:  # --shorts 0
            continue
        dec_w, dec_c, fr_w, fr_c = [], [], [], []
        for _ in range(repeats):
            w, c = _timed([sys.executable, "-c", _DECODE_ONLY, *map(str, paths)])
            dec_w.append(w)
            dec_c.append(c)
            out = work / "out"
            shutil.rmtree(out, ignore_errors=True)
            cmd = [sys.executable, "-m", "labglass_is", "frames", *map(str, paths)]
            w, c = _timed([*cmd, "--out", str(out), "--quiet", *extra])
            fr_w.append(w)
            fr_c.append(c)
        with (out / "manifest.jsonl").open() as fh:
            kept = sum(1 for _ in fh)
        dw, dc = statistics.median(dec_w), statistics.median(dec_c)
        fw, fc = statistics.median(fr_w), statistics.median(fr_c)
        print(
            f"  {name:36s} {n:6d} {dw:9.2f} {fw:9.2f} {n / dw:8.0f} {n / fw:10.0f} "
            f"{fw / dw:6.2f} {fc / dc:9.2f} {kept:5d}"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--keep", type=Path, default=None, help="keep the videos here")
    ap.add_argument(
        "--whole-process",
        action="store_true",
        help="only the whole-process suite (long static, long moving, many short, real)",
    )
    ap.add_argument("--minutes", type=float, default=10.0, help="whole-process: long videos")
    ap.add_argument("--shorts", type=int, default=30, help="whole-process: short videos")
    ap.add_argument(
        "--static-size", default="768x576", help="whole-process: static video WxH (vtest.avi's)"
    )
    ap.add_argument(
        "--exhaustive",
        action="store_true",
        help="whole-process: also the static video with --dup-neighbours 0 (quadratic)",
    )
    args = ap.parse_args()
    if args.whole_process:
        with open("/proc/loadavg") as fh:
            print(f"OpenCV {cv2.__version__}, load average {fh.read().split()[:3]}")
        work = Path(tempfile.mkdtemp(prefix="bench_frames_wp_"))
        try:
            sw, sh = (int(v) for v in args.static_size.lower().split("x"))
            whole_process_suite(
                args.minutes, args.shorts, args.repeats, work, (sw, sh), args.exhaustive
            )
        finally:
            shutil.rmtree(work, ignore_errors=True)
        with open("/proc/loadavg") as fh:
            print(f"load average at the end: {fh.read().split()[:3]}")
        return 0
    cv2.setNumThreads(1)
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[:3]
    print(f"OpenCV {cv2.__version__}, {os.cpu_count()} CPUs, load average {load}")
    work = Path(tempfile.mkdtemp(prefix="bench_frames_"))
    try:
        fps = 30.0
        folder = args.keep or work
        folder.mkdir(parents=True, exist_ok=True)
        mp4 = folder / "paused_640x480_30fps.mp4"
        n = make_paused_video(mp4, seconds=args.seconds, fps=fps)
        videos = [mp4]
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg:
            h264 = folder / "paused_640x480_30fps_h264.mp4"
            subprocess.run(
                [
                    ffmpeg,
                    "-y",
                    "-loglevel",
                    "error",
                    "-i",
                    str(mp4),
                    "-c:v",
                    "libx264",
                    "-preset",
                    "medium",
                    "-crf",
                    "20",
                    "-pix_fmt",
                    "yuv420p",
                    str(h264),
                ],
                check=True,
            )
            videos.append(h264)
        else:
            print("ffmpeg not installed: H.264 variant and mpdecimate comparison skipped")
        for v in videos:
            bench_one(v, n, fps, args.repeats, work)
        with open("/proc/loadavg") as fh:
            print(f"\nload average at the end: {fh.read().split()[:3]}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
