"""Predictions made elsewhere, as a COCO results JSON file, scored like any other model.

The file is the benchmark's results format (docs/metrics.md, "Results files"): a list of
``{image_id, category_id, segmentation (RLE), score[, bbox]}``. It is read once, through the
project's results reader (:func:`labglass_is.metrics.results.validate_results`), so an entry is
refused here with the same message ``labglass eval`` gives; without the GT at hand each entry is
checked on its own (ids, score, RLE against its own size), and the runner additionally validates
the whole file against the ground truth (unknown image/category ids, sizes, missing images).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks as mask_ops
from ..errors import LabglassError
from ..metrics.results import ValidatedResults, validate_results
from ..predictions import InstancePredictions
from .base import AdapterMetadata, DryRunCheck, check_file, require_file, sha256_file


def read_mask_results(path: str | Path) -> ValidatedResults:
    """The results file, validated entry by entry; LabglassError naming the first bad entry.

    Box-only entries are refused: this adapter hands the runner masks.
    """
    validated = validate_results(path, None)
    validated.raise_for_errors()
    for e, i in zip(validated.entries, validated.positions):
        if "segmentation" not in e:
            raise LabglassError(
                "entry has only a bbox; the coco-results adapter needs mask results",
                path=path,
                record=f"results[{i}] image_id {e['image_id']} category_id {e['category_id']}",
            )
    return validated


class CocoResultsAdapter:
    """``weights`` is the results JSON; images are matched by ``image_id``."""

    name = "coco-results"

    def __init__(self, weights: str | Path, **_: Any):
        self.path = require_file(weights, "COCO results JSON (--weights)")
        validated = read_mask_results(self.path)
        self.by_image: dict[int, list[tuple[int, dict[str, Any]]]] = defaultdict(list)
        for e, i in zip(validated.entries, validated.positions):
            self.by_image[e["image_id"]].append((i, e))

    def predict(
        self, images: Sequence[np.ndarray], image_ids: Sequence[int] | None = None
    ) -> list[InstancePredictions]:
        if image_ids is None or len(image_ids) != len(images):
            raise LabglassError("coco-results needs the image ids of the images", path=self.path)
        return [self._one(int(i), img.shape[:2]) for img, i in zip(images, image_ids)]

    def _one(self, image_id: int, shape: tuple[int, int]) -> InstancePredictions:
        entries = self.by_image.get(image_id, [])
        if not entries:
            return InstancePredictions.empty(*shape)
        masks, scores, cats = [], [], []
        for i, e in entries:
            h, w = e["segmentation"]["size"]
            if (h, w) != tuple(shape):
                raise LabglassError(
                    f"mask size [{h}, {w}] differs from the image's [{shape[0]}, {shape[1]}] "
                    "[mask_size]",
                    path=self.path,
                    record=f"results[{i}] image_id {image_id} category_id {e['category_id']}",
                )
            masks.append(mask_ops.rle_to_mask(e["segmentation"]).astype(bool))
            scores.append(e["score"])
            cats.append(e["category_id"])
        return InstancePredictions.from_masks(np.stack(masks), np.array(scores), np.array(cats))

    def forward_only(self, image: np.ndarray) -> Callable[[], Any] | None:
        return None

    def metadata(self) -> AdapterMetadata:
        return AdapterMetadata(
            adapter=self.name,
            framework="none (precomputed)",
            weights=str(self.path),
            weights_sha256=sha256_file(self.path),
            notes=["predictions made elsewhere; latency is not measured for this adapter"],
        )


def dry_run(weights: str | Path | None) -> list[DryRunCheck]:
    checks = [check_file(weights, "COCO results JSON")]
    if checks[0].ok:
        try:
            n = read_mask_results(weights).n_entries  # type: ignore[arg-type]
            checks.append(DryRunCheck("results JSON parses", True, f"{n} entries"))
        except LabglassError as exc:
            checks.append(DryRunCheck("results JSON parses", False, exc.message))
    return checks
