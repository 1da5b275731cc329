"""COCOeval's segm and bbox evaluation in numpy: pycocotools' numbers, bit for bit, in arrays.

pycocotools spends its time in Python per (image, category, area range): a dict per detection,
``evaluateImg``'s three nested loops, a list per record. The arithmetic itself is small and is
kept here operation for operation, only applied to many pairs at once:

* the overlaps are pycocotools' own ``mask.iou`` (``rleIou`` / ``bbIou``) on the same inputs,
  one call per (image, category) pair that has both GT and detections, on the detections that
  ``computeIoU`` keeps (the top ``maxDets[-1]`` by ``argsort(-score, kind="mergesort")`` in file
  order);
* ``evaluateImg``'s greedy matching is run for every pair, IoU threshold and area range at once,
  one detection rank at a time. Its scan (skip a taken non-crowd GT, stop at the first ignored GT
  once a regular one matched, move on whenever ``iou >= best``) picks, for a detection, the *last*
  of the highest-IoU available regular GT with IoU >= the threshold, and only when there is none
  the last of the highest available ignored GT: that choice is what is computed;
* ``accumulate`` keeps its order (images in id order, each image's detections in score order,
  then one stable sort on ``-score``), its cumulative sums in float64, ``tp / (fp + tp + eps)``,
  the running maximum from the right and ``searchsorted(rc, recThrs, "left")``;
* ``summarize`` is pycocotools' own, on the accumulated arrays.

Quirks kept: a GT ``id`` of 0 matches but counts as unmatched (pycocotools stores the id and
tests it for truth); ``ignore`` is ``iscrowd``. GT ids are unique (the COCO reader refuses
duplicates, :func:`.coco_map.cocoeval_gt` numbers its copies afresh): pycocotools would index
duplicates by id and score one of them twice. The tests compare every array with pycocotools
on the official fixture and on generated sets (tests/test_metrics_map_numpy.py).
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from .results import ResultsTable


@dataclass
class NumpyEval:
    """What ``accumulate`` + ``summarize`` leave on a COCOeval: arrays, params and stats."""

    params: Any
    precision: np.ndarray
    recall: np.ndarray
    scores: np.ndarray
    stats: np.ndarray
    summary_text: str


@dataclass
class _GtColumns:
    img: np.ndarray  # position of the image in the sorted image ids
    cat: np.ndarray  # position of the category in the sorted category ids
    crowd: np.ndarray
    area: np.ndarray
    id_nonzero: np.ndarray
    segm: list[Any]
    bbox: np.ndarray


@dataclass
class _DetColumns:
    """The detections ``computeIoU`` keeps, ordered by (image, category, rank by score)."""

    img: np.ndarray
    cat: np.ndarray
    rank: np.ndarray
    score: np.ndarray
    area: np.ndarray
    rows: np.ndarray  # table row of each detection
    bbox: np.ndarray


def _params(iou_type: str, img_ids: Sequence[int], cat_ids: Sequence[int], max_dets: Sequence[int]):
    from pycocotools.cocoeval import Params

    p = Params(iouType=iou_type)
    p.imgIds = sorted({int(i) for i in img_ids})
    p.catIds = sorted({int(c) for c in cat_ids})
    p.maxDets = sorted(int(m) for m in max_dets)
    return p


def _gt_columns(doc: Mapping[str, Any], img_ids: np.ndarray, cat_ids: np.ndarray) -> _GtColumns:
    """The GT ``getAnnIds(imgIds, catIds)`` returns, in annotation order."""
    anns = doc.get("annotations", [])
    a_img = np.array([a["image_id"] for a in anns], dtype=np.int64)
    a_cat = np.array([a["category_id"] for a in anns], dtype=np.int64)
    keep = np.flatnonzero(_member(a_img, img_ids) & _member(a_cat, cat_ids))
    if keep.size < len(anns):
        anns = [anns[k] for k in keep.tolist()]
        a_img, a_cat = a_img[keep], a_cat[keep]
    n = len(anns)
    return _GtColumns(
        img=np.searchsorted(img_ids, a_img).astype(np.int64),
        cat=np.searchsorted(cat_ids, a_cat).astype(np.int64),
        crowd=np.array([bool(a["iscrowd"]) for a in anns], dtype=bool),
        area=np.array([a["area"] for a in anns], dtype=np.float64),
        id_nonzero=np.array([a["id"] != 0 for a in anns], dtype=bool),
        segm=[a.get("segmentation") for a in anns],
        bbox=np.array([a["bbox"] for a in anns], dtype=np.float64).reshape(n, 4),
    )


def _member(values: np.ndarray, sorted_ids: np.ndarray) -> np.ndarray:
    """``np.isin(values, sorted_ids)`` for sorted ids, by binary search."""
    if not sorted_ids.size:
        return np.zeros(values.shape, dtype=bool)
    pos = np.minimum(np.searchsorted(sorted_ids, values), sorted_ids.size - 1)
    return sorted_ids[pos] == values


def _det_columns(
    table: ResultsTable, img_ids: np.ndarray, cat_ids: np.ndarray, max_det: int, iou_type: str
) -> tuple[_DetColumns, np.ndarray]:
    """The kept detections and, for the segm branch, every table row's mask area.

    ``loadRes`` picks its branch on the first result: with a non-empty ``bbox`` the box branch
    (area ``w * h``, for segm too), else the mask branch (area from the RLE, ``bbox`` from the
    RLE where absent)."""
    n = len(table)
    box_branch = bool(n) and bool(table.has_bbox[0])
    img_pos = np.searchsorted(img_ids, table.image_ids)
    cat_pos = np.searchsorted(cat_ids, table.category_ids)
    ok = (cat_pos < cat_ids.size) & (
        cat_ids[np.minimum(cat_pos, cat_ids.size - 1)] == table.category_ids
    )
    bad_img = (img_pos >= img_ids.size) | (
        img_ids[np.minimum(img_pos, img_ids.size - 1)] != table.image_ids
    )
    if bad_img.any():
        unknown = sorted(set(table.image_ids[bad_img].tolist()))[:10]
        raise ValueError(f"results refer to images not in the GT: {unknown}")
    rows = np.flatnonzero(ok)
    neg = -table.scores[rows]
    order = rows[np.lexsort((rows, neg, cat_pos[rows], img_pos[rows]))]
    key = img_pos[order] * cat_ids.size + cat_pos[order]
    start = (
        np.flatnonzero(np.r_[True, key[1:] != key[:-1]]) if order.size else np.zeros(0, np.int64)
    )
    rank = np.arange(order.size) - np.repeat(start, np.diff(np.r_[start, order.size]))
    keep = rank < max_det
    order, rank = order[keep], rank[keep]
    bbox = table.bboxes[order].copy()
    missing = ~table.has_bbox[order]
    if box_branch:
        area = bbox[:, 2] * bbox[:, 3]
    else:
        area = _per_batch(mask_utils.area, table, order).astype(np.float64)
    if iou_type == "bbox" and missing.any():
        idx = np.flatnonzero(missing)
        bbox[idx] = _per_batch(mask_utils.toBbox, table, order[idx]).reshape(-1, 4)
    dets = _DetColumns(
        img=img_pos[order].astype(np.int64),
        cat=cat_pos[order].astype(np.int64),
        rank=rank.astype(np.int64),
        score=table.scores[order],
        area=area,
        rows=order,
        bbox=bbox,
    )
    return dets, key[keep] if order.size else np.zeros(0, np.int64)


def _rle(table: ResultsTable, k: int) -> dict[str, Any]:
    return {"size": [int(table.heights[k]), int(table.widths[k])], "counts": table.counts[k]}


def _per_batch(fn: Any, table: ResultsTable, rows: np.ndarray, size: int = 255) -> np.ndarray:
    """``fn`` of the rows' RLEs a slice at a time: pycocotools 2.0.11 counts a list's length
    in a uint8, and the dicts of a slice are all that is held at once."""
    parts = [
        np.asarray(fn([_rle(table, k) for k in rows[j : j + size].tolist()]))
        for j in range(0, rows.size, size)
    ]
    return np.concatenate(parts) if parts else np.zeros(0)


def evaluate_arrays(
    doc: Mapping[str, Any],
    table: ResultsTable,
    iou_type: str = "segm",
    max_dets: Sequence[int] = (1, 10, 100),
) -> NumpyEval:
    """pycocotools' ``evaluate(); accumulate(); summarize()`` of ``table`` against the GT
    document ``doc`` (a COCO dict whose segmentations are compressed RLE)."""
    if iou_type not in ("segm", "bbox"):
        raise ValueError(f"iou_type must be 'segm' or 'bbox', got {iou_type!r}")
    img_list = [im["id"] for im in doc.get("images", [])]
    cat_list = [c["id"] for c in doc.get("categories", [])]
    p = _params(iou_type, img_list, cat_list, max_dets)
    img_ids = np.asarray(p.imgIds, dtype=np.int64)
    cat_ids = np.asarray(p.catIds, dtype=np.int64)
    n_cat = cat_ids.size
    gt = _gt_columns(doc, img_ids, cat_ids)
    dets, det_key = _det_columns(table, img_ids, cat_ids, p.maxDets[-1], iou_type)
    T, A = len(p.iouThrs), len(p.areaRng)
    lo = np.array([r[0] for r in p.areaRng], dtype=np.float64)
    hi = np.array([r[1] for r in p.areaRng], dtype=np.float64)
    # per detection and (threshold, area range): matched to a GT with a non-zero id, ignored
    matched = np.zeros((dets.img.size, T, A), dtype=bool)
    ignored = np.zeros((dets.img.size, T, A), dtype=bool)
    _greedy(p, gt, dets, det_key, table, n_cat, lo, hi, matched, ignored, iou_type)
    outside = (dets.area[:, None] < lo[None, :]) | (dets.area[:, None] > hi[None, :])  # (N, A)
    ignored |= ~matched & outside[:, None, :]
    precision, recall, scores = _accumulate(p, gt, dets, matched, ignored, lo, hi)
    stats, text = _summarize(p, precision, recall, scores)
    return NumpyEval(p, precision, recall, scores, stats, text)


def _greedy(
    p: Any,
    gt: _GtColumns,
    dets: _DetColumns,
    det_key: np.ndarray,
    table: ResultsTable,
    n_cat: int,
    lo: np.ndarray,
    hi: np.ndarray,
    matched: np.ndarray,
    ignored: np.ndarray,
    iou_type: str,
) -> None:
    """``evaluateImg``'s matching of every (image, category) pair with GT and detections."""
    if not dets.img.size or not gt.img.size:
        return
    g_key = gt.img * n_cat + gt.cat
    g_order = np.lexsort((np.arange(g_key.size), g_key))  # by pair, annotation order
    g_sorted = g_key[g_order]
    d_start = np.flatnonzero(np.r_[True, det_key[1:] != det_key[:-1]])
    d_end = np.r_[d_start[1:], det_key.size]
    pair_keys = det_key[d_start]
    g_lo = np.searchsorted(g_sorted, pair_keys, side="left")
    g_hi = np.searchsorted(g_sorted, pair_keys, side="right")
    n_g = g_hi - g_lo
    with_gt = np.flatnonzero(n_g > 0)
    if not with_gt.size:
        return
    # pairs in buckets of GT counts up to a power of two: padding costs at most twice the work
    bucket = np.ceil(np.log2(n_g[with_gt])).astype(np.int64)
    thr = np.asarray(p.iouThrs, dtype=np.float64)
    for b in sorted(set(bucket.tolist())):  # (np.unique would load numpy.ma: 15 ms)
        pairs = with_gt[bucket == b]
        width = 1 << b
        n_d = d_end[pairs] - d_start[pairs]
        pairs = pairs[np.argsort(-n_d, kind="stable")]  # the active pairs are a prefix
        n_d = d_end[pairs] - d_start[pairs]
        n_p = pairs.size
        g_idx = np.full((n_p, width), -1, dtype=np.int64)
        iou = np.full((int(n_d.sum()), width), -1.0)
        row0 = np.r_[0, np.cumsum(n_d)[:-1]]
        for j, q in enumerate(pairs.tolist()):
            cols = g_order[g_lo[q] : g_hi[q]]
            g_idx[j, : cols.size] = cols
            rows = slice(int(d_start[q]), int(d_end[q]))
            m = _ious(iou_type, table, dets, rows, gt, cols)
            iou[row0[j] : row0[j] + m.shape[0], : cols.size] = m
        valid = g_idx >= 0
        safe = np.where(valid, g_idx, 0)
        crowd = gt.crowd[safe] & valid  # (P, W)
        area = gt.area[safe]
        g_ig = crowd[:, None, :] | (area[:, None, :] < lo[None, :, None])
        g_ig |= area[:, None, :] > hi[None, :, None]  # (P, A, W)
        id_nz = gt.id_nonzero[safe]
        taken = np.zeros((n_p, thr.size, lo.size, width), dtype=bool)
        det_rows = d_start[pairs]
        for r in range(int(n_d.max())):
            n_act = int(np.count_nonzero(n_d > r))
            v = iou[row0[:n_act] + r]  # (Pa, W)
            ok = (v[:, None, :] >= thr[None, :, None])[:, :, None, :]  # (Pa, T, 1, W)
            ok = ok & (~taken[:n_act] | crowd[:n_act, None, None, :]) & valid[:n_act, None, None, :]
            ig = g_ig[:n_act, None, :, :]
            m_reg, has_reg = _last_best(v, ok & ~ig)
            m_ign, has_ign = _last_best(v, ok & ig)
            found = has_reg | has_ign
            m = np.where(has_reg, m_reg, m_ign)  # (Pa, T, A)
            pa, t, a = np.nonzero(found)
            taken[pa, t, a, m[pa, t, a]] = True
            rows = det_rows[:n_act] + r
            matched[rows] = found & id_nz[np.arange(n_act)[:, None, None], m]
            ignored[rows] = found & ~has_reg


def _last_best(v: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``cand`` (.., W): the last position holding the highest ``v`` among the
    candidates, and whether there is a candidate."""
    val = np.where(cand, v[:, None, None, :], -np.inf)
    best = val.max(axis=-1, keepdims=True)
    hit = cand & (val == best)
    width = cand.shape[-1]
    last = width - 1 - np.argmax(hit[..., ::-1], axis=-1)
    return last, hit.any(axis=-1)


def _ious(
    iou_type: str,
    table: ResultsTable,
    dets: _DetColumns,
    rows: slice,
    gt: _GtColumns,
    cols: np.ndarray,
) -> np.ndarray:
    """pycocotools' ``computeIoU`` of one pair: detections (score order) x GT (file order)."""
    crowd = [int(c) for c in gt.crowd[cols].tolist()]
    if iou_type == "bbox":
        d = dets.bbox[rows]
        g = gt.bbox[cols]
    else:
        d = [_rle(table, int(k)) for k in dets.rows[rows].tolist()]
        g = [gt.segm[int(c)] for c in cols.tolist()]
    return np.asarray(mask_utils.iou(d, g, crowd), dtype=np.float64).reshape(-1, cols.size)


def _accumulate(
    p: Any,
    gt: _GtColumns,
    dets: _DetColumns,
    matched: np.ndarray,
    ignored: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pycocotools' ``accumulate`` over the per-detection flags: for each maxDets, every
    category, threshold and area range at once.

    The categories' detection lists lie side by side on one axis, each in pycocotools' order
    (image, then rank by score, then one stable sort on ``-score``); cumulative sums restart at
    each list (integer counts, so the same numbers), the divisions are elementwise as in
    pycocotools, and only the running maximum from the right is taken list by list."""
    T, R, K, A, M = len(p.iouThrs), len(p.recThrs), len(p.catIds), len(p.areaRng), len(p.maxDets)
    # pycocotools' -np.ones, in one allocation each: on COCO's 80 categories precision and
    # scores are 7.8 MB apiece, and a second fresh array for the negation doubled the page faults
    precision = np.full((T, R, K, A, M), -1.0)
    recall = np.full((T, K, A, M), -1.0)
    scores = np.full((T, R, K, A, M), -1.0)
    rec_thrs = np.asarray(p.recThrs, dtype=np.float64)
    regular = ~gt.crowd
    in_range = (gt.area[:, None] >= lo[None, :]) & (gt.area[:, None] <= hi[None, :])  # (G, A)
    npig = np.zeros((K, A), dtype=np.int64)
    for a in range(A):
        npig[:, a] = np.bincount(gt.cat[regular & in_range[:, a]], minlength=K)
    scored = npig > 0  # (K, A); elsewhere pycocotools leaves -1
    need = _true_positives_needed(npig, rec_thrs)  # (K, A, R)
    by_cat = np.argsort(dets.cat, kind="stable")  # keeps (image, rank) order in a category
    for m, max_det in enumerate(p.maxDets):
        mine = by_cat[dets.rank[by_cat] < max_det]
        # per category, a stable sort on -score (lexsort is stable: ties keep (image, rank))
        picked = mine[np.lexsort((-dets.score[mine], dets.cat[mine]))]
        nd = picked.size
        cat = dets.cat[picked]
        start = np.searchsorted(cat, np.arange(K))
        end = np.searchsorted(cat, np.arange(K), side="right")
        has = end > start
        # categories with GT and no detection: recall, precision and scores 0
        empty = scored & ~has[:, None]
        kk, aa = np.nonzero(empty)
        recall[:, kk, aa, m] = 0
        precision[:, :, kk, aa, m] = 0.0
        scores[:, :, kk, aa, m] = 0.0
        if not nd:
            continue
        for k0, k1 in _category_blocks(start, end):
            cols = slice(int(start[k0]), int(end[k1 - 1]))
            out = _accumulate_block(
                picked[cols],
                start[k0:k1] - cols.start,
                end[k0:k1] - cols.start,
                matched,
                ignored,
                dets.score,
                npig[k0:k1],
                need[k0:k1],
                T,
            )
            kc, tt, aa, last, q, ss = out
            kc = kc + k0
            recall[tt, kc, aa, m] = last
            precision[tt, :, kc, aa, m] = q
            scores[tt, :, kc, aa, m] = ss
    return precision, recall, scores


#: Detections accumulated together (a category with more is a block of its own): many small
#: categories share the numpy calls, a large one gets the plain per-category arithmetic.
BLOCK_DETECTIONS = 20_000


def _category_blocks(start: np.ndarray, end: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive category ranges [k0, k1) holding about :data:`BLOCK_DETECTIONS` each."""
    blocks: list[tuple[int, int]] = []
    k0 = 0
    K = start.size
    for k in range(K):
        if k > k0 and end[k] - start[k0] > BLOCK_DETECTIONS:
            blocks.append((k0, k))
            k0 = k
    if K:
        blocks.append((k0, K))
    return blocks


def _accumulate_block(
    picked: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    matched: np.ndarray,
    ignored: np.ndarray,
    score: np.ndarray,
    npig: np.ndarray,
    need: np.ndarray,
    T: int,
) -> tuple[np.ndarray, ...]:
    """One block of categories (their detection lists side by side in ``picked``, category
    k's in ``start[k]:end[k]``): per (category, threshold, area range) with GT, the final
    recall and the precision and score at each recall threshold."""
    nd = picked.size
    K = npig.shape[0]
    has = end > start
    # only the area ranges with GT in this block: pycocotools skips the others
    areas = np.flatnonzero((npig > 0).any(axis=0))
    npig, need = npig[:, areas], need[:, areas]
    A = areas.size
    # rows (area range, threshold), columns the detections
    dtm = matched[picked][:, :, areas].transpose(2, 1, 0).reshape(A * T, nd)
    dtig = ignored[picked][:, :, areas].transpose(2, 1, 0).reshape(A * T, nd)
    tps = dtm & ~dtig
    fps = ~dtm & ~dtig
    tp_c = np.cumsum(tps, axis=1)
    fp_c = np.cumsum(fps, axis=1)
    del dtm, dtig, fps
    if K == 1:  # one list (a large category): no restarts to make
        tp_sum = tp_c.astype(dtype=float)
        fp_sum = fp_c.astype(dtype=float)
        row_npig = np.repeat(npig[0], T)[:, None]  # (A * T, 1)
    else:
        seg_of = np.repeat(np.arange(K), end - start)  # category of each column
        first_col = start[seg_of]
        tp_before = np.where(first_col > 0, tp_c[:, np.maximum(first_col - 1, 0)], 0)
        fp_before = np.where(first_col > 0, fp_c[:, np.maximum(first_col - 1, 0)], 0)
        tp_sum = (tp_c - tp_before).astype(dtype=float)
        fp_sum = (fp_c - fp_before).astype(dtype=float)
        del tp_before, fp_before
        row_npig = np.repeat(npig[seg_of].T, T, axis=0)  # (A * T, nd)
    del fp_c
    with np.errstate(divide="ignore", invalid="ignore"):  # npig 0: never read
        rc = tp_sum / row_npig
    fp_sum += tp_sum
    fp_sum += np.spacing(1)
    pr = tp_sum / fp_sum  # tp / (fp + tp + eps), added in pycocotools' order
    del fp_sum, tp_sum
    env = pr  # the running maximum from the right, in place, list by list
    for k in np.flatnonzero(has).tolist():
        s, e = int(start[k]), int(end[k])
        np.maximum.accumulate(env[:, s:e][:, ::-1], axis=1, out=env[:, s:e][:, ::-1])
    # the first column of a category's list reaching each recall threshold: that of its
    # need-th true positive (see _true_positives_needed), from the row's true positives
    row, col = np.nonzero(tps)
    row_first = np.searchsorted(row, np.arange(A * T))
    cats = np.flatnonzero(has)
    kc = np.repeat(cats, A * T)  # rows of every category with detections ...
    rr = np.tile(np.arange(A * T), cats.size)
    aa = rr // T
    keep = npig[kc, aa] > 0  # ... in an area range with GT (pycocotools skips the others)
    kc, rr, aa = kc[keep], rr[keep], aa[keep]
    c_need = need[kc, aa]  # (rows, R)
    s0 = start[kc]
    before = np.where(s0 > 0, tp_c[rr, np.maximum(s0 - 1, 0)], 0)
    count = tp_c[rr, end[kc] - 1] - before
    if row.size:
        pos = row_first[rr][:, None] + before[:, None] + c_need - 1
        reach = (c_need >= 1) & (c_need <= count[:, None])
        at = np.where(reach, col[np.clip(pos, 0, row.size - 1)], -1)
    else:
        at = np.full(c_need.shape, -1)
    at = np.where(c_need == 0, s0[:, None], at)
    inside = at >= 0
    safe = np.where(inside, at, 0)
    q = np.where(inside, env[rr[:, None], safe], 0.0)
    ss = np.where(inside, score[picked][safe], 0.0)
    last = rc[rr, end[kc] - 1]
    return kc, rr % T, areas[aa], last, q, ss


def _true_positives_needed(npig: np.ndarray, rec_thrs: np.ndarray) -> np.ndarray:
    """(K, A, R): the fewest true positives c whose recall ``c / npig`` reaches each recall
    threshold, by the same division pycocotools makes (``searchsorted(tp / npig, thr, 'left')``
    on a row is then the position of the c-th true positive). A guess from the product,
    corrected by the division itself, which is monotone in c."""
    n = np.maximum(npig, 1).astype(np.float64)[:, :, None]
    c = np.ceil(rec_thrs[None, None, :] * n)
    for _ in range(3):
        c = np.where((c >= 1) & ((c - 1) / n >= rec_thrs), c - 1, c)
        c = np.where(c / n < rec_thrs, c + 1, c)
    return c.astype(np.int64)


def _summarize(
    p: Any, precision: np.ndarray, recall: np.ndarray, scores: np.ndarray
) -> tuple[np.ndarray, str]:
    """pycocotools' own ``summarize`` on the arrays: the 12 stats and the printed text."""
    from pycocotools.cocoeval import COCOeval

    ev = COCOeval(iouType=p.iouType)
    ev.params = p
    ev.eval = {
        "params": p,
        "counts": [len(p.iouThrs), len(p.recThrs), len(p.catIds), len(p.areaRng), len(p.maxDets)],
        "precision": precision,
        "recall": recall,
        "scores": scores,
    }
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        ev.summarize()
    return np.asarray(ev.stats), buf.getvalue()
