"""``evaluate``: one call from a GT and a results file to every benchmark number.

Stages, each a function over small typed state: read the GT (:func:`.gt.load_ground_truth`, from
a COCO path, dict or :class:`~labglass_is.dataset.Dataset`) -> validate the results (streamed;
any error stops scoring with a message naming the entry) -> settle the settings (slender ids,
sweep) -> one-to-one matching per image and category (:mod:`.matching`) and BF, slender BF, mIoU
(:mod:`.dataset_scores`) -> segm and bbox mAP through COCOeval (:mod:`.coco_map`; in a forked
process beside the matching where the machine has two cores) -> the report. Categories come
from the GT file, so any COCO dataset works; the slender set is matched by category *name*.
Definitions: docs/metrics.md.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset
from ..errors import LabglassError
from ..taxonomy import default_taxonomy
from .boundary import tolerance_pixels
from .coco_map import CocoEvalResult, coco_map, cocoeval_gt, default_engine
from .dataset_scores import (
    CategoryTally,
    DatasetScores,
    aggregate,
    bf_pq,
    reference_best_ious,
    tally_image,
)
from .gt import GroundTruth, GtImage, load_ground_truth
from .headline import Headline, percent, percent_ap
from .matching import ImageMatches, PredRegion, match_regions
from .results import GtIndex, ResultsTable, ValidatedResults, validate_results

CURVE_TOLERANCES = (1.0, 2.0, 3.0, 4.0, 5.0)
DEFAULT_SWEEP = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


@dataclass
class EvalReport:
    """Everything one evaluation produced. Fractions in [0, 1] in the parts; ``headline()`` and
    the table are ×100 (percent), as the paper reports them."""

    settings: dict[str, Any]
    counts: dict[str, int]
    scores: DatasetScores | None
    segm: CocoEvalResult | None
    bbox: CocoEvalResult | None
    validation: dict[str, Any]
    boundary: CocoEvalResult | None = None
    score_sweep: list[dict[str, Any]] = field(default_factory=list)
    per_image: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0

    def headline(self) -> Headline:
        """The benchmark's headline numbers in percent, plus the counts."""
        s = self.scores
        o = s.overall if s else {}
        sl = s.slender if s else {}
        seg = self.segm.stats if self.segm else {}
        box = self.bbox.stats if self.bbox else {}
        return Headline(
            BF=percent(o.get("bf")),
            BF_matched=percent(o.get("bf_matched")),
            slender_BF=percent(sl.get("bf")),
            slender_BF_matched=percent(sl.get("bf_matched")),
            mAP50=percent_ap(seg.get("AP50")),
            mAP75=percent_ap(seg.get("AP75")),
            mAP50_95=percent_ap(seg.get("AP")),
            box_mAP50=percent_ap(box.get("AP50")),
            box_mAP50_95=percent_ap(box.get("AP")),
            boundary_AP=percent_ap(self.boundary.stats["AP"]) if self.boundary else None,
            mIoU=percent(o.get("miou")),
            mIoU_reference=percent(o.get("miou_reference")),
            TP=o.get("tp"),
            FP=o.get("fp"),
            FN=o.get("fn"),
            n_images=self.counts["n_images"],
            n_gt=self.counts["n_gt"],
            n_pred=self.counts["n_pred"],
        )

    def to_dict(self) -> dict[str, Any]:
        """The full record, JSON-serialisable (NaN never appears; undefined values are null)."""
        return {
            "headline_percent": self.headline().to_dict(),
            "settings": self.settings,
            "counts": self.counts,
            "boundary_and_iou": self.scores.to_dict() if self.scores else None,
            "coco": {
                "segm": self.segm.to_dict() if self.segm else None,
                "bbox": self.bbox.to_dict() if self.bbox else None,
                "boundary": self.boundary.to_dict() if self.boundary else None,
            },
            "score_sweep": self.score_sweep,
            "validation": self.validation,
            "per_image": self.per_image,
            "seconds": self.seconds,
        }

    def table(self) -> str:
        """A compact text table of the headline (percent) for terminals and logs."""
        h = self.headline()

        def f(v: float | None) -> str:
            return "   -  " if v is None else f"{v:6.2f}"

        tol = self.settings["bf_tolerance_description"]
        slender = ", ".join(self.settings["slender_categories"]) or "no slender categories in GT"
        thr = self.settings["score_threshold"]
        rows = [
            f"BF@{tol}  {f(h.BF)}   BF-matched {f(h.BF_matched)}",
            f"slender BF      {f(h.slender_BF)}   "
            f"slender BF-matched {f(h.slender_BF_matched)}   ({slender})",
            f"mAP50 {f(h.mAP50)}   mAP75 {f(h.mAP75)}   mAP50:95 {f(h.mAP50_95)}"
            f"   box mAP50:95 {f(h.box_mAP50_95)}"
            + (f"   boundary AP {f(h.boundary_AP)}" if h.boundary_AP is not None else ""),
            f"mIoU (strict) {f(h.mIoU)}   mIoU (reference, optimistic) {f(h.mIoU_reference)}",
            f"images {h.n_images}  GT {h.n_gt}  predictions {h.n_pred}  "
            + (
                f"(score >= {thr}: TP {h.TP} FP {h.FP} FN {h.FN})"
                if h.TP is not None
                else "(no matching: see below)"
            ),
        ]
        if not self.validation.get("has_masks", True):
            rows.append(
                "box-only results (no segmentation in the file): BF, mIoU and mask mAP need "
                "masks; only box mAP is scored"
            )
        return "\n".join(rows)


def resolve_slender(gt: GroundTruth, slender: Iterable[str] | None) -> list[int]:
    """GT category ids of the slender set: given names (each must exist in the GT), else the
    taxonomy's slender flags, matched by name (glass_rod, dropper by default)."""
    by_name = {name: cid for cid, name in gt.categories.items()}
    if slender is not None:
        names = [n.strip() for n in slender if n.strip()]
        unknown = [n for n in names if n not in by_name]
        if unknown:
            shown = ", ".join(list(by_name)[:8])
            raise LabglassError(
                f"slender categories {unknown} are not GT categories "
                f"(GT has {len(by_name)}: {shown}{', ...' if len(by_name) > 8 else ''})"
            )
        return sorted(by_name[n] for n in names)
    flagged = gt.slender_flagged | {c.name for c in default_taxonomy() if c.slender}
    return sorted(cid for name, cid in by_name.items() if name in flagged)


def _tolerance_description(tol: float) -> str:
    return f"{tol:g}px" if tol >= 1 else f"{tol:g}*diag"


# ------------------------------------------------------------------------------ stage state


@dataclass(frozen=True)
class EvalSettings:
    """The checked settings of one evaluation, with the GT's slender category ids."""

    bf_tolerance: float
    score_threshold: float
    iou_threshold: float
    curve_tolerances: tuple[float, ...]
    sweep: tuple[float, ...]
    slender_ids: tuple[int, ...]
    compute_map: bool
    boundary_ap: bool
    progress: bool | None

    @property
    def base_threshold(self) -> float:
        """The lowest threshold anything is reported at: matching runs once, at this one."""
        return min([self.score_threshold, *self.sweep])


@dataclass
class MatchScores:
    """What the matching stage produced: BF / mIoU scores, the score sweep, per-image rows."""

    scores: DatasetScores | None = None
    score_sweep: list[dict[str, Any]] = field(default_factory=list)
    per_image: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class MapScores:
    """What the mAP stage produced (None where not computed)."""

    segm: CocoEvalResult | None = None
    bbox: CocoEvalResult | None = None
    boundary: CocoEvalResult | None = None


@dataclass
class _Tallies:
    """Per-category running sums at the score threshold and at each sweep threshold."""

    main: dict[int, CategoryTally]
    sweep: dict[float, dict[int, CategoryTally]]
    n_curve: int


# ------------------------------------------------------------------------------ stages


def _check_arguments(bf_tolerance: float, score_threshold: float) -> None:
    tolerance_pixels(bf_tolerance, (1, 1))  # rejects non-positive / NaN early
    if not 0.0 <= score_threshold <= 1.0:
        raise LabglassError(f"score threshold must be in [0, 1], got {score_threshold}")


def validate_for_scoring(
    truth: GroundTruth, results: str | Path | Sequence[dict[str, Any]]
) -> ValidatedResults:
    """The results checked against the GT's images and categories; raises on any error."""
    index = GtIndex(
        {im.id: (im.height, im.width) for im in truth.images}, frozenset(truth.categories)
    )
    validated = validate_results(results, index)
    validated.raise_for_errors()
    return validated


def settle_settings(
    truth: GroundTruth,
    *,
    bf_tolerance: float,
    score_threshold: float,
    iou_threshold: float,
    slender: Iterable[str] | None,
    curve_tolerances: Sequence[float],
    score_sweep: Sequence[float] | None,
    compute_map: bool,
    boundary_ap: bool,
    progress: bool | None,
) -> EvalSettings:
    """The settings with the slender names resolved against the GT and the sweep cleaned."""
    return EvalSettings(
        bf_tolerance=bf_tolerance,
        score_threshold=score_threshold,
        iou_threshold=iou_threshold,
        curve_tolerances=tuple(curve_tolerances),
        sweep=tuple(sorted({float(s) for s in (score_sweep or ()) if 0.0 <= s <= 1.0})),
        slender_ids=tuple(resolve_slender(truth, slender)),
        compute_map=compute_map,
        boundary_ap=boundary_ap,
        progress=progress,
    )


def _pred_regions(table: ResultsTable, rows: Any) -> list[PredRegion]:
    """One image's predictions (table rows, file order) as regions for the matching."""
    out = []
    for k in rows.tolist():
        size = [int(table.heights[k]), int(table.widths[k])]
        rle = {"size": size, "counts": table.counts[k].encode()}  # type: ignore[union-attr]
        out.append(PredRegion(int(table.category_ids[k]), rle, float(table.scores[k])))
    return out


def _match_image(
    img: GtImage, preds: list[PredRegion], settings: EvalSettings, tallies: _Tallies
) -> dict[str, Any]:
    """Match one image once, tally it at every threshold; its per-image row."""
    base = match_regions(
        img.regions,
        preds,
        image_id=img.id,
        height=img.height,
        width=img.width,
        iou_threshold=settings.iou_threshold,
        score_threshold=settings.base_threshold,
        bf_tolerance=settings.bf_tolerance,
        bf_curve=settings.curve_tolerances,
    )
    main = base.at_threshold(settings.score_threshold)
    tally_image(main, tallies.main, tallies.n_curve)
    for c, v in reference_best_ious(img.regions, preds):
        t = tallies.main.setdefault(c, CategoryTally(sum_f_curve=[0.0] * tallies.n_curve))
        t.ref_sum += v
        t.ref_n += 1
    for s in settings.sweep:
        tally_image(base.at_threshold(s), tallies.sweep[s], 0)
    return _image_row(img.id, img.file_name, main)


def _sweep_rows(truth: GroundTruth, settings: EvalSettings, tallies: _Tallies) -> list[dict]:
    rows = []
    for s in settings.sweep:
        agg = aggregate(
            tallies.sweep[s], categories=dict(truth.categories), slender_ids=settings.slender_ids
        )
        rows.append(
            {
                "score_threshold": s,
                "bf": agg.overall["bf"],
                "bf_matched": agg.overall["bf_matched"],
                "slender_bf": agg.slender.get("bf"),
                "miou": agg.overall["miou"],
                "tp": agg.overall["tp"],
                "fp": agg.overall["fp"],
                "fn": agg.overall["fn"],
            }
        )
    return rows


def match_and_score(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> MatchScores:
    """BF, slender BF and mIoU (at the threshold and along the sweep); nothing for boxes."""
    if not validated.has_masks:
        return MatchScores()
    from ..progress import Progress

    table = validated.table
    by_image = table.rows_by_image()
    none = np.zeros(0, dtype=np.int64)
    n_curve = len(settings.curve_tolerances)
    tallies = _Tallies({}, {s: {} for s in settings.sweep}, n_curve)
    per_image = []
    # None: a bar on a terminal, and off one a line every ~10 s only for a long evaluation
    bar = Progress(
        len(truth.images),
        "matching",
        unit="img",
        enabled=settings.progress is not False,
        silent_if_quick=settings.progress is None,
    )
    for img in bar.wrap(truth.images):
        preds = _pred_regions(table, by_image.get(img.id, none))
        per_image.append(_match_image(img, preds, settings, tallies))
    scores = aggregate(
        tallies.main,
        categories=dict(truth.categories),
        slender_ids=settings.slender_ids,
        curve_tolerances=settings.curve_tolerances,
    )
    return MatchScores(scores, _sweep_rows(truth, settings, tallies), per_image)


def map_scores(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> MapScores:
    """Segm (masks only), bbox and, if asked, Boundary AP, on one pycocotools GT."""
    if not settings.compute_map:
        return MapScores()
    gt_coco = cocoeval_gt(truth, engine=default_engine())
    table = validated.table
    out = MapScores()
    if validated.has_masks:
        out.segm = coco_map(gt_coco, table, "segm")
    out.bbox = coco_map(gt_coco, table, "bbox")
    if settings.boundary_ap and validated.has_masks:
        out.boundary = coco_map(gt_coco, table, "boundary")
    return out


#: Set ``LABGLASS_EVAL_PROCESSES=1`` to compute mAP in the calling process, after the matching.
ENV_PROCESSES = "LABGLASS_EVAL_PROCESSES"
# what the forked mAP process reads: inherited at the fork, never pickled (the GT and the
# results table can be gigabytes)
_FORKED_INPUTS: tuple[GroundTruth, ValidatedResults, EvalSettings] | None = None


def _forked_map_scores() -> MapScores:
    assert _FORKED_INPUTS is not None
    return map_scores(*_FORKED_INPUTS)


class _Pending:
    """mAP being computed in a forked process (or, where that is not possible, on demand)."""

    def __init__(self, inputs: tuple[GroundTruth, ValidatedResults, EvalSettings]) -> None:
        self.inputs = inputs
        self.future: Any = None
        self.pool: Any = None

    def result(self) -> MapScores:
        if self.future is not None:
            try:
                return self.future.result()
            except (OSError, RuntimeError, EOFError):  # the process broke: compute it here
                pass
            finally:
                self.pool.shutdown()
        return map_scores(*self.inputs)


@contextlib.contextmanager
def map_scores_beside(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> Iterator[_Pending]:
    """:func:`map_scores` in a forked process while the caller matches (two cores: the two
    stages side by side); in this process instead where fork is unavailable, on one core, when
    ``LABGLASS_EVAL_PROCESSES=1``, or when there is no mAP to compute."""
    global _FORKED_INPUTS
    pending = _Pending((truth, validated, settings))
    parallel = (
        settings.compute_map
        and os.environ.get(ENV_PROCESSES, "").strip() != "1"
        and (os.cpu_count() or 1) > 1
        and "fork" in multiprocessing.get_all_start_methods()
        and not multiprocessing.current_process().daemon
    )
    if parallel:
        from concurrent.futures import ProcessPoolExecutor

        _FORKED_INPUTS = (truth, validated, settings)
        try:
            pending.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
            pending.future = pending.pool.submit(_forked_map_scores)  # forks here
        except (OSError, RuntimeError):
            pending.future = None
        finally:
            _FORKED_INPUTS = None
    try:
        yield pending
    except BaseException:
        if pending.pool is not None:
            pending.pool.shutdown(wait=False, cancel_futures=True)
        raise


def settings_record(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> dict[str, Any]:
    """The report's ``settings``: what was asked for and how each number is defined."""
    tol = settings.bf_tolerance
    sizes = sorted({(im.height, im.width) for im in truth.images})
    return {
        "gt": truth.source,
        "results": validated.source,
        "bf_tolerance": float(tol),
        "bf_tolerance_unit": "pixels" if tol >= 1 else "fraction of image diagonal",
        "bf_tolerance_description": _tolerance_description(tol),
        "bf_tolerance_pixels_by_image_size": {
            f"{w}x{h}": tolerance_pixels(tol, (h, w)) for h, w in sizes
        },
        "bf_boundary_definition": "DAVIS seg2bmap; inclusive Euclidean disk; DAVIS empty rules",
        "score_threshold": float(settings.score_threshold),
        "iou_threshold": float(settings.iou_threshold),
        "matching": "one-to-one per image and category, greedy by descending score; "
        "crowd (same category) and ignore (any category) regions absorb predictions",
        "curve_tolerances_pixels": [float(t) for t in settings.curve_tolerances],
        "slender_categories": [truth.categories[c] for c in settings.slender_ids],
        "map": "pycocotools COCOeval, maxDets (1, 10, 100), all predictions (no score threshold)",
        "miou_reference": "authors' definition: best same-class IoU of any prediction with "
        "score >= 0.001 (top 300 per image), GTs with IoU 0 excluded, instance mean",
        "has_masks": validated.has_masks,
    }


def count_record(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> dict[str, int]:
    """The report's ``counts``: images, GT (regular and crowd/ignore), predictions."""
    n_gt = truth.n_regular
    thr = settings.score_threshold
    return {
        "n_images": len(truth.images),
        "n_gt": n_gt,
        "n_gt_crowd_or_ignore": truth.n_regions - n_gt,
        "n_pred": len(validated.table),
        "n_pred_at_threshold": int(np.count_nonzero(validated.table.scores >= thr)),
    }


def evaluate(
    gt: str | Path | Mapping[str, Any] | Dataset,
    results: str | Path | Sequence[dict[str, Any]],
    *,
    bf_tolerance: float = 2.0,
    score_threshold: float = 0.25,
    iou_threshold: float = 0.5,
    slender: Iterable[str] | None = None,
    curve_tolerances: Sequence[float] = CURVE_TOLERANCES,
    score_sweep: Sequence[float] | None = DEFAULT_SWEEP,
    compute_map: bool = True,
    boundary_ap: bool = False,
    progress: bool | None = None,
) -> EvalReport:
    """Score COCO results against a GT with the benchmark's definitions (docs/metrics.md).

    ``bf_tolerance`` >= 1 is pixels, < 1 a fraction of the image diagonal; BF, mIoU and the
    tolerance curve use predictions with ``score >= score_threshold``; mAP uses all of them
    (pycocotools, maxDets 100); ``score_sweep`` thresholds get BF / BF-matched / mIoU too;
    ``boundary_ap`` adds Boundary AP (Cheng et al., slower: one erosion per mask).
    ``progress``: a bar on a terminal, timed lines elsewhere (None: lines only when the
    evaluation runs longer than ~10 s; False: nothing).
    Raises :class:`LabglassError` if the results have any validation error.

    Example::

        report = evaluate("test.json", "results.json")  # COCO GT, COCO results
        h = report.headline()  # percent: h.BF, h.slender_BF, h.mAP50, h.mAP50_95, ...
        print(report.table())
    """
    t0 = time.perf_counter()
    _check_arguments(bf_tolerance, score_threshold)
    truth = load_ground_truth(gt)
    validated = validate_for_scoring(truth, results)
    settings = settle_settings(
        truth,
        bf_tolerance=bf_tolerance,
        score_threshold=score_threshold,
        iou_threshold=iou_threshold,
        slender=slender,
        curve_tolerances=curve_tolerances,
        score_sweep=score_sweep,
        compute_map=compute_map,
        boundary_ap=boundary_ap,
        progress=progress,
    )
    with map_scores_beside(truth, validated, settings) as pending:
        matched = match_and_score(truth, validated, settings)
    maps = pending.result()
    return EvalReport(
        settings=settings_record(truth, validated, settings),
        counts=count_record(truth, validated, settings),
        scores=matched.scores,
        segm=maps.segm,
        bbox=maps.bbox,
        boundary=maps.boundary,
        validation=validated.summary(),
        score_sweep=matched.score_sweep,
        per_image=matched.per_image,
        seconds=time.perf_counter() - t0,
    )


def _image_row(image_id: int, file_name: str, m: ImageMatches) -> dict[str, Any]:
    sum_f = sum(x.f or 0.0 for x in m.matches)
    return {
        "image_id": image_id,
        "file_name": file_name,
        "tp": m.tp,
        "fp": m.fp,
        "fn": m.fn,
        "bf": bf_pq(sum_f, m.tp, m.fp, m.fn),
        "bf_matched": sum_f / m.tp if m.tp else None,
        "mean_iou_matched": sum(x.iou for x in m.matches) / m.tp if m.tp else None,
    }
