"""Dataset-level scores from per-image matches: BF (PQ-style), BF-matched, slender BF, mIoU.

* **BF** = Σ F over matched pairs / (TP + ½ FP + ½ FN): a miss or a hallucination costs half a
  pair each, as in panoptic quality. **BF-matched** = mean F over matched pairs.
* **Slender BF** (and slender BF-matched): the same, with TP, FP, FN and F restricted to the
  slender categories.
* **mIoU (strict)**: Σ IoU over matched pairs / number of regular GT instances (a GT without a
  one-to-one match counts 0); instance-weighted, plus the class mean alongside.
* **mIoU reference**: the authors' optimistic definition (docs/authors_code.md §4): for each GT
  instance the best IoU with *any* prediction of its class (score >= 0.001, top 300 per image, not
  one-to-one); GTs whose best IoU is 0 are left out, and the rest averaged over instances.

All values are fractions in [0, 1] (reports multiply by 100); ``None`` when undefined.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from .matching import GtRegion, ImageMatches, PredRegion


def bf_pq(sum_f: float, tp: int, fp: int, fn: int) -> float | None:
    """Σ F / (TP + FP/2 + FN/2); None when there is nothing to score (no GT, no prediction)."""
    denom = tp + 0.5 * fp + 0.5 * fn
    return None if denom == 0 else float(sum_f / denom)


def _ratio(a: float, b: float) -> float | None:
    return None if b == 0 else float(a / b)


@dataclass
class CategoryTally:
    """Running sums for one category."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    ignored: int = 0
    n_gt: int = 0
    sum_f: float = 0.0
    sum_p: float = 0.0
    sum_r: float = 0.0
    sum_iou: float = 0.0
    sum_f_curve: list[float] = field(default_factory=list)
    ref_sum: float = 0.0
    ref_n: int = 0

    def add(self, other: CategoryTally) -> None:
        self.tp += other.tp
        self.fp += other.fp
        self.fn += other.fn
        self.ignored += other.ignored
        self.n_gt += other.n_gt
        self.sum_f += other.sum_f
        self.sum_p += other.sum_p
        self.sum_r += other.sum_r
        self.sum_iou += other.sum_iou
        self.ref_sum += other.ref_sum
        self.ref_n += other.ref_n
        if len(self.sum_f_curve) < len(other.sum_f_curve):
            self.sum_f_curve += [0.0] * (len(other.sum_f_curve) - len(self.sum_f_curve))
        for k, v in enumerate(other.sum_f_curve):
            self.sum_f_curve[k] += v

    def scores(self) -> dict[str, Any]:
        return {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "ignored": self.ignored,
            "n_gt": self.n_gt,
            "bf": bf_pq(self.sum_f, self.tp, self.fp, self.fn),
            "bf_matched": _ratio(self.sum_f, self.tp),
            "boundary_precision_matched": _ratio(self.sum_p, self.tp),
            "boundary_recall_matched": _ratio(self.sum_r, self.tp),
            "miou": _ratio(self.sum_iou, self.n_gt),
            "matched_iou": _ratio(self.sum_iou, self.tp),
            "miou_reference": _ratio(self.ref_sum, self.ref_n),
            "precision": _ratio(self.tp, self.tp + self.fp),
            "recall": _ratio(self.tp, self.n_gt),
        }


def tally_image(m: ImageMatches, tallies: dict[int, CategoryTally], n_curve: int) -> None:
    """Add one image's matching outcome to per-category tallies (created on demand)."""

    def t(c: int) -> CategoryTally:
        if c not in tallies:
            tallies[c] = CategoryTally(sum_f_curve=[0.0] * n_curve)
        return tallies[c]

    for c, regular in zip(m.gt_categories, m.gt_regular):
        if regular:
            t(c).n_gt += 1
    for match in m.matches:
        tt = t(match.category_id)
        tt.tp += 1
        tt.sum_iou += match.iou
        if match.boundary is not None:
            tt.sum_f += match.boundary.f
            tt.sum_p += match.boundary.precision
            tt.sum_r += match.boundary.recall
        for k, b in enumerate(match.boundary_curve[:n_curve]):
            tt.sum_f_curve[k] += b.f
    for i in m.false_positives:
        t(m.pred_categories[i]).fp += 1
    for i in m.ignored_predictions:
        t(m.pred_categories[i]).ignored += 1
    for g in m.false_negatives:
        t(m.gt_categories[g]).fn += 1


def reference_best_ious(
    gt: Sequence[GtRegion],
    pred: Sequence[PredRegion],
    *,
    conf: float = 0.001,
    max_det: int = 300,
) -> list[tuple[int, float]]:
    """(category, best IoU) for each regular GT whose best same-class IoU is > 0
    (docs/authors_code.md §4)."""
    order = sorted(range(len(pred)), key=lambda i: -pred[i].score)
    kept = [i for i in order if pred[i].score >= conf][:max_det]
    out: list[tuple[int, float]] = []
    by_cat: dict[int, list[int]] = {}
    for i in kept:
        by_cat.setdefault(pred[i].category_id, []).append(i)
    for c, p_idx in by_cat.items():
        g_idx = [g for g, r in enumerate(gt) if r.category_id == c and r.regular]
        if not g_idx:
            continue
        ious = np.asarray(
            mask_utils.iou(
                [pred[i].rle for i in p_idx], [gt[g].rle for g in g_idx], [0] * len(g_idx)
            ),
            dtype=np.float64,
        ).reshape(len(p_idx), len(g_idx))
        best = ious.max(axis=0)
        out.extend((c, float(v)) for v in best if v > 0)
    return out


@dataclass
class DatasetScores:
    """Aggregated boundary and IoU scores; fractions in [0, 1], None when undefined."""

    overall: dict[str, Any]
    slender: dict[str, Any]
    per_category: list[dict[str, Any]]
    bf_curve: list[dict[str, Any]]
    slender_category_ids: list[int]
    miou_class_mean: float | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "overall": self.overall,
            "slender": self.slender,
            "slender_category_ids": self.slender_category_ids,
            "miou_class_mean": self.miou_class_mean,
            "bf_curve": self.bf_curve,
            "per_category": self.per_category,
        }


def aggregate(
    tallies: Mapping[int, CategoryTally],
    *,
    categories: Mapping[int, str],
    slender_ids: Iterable[int],
    curve_tolerances: Sequence[float] = (),
) -> DatasetScores:
    """Combine per-category tallies into the dataset scores (overall, slender, per category)."""
    slender = sorted(set(slender_ids))
    n_curve = len(curve_tolerances)
    total = CategoryTally(sum_f_curve=[0.0] * n_curve)
    slender_total = CategoryTally(sum_f_curve=[0.0] * n_curve)
    per_cat = []
    for cid, name in categories.items():
        tt = tallies.get(cid, CategoryTally(sum_f_curve=[0.0] * n_curve))
        total.add(tt)
        if cid in slender:
            slender_total.add(tt)
        per_cat.append({"category_id": cid, "name": name, "slender": cid in slender, **tt.scores()})
    curve = []
    for k, tol in enumerate(curve_tolerances):
        curve.append(
            {
                "tolerance": float(tol),
                "bf": bf_pq(total.sum_f_curve[k], total.tp, total.fp, total.fn),
                "bf_matched": _ratio(total.sum_f_curve[k], total.tp),
                "slender_bf": bf_pq(
                    slender_total.sum_f_curve[k],
                    slender_total.tp,
                    slender_total.fp,
                    slender_total.fn,
                )
                if slender
                else None,
                "slender_bf_matched": _ratio(slender_total.sum_f_curve[k], slender_total.tp)
                if slender
                else None,
            }
        )
    class_mious = [c["miou"] for c in per_cat if c["n_gt"] > 0]
    return DatasetScores(
        overall=total.scores(),
        slender=slender_total.scores() if slender else {},
        per_category=per_cat,
        bf_curve=curve,
        slender_category_ids=slender,
        miou_class_mean=float(np.mean(class_mious)) if class_mious else None,
    )
