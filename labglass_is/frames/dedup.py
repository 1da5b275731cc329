"""The global pass over the kept frames of all videos: near-duplicate removal and clusters.

Candidates are kept frames within a pHash Hamming threshold; a pair is a duplicate only when
SSIM on the small thumbnails confirms it, because pHash alone merges frames that merely share a
layout. A frame is compared with at most a bounded number of its candidates, the most alike
first, so that the pass stays linear on a still camera (docs/frames.md, "Near-duplicates").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from .. import imagehash
from . import analysis

_CHUNK = 1024


def pairs_within(hashes: np.ndarray, threshold: int) -> list[tuple[int, int, int]]:
    """All ``(i, j, distance)`` with ``i < j`` and Hamming distance <= ``threshold``."""
    h = np.ascontiguousarray(hashes, dtype=np.uint64)
    out: list[tuple[int, int, int]] = []
    for start in range(0, len(h), _CHUNK):
        block = imagehash.hamming_matrix(h[start : start + _CHUNK], h)
        rows, cols = np.nonzero(block <= threshold)
        for r, c in zip(rows.tolist(), cols.tolist()):
            i = start + r
            if c > i:
                out.append((i, c, int(block[r, c])))
    return out


@dataclass
class DuplicateDecision:
    keep: np.ndarray  # bool per item
    duplicate_of: dict[int, int]  # dropped item -> the kept item it duplicates
    ssim_of: dict[int, float]  # dropped item -> its SSIM with that kept item


# Kept neighbours are compared in rounds of this many, most alike first; the first round with a
# confirmed duplicate ends the search (see remove_near_duplicates).
_ROUND = 8

#: side of the block means that rank a frame's kept neighbours (``appearance``)
_LOOK_BLOCKS = (16, 12)


def appearance(thumbs: list[np.ndarray]) -> np.ndarray:
    """(N, 192) float32 block means of the SSIM thumbnails: what ranks the kept neighbours a
    frame is compared with. pHash only gates the candidates: on a still camera dozens of frames
    share one hash, and the one that repeats this frame is the one that looks most like it."""
    if not thumbs:
        return np.zeros((0, _LOOK_BLOCKS[0] * _LOOK_BLOCKS[1]), np.float32)
    return np.stack(
        [cv2.resize(t, _LOOK_BLOCKS, interpolation=cv2.INTER_AREA).reshape(-1) for t in thumbs]
    ).astype(np.float32)


@dataclass
class DedupCache:
    """What the comparisons of an item need, kept between passes over a growing list of items:
    a video's own pass runs again each time its held frames overflow, over every candidate so
    far. Only kept items' SSIM statistics stay (about 0.5 MB each); a dropped item's go."""

    stats: dict[int, analysis.SsimStats] = field(default_factory=dict)
    # pairs the screen confirmed without an exact value (it was not needed): (i, j) -> estimate
    screened: dict[tuple[int, int], float] = field(default_factory=dict)
    looks: np.ndarray = field(
        default_factory=lambda: np.zeros((0, _LOOK_BLOCKS[0] * _LOOK_BLOCKS[1]), np.float32)
    )

    def appearance(self, thumbs: list[np.ndarray]) -> np.ndarray:
        if len(self.looks) < len(thumbs):
            self.looks = np.concatenate([self.looks, appearance(thumbs[len(self.looks) :])])
        return self.looks[: len(thumbs)]


def _best_of_round(
    i: int,
    round_: list[int],
    stat: Callable[[int], analysis.SsimStats],
    known: dict[tuple[int, int], float | None],
    cache: DedupCache,
    min_ssim: float,
) -> tuple[float, int] | None:
    """The most similar confirmed duplicate of ``i`` among ``round_`` (ties: the first), by
    exact SSIM, or None.

    The float32 screen decides every pair it puts more than ``SCREEN_MARGIN`` from the
    threshold: below, the pair is no duplicate (``known`` stores None); above, it is one,
    which is what decides the kept set. The exact value is computed where the screen cannot
    decide, and for the confirmed pairs whose estimate is within two margins of the round's
    best estimate, which holds the exact maximum: the recorded SSIM and the neighbour chosen
    are the exact ones, at one or two exact values per dropped frame instead of one per
    confirmed pair.
    """
    margin = analysis.SCREEN_MARGIN
    exact: dict[int, float] = {}
    screened: dict[int, float] = {}
    for j in round_:
        key = (i, j) if i < j else (j, i)
        if key in known:
            v = known[key]
            if v is not None and v >= min_ssim:
                exact[j] = v
            continue
        if key in cache.screened:
            screened[j] = cache.screened[key]
            continue
        est = analysis.ssim_estimate(stat(i), stat(j))
        if est < min_ssim - margin:
            known[key] = None
        elif est >= min_ssim + margin:
            screened[j] = cache.screened[key] = est
        else:
            v = known[key] = analysis.ssim_of(stat(i), stat(j))
            if v >= min_ssim:
                exact[j] = v
    if screened:
        top = max(max(screened.values()), max(exact.values(), default=-2.0) - margin)
        for j, est in screened.items():
            if est >= top - 2 * margin:
                key = (i, j) if i < j else (j, i)
                exact[j] = known[key] = analysis.ssim_of(stat(i), stat(j))
                del cache.screened[key]
    best: tuple[float, int] | None = None
    for j in round_:  # visiting order, so that ties keep the first as before
        if j in exact and (best is None or exact[j] > best[0]):
            best = (exact[j], j)
    return best


def remove_near_duplicates(
    hashes: np.ndarray,
    sharpness: np.ndarray,
    thumbs: list[np.ndarray],
    *,
    max_hamming: int,
    min_ssim: float,
    neighbours: int = 0,
    known_ssim: dict[tuple[int, int], float | None] | None = None,
    cache: DedupCache | None = None,
    subset: Sequence[int] | None = None,
    on_keep: Callable[[int], None] | None = None,
) -> DuplicateDecision:
    """Keep a set in which no item duplicates one of its compared kept neighbours (pHash close
    AND SSIM confirmed).

    Greedy in order of decreasing sharpness (ties: the earlier item), so the sharpest frame of
    every duplicate set survives; items are given in (video, frame) order, which makes the
    result deterministic.

    An item's candidates are the kept items within ``max_hamming`` bits of pHash, visited most
    alike first (squared difference of :func:`appearance`, then pHash distance, then input
    order), in rounds of ``_ROUND``; the item is dropped against the most similar neighbour of
    the first round that confirms one. ``neighbours`` bounds how many candidates are compared
    (0: all of them, which makes the kept set free of any confirmed pair but costs one
    comparison per pair of kept frames: quadratic on a still camera, where every kept frame is
    a candidate of every other). docs/frames.md ("Near-duplicates") says what the bound
    changes. Each thumbnail's SSIM statistics are computed once.

    ``known_ssim`` maps ``(i, j)``, ``i < j``, to an SSIM already computed, or None for "below
    ``min_ssim``" (a video's own pass stored them in its part); every value computed here is
    added to it, so the caller can store them in turn. ``cache`` carries thumbnail statistics
    from one pass to the next over the same items (more appended).

    ``subset`` decides only those items (indices into the full arrays), as if the others did
    not exist; they come back neither kept nor dropped. A subset that holds every item within
    ``max_hamming`` of each of its items (a union of connected parts of the pHash graph)
    gets exactly the decisions of the pass over all items: an item is only ever compared
    with kept items that close to it.

    ``on_keep`` is told of each item as it is kept: an item once kept stays kept, so a caller
    can act on it (decode it again, write it) while the pass goes on.
    """
    n = len(hashes)
    h = np.ascontiguousarray(hashes, dtype=np.uint64)
    cache = DedupCache() if cache is None else cache
    look = cache.appearance(thumbs)
    items = range(n) if subset is None else [int(k) for k in subset]
    order = sorted(items, key=lambda k: (-float(sharpness[k]), k))
    keep = np.zeros(n, dtype=bool)
    kept: list[int] = []
    duplicate_of: dict[int, int] = {}
    ssim_of: dict[int, float] = {}
    stats = cache.stats
    known = {} if known_ssim is None else known_ssim

    def stat(k: int) -> analysis.SsimStats:
        if k not in stats:
            stats[k] = analysis.SsimStats(thumbs[k])
        return stats[k]

    for i in order:
        best: tuple[float, int] | None = None
        if kept:
            ks = np.asarray(kept)
            dist = imagehash.hamming_matrix(h[i : i + 1], h[ks])[0].astype(np.int64)
            close = np.flatnonzero(dist <= max_hamming)
            if len(close):
                diff = look[ks[close]] - look[i]
                alike = np.einsum("ij,ij->i", diff, diff)
                # most alike first, then pHash, then input order: deterministic
                close = close[np.lexsort((ks[close], dist[close], alike))]
                if neighbours:
                    close = close[:neighbours]
            for start in range(0, len(close), _ROUND):
                best = _best_of_round(
                    i, ks[close[start : start + _ROUND]].tolist(), stat, known, cache, min_ssim
                )
                if best is not None:
                    break
        if best is None:
            keep[i] = True
            kept.append(i)
            if on_keep is not None:
                on_keep(i)
        else:
            duplicate_of[i] = best[1]
            ssim_of[i] = round(best[0], 4)
            stats.pop(i, None)  # never compared again
    return DuplicateDecision(keep, duplicate_of, ssim_of)


def groups_apart(
    hashes: np.ndarray, bounds: Sequence[tuple[int, int]], max_hamming: int
) -> list[bool]:
    """For each group ``hashes[start:end]`` (``bounds`` in order, not overlapping): True when
    none of its items is within ``max_hamming`` bits of an item of another group. The pass over
    such a group's items alone decides them as the pass over every item does (``subset`` of
    :func:`remove_near_duplicates`), so a video's own decision stands in the global pass."""
    h = np.ascontiguousarray(hashes, dtype=np.uint64)
    starts = np.array([a for a, _ in bounds], dtype=np.int64)
    apart = [True] * len(bounds)
    rows = max(1, _CHUNK // 4)  # a block is rows x (items after the group) x 8 bytes
    for g, (a, b) in enumerate(bounds):
        later = h[b:]
        if b <= a or not len(later):
            continue
        for start in range(a, b, rows):
            hit = np.flatnonzero(
                (
                    imagehash.hamming_matrix(h[start : min(b, start + rows)], later) <= max_hamming
                ).any(axis=0)
            )
            if len(hit):
                apart[g] = False
                for other in np.unique(np.searchsorted(starts, hit + b, side="right") - 1):
                    apart[int(other)] = False
    return apart


def cluster_ids(hashes: np.ndarray, max_hamming: int) -> np.ndarray:
    """Connected components of the "within ``max_hamming`` bits" graph, numbered 0.. in order of
    each component's first item (so ids are stable for a given item order)."""
    n = len(hashes)
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for i, j, _ in pairs_within(hashes, max_hamming):
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    ids = np.empty(n, dtype=np.int64)
    numbering: dict[int, int] = {}
    for k in range(n):
        root = find(k)
        ids[k] = numbering.setdefault(root, len(numbering))
    return ids
