"""One detections type for every model family (the edge-aware model, every adapter, QA).

Like supervision's ``Detections``: per image, N instances as parallel arrays, masks at the
image's native resolution. COCO results JSON is the file form (``image_id, category_id,
segmentation (compressed RLE), score``, plus ``bbox``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import masks as mask_ops


@dataclass
class InstancePredictions:
    """Predicted instances of one image.

    ``masks`` (N, H, W) bool at native resolution; ``scores`` (N,) float in [0, 1];
    ``category_ids`` (N,) int, taxonomy ids (1..K); ``boxes`` (N, 4) float xyxy in pixels.
    """

    masks: np.ndarray
    scores: np.ndarray
    category_ids: np.ndarray
    boxes: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.masks = np.asarray(self.masks, dtype=bool)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        self.category_ids = np.asarray(self.category_ids, dtype=np.int64).reshape(-1)
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        n = len(self.scores)
        if self.masks.ndim != 3 or self.masks.shape[0] != n:
            raise ValueError(f"masks must be (N, H, W) with N={n}, got {self.masks.shape}")
        if len(self.category_ids) != n or len(self.boxes) != n:
            raise ValueError("scores, category_ids and boxes must have the same length")

    def __len__(self) -> int:
        return len(self.scores)

    @property
    def image_size(self) -> tuple[int, int]:
        """(height, width)."""
        return int(self.masks.shape[1]), int(self.masks.shape[2])

    @classmethod
    def empty(cls, height: int, width: int) -> InstancePredictions:
        return cls(
            masks=np.zeros((0, height, width), dtype=bool),
            scores=np.zeros(0),
            category_ids=np.zeros(0, dtype=np.int64),
            boxes=np.zeros((0, 4)),
        )

    @classmethod
    def from_masks(
        cls, masks: np.ndarray, scores: np.ndarray, category_ids: np.ndarray
    ) -> InstancePredictions:
        """Boxes from the mask extents (as the authors' server does)."""
        masks = np.asarray(masks, dtype=bool)
        boxes = np.array([mask_ops.mask_box_xyxy(m) for m in masks]).reshape(-1, 4)
        return cls(masks=masks, scores=scores, category_ids=category_ids, boxes=boxes)

    def select(self, keep: np.ndarray) -> InstancePredictions:
        return InstancePredictions(
            masks=self.masks[keep],
            scores=self.scores[keep],
            category_ids=self.category_ids[keep],
            boxes=self.boxes[keep],
            extra=dict(self.extra),
        )

    def to_coco_results(self, image_id: int) -> list[dict[str, Any]]:
        out = []
        for m, s, c, b in zip(self.masks, self.scores, self.category_ids, self.boxes):
            x0, y0, x1, y1 = (float(v) for v in b)
            out.append(
                {
                    "image_id": int(image_id),
                    "category_id": int(c),
                    "segmentation": mask_ops.mask_to_rle(m),
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "score": float(s),
                }
            )
        return out
