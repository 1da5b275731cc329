"""mAP through pycocotools' COCOeval, with every number returned and nothing printed.

pycocotools is given the GT as :mod:`labglass_is.io.coco` read it, with the regions already
rasterised for the matching (so COCOeval decodes nothing twice), and changed only where
pycocotools cannot express the benchmark's rules (docs/metrics.md, "mAP"): ``ignore`` regions
(pycocotools overwrites the ``ignore`` flag with ``iscrowd``) become crowd regions copied into
every category, because an ignore region has no class (the same rule as :mod:`.matching`; a
class-agnostic region is one instance of the dataset and one crowd region per category here);
box-only instances (``"segmentation": []``, on which COCOeval's segm mode fails) are GT for
bbox mAP and left out of segm and Boundary AP; and fields COCOeval requires but COCO allows to
be absent are filled in. A COCO file with
``iscrowd``, ``area``, ``bbox`` and ids, and without ``ignore`` flags, is scored exactly as the
official tools score it.
"""

from __future__ import annotations

import contextlib
import copy
import io
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.cocoeval import COCOeval

from ..dataset import Dataset
from .boundary_iou import BoundaryCOCOeval
from .gt import GroundTruth, load_ground_truth

if TYPE_CHECKING:
    from pycocotools.coco import COCO

STAT_NAMES = (
    "AP",
    "AP50",
    "AP75",
    "AP_small",
    "AP_medium",
    "AP_large",
    "AR1",
    "AR10",
    "AR100",
    "AR_small",
    "AR_medium",
    "AR_large",
)


@dataclass
class CocoEvalResult:
    """One COCOeval run: the 12 summary stats, per-category AP and the accumulated arrays.

    ``precision`` is pycocotools' ``eval['precision']`` with shape (T iou thresholds, R=101 recall
    points, K categories, A area ranges, M maxDets), -1 where a category has no GT; ``recall``
    is (T, K, A, M); ``scores`` like ``precision``.
    """

    iou_type: str
    stats: dict[str, float]
    per_category: list[dict[str, Any]]
    precision: np.ndarray
    recall: np.ndarray
    scores: np.ndarray
    iou_thresholds: list[float]
    recall_thresholds: list[float]
    category_ids: list[int]
    max_dets: list[int]
    area_ranges: list[str]
    summary_text: str

    def to_dict(self, *, arrays: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "iou_type": self.iou_type,
            "stats": dict(self.stats),
            "per_category": list(self.per_category),
            "iou_thresholds": self.iou_thresholds,
            "max_dets": self.max_dets,
            "area_ranges": self.area_ranges,
            "summary_text": self.summary_text,
        }
        if arrays:
            out["precision"] = self.precision.tolist()
            out["recall"] = self.recall.tolist()
        return out

    def pr_curve(self, iou: float = 0.5, category_id: int | None = None) -> np.ndarray:
        """Precision at the 101 recall points (area all, last maxDets); mean over categories."""
        t = int(np.argmin(np.abs(np.asarray(self.iou_thresholds) - iou)))
        p = self.precision[t, :, :, 0, -1]
        if category_id is not None:
            return p[:, self.category_ids.index(category_id)]
        valid = p > -1
        with np.errstate(invalid="ignore"):
            return np.where(valid.any(axis=1), (p * valid).sum(1) / valid.sum(1), np.nan)


def cocoeval_gt(gt: GroundTruth | Dataset | Mapping[str, Any] | str | Path) -> COCO:
    """The pycocotools GT object that scores with the benchmark's crowd/ignore semantics.

    Fields COCOeval needs but a valid COCO file may omit come from the geometry (``iscrowd`` 0,
    ``area`` the pycocotools pixel count, ``bbox`` as :meth:`~labglass_is.dataset.Instance.bbox`,
    missing ``id``s numbered after the largest one); values the source stated are kept.
    """
    truth = gt if isinstance(gt, GroundTruth) else load_ground_truth(gt)
    ds = truth.dataset
    next_id = max((inst.id for _, inst in ds.iter_instances() if inst.id is not None), default=0)
    next_id += 1
    cat_ids = [c.id for c in ds.taxonomy]
    anns: list[dict[str, Any]] = []
    for img, gimg in zip(ds.images, truth.images):
        regions = iter(gimg.regions)
        for inst in img.instances:
            if inst.id is None:
                ann_id, next_id = next_id, next_id + 1
            else:
                ann_id = inst.id
            area = inst.source_area
            ann = {
                "id": ann_id,
                "image_id": img.id,
                "category_id": inst.category_id,
                "bbox": inst.bbox(img.height, img.width),
                "iscrowd": int(inst.iscrowd),
            }
            if inst.box_only:
                # the bbox evaluator reads only the bbox; _mask_gt leaves these out
                ann.update(segmentation=[], area=inst.area(img.height, img.width))
                ann[BOX_ONLY_KEY] = 1
            else:
                rle = next(regions).rle
                ann["segmentation"] = rle
                ann["area"] = float(mask_utils.area(rle)) if area is None else area
            if not inst.ignore:
                anns.append(ann)
                continue
            # an ignore region has no class: a crowd region in every category
            for c in cat_ids:
                anns.append(dict(ann, category_id=c, iscrowd=1, id=next_id))
                next_id += 1
    return _coco_from_doc(
        {
            "images": [
                {"id": im.id, "file_name": im.file_name, "height": im.height, "width": im.width}
                for im in ds.images
            ],
            "annotations": anns,
            "categories": [{"id": c.id, "name": c.name} for c in ds.taxonomy],
        }
    )


#: Marks a box-only annotation in the pycocotools GT made by :func:`cocoeval_gt`.
BOX_ONLY_KEY = "labglass_box_only"


def _is_box_only(ann: dict[str, Any]) -> bool:
    seg = ann.get("segmentation")
    return bool(ann.get(BOX_ONLY_KEY)) or (isinstance(seg, list) and not seg)


def _mask_gt(gt: COCO) -> COCO:
    """The GT without its box-only annotations, for the mask iou types (made once, kept)."""
    cached = getattr(gt, "_labglass_mask_gt", None)
    if cached is not None:
        return cached
    anns = gt.dataset.get("annotations", [])
    if not any(_is_box_only(a) for a in anns):
        masked = gt
    else:
        masked = _coco_from_doc(
            dict(gt.dataset, annotations=[a for a in anns if not _is_box_only(a)])
        )
    gt._labglass_mask_gt = masked  # type: ignore[attr-defined]
    return masked


class _SparseEvaluate:
    """``COCOeval.evaluate`` that visits only (image, category) pairs holding a GT or a detection.

    pycocotools' ``evaluateImg`` returns None for every other pair, so ``evalImgs`` (and every
    number accumulated from it) is identical; a 700-image, 21-class split has ~60,000 pairs per
    area range of which a few thousand are non-empty, and pycocotools would visit them all.
    """

    def evaluate(self) -> None:
        p = self.params
        if p.useSegm is not None:
            p.iouType = "segm" if p.useSegm == 1 else "bbox"
        if not p.useCats or p.iouType not in ("segm", "bbox"):
            super().evaluate()  # type: ignore[misc]
            return
        p.imgIds = list(np.unique(p.imgIds))
        p.catIds = list(np.unique(p.catIds))
        p.maxDets = sorted(p.maxDets)
        self.params = p
        self._prepare()
        nonempty = set(self._gts) | set(self._dts)
        self.ious = {key: self.computeIoU(*key) for key in nonempty}
        max_det = p.maxDets[-1]
        self.evalImgs = [
            self.evaluateImg(img, cat, area, max_det) if (img, cat) in nonempty else None
            for cat in p.catIds
            for area in p.areaRng
            for img in p.imgIds
        ]
        self._paramsEval = copy.deepcopy(self.params)


def _coco_from_doc(doc: dict[str, Any]) -> COCO:
    from pycocotools.coco import COCO  # urllib and friends: only when mAP is computed

    coco = COCO()
    coco.dataset = doc
    with contextlib.redirect_stdout(io.StringIO()):
        coco.createIndex()
    return coco


def coco_map(
    gt: COCO | GroundTruth | Dataset | Mapping[str, Any] | str | Path,
    results: list[dict[str, Any]],
    iou_type: str = "segm",
    *,
    max_dets: tuple[int, int, int] = (1, 10, 100),
) -> CocoEvalResult:
    """Run COCOeval and return every number; pycocotools' printing is captured into
    ``summary_text``. ``gt``: a :func:`cocoeval_gt` object (reuse it across iou types), or what
    that takes. ``iou_type``: ``segm``, ``bbox`` or ``boundary`` (Boundary AP,
    :mod:`.boundary_iou`). ``results`` are COCO result dicts (copied, not modified)."""
    if iou_type not in ("segm", "bbox", "boundary"):
        raise ValueError(f"iou_type must be 'segm', 'bbox' or 'boundary', got {iou_type!r}")
    from pycocotools.coco import COCO

    if not isinstance(gt, COCO):
        gt = cocoeval_gt(gt)
    if iou_type != "bbox":
        gt = _mask_gt(gt)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        if results:
            dt = gt.loadRes([dict(r) for r in results])
        else:
            dt = _coco_from_doc(
                {
                    "images": list(gt.dataset["images"]),
                    "categories": copy.deepcopy(gt.dataset["categories"]),
                    "annotations": [],
                }
            )
        if iou_type == "boundary":
            ev = _SparseBoundaryCOCOeval(gt, dt)
        else:
            ev = _SparseCOCOeval(gt, dt, iou_type)
        ev.params.maxDets = list(max_dets)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    # COCOeval adds its 'ignore' flags to the GT dicts in place: harmless when the same GT
    # object is reused for another iou_type, as the flags are recomputed each run
    precision = np.asarray(ev.eval["precision"])
    recall = np.asarray(ev.eval["recall"])
    cat_ids = [int(c) for c in ev.params.catIds]
    names = {int(c["id"]): c["name"] for c in gt.dataset["categories"]}
    per_cat = []
    for k, cid in enumerate(cat_ids):
        p = precision[:, :, k, 0, -1]
        per_cat.append(
            {
                "category_id": cid,
                "name": names.get(cid, str(cid)),
                "AP": _mean_valid(p),
                "AP50": _mean_valid(p[0]),
                "AP75": _mean_valid(p[5]) if p.shape[0] > 5 else None,
                "AR100": _mean_valid(recall[:, k, 0, -1]),
            }
        )
    return CocoEvalResult(
        iou_type=iou_type,
        stats={name: float(v) for name, v in zip(STAT_NAMES, ev.stats)},
        per_category=per_cat,
        precision=precision,
        recall=recall,
        scores=np.asarray(ev.eval["scores"]),
        iou_thresholds=[float(v) for v in ev.params.iouThrs],
        recall_thresholds=[float(v) for v in ev.params.recThrs],
        category_ids=cat_ids,
        max_dets=[int(v) for v in ev.params.maxDets],
        area_ranges=list(ev.params.areaRngLbl),
        summary_text=buf.getvalue(),
    )


class _SparseCOCOeval(_SparseEvaluate, COCOeval):
    pass


class _SparseBoundaryCOCOeval(_SparseEvaluate, BoundaryCOCOeval):
    pass


def _mean_valid(a: np.ndarray) -> float | None:
    """pycocotools' averaging: mean of entries > -1; None when a category has no GT."""
    v = a[a > -1]
    return float(np.mean(v)) if v.size else None
