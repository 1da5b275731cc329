"""The multi-view tracker of the paper's Algorithm 1 (docs/geometry.md, docs/authors_code.md §5).

Per frame: detections are taken greedily by descending confidence; each takes the best
still-unmatched track whose last mask has IoU > ``iou_threshold`` with it (optionally only
tracks of the same class); unmatched detections open new tracks (no cap, unlike the authors'
10); unmatched tracks age by one and are dropped once they have been missed more than
``max_missed`` frames in a row (the authors' ``age > 5``). Each match appends the detection's
ray (mask centroid or box centre, back-projected from the frame's pose) to a deque of the last
``max_rays``; once a track holds ``min_rays`` rays its 3D point is re-triangulated.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import LabglassError
from ..masks import mask_box_xyxy
from ..predictions import InstancePredictions
from .camera import Intrinsics
from .centroids import mask_box_centre, mask_centroid
from .rays import pixel_rays
from .triangulation import (
    DegenerateRaysError,
    Triangulation,
    triangulate_rays,
    triangulate_rays_robust,
)


@dataclass(frozen=True)
class TrackerConfig:
    """Knobs of Algorithm 1; defaults are the authors' values."""

    iou_threshold: float = 0.3
    max_missed: int = 5
    max_rays: int = 30
    min_rays: int = 3
    class_consistent: bool = False
    centroid: Literal["mask", "box"] = "mask"
    robust: Literal["none", "ransac", "irls"] = "none"
    robust_threshold_m: float = 0.02
    centroid_sigma_px: float | None = 1.0
    max_tracks: int | None = None  # None = no cap (the authors stop opening tracks at 10)
    online: bool = True  # re-triangulate on every matched frame (Algorithm 1); False: on demand

    def __post_init__(self) -> None:
        if not 0.0 <= self.iou_threshold < 1.0:
            raise LabglassError(f"iou_threshold must be in [0, 1), got {self.iou_threshold}")
        if self.min_rays < 2 or self.max_rays < self.min_rays:
            raise LabglassError("need 2 <= min_rays <= max_rays")
        if self.max_missed < 0:
            raise LabglassError("max_missed must be >= 0")
        if self.centroid not in ("mask", "box"):
            raise LabglassError(f"centroid must be 'mask' or 'box', got {self.centroid!r}")
        if self.robust not in ("none", "ransac", "irls"):
            raise LabglassError(f"robust must be none, ransac or irls, got {self.robust!r}")


@dataclass
class Track:
    """One object hypothesis: its rays, its last mask and its current 3D estimate."""

    id: int
    last_mask: np.ndarray
    last_box: np.ndarray
    origins: deque
    directions: deque
    pixels: deque
    frames: deque
    poses: deque
    detections: deque = field(default_factory=deque)
    class_votes: Counter = field(default_factory=Counter)
    missed: int = 0
    hits: int = 0
    estimate: Triangulation | None = None
    inliers: np.ndarray | None = None
    first_estimate_frame: int | None = None
    created_frame: int = 0

    @property
    def category_id(self) -> int:
        """The track's class: the majority vote over its detections (ties: the earliest)."""
        return self.class_votes.most_common(1)[0][0]

    @property
    def point(self) -> np.ndarray | None:
        if self.estimate is None or not bool(self.estimate.valid):
            return None
        return self.estimate.points


def _iou_boxed(a: np.ndarray, box_a: np.ndarray, b: np.ndarray, box_b: np.ndarray) -> float:
    """Mask IoU that only looks at the union of the two boxes (identical to the full-image IoU,
    much cheaper for small objects)."""
    x1, y1 = min(box_a[0], box_b[0]), min(box_a[1], box_b[1])
    x2, y2 = max(box_a[2], box_b[2]), max(box_a[3], box_b[3])
    if box_a[2] <= box_b[0] or box_b[2] <= box_a[0] or box_a[3] <= box_b[1] or box_b[3] <= box_a[1]:
        return 0.0
    pa, pb = a[y1:y2, x1:x2], b[y1:y2, x1:x2]
    inter = np.count_nonzero(pa & pb)
    union = np.count_nonzero(pa | pb)
    return inter / union if union else 0.0


@dataclass
class FrameUpdate:
    """What one :meth:`Tracker.update` did: detection index -> track id, new and dropped
    tracks, tracks whose estimate changed."""

    frame: int
    assignments: dict[int, int]
    new_tracks: list[int]
    dropped_tracks: list[int]
    updated_estimates: list[int]


class Tracker:
    """Algorithm 1's association and triangulation; feed it one frame at a time."""

    def __init__(self, intrinsics: Intrinsics, config: TrackerConfig | None = None):
        self.intrinsics = intrinsics
        self.config = config or TrackerConfig()
        self.tracks: dict[int, Track] = {}
        self.dropped: dict[int, Track] = {}
        self._next_id = 0
        self.frame = -1

    def _new_track(self, mask: np.ndarray, box: np.ndarray) -> Track:
        c = self.config
        t = Track(
            id=self._next_id,
            last_mask=mask,
            last_box=box,
            origins=deque(maxlen=c.max_rays),
            directions=deque(maxlen=c.max_rays),
            pixels=deque(maxlen=c.max_rays),
            frames=deque(maxlen=c.max_rays),
            poses=deque(maxlen=c.max_rays),
            created_frame=self.frame,
        )
        self._next_id += 1
        self.tracks[t.id] = t
        return t

    def update(
        self,
        predictions: InstancePredictions,
        T_base_cam: np.ndarray,
        points: np.ndarray | None = None,
    ) -> FrameUpdate:
        """Associate one frame's detections (taken at camera pose ``T_base_cam``).

        ``points`` (N, 2) optionally replaces the 2D point of each detection (e.g. a refined or
        perturbed centroid in a study); association still uses the masks.
        """
        c = self.config
        self.frame += 1
        T = np.asarray(T_base_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise LabglassError(f"frame {self.frame}: T_base_cam must be a finite 4x4 pose")
        h, w = predictions.image_size if len(predictions) else (0, 0)
        if len(predictions) and (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise LabglassError(
                f"frame {self.frame}: masks are {w}x{h} but the intrinsics are "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )
        if points is not None:
            points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
            if len(points) != len(predictions):
                raise LabglassError(
                    f"frame {self.frame}: {len(points)} points for {len(predictions)} detections"
                )
        order = np.argsort(-predictions.scores, kind="stable")
        matched: set[int] = set()
        assignments: dict[int, int] = {}
        new_tracks: list[int] = []
        updated: list[int] = []
        for det in order.tolist():
            mask = predictions.masks[det]
            if not mask.any():
                continue  # the authors' server drops empty masks too
            box = mask_box_xyxy(mask).astype(np.int64)  # int: it slices the masks
            cls = int(predictions.category_ids[det])
            best, best_iou = None, c.iou_threshold
            for tid, trk in self.tracks.items():
                if tid in matched:
                    continue
                if c.class_consistent and trk.category_id != cls:
                    continue
                iou = _iou_boxed(mask, box, trk.last_mask, trk.last_box)
                if iou > best_iou:
                    best, best_iou = trk, iou
            if best is None:
                if c.max_tracks is not None and len(self.tracks) >= c.max_tracks:
                    continue
                best = self._new_track(mask, box)
                new_tracks.append(best.id)
            matched.add(best.id)
            assignments[det] = best.id
            best.last_mask, best.last_box = mask, box
            best.missed = 0
            best.hits += 1
            best.class_votes[cls] += 1
            if points is not None:
                uv = points[det]
            elif c.centroid == "mask":
                uv = mask_centroid(mask)
            else:
                uv = mask_box_centre(mask)
            o, d = pixel_rays(self.intrinsics.K, T, uv, self.intrinsics.distortion or None)
            best.origins.append(o)
            best.directions.append(d)
            best.pixels.append(uv)
            best.frames.append(self.frame)
            best.poses.append(T)
            best.detections.append((self.frame, det))
            if c.online and len(best.origins) >= c.min_rays and self._triangulate(best):
                updated.append(best.id)
        dropped: list[int] = []
        for tid in list(self.tracks):
            if tid in matched:
                continue
            trk = self.tracks[tid]
            trk.missed += 1
            if trk.missed > c.max_missed:
                self.dropped[tid] = self.tracks.pop(tid)
                dropped.append(tid)
        return FrameUpdate(self.frame, assignments, new_tracks, dropped, updated)

    def _triangulate(self, trk: Track) -> bool:
        c = self.config
        O = np.asarray(trk.origins)
        D = np.asarray(trk.directions)
        f = float(np.sqrt(self.intrinsics.fx * self.intrinsics.fy))
        cov_kw = (
            {"centroid_sigma_px": c.centroid_sigma_px, "focal_px": f}
            if c.centroid_sigma_px is not None
            else {}
        )
        try:
            if c.robust == "none":
                est = triangulate_rays(O, D, **cov_kw)
                inl = np.ones(len(O), dtype=bool)
            else:
                kw = (
                    {"threshold_m": c.robust_threshold_m}
                    if c.robust == "ransac"
                    else {"scale_m": c.robust_threshold_m / 3}
                )
                r = triangulate_rays_robust(O, D, method=c.robust, **kw, **cov_kw)
                est, inl = r.result, r.inliers
                if not bool(est.valid):
                    return False
        except DegenerateRaysError:
            return False  # not yet enough parallax; keep the previous estimate
        trk.estimate, trk.inliers = est, inl
        if trk.first_estimate_frame is None:
            trk.first_estimate_frame = self.frame
        return True

    def triangulate_all(self) -> list[int]:
        """Triangulate every track holding ``min_rays`` rays now (the offline use, with
        ``online=False``); returns the ids that got an estimate."""
        done = []
        for trk in self.all_tracks():
            if len(trk.origins) >= self.config.min_rays and self._triangulate(trk):
                done.append(trk.id)
        return done

    def all_tracks(self) -> list[Track]:
        """Live and dropped tracks, by id."""
        return sorted([*self.tracks.values(), *self.dropped.values()], key=lambda t: t.id)

    def estimates(self, include_dropped: bool = True) -> list[Track]:
        """Tracks that have a valid 3D point."""
        pool = (
            self.all_tracks()
            if include_dropped
            else sorted(self.tracks.values(), key=lambda t: t.id)
        )
        return [t for t in pool if t.point is not None]
