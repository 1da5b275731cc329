"""The global pass over the kept frames of all videos: near-duplicate removal and clusters.

Candidates are pairs within a pHash Hamming threshold (all pairs, computed in row chunks so
memory stays bounded); a pair is a duplicate only when SSIM on the small thumbnails confirms
it, because pHash alone merges frames that merely share a layout.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def remove_near_duplicates(
    hashes: np.ndarray,
    sharpness: np.ndarray,
    thumbs: list[np.ndarray],
    *,
    max_hamming: int,
    min_ssim: float,
) -> DuplicateDecision:
    """Keep a set in which no two items are duplicates (pHash close AND SSIM confirmed).

    Greedy in order of decreasing sharpness (ties: the earlier item), so the sharpest frame of
    every duplicate set survives; items are given in (video, frame) order, which makes the
    result deterministic.
    """
    n = len(hashes)
    neighbours: dict[int, list[int]] = {}
    for i, j, _ in pairs_within(hashes, max_hamming):
        neighbours.setdefault(i, []).append(j)
        neighbours.setdefault(j, []).append(i)
    order = sorted(range(n), key=lambda k: (-float(sharpness[k]), k))
    keep = np.zeros(n, dtype=bool)
    duplicate_of: dict[int, int] = {}
    ssim_of: dict[int, float] = {}
    for i in order:
        best: tuple[float, int] | None = None
        for j in neighbours.get(i, ()):
            if not keep[j]:
                continue
            s = analysis.ssim(thumbs[i], thumbs[j])
            if s >= min_ssim and (best is None or s > best[0]):
                best = (s, j)
        if best is None:
            keep[i] = True
        else:
            duplicate_of[i] = best[1]
            ssim_of[i] = round(best[0], 4)
    return DuplicateDecision(keep, duplicate_of, ssim_of)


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
