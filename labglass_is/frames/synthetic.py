"""Videos with known redundancy, for tests and the benchmark (ground truth per frame).

The picture is a window panning over a mosaic of scikit-image's sample photographs, so every
frame has real texture; redundancy is planted on purpose and labelled:

* ``distinct``: a new view (the window moved far enough that nothing filters it);
* ``exact_duplicate``: the previous frame again, byte for byte;
* ``near_duplicate``: the previous frame with sensor-like noise, a small brightness change or a
  one-pixel shift;
* ``blur``: a new view smeared by horizontal motion blur;
* ``revisit``: a view shown much earlier, returned to (only the global pass can catch it).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

DROP_LABELS = frozenset({"exact_duplicate", "near_duplicate", "blur", "revisit"})


def photo_mosaic(height: int = 1080, width: int = 1920) -> np.ndarray:
    """A BGR canvas tiled with scikit-image's bundled photographs."""
    from skimage import data

    photos = [
        data.astronaut(),
        data.coffee(),
        data.chelsea(),
        data.rocket(),
        np.dstack([data.camera()] * 3),
        data.immunohistochemistry(),
    ]
    tile_h, tile_w = height // 2, width // 3
    rows = []
    for r in range(2):
        row = []
        for c in range(3):
            img = photos[r * 3 + c]
            img = cv2.resize(img[..., :3], (tile_w, tile_h), interpolation=cv2.INTER_AREA)
            row.append(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        rows.append(np.hstack(row))
    return np.ascontiguousarray(np.vstack(rows))


def _view(canvas: np.ndarray, x: int, y: int, w: int, h: int) -> np.ndarray:
    return np.ascontiguousarray(canvas[y : y + h, x : x + w])


def _motion_blur(img: np.ndarray, length: int) -> np.ndarray:
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    return cv2.filter2D(img, -1, kernel)


def _writer(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter:
    fourcc = "MJPG" if path.suffix.lower() == ".avi" else "mp4v"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, size)
    if not w.isOpened():
        raise RuntimeError(f"OpenCV cannot write {path}")
    return w


def make_redundancy_video(
    path: str | Path,
    *,
    n_views: int = 40,
    size: tuple[int, int] = (320, 240),
    fps: float = 30.0,
    step: int = 60,
    blur_px: int | None = None,
    seed: int = 0,
) -> list[str]:
    """Write a video of ``n_views`` distinct views with planted redundancy; return the label
    of every frame (see module docstring). ``blur_px`` is the motion-blur length (default
    ``max(9, width // 20)``). ``.avi`` is MJPG, anything else mp4v."""
    rng = np.random.default_rng(seed)
    w, h = size
    canvas = photo_mosaic()
    xs = list(range(0, canvas.shape[1] - w, step))
    ys = list(range(0, canvas.shape[0] - h, max(step, h // 2)))
    positions = [(x, y) for y in ys for x in (xs if (ys.index(y) % 2 == 0) else xs[::-1])]
    if n_views > len(positions):
        raise ValueError(f"at most {len(positions)} views fit this canvas at step {step}")
    labels: list[str] = []
    frames: list[np.ndarray] = []
    shown: list[np.ndarray] = []
    for k in range(n_views):
        x, y = positions[k]
        view = _view(canvas, x, y, w, h)
        frames.append(view)
        labels.append("distinct")
        shown.append(view)
        kind = rng.choice(["none", "exact", "near", "blur"], p=[0.25, 0.25, 0.25, 0.25])
        if kind == "exact":
            for _ in range(int(rng.integers(1, 4))):
                frames.append(view.copy())
                labels.append("exact_duplicate")
        elif kind == "near":
            for _ in range(int(rng.integers(1, 4))):
                how = rng.integers(0, 3)
                if how == 0:
                    noisy = view.astype(np.float32) + rng.normal(0, 3.0, view.shape)
                elif how == 1:
                    noisy = view.astype(np.float32) + float(rng.uniform(-6, 6))
                else:
                    nx = min(x + 1, canvas.shape[1] - w)
                    noisy = _view(canvas, nx, y, w, h).astype(np.float32)
                frames.append(np.clip(noisy, 0, 255).astype(np.uint8))
                labels.append("near_duplicate")
        elif kind == "blur" and k + 1 < n_views:
            # A new view between this one and the next, seen while the camera moves fast.
            bx = (x + positions[k + 1][0]) // 2
            by = (y + positions[k + 1][1]) // 2
            length = blur_px if blur_px is not None else max(9, w // 20)
            frames.append(_motion_blur(_view(canvas, bx, by, w, h), length))
            labels.append("blur")
    for back in range(min(3, n_views // 4)):
        frames.append(shown[back * 2].copy())
        labels.append("revisit")
    writer = _writer(Path(path), fps, size)
    for f in frames:
        writer.write(f)
    writer.release()
    return labels


def make_paused_video(
    path: str | Path,
    *,
    seconds: float = 10.0,
    size: tuple[int, int] = (640, 480),
    fps: float = 30.0,
    pause_s: float = 2.0,
    move_s: float = 1.0,
    speed_px_s: float = 240.0,
    noise: float = 2.0,
    seed: int = 0,
) -> int:
    """A camera that pauses (still, with sensor noise) and pans, alternately, like the
    authors' recordings; returns the number of frames written."""
    rng = np.random.default_rng(seed)
    w, h = size
    canvas = photo_mosaic()
    n = int(round(seconds * fps))
    period = pause_s + move_s
    writer = _writer(Path(path), fps, size)
    x = 0.0
    direction = 1.0
    max_x = canvas.shape[1] - w - 1
    for i in range(n):
        t = i / fps
        if (t % period) >= pause_s:
            x += direction * speed_px_s / fps
            if not 0 <= x <= max_x:
                direction = -direction
                x = min(max(x, 0), max_x)
        y = int((canvas.shape[0] - h) / 2)
        view = _view(canvas, int(x), y, w, h).astype(np.float32)
        view += rng.normal(0, noise, view.shape)
        writer.write(np.clip(view, 0, 255).astype(np.uint8))
    writer.release()
    return n


def make_static_video(
    path: str | Path,
    *,
    seconds: float = 80.0,
    size: tuple[int, int] = (768, 576),
    fps: float = 10.0,
    walkers: int = 5,
    noise: float = 2.5,
    flicker: float = 0.02,
    seed: int = 0,
) -> int:
    """A fixed camera over a still scene that people walk through (OpenCV's ``vtest.avi`` is
    such footage: 795 frames, 768x576): sensor noise, a small brightness flicker, ``walkers``
    textured figures crossing the picture. Nearly every frame is a near-duplicate of nearly
    every other, the hard case of the global pass. Returns the number of frames written."""
    rng = np.random.default_rng(seed)
    w, h = size
    canvas = photo_mosaic()
    scene = cv2.resize(_view(canvas, 0, 0, canvas.shape[1], canvas.shape[0]), (w, h))
    figures = [
        _view(canvas, int(rng.integers(0, 1700)), int(rng.integers(0, 800)), w // 16, h // 5)
        for _ in range(walkers)
    ]
    starts = rng.uniform(0, w, walkers)
    rows = rng.uniform(h * 0.3, h * 0.75, walkers).astype(int)
    speeds = rng.uniform(15, 45, walkers) * rng.choice([-1.0, 1.0], walkers)
    n = int(round(seconds * fps))
    span = w + w // 16
    writer = _writer(Path(path), fps, size)
    noise_bank = [rng.normal(0, noise, (h, w, 3)).astype(np.float32) for _ in range(8)]
    for i in range(n):
        frame = scene.copy()
        t = i / fps
        for fig, x0, y, v in zip(figures, starts, rows, speeds):
            x = int((x0 + v * t) % span) - w // 16
            fh, fw = fig.shape[:2]
            a, b = max(x, 0), min(x + fw, w)
            if a < b:
                frame[y : y + fh, a:b] = fig[:, a - x : b - x]
        out = frame.astype(np.float32) * (1.0 + flicker * math.sin(2 * math.pi * 0.7 * t))
        out += noise_bank[int(rng.integers(0, len(noise_bank)))]
        writer.write(np.clip(out, 0, 255).astype(np.uint8))
    writer.release()
    return n


def make_moving_video(
    path: str | Path,
    *,
    seconds: float = 60.0,
    size: tuple[int, int] = (640, 360),
    fps: float = 30.0,
    noise: float = 2.0,
    seed: int = 0,
) -> int:
    """A hand-held camera wandering over the photo mosaic without pauses (a smooth random
    walk, occasionally coming back over earlier views). Returns the number of frames written."""
    rng = np.random.default_rng(seed)
    w, h = size
    canvas = photo_mosaic()
    max_x, max_y = canvas.shape[1] - w - 1, canvas.shape[0] - h - 1
    x, y = max_x / 2, max_y / 2
    vx, vy = 60.0, 20.0
    n = int(round(seconds * fps))
    writer = _writer(Path(path), fps, size)
    for _ in range(n):
        vx = 0.97 * vx + rng.normal(0, 12)
        vy = 0.97 * vy + rng.normal(0, 6)
        x, y = x + vx / fps, y + vy / fps
        if not 0 <= x <= max_x:
            vx, x = -vx, min(max(x, 0), max_x)
        if not 0 <= y <= max_y:
            vy, y = -vy, min(max(y, 0), max_y)
        view = _view(canvas, int(x), int(y), w, h).astype(np.float32)
        view += rng.normal(0, noise, view.shape).astype(np.float32)
        writer.write(np.clip(view, 0, 255).astype(np.uint8))
    writer.release()
    return n
