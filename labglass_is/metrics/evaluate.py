"""``evaluate``: one call from a GT and a results file to every benchmark number.

Stages, each a function over small typed state: read the GT (:func:`.gt.load_ground_truth`, from
a COCO path, dict or :class:`~labglass_is.dataset.Dataset`) -> validate the results (streamed;
any error stops scoring with a message naming the entry) -> settle the settings (slender ids,
sweep) -> one-to-one matching per image and category (:mod:`.matching`) and BF, slender BF, mIoU
(:mod:`.dataset_scores`) -> segm and bbox mAP (:mod:`.coco_map`; with two cores a forked process
computes segm mAP while this one computes bbox mAP, then both share the matching,
:func:`score_both`) -> the report. Categories come
from the GT file, so any COCO dataset works; the slender set is matched by category *name*.
Definitions: docs/metrics.md.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset
from ..errors import LabglassError
from ..taxonomy import default_slender_among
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
from .matching import ImageMatches, PredRegion, match_regions, score_boundaries_batched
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
    #: wall seconds per stage (GT, validation, matching + mAP); not part of the record
    stage_seconds: dict[str, float] = field(default_factory=dict)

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
    flagged = gt.slender_flagged | default_slender_among(by_name)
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


#: One image's matching at the lowest threshold and its reference best IoUs (what the second
#: process sends back per image: one object, rather than a tally per threshold and category).
_ImageWork = tuple[ImageMatches, list[tuple[int, float]]]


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


def _image_work(img: GtImage, preds: list[PredRegion], settings: EvalSettings) -> _ImageWork:
    """What one image needs from the masks: its matching (once, at the lowest threshold) and
    the reference best IoUs. Pure, so either process may compute it."""
    (work,) = _chunk_work([(img, preds)], settings)
    return work


def _chunk_work(
    items: Sequence[tuple[GtImage, list[PredRegion]]], settings: EvalSettings
) -> list[_ImageWork]:
    """:func:`_image_work` of several images, their boundary F-scores computed in one batch
    per image size (per pair the same values; per pair a third of the time of an image's few)."""
    bases = [
        match_regions(
            img.regions,
            preds,
            image_id=img.id,
            height=img.height,
            width=img.width,
            iou_threshold=settings.iou_threshold,
            score_threshold=settings.base_threshold,
            bf_tolerance=None,
        )
        for img, preds in items
    ]
    scored = score_boundaries_batched(
        [(b, img.regions, preds) for b, (img, preds) in zip(bases, items)],
        [settings.bf_tolerance, *settings.curve_tolerances],
    )
    return [(b, reference_best_ious(img.regions, preds)) for b, (img, preds) in zip(scored, items)]


def _tally_image_work(
    img: GtImage, work: _ImageWork, settings: EvalSettings, tallies: _Tallies
) -> dict[str, Any]:
    """Tally one image at every threshold; its per-image row. Always in image order, in one
    process, so every sum adds the same numbers in the same order however the work was split."""
    base, ref = work
    main = base.at_threshold(settings.score_threshold)
    tally_image(main, tallies.main, tallies.n_curve)
    for c, v in ref:
        t = tallies.main.setdefault(c, CategoryTally(sum_f_curve=[0.0] * tallies.n_curve))
        t.ref_sum += v
        t.ref_n += 1
    for s in settings.sweep:
        tally_image(base.at_threshold(s), tallies.sweep[s], 0)
    return _image_row(img.id, img.file_name, main, settings.slender_ids)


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


#: Images taken from the shared claims at a time (at most; fewer on a small set).
CHUNK_IMAGES = 32


class _Claims:
    """Which images a process matches next: runs of :data:`CHUNK_IMAGES` taken from the
    front (this process) or from the back (the forked one) of the image list.

    Shared, the two ends are two int64 counters in memory mapped before the fork, each written
    by one process only and read by the other, so no lock is needed: a stale read can at worst
    make both match the same chunk in the middle (pure work, the same result), never leave an
    image out. Unshared, it is a plain counter."""

    def __init__(self, n: int, ends: np.ndarray | None = None, *, from_back: bool = False):
        self.ends = np.array([0, n], dtype=np.int64) if ends is None else ends
        self.from_back = from_back
        # small sets in small chunks: the last chunk taken is what the other process waits for
        self.chunk = max(1, min(CHUNK_IMAGES, n // 32))

    def claim(self) -> range | None:
        ends = self.ends
        front, back = int(ends[0]), int(ends[1])
        if front >= back:
            return None
        if self.from_back:
            start = max(back - self.chunk, front)
            ends[1] = start
            return range(start, back)
        end = min(front + self.chunk, back)
        ends[0] = end
        return range(front, end)


def _match_claimed(
    truth: GroundTruth,
    validated: ValidatedResults,
    settings: EvalSettings,
    claims: _Claims,
    bar: Any = None,
) -> dict[int, _ImageWork]:
    """Match the images this process claims until none is left."""
    table = validated.table
    by_image = _rows_by_image(validated)
    none = np.zeros(0, dtype=np.int64)
    out: dict[int, _ImageWork] = {}
    while (chunk := claims.claim()) is not None:
        items = [
            (truth.images[k], _pred_regions(table, by_image.get(truth.images[k].id, none)))
            for k in chunk
        ]
        for k, work in zip(chunk, _chunk_work(items, settings)):
            out[k] = work
        if bar is not None:
            bar.update(len(chunk))
    return out


def _rows_by_image(validated: ValidatedResults) -> dict[int, np.ndarray]:
    """The table's rows by image, made once (before the fork, so both processes share it)."""
    cached = getattr(validated, "_rows_by_image", None)
    if cached is None:
        cached = validated.table.rows_by_image()
        validated._rows_by_image = cached  # type: ignore[attr-defined]
    return cached


def _scores_from_work(
    truth: GroundTruth, settings: EvalSettings, work: Mapping[int, _ImageWork]
) -> MatchScores:
    n_curve = len(settings.curve_tolerances)
    tallies = _Tallies({}, {s: {} for s in settings.sweep}, n_curve)
    per_image = [
        _tally_image_work(img, work[k], settings, tallies) for k, img in enumerate(truth.images)
    ]
    scores = aggregate(
        tallies.main,
        categories=dict(truth.categories),
        slender_ids=settings.slender_ids,
        curve_tolerances=settings.curve_tolerances,
    )
    return MatchScores(scores, _sweep_rows(truth, settings, tallies), per_image)


def _progress_bar(truth: GroundTruth, settings: EvalSettings) -> Any:
    from ..progress import Progress

    # None: a bar on a terminal, and off one a line every ~10 s only for a long evaluation
    return Progress(
        len(truth.images),
        "matching",
        unit="img",
        enabled=settings.progress is not False,
        silent_if_quick=settings.progress is None,
    )


def match_and_score(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings
) -> MatchScores:
    """BF, slender BF and mIoU (at the threshold and along the sweep); nothing for boxes."""
    if not validated.has_masks:
        return MatchScores()
    with _progress_bar(truth, settings) as bar:
        work = _match_claimed(truth, validated, settings, _Claims(len(truth.images)), bar)
    return _scores_from_work(truth, settings, work)


#: The mAP iou types, each an independent COCOeval run over the same GT.
MAP_KINDS = ("segm", "bbox", "boundary")


def map_scores(
    truth: GroundTruth,
    validated: ValidatedResults,
    settings: EvalSettings,
    kinds: Sequence[str] = MAP_KINDS,
) -> MapScores:
    """Segm (masks only), bbox and, if asked, Boundary AP, on one GT; only ``kinds`` of them."""
    out = MapScores()
    if not settings.compute_map:
        return out
    wanted = [
        k
        for k in kinds
        if k == "bbox" or (validated.has_masks and (k == "segm" or settings.boundary_ap))
    ]
    if not wanted:
        return out
    gt_coco = cocoeval_gt(truth, engine=default_engine())
    for kind in wanted:
        setattr(out, kind, coco_map(gt_coco, validated.table, kind))
    return out


#: Set ``LABGLASS_EVAL_PROCESSES=1`` to do everything in the calling process.
ENV_PROCESSES = "LABGLASS_EVAL_PROCESSES"
#: Below this many predictions one process does everything: forking costs more than it saves.
MIN_PREDICTIONS_TO_FORK = 200


def _two_processes(settings: EvalSettings, validated: ValidatedResults) -> bool:
    return (
        os.environ.get(ENV_PROCESSES, "").strip() != "1"
        and len(validated.table) >= MIN_PREDICTIONS_TO_FORK
        and validated.has_masks  # box-only results: one bbox mAP, nothing to share
        and (os.cpu_count() or 1) > 1
        and hasattr(os, "fork")
    )


class _Shared:
    """Anonymous shared memory, mapped before the fork: the two ends of the image claims and
    room for the mAP arrays (precision, recall, scores), which the second process writes there
    rather than through the pipe (a few MB per iou type: piped, they would cost more than they
    took to compute on a small test set)."""

    def __init__(self, n_images: int, array_bytes: int) -> None:
        self.mem = mmap.mmap(-1, 16 + array_bytes)
        self.ends = np.frombuffer(self.mem, dtype=np.int64, count=2)
        self.ends[:] = (0, n_images)
        self.used = 16

    def park(self, result: CocoEvalResult | None) -> None:
        """(second process) Move a result's arrays into the shared memory where they fit."""
        if result is None:
            return
        for name in ("precision", "recall", "scores"):
            arr = np.ascontiguousarray(getattr(result, name))
            if self.used + arr.nbytes > len(self.mem):
                continue  # does not fit: it goes through the pipe
            view = np.frombuffer(self.mem, arr.dtype, arr.size, self.used).reshape(arr.shape)
            view[...] = arr
            setattr(result, name, _Parked(self.used, arr.shape, arr.dtype.str))
            self.used += arr.nbytes

    def unpark(self, result: CocoEvalResult | None) -> None:
        """(this process) Put a result's parked arrays back, as views of the shared memory."""
        if result is None:
            return
        for name in ("precision", "recall", "scores"):
            spot = getattr(result, name)
            if isinstance(spot, _Parked):
                n = int(np.prod(spot.shape))
                arr = np.frombuffer(self.mem, np.dtype(spot.dtype), n, spot.offset)
                setattr(result, name, arr.reshape(spot.shape))


@dataclass(frozen=True)
class _Parked:
    offset: int
    shape: tuple[int, ...]
    dtype: str


def _map_array_bytes(truth: GroundTruth, settings: EvalSettings) -> int:
    """Room for every mAP array the second process returns: COCOeval's 10 IoU thresholds,
    101 recall points, 4 area ranges and 3 maxDets per category (pages never written are never
    allocated, so room to spare costs nothing)."""
    if not settings.compute_map:
        return 0
    cells = 10 * 4 * 3 * max(1, len(truth.categories))
    per_type = 8 * (2 * 101 * cells + cells)
    return per_type * (2 if settings.boundary_ap else 1)  # segm, Boundary (SECOND_PROCESS_KINDS)


def _die_with_parent() -> None:
    """(second process) Let the kernel end it if this process is killed (Linux)."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass


def _second_process(
    truth: GroundTruth, validated: ValidatedResults, settings: EvalSettings, shared: _Shared
) -> dict[str, Any]:
    """The forked process: segm (and Boundary) mAP first, then images claimed from the back
    of the list."""
    t0 = time.perf_counter()
    maps = map_scores(truth, validated, settings, SECOND_PROCESS_KINDS)
    t_map = time.perf_counter()
    work: dict[int, _ImageWork] = {}
    if validated.has_masks:
        claims = _Claims(len(truth.images), shared.ends, from_back=True)
        work = _match_claimed(truth, validated, settings, claims)
    for r in (maps.segm, maps.bbox, maps.boundary):
        shared.park(r)
    stages = {
        "map (second process)": t_map - t0,
        "matching (second process)": time.perf_counter() - t_map,
    }
    return {"maps": maps, "work": work, "stages": stages, "n_matched": len(work)}


#: What the forked process scores; this one scores bbox mAP before its share of the matching.
SECOND_PROCESS_KINDS = ("segm", "boundary")


def _fork(fn: Any) -> tuple[int, int] | None:
    """Run ``fn()`` in a forked process; (pid, read end of the pipe its pickled result comes
    through), or None when no process could be made."""
    try:
        r, w = os.pipe()
    except OSError:
        return None
    try:
        pid = os.fork()
    except OSError:
        os.close(r)
        os.close(w)
        return None
    if pid:
        os.close(w)
        return pid, r
    # the child: never returns, never runs the parent's exit handlers or flushes its buffers
    code = 1
    try:
        os.close(r)
        _die_with_parent()
        data = pickle.dumps(fn(), protocol=pickle.HIGHEST_PROTOCOL)
        with os.fdopen(w, "wb") as fh:
            fh.write(data)
        code = 0
    except BaseException:  # noqa: BLE001 (whatever broke, this process must only exit; the
        pass  # parent does the work again, where a user error raises with its message)
    finally:
        os._exit(code)


def _collect(child: tuple[int, int] | None) -> Any:
    """The forked process's result, or None when it broke (or never started)."""
    if child is None:
        return None
    pid, r = child
    try:
        with os.fdopen(r, "rb") as fh:
            data = fh.read()
        _, status = os.waitpid(pid, 0)
        if status != 0 or not data:
            return None
        return pickle.loads(data)
    except Exception:  # noqa: BLE001 (a broken result is no result: done again here)
        return None


def _end(child: tuple[int, int] | None) -> None:
    """Stop the forked process if it is still running (this one failed or was interrupted)."""
    if child is None:
        return
    pid, _ = child
    try:
        if os.waitpid(pid, os.WNOHANG) == (0, 0):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    except ChildProcessError:
        pass  # already collected


def score_both(
    truth: GroundTruth,
    validated: ValidatedResults,
    settings: EvalSettings,
    stages: dict[str, float] | None = None,
) -> tuple[MatchScores, MapScores]:
    """The matching scores and mAP. With two cores, a forked process computes segm mAP and
    then matches images from the back of the list, while this one computes bbox mAP and
    matches from the front; each image's matching is returned to this process, which tallies
    all images in order (so the sums are those of one process). Anything the other process did
    not deliver (it broke) is computed here. ``stages`` receives the per-process timings."""
    if not _two_processes(settings, validated):
        return match_and_score(truth, validated, settings), map_scores(truth, validated, settings)
    n = len(truth.images)
    shared = _Shared(n, _map_array_bytes(truth, settings))
    _rows_by_image(validated)  # made once, before the fork, so both processes share it
    if settings.compute_map and default_engine() == "labglass":
        # imported once, here, rather than once in each process
        from pycocotools import cocoeval  # noqa: F401

        from . import map_numpy  # noqa: F401
    child = _fork(lambda: _second_process(truth, validated, settings, shared))
    got = None
    try:
        t0 = time.perf_counter()
        here = [k for k in MAP_KINDS if k not in SECOND_PROCESS_KINDS]
        maps = map_scores(truth, validated, settings, here)
        t_map = time.perf_counter()
        with _progress_bar(truth, settings) as bar:
            work = _match_claimed(truth, validated, settings, _Claims(n, shared.ends), bar)
        t_match = time.perf_counter()
        got = _collect(child)
        child = None
    finally:
        _end(child)
    if stages is not None:
        stages["map (this process)"] = t_map - t0
        stages["matching (this process)"] = t_match - t_map
        stages["waiting for the second process"] = time.perf_counter() - t_match
    theirs = got["maps"] if got is not None else None
    if theirs is not None:
        for r in (theirs.segm, theirs.boundary):
            shared.unpark(r)
        maps.segm, maps.boundary = theirs.segm, theirs.boundary
        for k, w in got["work"].items():
            work.setdefault(k, w)
        if stages is not None:
            stages.update(got["stages"])
            stages["images matched there"] = float(got["n_matched"])
    else:  # the second process broke: its share is done here
        done = map_scores(truth, validated, settings, SECOND_PROCESS_KINDS)
        maps.segm, maps.boundary = done.segm, done.boundary
    missing = [k for k in range(len(truth.images)) if k not in work]
    if missing:
        by_image = _rows_by_image(validated)
        none = np.zeros(0, dtype=np.int64)
        for k in missing:
            img = truth.images[k]
            preds = _pred_regions(validated.table, by_image.get(img.id, none))
            work[k] = _image_work(img, preds, settings)
    return _scores_from_work(truth, settings, work), maps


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
    t_gt = time.perf_counter()
    validated = validate_for_scoring(truth, results)
    t_valid = time.perf_counter()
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
    forked_stages: dict[str, float] = {}
    matched, maps = score_both(truth, validated, settings, forked_stages)
    t_scored = time.perf_counter()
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
        stage_seconds={
            "gt": t_gt - t0,
            "validation": t_valid - t_gt,
            "matching_and_map": t_scored - t_valid,
            **forked_stages,
        },
    )


def _image_row(
    image_id: int, file_name: str, m: ImageMatches, slender_ids: Sequence[int] = ()
) -> dict[str, Any]:
    """One image's row: its counts and BF, with the sums they come from (``sum_f``, and the
    same parts restricted to the slender categories under ``slender`` when the GT has any),
    so that a bootstrap over images can rebuild BF and slender BF as ratios of sums
    (:mod:`labglass_is.bench.intervals`)."""
    sum_f = sum(x.f or 0.0 for x in m.matches)
    row: dict[str, Any] = {
        "image_id": image_id,
        "file_name": file_name,
        "tp": m.tp,
        "fp": m.fp,
        "fn": m.fn,
        "sum_f": sum_f,
        "bf": bf_pq(sum_f, m.tp, m.fp, m.fn),
        "bf_matched": sum_f / m.tp if m.tp else None,
        "mean_iou_matched": sum(x.iou for x in m.matches) / m.tp if m.tp else None,
    }
    if slender_ids:
        wanted = set(slender_ids)
        mine = [x for x in m.matches if x.category_id in wanted]
        row["slender"] = {
            "tp": len(mine),
            "fp": sum(1 for i in m.false_positives if m.pred_categories[i] in wanted),
            "fn": sum(1 for g in m.false_negatives if m.gt_categories[g] in wanted),
            # summed in match order, as the tallies sum them (the same floats)
            "sum_f": sum(x.f or 0.0 for x in mine),
        }
    return row
