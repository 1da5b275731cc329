"""Ground truth for scoring: the GT dataset and, per image, its instances as RLE regions.

The GT is always read by :mod:`labglass_is.io.coco` (the one reader of COCO files, with errors
naming the file and record); this module only rasterises its instances once, with the project's
single convention (pycocotools, as :func:`labglass_is.masks.polygons_to_rle`), so areas and IoUs
equal what COCOeval computes. The same regions feed the matching and, through
:func:`labglass_is.metrics.coco_map.cocoeval_gt`, pycocotools. Box-only instances (a bbox and no
mask, e.g. CVAT's COCO rectangles) have no region: they are left out of every mask measure
(matching, BF, mIoU, segm and Boundary AP) and kept for box mAP only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..dataset import Dataset, Instance
from ..io.coco import dataset_from_coco, read_coco
from .matching import GtRegion, gt_regions_from_instances


@dataclass
class GtImage:
    """One GT image: id, file name, size and its regions in annotation order."""

    id: int
    file_name: str
    height: int
    width: int
    regions: list[GtRegion]


@dataclass
class GroundTruth:
    """Images, the category names by id (GT order) and which categories are flagged slender.

    ``dataset`` is what the regions were rasterised from; ``images[k].regions[j]`` is the
    ``j``-th instance of ``dataset.images[k]`` that has a mask (:func:`mask_instances`).
    """

    images: list[GtImage]
    categories: dict[int, str]
    slender_flagged: set[str]
    dataset: Dataset
    source: str = "<dataset>"

    @property
    def n_regular(self) -> int:
        return sum(1 for im in self.images for r in im.regions if r.regular)

    @property
    def n_regions(self) -> int:
        return sum(len(im.regions) for im in self.images)

    @property
    def n_box_only(self) -> int:
        """GT instances with a box and no mask: in box mAP, in no mask measure."""
        return sum(inst.box_only for _, inst in self.dataset.iter_instances())


def mask_instances(instances: list[Instance]) -> list[Instance]:
    """The instances that have a mask, in order: those the regions stand for."""
    return [inst for inst in instances if not inst.box_only]


def ground_truth_from_dataset(ds: Dataset, source: str = "<dataset>") -> GroundTruth:
    """Rasterise every instance of ``ds`` (taxonomy slender flags kept)."""
    return GroundTruth(
        [
            GtImage(
                im.id,
                im.file_name,
                im.height,
                im.width,
                gt_regions_from_instances(mask_instances(im.instances), im.height, im.width),
            )
            for im in ds.images
        ],
        {c.id: c.name for c in ds.taxonomy},
        {c.name for c in ds.taxonomy if c.slender},
        ds,
        source,
    )


def load_ground_truth(gt: str | Path | Mapping[str, Any] | Dataset) -> GroundTruth:
    """The GT from a COCO file path, a parsed COCO document or a dataset."""
    if isinstance(gt, Dataset):
        return ground_truth_from_dataset(gt)
    if isinstance(gt, (str, Path)):
        return ground_truth_from_dataset(read_coco(gt), str(gt))
    if isinstance(gt, Mapping):
        return ground_truth_from_dataset(dataset_from_coco(gt, "<gt>"), "<gt>")
    raise TypeError(f"gt must be a COCO path, dict or Dataset, not {type(gt).__name__}")
