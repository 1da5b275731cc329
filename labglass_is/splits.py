"""Group-aware, multi-label stratified splits and a leak audit.

Frames of one video (or one near-duplicate cluster, or one scene) are near-copies of each
other, so they must all land in the same split: the group is the unit of assignment and no
group ever straddles splits. Groups come from each image's provenance; for annotated frames
that carry none (the LabelMe tool and hand-made COCO files keep no video or frame), it is
joined from the frames manifest by file name (:func:`split_and_audit`'s ``manifest``), and
near-duplicate clusters can be computed from the pixels (:func:`cluster_from_images`). Grouping
by ``image`` (every image its own group) is allowed, with a warning: near-duplicate frames may
then land in different splits. Within that hard constraint the per-category instance counts are
brought as close to the ratios as possible:

1. iterative stratification (Sechidis et al., 2011) over groups: repeatedly take the category
   with the fewest unassigned instances (slender categories first, so the scarce and hardest
   classes get the freest choice), and give its largest unassigned group to the split that
   still wants most of that category;
2. a deterministic local search that moves single groups between splits while that lowers a
   squared relative deviation of every category's counts (slender ones weighted double) and
   of the image counts.

The report gives, per category and split, the count, the target and the deviation in
percentage points, and the same figures for a plain random assignment of the same groups, so
the gain of stratification is visible. The leak audit lists image pairs in different splits
whose perceptual hashes are within a threshold, plus any group found in two splits.
"""

from __future__ import annotations

import os
import random
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_text
from .dataset import Dataset, Image
from .errors import LabglassError

GROUP_KEYS = ("video", "cluster", "scene", "image")
#: pHash bits within which two images are one near-duplicate cluster (as ``labglass frames``)
CLUSTER_HAMMING = 8
IMAGE_GROUP_WARNING = (
    "grouping by image: near-duplicate frames (e.g. neighbouring frames of one video) may land "
    "in different splits and leak; group by video or cluster where the frames allow"
)
SPLIT_NAMES = {2: ("train", "test"), 3: ("train", "val", "test")}
SLENDER_WEIGHT = 2.0
IMAGE_WEIGHT = 0.5
_MAX_SWEEPS = 50
_MAX_SWAP_GROUPS = 400


# --------------------------------------------------------------------------- groups


def _key_of(img: Image, key: str) -> str | None:
    prov = img.provenance
    if key == "video":
        return None if prov.video_id is None else f"video:{prov.video_id}"
    if key == "cluster":
        return None if prov.cluster_id is None else f"cluster:{prov.cluster_id}"
    if key == "scene":
        return None if prov.scene_id is None else f"scene:{prov.scene_id}"
    if key == "image":
        return f"image:{img.id}"
    raise LabglassError(f"unknown group key {key!r}; use video, cluster, scene or image (or a+b)")


def parse_group_by(group_by: str) -> tuple[str, ...]:
    """``"video"``, ``"cluster"``, ``"scene"``, ``"image"`` or a ``+``-joined union such as
    ``video+cluster`` (images sharing any of the keys end up in one group)."""
    keys = tuple(k.strip() for k in group_by.split("+") if k.strip())
    if not keys or any(k not in GROUP_KEYS for k in keys):
        raise LabglassError(
            f"invalid --group-by {group_by!r}; use video, cluster, scene, image or a union like "
            "video+cluster"
        )
    return keys


def image_groups(ds: Dataset, group_by: str = "video") -> dict[int, str]:
    """Group id per image id. Every image needs the provenance field(s) named."""
    keys = parse_group_by(group_by)
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    per_image: dict[int, list[str]] = {}
    for img in ds.images:
        found = []
        for k in keys:
            v = _key_of(img, k)
            if v is None:
                field_name = {"video": "video_id", "cluster": "cluster_id", "scene": "scene_id"}[k]
                raise LabglassError(
                    f"has no provenance {field_name}, so it cannot be grouped by {k} (join it "
                    "from the frames with --manifest frames/manifest.jsonl, or group by "
                    "cluster, which is computed from the images when missing)",
                    record=f"image {img.id} ({img.file_name})",
                )
            found.append(v)
        per_image[img.id] = found
        for v in found[1:]:
            a, b = find(found[0]), find(v)
            if a != b:
                parent[max(a, b)] = min(a, b)
        find(found[0])
    return {iid: find(vals[0]) for iid, vals in per_image.items()}


# --------------------------------------------------------------------------- report types


@dataclass
class CategoryBalance:
    """One category's instances per split; ``deviation_pp`` = (share - ratio) x 100."""

    id: int
    name: str
    slender: bool
    total: int
    counts: dict[str, int]
    targets: dict[str, float]
    deviation_pp: dict[str, float]
    random_deviation_pp: dict[str, float]

    @property
    def max_abs_deviation_pp(self) -> float:
        return max((abs(v) for v in self.deviation_pp.values()), default=0.0)


@dataclass
class Leak:
    """Two images in different splits that should not be: ``kind`` is ``near_duplicate``
    (pHash within the threshold; ``distance`` in bits), ``group`` (the same group id in two
    splits) or ``same_file`` (one file listed in two splits)."""

    kind: str
    split_a: str
    image_a: int
    file_a: str
    split_b: str
    image_b: int
    file_b: str
    distance: int | None = None
    detail: str = ""


@dataclass
class SplitReport:
    ratios: dict[str, float]
    group_by: str
    seed: int
    images: dict[str, int]
    instances: dict[str, int]
    groups: dict[str, int]
    categories: list[CategoryBalance]
    max_abs_deviation_pp: float
    mean_abs_deviation_pp: float
    slender_max_abs_deviation_pp: float
    random_max_abs_deviation_pp: float
    random_mean_abs_deviation_pp: float
    image_deviation_pp: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    leaks: list[Leak] = field(default_factory=list)
    audit: dict[str, Any] = field(default_factory=dict)
    #: where the groups' provenance came from when it was not in the dataset: the manifest join
    #: (images matched by file name) and how many images got clusters computed from pixels
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for c, cat in zip(d["categories"], self.categories):
            c["max_abs_deviation_pp"] = round(cat.max_abs_deviation_pp, 3)
        return d


@dataclass
class SplitResult:
    """The split datasets (``train``/``val``/``test``), the split of every image and group."""

    splits: dict[str, Dataset]
    assignment: dict[int, str]
    group_of: dict[int, str]
    group_split: dict[str, str]
    report: SplitReport


# --------------------------------------------------------------------------- algorithm


def _counts_matrix(
    ds: Dataset, groups: list[str], group_of: dict[int, str]
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    cat_ids = ds.taxonomy.ids
    col = {cid: k for k, cid in enumerate(cat_ids)}
    row = {g: k for k, g in enumerate(groups)}
    counts = np.zeros((len(groups), len(cat_ids)), dtype=np.int64)
    images = np.zeros(len(groups), dtype=np.int64)
    for img in ds.images:
        r = row[group_of[img.id]]
        images[r] += 1
        for inst in img.instances:
            if inst.iscrowd or inst.ignore:
                continue
            if inst.category_id in col:
                counts[r, col[inst.category_id]] += 1
    return counts, images, cat_ids


def _stratify(
    counts: np.ndarray,
    images: np.ndarray,
    ratios: np.ndarray,
    slender: np.ndarray,
    rng: random.Random,
) -> np.ndarray:
    n_groups, n_cats = counts.shape
    active = np.flatnonzero(ratios > 0)
    demand = ratios[:, None] * counts.sum(axis=0)[None, :]
    image_demand = ratios * images.sum()
    assign = np.full(n_groups, -1, dtype=np.int64)
    tiebreak = [rng.random() for _ in range(n_groups)]
    split_tiebreak = [rng.random() for _ in range(len(ratios))]
    remaining = counts.sum(axis=0).astype(np.int64)
    unassigned = np.ones(n_groups, dtype=bool)

    def choose_split(cat: int | None) -> int:
        def key(s: int) -> tuple[float, float, float]:
            if cat is None:  # no instances: the split missing most images
                return (image_demand[s], 0.0, split_tiebreak[s])
            return (demand[s, cat], image_demand[s] / max(ratios[s], 1e-12), split_tiebreak[s])

        return max(active.tolist(), key=key)

    while True:
        live = np.flatnonzero(remaining > 0)
        if live.size == 0:
            break
        # Slender first, then the rarest category (ties: taxonomy order).
        cat = int(min(live.tolist(), key=lambda c: (not slender[c], remaining[c], c)))
        holders = np.flatnonzero(unassigned & (counts[:, cat] > 0))
        g = int(max(holders.tolist(), key=lambda k: (counts[k, cat], tiebreak[k])))
        s = choose_split(cat)
        assign[g] = s
        unassigned[g] = False
        demand[s] -= counts[g]
        image_demand[s] -= images[g]
        remaining -= counts[g]
    # Groups without instances (background frames) fill the image quotas.
    for g in sorted(np.flatnonzero(unassigned).tolist(), key=lambda k: (-images[k], tiebreak[k])):
        s = choose_split(None)
        assign[g] = s
        image_demand[s] -= images[g]
    return assign


def _local_search(
    assign: np.ndarray,
    counts: np.ndarray,
    images: np.ndarray,
    ratios: np.ndarray,
    slender: np.ndarray,
    rng: random.Random,
) -> np.ndarray:
    """Move single groups between splits while the weighted squared deviation drops.

    The objective is sum over splits s and categories c of w_c (n_sc - r_s N_c)^2 / N_c plus
    the same for image counts (weight ``IMAGE_WEIGHT``); w_c is ``SLENDER_WEIGHT`` for slender
    categories. A move only changes the two rows involved, so each trial costs O(categories).
    """
    assign = assign.copy()
    n_splits = len(ratios)
    active = np.flatnonzero(ratios > 0).tolist()
    totals = counts.sum(axis=0).astype(np.float64)
    weights = np.where(slender, SLENDER_WEIGHT, 1.0) / np.maximum(totals, 1.0)
    n_images = float(max(images.sum(), 1))
    target = ratios[:, None] * totals[None, :]
    img_target = ratios * n_images
    per_split = np.zeros((n_splits, counts.shape[1]))
    img_split = np.zeros(n_splits)
    for g, s in enumerate(assign):
        per_split[s] += counts[g]
        img_split[s] += images[g]

    def row_cost(s: int, row: np.ndarray, n_img: float) -> float:
        cat = float((((row - target[s]) ** 2) * weights).sum())
        return cat + IMAGE_WEIGHT * (n_img - img_target[s]) ** 2 / n_images

    cost = [row_cost(s, per_split[s], img_split[s]) for s in range(n_splits)]
    order = list(range(len(assign)))
    for _ in range(_MAX_SWEEPS):
        rng.shuffle(order)
        improved = False
        for g in order:
            src = int(assign[g])
            # Never empty a split that has a ratio (a split with no images is useless).
            if images[g] > 0 and img_split[src] - images[g] <= 0:
                continue
            best: tuple[float, int, float, float] | None = None
            src_new = row_cost(src, per_split[src] - counts[g], img_split[src] - images[g])
            for dst in active:
                if dst == src:
                    continue
                dst_new = row_cost(dst, per_split[dst] + counts[g], img_split[dst] + images[g])
                delta = src_new + dst_new - cost[src] - cost[dst]
                if delta < -1e-12 and (best is None or delta < best[0]):
                    best = (delta, dst, src_new, dst_new)
            if best is not None:
                _, dst, src_new, dst_new = best
                per_split[src] -= counts[g]
                per_split[dst] += counts[g]
                img_split[src] -= images[g]
                img_split[dst] += images[g]
                cost[src], cost[dst] = src_new, dst_new
                assign[g] = dst
                improved = True
        if not improved and not _swap_pass(
            assign, counts, images, per_split, img_split, cost, row_cost, order
        ):
            break
    return assign


def _swap_pass(
    assign: np.ndarray,
    counts: np.ndarray,
    images: np.ndarray,
    per_split: np.ndarray,
    img_split: np.ndarray,
    cost: list[float],
    row_cost: Callable[[int, np.ndarray, float], float],
    order: list[int],
) -> bool:
    """Exchange two groups of different splits where that lowers the objective (single moves
    cannot, e.g., when a split's only group is the wrong size). Quadratic, so only for up to
    ``_MAX_SWAP_GROUPS`` groups. Updates the arrays in place; True if anything changed."""
    if len(assign) > _MAX_SWAP_GROUPS:
        return False
    changed = False
    for g in order:
        for h in order:
            a, b = int(assign[g]), int(assign[h])
            if a >= b:  # each unordered pair of splits once; same split: nothing to swap
                continue
            diff = counts[g] - counts[h]
            dimg = images[g] - images[h]
            a_new = row_cost(a, per_split[a] - diff, img_split[a] - dimg)
            b_new = row_cost(b, per_split[b] + diff, img_split[b] + dimg)
            if a_new + b_new < cost[a] + cost[b] - 1e-12:
                per_split[a] -= diff
                per_split[b] += diff
                img_split[a] -= dimg
                img_split[b] += dimg
                cost[a], cost[b] = a_new, b_new
                assign[g], assign[h] = b, a
                changed = True
    return changed


def _fill_empty_splits(
    assign: np.ndarray,
    counts: np.ndarray,
    images: np.ndarray,
    ratios: np.ndarray,
    slender: np.ndarray,
) -> np.ndarray:
    """Give every split with a ratio at least one group when there are enough groups: move the
    group whose move costs least (in the local-search objective) from a split that has several.
    """
    assign = assign.copy()
    totals = counts.sum(axis=0).astype(np.float64)
    weights = np.where(slender, SLENDER_WEIGHT, 1.0) / np.maximum(totals, 1.0)
    n_images = float(max(images.sum(), 1))

    def objective(a: np.ndarray) -> float:
        per = np.zeros((len(ratios), counts.shape[1]))
        img = np.zeros(len(ratios))
        np.add.at(per, a, counts)
        np.add.at(img, a, images)
        cat = (((per - ratios[:, None] * totals[None, :]) ** 2) * weights[None, :]).sum()
        return float(cat + IMAGE_WEIGHT * ((img - ratios * n_images) ** 2).sum() / n_images)

    active = np.flatnonzero(ratios > 0).tolist()
    while True:
        sizes = np.bincount(assign, minlength=len(ratios))
        empty = [s for s in active if sizes[s] == 0]
        donors = [g for g in range(len(assign)) if sizes[assign[g]] > 1]
        if not empty or not donors:
            return assign
        dst = empty[0]
        trials = []
        for g in donors:
            trial = assign.copy()
            trial[g] = dst
            trials.append((objective(trial), g))
        assign[min(trials)[1]] = dst


def _random_assignment(images: np.ndarray, ratios: np.ndarray, rng: random.Random) -> np.ndarray:
    """The naive baseline: shuffle the groups, cut the sequence at the image-count ratios."""
    order = list(range(len(images)))
    rng.shuffle(order)
    cuts = np.cumsum(ratios) * images.sum()
    assign = np.zeros(len(images), dtype=np.int64)
    done = 0
    for g in order:
        centre = done + images[g] / 2
        assign[g] = int(min(np.searchsorted(cuts, centre, side="right"), len(ratios) - 1))
        done += images[g]
    return assign


def _normalise_ratios(ratios: Sequence[float]) -> np.ndarray:
    r = np.asarray([float(x) for x in ratios], dtype=np.float64)
    if len(r) not in SPLIT_NAMES:
        raise LabglassError(
            f"--ratios needs 2 (train test) or 3 (train val test) values, got {len(r)}"
        )
    if np.any(~np.isfinite(r)) or np.any(r < 0) or r.sum() <= 0:
        raise LabglassError(f"--ratios must be non-negative with a positive sum, got {list(r)}")
    if abs(r.sum() - 1.0) > 0.01:
        raise LabglassError(f"--ratios must sum to 1, got {r.sum():g}")
    return r / r.sum()


def _deviation(per_split: np.ndarray, totals: np.ndarray, ratios: np.ndarray) -> np.ndarray:
    share = per_split / np.maximum(totals, 1)[None, :]
    return np.where(totals[None, :] > 0, (share - ratios[:, None]) * 100.0, 0.0)


def split_dataset(
    ds: Dataset,
    ratios: Sequence[float] = (0.7, 0.1, 0.2),
    group_by: str = "video",
    seed: int = 0,
) -> SplitResult:
    """Split ``ds`` into train/val/test (or train/test) with no group straddling splits.

    Groups come from each image's provenance (``video_id``, ``cluster_id``, ``scene_id``; see
    :func:`parse_group_by`). The same inputs and seed always give the same split.
    """
    r = _normalise_ratios(ratios)
    names = SPLIT_NAMES[len(r)]
    if not ds.images:
        raise LabglassError("the dataset has no images to split")
    group_of = image_groups(ds, group_by)
    groups = sorted(set(group_of.values()))
    counts, images, cat_ids = _counts_matrix(ds, groups, group_of)
    slender = _slender_mask(ds, cat_ids)

    assign = _stratify(counts, images, r, slender, random.Random(seed))
    assign = _local_search(assign, counts, images, r, slender, random.Random(seed + 1))
    assign = _fill_empty_splits(assign, counts, images, r, slender)
    baseline = _random_assignment(images, r, random.Random(seed))

    group_split = {g: names[int(s)] for g, s in zip(groups, assign)}
    assignment = {img.id: group_split[group_of[img.id]] for img in ds.images}
    splits = {}
    for name in names:
        sub = ds.subset({iid for iid, s in assignment.items() if s == name})
        sub.info = {
            **ds.info,
            "labglass_split": name,
            "labglass_group_by": group_by,
            "labglass_seed": seed,
        }
        splits[name] = sub

    report = _make_report(
        ds, names, r, group_by, seed, counts, images, assign, baseline, cat_ids, slender
    )
    if "image" in parse_group_by(group_by):
        report.warnings.insert(0, IMAGE_GROUP_WARNING)
    return SplitResult(splits, assignment, group_of, group_split, report)


def _slender_mask(ds: Dataset, cat_ids: list[int]) -> np.ndarray:
    """Which categories are slender: the dataset's own flags, else (a COCO file stores none)
    the project taxonomy's, matched by name as the evaluator matches them."""
    from .taxonomy import slender_names

    own = ds.taxonomy.slender_ids()
    by_name = slender_names()
    return np.array(
        [cid in own or ds.taxonomy.by_id(cid).name in by_name for cid in cat_ids], dtype=bool
    )


def _unspreadable_categories(
    ds: Dataset,
    names: Sequence[str],
    r: np.ndarray,
    group_by: str,
    counts: np.ndarray,
    cat_ids: list[int],
    slender: np.ndarray,
) -> list[str]:
    """Categories found in fewer groups than there are splits: no split that keeps groups
    whole can put them in every split, however it balances (slender ones named first, as the
    metric that needs them most cannot be measured on a split without them)."""
    n_splits = int((r > 0).sum())
    out = []
    order = sorted(range(len(cat_ids)), key=lambda k: (not slender[k], cat_ids[k]))
    for k in order:
        total = int(counts[:, k].sum())
        n_groups = int((counts[:, k] > 0).sum())
        if total and n_groups < n_splits:
            name = ds.taxonomy.by_id(cat_ids[k]).name
            tag = " (slender)" if slender[k] else ""
            out.append(
                f"{name}{tag}: all {total} instances are in {n_groups} {group_by} group(s), "
                f"fewer than the {n_splits} splits; it cannot reach every split (add "
                f"{group_by}s that contain it)"
            )
    return out


def _make_report(
    ds: Dataset,
    names: Sequence[str],
    r: np.ndarray,
    group_by: str,
    seed: int,
    counts: np.ndarray,
    images: np.ndarray,
    assign: np.ndarray,
    baseline: np.ndarray,
    cat_ids: list[int],
    slender: np.ndarray,
) -> SplitReport:
    n_s = len(names)
    per_split = np.zeros((n_s, counts.shape[1]), dtype=np.int64)
    rand_split = np.zeros_like(per_split)
    img_split = np.zeros(n_s, dtype=np.int64)
    grp_split = np.zeros(n_s, dtype=np.int64)
    for g in range(len(assign)):
        per_split[assign[g]] += counts[g]
        rand_split[baseline[g]] += counts[g]
        img_split[assign[g]] += images[g]
        grp_split[assign[g]] += 1
    totals = counts.sum(axis=0)
    dev = _deviation(per_split, totals, r)
    rdev = _deviation(rand_split, totals, r)
    present = totals > 0
    cats = []
    for k, cid in enumerate(cat_ids):
        cat = ds.taxonomy.by_id(cid)
        cats.append(
            CategoryBalance(
                id=cid,
                name=cat.name,
                slender=bool(slender[k]),
                total=int(totals[k]),
                counts={n: int(per_split[s, k]) for s, n in enumerate(names)},
                targets={n: round(float(r[s] * totals[k]), 2) for s, n in enumerate(names)},
                deviation_pp={n: round(float(dev[s, k]), 3) for s, n in enumerate(names)},
                random_deviation_pp={n: round(float(rdev[s, k]), 3) for s, n in enumerate(names)},
            )
        )

    def agg(d: np.ndarray, mask: np.ndarray, how: str) -> float:
        vals = np.abs(d[:, mask])
        if vals.size == 0:
            return 0.0
        return round(float(vals.max() if how == "max" else vals.mean()), 3)

    warnings = []
    for s, n in enumerate(names):
        if r[s] > 0 and img_split[s] == 0:
            warnings.append(f"split {n} is empty: only {len(assign)} group(s) to distribute")
    warnings += _unspreadable_categories(ds, names, r, group_by, counts, cat_ids, slender)
    n_img = max(int(images.sum()), 1)
    return SplitReport(
        ratios={n: round(float(r[s]), 6) for s, n in enumerate(names)},
        group_by=group_by,
        seed=seed,
        images={n: int(img_split[s]) for s, n in enumerate(names)},
        instances={n: int(per_split[s].sum()) for s, n in enumerate(names)},
        groups={n: int(grp_split[s]) for s, n in enumerate(names)},
        categories=cats,
        max_abs_deviation_pp=agg(dev, present, "max"),
        mean_abs_deviation_pp=agg(dev, present, "mean"),
        slender_max_abs_deviation_pp=agg(dev, present & slender, "max"),
        random_max_abs_deviation_pp=agg(rdev, present, "max"),
        random_mean_abs_deviation_pp=agg(rdev, present, "mean"),
        image_deviation_pp={
            n: round(float((img_split[s] / n_img - r[s]) * 100), 3) for s, n in enumerate(names)
        },
        warnings=warnings,
    )


# --------------------------------------------------------------------------- leak audit


def _image_hash(root: Path, file_name: str, record: str) -> int:
    import cv2

    from . import imagehash
    from .io.image_files import read_image_cv2, resolve_image_path

    # inside the root (unless the command allows otherwise), an image, within the size limits:
    # checked before OpenCV allocates anything for it
    path = resolve_image_path(root, file_name, record=record)
    if not path.is_file():
        raise LabglassError(
            "image not found (pass --images with the image root)", path=path, record=record
        )
    st = path.stat()
    # clustering from pixels and the leak audit hash the same images in one run: decode each
    # file once (keyed by its size and mtime, so an image changed in between is hashed again)
    key = (os.path.realpath(path), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        gray = read_image_cv2(path, cv2.IMREAD_GRAYSCALE, record=record)
        if gray is None:
            raise LabglassError("not a readable image", path=path, record=record)
        _HASHES[key] = imagehash.phash(imagehash.analysis_image(gray))
    return _HASHES[key]


#: pHash of every image file hashed in this process: (real path, size, mtime) -> hash
_HASHES: dict[tuple[str, int, int], int] = {}


def cluster_from_images(
    ds: Dataset, images_root: str | Path, max_hamming: int = CLUSTER_HAMMING
) -> int:
    """Give every image without a cluster id the near-duplicate cluster of its pixels.

    The clusters are those of ``labglass frames``: pHash on the same analysis image, images
    within ``max_hamming`` bits linked transitively. New ids start after the largest id already
    present, so clusters joined from a manifest keep theirs. Returns how many images got one.
    """
    from .frames.dedup import cluster_ids

    todo = [img for img in ds.images if img.provenance.cluster_id is None]
    if not todo:
        return 0
    root = Path(images_root)
    hashes = np.array(
        [_image_hash(root, im.file_name, f"image {im.id} ({im.file_name})") for im in todo],
        dtype=np.uint64,
    )
    known = [
        img.provenance.cluster_id for img in ds.images if img.provenance.cluster_id is not None
    ]
    first = max(known, default=-1) + 1
    for img, c in zip(todo, cluster_ids(hashes, max_hamming).tolist()):
        img.provenance.cluster_id = first + int(c)
    return len(todo)


def audit_leaks(
    splits: dict[str, Dataset],
    images_dir: str | Path | None,
    threshold: int = 6,
    *,
    group_by: str | None = None,
) -> list[Leak]:
    """Pairs of images in different splits that leak: pHash within ``threshold`` bits
    (needs ``images_dir``, the root ``file_name`` is relative to; None skips this check), the
    same ``file_name`` in two splits, and, with ``group_by``, a group present in two splits."""
    if not 0 <= threshold <= 64:
        raise LabglassError(f"leak threshold must be 0..64 bits, got {threshold}")
    names = list(splits)
    leaks: list[Leak] = []
    where: dict[str, tuple[str, Image]] = {}
    for name in names:
        for img in splits[name].images:
            prev = where.get(img.file_name)
            if prev is not None and prev[0] != name:
                leaks.append(
                    Leak(
                        "same_file",
                        prev[0],
                        prev[1].id,
                        prev[1].file_name,
                        name,
                        img.id,
                        img.file_name,
                        0,
                        "one file in two splits",
                    )
                )
            else:
                where[img.file_name] = (name, img)
    if group_by is not None:
        seen: dict[str, tuple[str, Image]] = {}
        for name in names:
            for iid, g in image_groups(splits[name], group_by).items():
                img = splits[name].image_by_id()[iid]
                prev = seen.get(g)
                if prev is None:
                    seen[g] = (name, img)
                elif prev[0] != name:
                    leaks.append(
                        Leak(
                            "group",
                            prev[0],
                            prev[1].id,
                            prev[1].file_name,
                            name,
                            img.id,
                            img.file_name,
                            None,
                            f"group {g} in both",
                        )
                    )
                    seen[g] = (name, img)  # report each further split once per group
    if images_dir is not None:
        leaks.extend(_hash_leaks(splits, Path(images_dir), threshold))
    return leaks


def _hash_leaks(splits: dict[str, Dataset], root: Path, threshold: int) -> list[Leak]:
    from . import imagehash

    names = list(splits)
    hashes: dict[str, np.ndarray] = {}
    for name in names:
        hashes[name] = np.array(
            [
                _image_hash(root, img.file_name, f"split {name}, file_name {img.file_name}")
                for img in splits[name].images
            ],
            dtype=np.uint64,
        )
    out = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            ha, hb = hashes[names[a]], hashes[names[b]]
            if len(ha) == 0 or len(hb) == 0:
                continue
            for start in range(0, len(ha), 1024):
                dist = imagehash.hamming_matrix(ha[start : start + 1024], hb)
                for i, j in zip(*np.nonzero(dist <= threshold)):
                    ia = splits[names[a]].images[start + int(i)]
                    ib = splits[names[b]].images[int(j)]
                    out.append(
                        Leak(
                            "near_duplicate",
                            names[a],
                            ia.id,
                            ia.file_name,
                            names[b],
                            ib.id,
                            ib.file_name,
                            int(dist[i, j]),
                            f"pHash distance {int(dist[i, j])} <= {threshold}",
                        )
                    )
    return out


# --------------------------------------------------------------------------- writing


def split_report_markdown(report: SplitReport) -> str:
    """A short markdown summary: sizes, then per-category counts and deviations."""
    names = list(report.ratios)
    lines = [
        f"# Split report (group by {report.group_by}, seed {report.seed})",
        "",
        "| split | ratio | groups | images | instances | images dev (pp) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for n in names:
        lines.append(
            f"| {n} | {report.ratios[n]:.3f} | {report.groups[n]} | {report.images[n]}"
            f" | {report.instances[n]} | {report.image_deviation_pp[n]:+.2f} |"
        )
    lines += [
        "",
        f"Per-category deviation from the ratios: max {report.max_abs_deviation_pp:.2f} pp, "
        f"mean {report.mean_abs_deviation_pp:.2f} pp (slender max "
        f"{report.slender_max_abs_deviation_pp:.2f} pp); a random assignment of the same "
        f"groups: max {report.random_max_abs_deviation_pp:.2f} pp, mean "
        f"{report.random_mean_abs_deviation_pp:.2f} pp.",
        "",
        "| category | total | " + " | ".join(names) + " | max dev (pp) | random max dev (pp) |",
        "|---|---:|" + "---:|" * len(names) + "---:|---:|",
    ]
    for c in report.categories:
        if c.total == 0:
            continue
        cells = " | ".join(f"{c.counts[n]} ({c.deviation_pp[n]:+.1f})" for n in names)
        rmax = max(abs(v) for v in c.random_deviation_pp.values())
        tag = " (slender)" if c.slender else ""
        lines.append(
            f"| {c.name}{tag} | {c.total} | {cells} | {c.max_abs_deviation_pp:.2f} | {rmax:.2f} |"
        )
    if report.warnings:
        lines += ["", "Warnings:", *[f"- {w}" for w in report.warnings]]
    if report.audit:
        lines += ["", f"Leak audit: {report.audit.get('summary', '')}"]
        for leak in report.leaks[:20]:
            lines.append(
                f"- {leak.kind}: {leak.split_a}/{leak.file_a} ~ {leak.split_b}/"
                f"{leak.file_b} {leak.detail}"
            )
        if len(report.leaks) > 20:
            lines.append(f"- ... and {len(report.leaks) - 20} more (see split_report.json)")
    return "\n".join(lines) + "\n"


def write_split(
    result: SplitResult, out_dir: str | Path, *, overwrite: bool = False
) -> dict[str, Path]:
    """Write ``<split>.json`` COCO files, ``split_report.json`` and ``split_report.md``.

    Every file is serialised before the first is written, and the folder is built beside
    ``out_dir`` and renamed into place: a value JSON cannot hold, a full disk or a kill leaves
    no split half-written. A non-empty ``out_dir`` is refused unless ``overwrite`` (replaced
    whole)."""
    import json

    from .atomic import atomic_dir, check_folder_target
    from .io.coco import dataset_to_coco

    out = Path(out_dir)
    check_folder_target(out, overwrite=overwrite)
    texts: dict[str, tuple[str, str]] = {}
    parts: dict[str, Any] = {**result.splits, "report_json": result.report}
    for key, part in parts.items():
        name = "split_report.json" if key == "report_json" else f"{key}.json"
        try:
            doc = part.to_dict() if key == "report_json" else dataset_to_coco(part)
            # as write_coco and write_json would write them, byte for byte
            indent = 2 if key == "report_json" else None
            text = json.dumps(doc, indent=indent, ensure_ascii=False, allow_nan=False)
        except ValueError as exc:  # NaN or infinity: not JSON; nothing is written yet
            raise LabglassError(f"cannot write {name}: {exc}", path=out) from None
        texts[key] = (name, text + "\n")
    texts["report_md"] = ("split_report.md", split_report_markdown(result.report))
    with atomic_dir(out, overwrite=overwrite) as tmp:
        for name, text in texts.values():
            write_text(tmp / name, text)
    return {key: out / name for key, (name, _) in texts.items()}


def read_splits(split_dir: str | Path) -> dict[str, Dataset]:
    """The COCO split files of a folder written by :func:`write_split`."""
    from .io.coco import read_coco

    d = Path(split_dir)
    if not d.is_dir():
        raise LabglassError("split folder not found", path=d)
    found = {n: d / f"{n}.json" for n in ("train", "val", "test") if (d / f"{n}.json").is_file()}
    if len(found) < 2:
        raise LabglassError("expected at least two of train.json, val.json, test.json", path=d)
    return {n: read_coco(p) for n, p in found.items()}


def summarise_leaks(leaks: list[Leak]) -> str:
    if not leaks:
        return "no leaks found"
    kinds: dict[str, int] = {}
    for leak in leaks:
        kinds[leak.kind] = kinds.get(leak.kind, 0) + 1
    return f"{len(leaks)} leak(s): " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))


def read_split_source(path: str | Path) -> Dataset:
    """What ``labglass split`` splits: a COCO file, or the output of ``labglass frames`` (its
    folder or ``manifest.jsonl``), whose frames, not annotated yet, are split by group with
    balanced image counts."""
    from .frames import MANIFEST_NAME, dataset_from_manifest, read_manifest
    from .io.coco import read_coco

    p = Path(path)
    if p.is_dir() and (p / MANIFEST_NAME).is_file():
        p = p / MANIFEST_NAME
    if p.suffix == ".jsonl":
        return dataset_from_manifest(read_manifest(p))
    return read_coco(p)


def audit_images_root(
    explicit: str | Path | None, default: str | Path, sample: str | None
) -> tuple[Path | None, str]:
    """The image root for the perceptual-hash audit, and a warning when there is none.

    ``explicit`` (the user's ``--images``) must exist. Otherwise ``default`` is used when the
    first image ``sample`` is found under it; when it is not, the pHash part of the audit is
    skipped (None) and the returned text says why.
    """
    if explicit is not None:
        root = Path(explicit)
        if not root.is_dir():
            raise LabglassError("image folder not found", path=root)
        return root, ""
    base = Path(default)
    if sample is None or (base / sample).is_file():
        return base, ""
    return None, (
        f"images not found under {base} (first: {sample}); perceptual-hash audit skipped, "
        "pass --images"
    )


@dataclass
class SplitRun:
    """A written split and its leak audit: what ``labglass split`` and the demo produce."""

    result: SplitResult
    leaks: list[Leak]
    paths: dict[str, Path]
    warnings: list[str] = field(default_factory=list)
    audited: bool = True
    notes: list[str] = field(default_factory=list)


def split_and_audit(
    ds: Dataset,
    out_dir: str | Path,
    *,
    ratios: Sequence[float] = (0.7, 0.1, 0.2),
    group_by: str = "video",
    seed: int = 0,
    images: str | Path | None = None,
    default_images: str | Path = ".",
    threshold: int = 6,
    audit: bool = True,
    manifest: str | Path | None = None,
    cluster_hamming: int = CLUSTER_HAMMING,
    overwrite: bool = False,
) -> SplitRun:
    """Split ``ds``, audit the splits for leaks, and write split files with the audit in the
    report. ``images`` is the image root (else ``default_images`` when the images are there;
    without images the audit checks file names and groups only, and says so in ``warnings``).

    ``manifest`` (a ``labglass frames`` manifest) first gives the images the provenance of the
    frames of the same file name (:func:`~labglass_is.frames.join_manifest`, in place). Grouping
    by cluster when images have no cluster id computes their clusters from the pixels
    (:func:`cluster_from_images`, ``cluster_hamming`` bits), which needs the images.
    """
    from .frames.provenance import join_manifest

    provenance: dict[str, Any] = {}
    notes: list[str] = []
    if manifest is not None:
        joined = join_manifest(ds, manifest)
        provenance["manifest"] = joined.to_dict()
        notes.append(joined.summary())
    lacking = [img for img in ds.images if img.provenance.cluster_id is None]
    if "cluster" in parse_group_by(group_by) and lacking:
        root, _ = audit_images_root(images, default_images, lacking[0].file_name)
        if root is None:
            raise LabglassError(
                f"{len(lacking)} image(s) have no cluster id and their files are not under "
                f"{default_images} to compute clusters from: pass --images with the image "
                "root, or --manifest frames/manifest.jsonl",
                record=f"image {lacking[0].id} ({lacking[0].file_name})",
            )
        n = cluster_from_images(ds, root, cluster_hamming)
        provenance["clusters_computed"] = {"images": n, "max_hamming": cluster_hamming}
        notes.append(
            f"{n} image(s) had no cluster id: near-duplicate clusters computed from the images "
            f"(pHash within {cluster_hamming} bits)"
        )
    result = split_dataset(ds, ratios=ratios, group_by=group_by, seed=seed)
    result.report.provenance = provenance
    leaks: list[Leak] = []
    warnings: list[str] = []
    if audit:
        sample = ds.images[0].file_name if ds.images else None
        root, note = audit_images_root(images, default_images, sample)
        leaks = audit_leaks(result.splits, root, threshold, group_by=group_by)
        result.report.leaks = leaks
        result.report.audit = {
            "threshold_bits": threshold,
            "images_root": None if root is None else str(root),
            "summary": summarise_leaks(leaks) + (f" ({note})" if note else ""),
        }
        if note:
            warnings.append(note)
    paths = write_split(result, out_dir, overwrite=overwrite)
    return SplitRun(
        result=result, leaks=leaks, paths=paths, warnings=warnings, audited=audit, notes=notes
    )
