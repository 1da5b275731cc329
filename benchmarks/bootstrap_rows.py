"""Paired bootstrap over test images: are two leaderboard rows' mAP50 / mAP50:95 apart?

    python benchmarks/bootstrap_rows.py leaderboard/results/edge-yolo-full-n.json \
        leaderboard/results/edge-yolo-full-fast-n.json leaderboard/results/edge-yolo-baseline-n.json

COCOeval's per-image matching (``evaluateImg``, at every IoU threshold, maxDets 100) is run once
per row; each resample then re-accumulates precision/recall from the per-image arrays of the
drawn images (with multiplicity), exactly as ``COCOeval.accumulate`` does for the whole set. The
identity resample reproduces pycocotools' own numbers (checked at start). Images are drawn with
replacement, the same draw for every row (paired), so the interval of a difference is the
interval of that pair of models on this test set, not of two independent draws.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from labglass_is.metrics.coco_map import _mask_gt, _SparseCOCOeval, cocoeval_gt  # noqa: E402


def per_image_eval(gt_path: Path, results: list[dict]) -> tuple[list, list[int], np.ndarray]:
    """COCOeval's per-(category, image) match arrays at area 'all', and the recall thresholds."""
    gt = _mask_gt(cocoeval_gt(gt_path))
    with contextlib.redirect_stdout(io.StringIO()):
        dt = gt.loadRes([dict(r) for r in results])
        ev = _SparseCOCOeval(gt, dt, "segm")
        ev.evaluate()
    p = ev.params
    n_img, n_area = len(p.imgIds), len(p.areaRng)
    cells = [
        [ev.evalImgs[k * n_area * n_img + i] for i in range(n_img)] for k in range(len(p.catIds))
    ]
    return cells, list(p.imgIds), np.asarray(p.recThrs)


def ap_from_cells(cells: list, draw: np.ndarray, rec_thrs: np.ndarray) -> np.ndarray:
    """AP per IoU threshold (T,) over the drawn images, as COCOeval.accumulate + summarize."""
    per_cat = []
    for cat_cells in cells:
        es = [cat_cells[i] for i in draw if cat_cells[i] is not None]
        if not es:
            continue
        scores = np.concatenate([e["dtScores"][:100] for e in es])
        order = np.argsort(-scores, kind="mergesort")
        dtm = np.concatenate([e["dtMatches"][:, :100] for e in es], axis=1)[:, order]
        dtig = np.concatenate([e["dtIgnore"][:, :100] for e in es], axis=1)[:, order]
        gtig = np.concatenate([e["gtIgnore"] for e in es])
        npig = int(np.count_nonzero(gtig == 0))
        if npig == 0:
            continue  # no regular GT of this class in the draw: COCO leaves the class out
        tps = np.cumsum(np.logical_and(dtm, np.logical_not(dtig)), axis=1, dtype=float)
        fps = np.cumsum(np.logical_and(np.logical_not(dtm), np.logical_not(dtig)), axis=1)
        aps = np.zeros(dtm.shape[0])
        for t in range(dtm.shape[0]):
            tp, fp = tps[t], fps[t].astype(float)
            if tp.size == 0:
                continue
            rc = tp / npig
            pr = np.maximum.accumulate((tp / (fp + tp + np.spacing(1)))[::-1])[::-1]
            idx = np.searchsorted(rc, rec_thrs, side="left")
            q = np.where(idx < len(pr), pr[np.minimum(idx, len(pr) - 1)], 0.0)
            aps[t] = q.mean()
        per_cat.append(aps)
    return np.mean(per_cat, axis=0) if per_cat else np.full(10, np.nan)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", nargs="+", type=Path, help="leaderboard records (same test set)")
    ap.add_argument("--resamples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = []
    for rec_path in args.records:
        rec = json.loads(rec_path.read_text())
        gt = (rec_path.parent / rec["data"]["gt"]).resolve()
        preds = json.loads((rec_path.parent / rec["predictions"]["path"]).read_text())
        cells, img_ids, rec_thrs = per_image_eval(gt, preds)
        full = ap_from_cells(cells, np.arange(len(img_ids)), rec_thrs)
        stored = rec["headline"]
        # the identity draw must be pycocotools' own result, or nothing below means anything
        assert abs(100 * full[0] - stored["mAP50"]) < 1e-9, (rec_path, full[0], stored["mAP50"])
        assert abs(100 * full.mean() - stored["mAP50_95"]) < 1e-9, rec_path
        rows.append((rec["name"], cells, img_ids))
    n = len(rows[0][2])
    if any(r[2] != rows[0][2] for r in rows):
        raise SystemExit("the records are not scored on the same test images")
    rng = np.random.default_rng(args.seed)
    draws = rng.integers(0, n, size=(args.resamples, n))
    samples = np.array(
        [[ap_from_cells(c, d, rec_thrs) for d in draws] for _, c, _ in rows]
    )  # (rows, resamples, T)
    m50, m5095 = 100 * samples[:, :, 0], 100 * samples.mean(axis=2)
    print(f"paired bootstrap over {n} test images, {args.resamples} resamples, seed {args.seed}")
    print("| row | mAP50 | 95 % interval | mAP50:95 | 95 % interval |")
    print("|---|---:|---|---:|---|")
    for k, (name, cells, _) in enumerate(rows):
        full = 100 * ap_from_cells(cells, np.arange(n), rec_thrs)
        lo50, hi50 = np.nanpercentile(m50[k], [2.5, 97.5])
        lo, hi = np.nanpercentile(m5095[k], [2.5, 97.5])
        print(
            f"| {name} | {full[0]:.2f} | [{lo50:.2f}, {hi50:.2f}] | {full.mean():.2f} "
            f"| [{lo:.2f}, {hi:.2f}] |"
        )
    print("\n| difference (paired) | mAP50 | 95 % interval | mAP50:95 | 95 % interval |")
    print("|---|---:|---|---:|---|")
    for k in range(1, len(rows)):
        d50, d = m50[k] - m50[0], m5095[k] - m5095[0]
        full_k = 100 * ap_from_cells(rows[k][1], np.arange(n), rec_thrs)
        full_0 = 100 * ap_from_cells(rows[0][1], np.arange(n), rec_thrs)
        lo50, hi50 = np.nanpercentile(d50, [2.5, 97.5])
        lo, hi = np.nanpercentile(d, [2.5, 97.5])
        print(
            f"| {rows[k][0]} − {rows[0][0]} | {full_k[0] - full_0[0]:+.2f} | "
            f"[{lo50:+.2f}, {hi50:+.2f}] | {full_k.mean() - full_0.mean():+.2f} | "
            f"[{lo:+.2f}, {hi:+.2f}] |"
        )


if __name__ == "__main__":
    main()
