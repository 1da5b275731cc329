"""The canonical in-memory dataset: every reader produces it, every writer consumes it.

COCO is the pivot (docs/conventions.md): category ids are the taxonomy's (1..N, never 0), image
ids are stable across conversions, an instance is either polygonal (one or more parts, kept as one
instance), an RLE (masks, holes, crowd regions) or box-only (a bbox and no mask), and areas come
from the pycocotools rasterisation in :mod:`labglass_is.masks`. A class-agnostic ignore region is
stored once, with :data:`IGNORE_ALL_ID` as its category.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import masks
from .taxonomy import Category, Taxonomy

#: ``category_id`` of a class-agnostic ignore region (LabelMe ``__ignore__``): one instance per
#: region, never a taxonomy category (docs/conventions.md, "The canonical dataset").
IGNORE_ALL_ID = 0


@dataclass
class Provenance:
    """Where an image came from: the file, and for video frames the video and the frame."""

    source_file: str | None = None
    video_id: str | None = None
    frame_index: int | None = None
    timestamp_s: float | None = None
    scene_id: str | None = None
    cluster_id: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {
            k: v
            for k, v in (
                ("source_file", self.source_file),
                ("video_id", self.video_id),
                ("frame_index", self.frame_index),
                ("timestamp_s", self.timestamp_s),
                ("scene_id", self.scene_id),
                ("cluster_id", self.cluster_id),
            )
            if v is not None
        }
        if self.extra:
            out["extra"] = dict(self.extra)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> Provenance:
        d = d or {}
        return cls(
            source_file=d.get("source_file"),
            video_id=d.get("video_id"),
            frame_index=None if d.get("frame_index") is None else int(d["frame_index"]),
            timestamp_s=None if d.get("timestamp_s") is None else float(d["timestamp_s"]),
            scene_id=d.get("scene_id"),
            cluster_id=None if d.get("cluster_id") is None else int(d["cluster_id"]),
            extra=dict(d.get("extra", {})),
        )


@dataclass
class Instance:
    """One object instance: ``polygons`` (non-empty), an ``rle``, or box-only (neither).

    ``iscrowd`` marks COCO crowd regions; ``ignore`` marks regions to be excluded from scoring
    (LabelMe ``__ignore__``); both are kept through every conversion, never dropped silently. A
    class-agnostic ignore region is one instance with ``category_id`` :data:`IGNORE_ALL_ID`.
    ``source_ref`` names the record in the source file, for error messages. ``source_area`` and
    ``source_bbox`` are what a COCO source stated (the evaluator bins by area and scores boxes
    against the bbox), kept so COCO round-trips exactly; every other source leaves them None and
    both come from the geometry (area from the pycocotools rasterisation). A *box-only* instance
    (CVAT's COCO export of a rectangle: ``"segmentation": []``) has only ``source_bbox``: it
    counts for box mAP and has no mask, so asking for one raises ValueError.
    """

    category_id: int
    polygons: list[np.ndarray] = field(default_factory=list)
    rle: masks.RLE | None = None
    iscrowd: bool = False
    ignore: bool = False
    id: int | None = None
    score: float | None = None
    source_area: float | None = None
    source_bbox: list[float] | None = None
    attributes: dict[str, Any] = field(default_factory=dict)
    source_ref: str | None = None

    def __post_init__(self) -> None:
        self.polygons = [masks.as_polygon(p) for p in self.polygons]
        if self.rle is not None and self.polygons:
            raise ValueError("an instance has polygons or an RLE, not both")
        if self.rle is None and not self.polygons and self.source_bbox is None:
            raise ValueError("an instance needs polygons, an RLE, or (box-only) a bbox")

    @property
    def is_polygonal(self) -> bool:
        return self.rle is None and bool(self.polygons)

    @property
    def box_only(self) -> bool:
        """A bbox without a mask: scored for boxes, left out of every mask measure."""
        return self.rle is None and not self.polygons

    @property
    def ignore_all(self) -> bool:
        """A class-agnostic ignore region (stored once, ignored for every category)."""
        return self.category_id == IGNORE_ALL_ID

    def to_rle(self, height: int, width: int) -> masks.RLE:
        if self.rle is not None:
            return self.rle
        if not self.polygons:
            raise ValueError(f"box-only instance {self.source_ref or self.id} has no mask")
        return masks.polygons_to_rle(self.polygons, height, width)

    def mask(self, height: int, width: int) -> np.ndarray:
        return masks.rle_to_mask(self.to_rle(height, width))

    def area(self, height: int, width: int) -> float:
        if self.source_area is not None:
            return self.source_area
        if self.box_only:
            _, _, w, h = self.source_bbox  # type: ignore[misc]
            return float(w * h)
        return masks.rle_area(self.to_rle(height, width))

    def bbox(self, height: int, width: int) -> list[float]:
        """COCO ``[x, y, w, h]``: from the vertices for polygons (as COCO does), else the RLE."""
        if self.source_bbox is not None:
            return list(self.source_bbox)
        if self.polygons:
            return masks.bbox_of_polygons(self.polygons)
        return masks.rle_bbox(self.rle)  # type: ignore[arg-type]


@dataclass
class Image:
    """One image and its instances. ``file_name`` is relative to the dataset's image root.

    ``source_image`` is where a reader found the image file and ``image_bytes`` the image itself
    when the source embeds it (LabelMe ``imageData``): what a writer needs to copy or embed the
    image. Both belong to this run, not to the annotation: no writer serialises them, they are
    left out of equality and ``repr``, and every transform that copies an image keeps them.
    """

    id: int
    file_name: str
    width: int
    height: int
    instances: list[Instance] = field(default_factory=list)
    provenance: Provenance = field(default_factory=Provenance)
    attributes: dict[str, Any] = field(default_factory=dict)
    source_image: Path | None = field(default=None, repr=False, compare=False)
    image_bytes: bytes | None = field(default=None, repr=False, compare=False)


@dataclass
class Dataset:
    """Images with instances, and the category set their ``category_id`` values refer to."""

    images: list[Image]
    taxonomy: Taxonomy
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.images)

    def iter_instances(self) -> Iterator[tuple[Image, Instance]]:
        for img in self.images:
            for inst in img.instances:
                yield img, inst

    @property
    def num_instances(self) -> int:
        return sum(len(img.instances) for img in self.images)

    def category(self, category_id: int) -> Category:
        return self.taxonomy.by_id(category_id)

    def counts(self) -> dict[str, int]:
        """What every command reports: objects, crowd regions, ignore regions, box-only objects.

        An instance is an ``ignore`` region if flagged so (a class-agnostic region counts once,
        as it is stored once), else a crowd region if ``iscrowd``, else an object; box-only
        objects are objects too, also counted on their own.
        """
        out = {"instances": 0, "crowd_regions": 0, "ignore_regions": 0, "box_only": 0}
        for _, inst in self.iter_instances():
            if inst.ignore:
                out["ignore_regions"] += 1
            elif inst.iscrowd:
                out["crowd_regions"] += 1
            else:
                out["instances"] += 1
                out["box_only"] += int(inst.box_only)
        return out

    def instances_per_category(self) -> dict[str, int]:
        """Counts by category name, in taxonomy order, crowd/ignore regions excluded."""
        counts = Counter(
            inst.category_id
            for _, inst in self.iter_instances()
            if not inst.iscrowd and not inst.ignore
        )
        return {c.name: counts.get(c.id, 0) for c in self.taxonomy}

    def image_by_id(self) -> dict[int, Image]:
        return {img.id: img for img in self.images}

    def subset(self, image_ids: set[int] | list[int]) -> Dataset:
        keep = set(image_ids)
        return Dataset(
            images=[img for img in self.images if img.id in keep],
            taxonomy=self.taxonomy,
            info=dict(self.info),
        )
