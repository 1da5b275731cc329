"""The dataset card: a markdown page of tables and matplotlib plots describing a dataset.

Numbers go in tables (so they can be diffed and quoted), distributions go in pictures. Every
per-instance measure is taken on the same pycocotools rasterisation the evaluator scores:

* area: mask pixel count;
* boundary length: total length of the mask's outer and hole contours (OpenCV, 8-connected
  pixel chains, diagonal steps count sqrt(2));
* elongation (the slenderness measure): sqrt(l1 / l2) of the eigenvalues of the mask's
  second-moment matrix, 1 for a disc, about L / W for a thin L x W bar; a glass rod is ~10+.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_json, write_text
from .dataset import Dataset
from .errors import LabglassError

CARD_NAME = "dataset_card.md"
STATS_NAME = "dataset_stats.json"
PLOTS_DIR = "plots"
# COCO's area bins (the evaluator's small / medium / large).
SMALL, MEDIUM = 32**2, 96**2


@dataclass
class InstanceMeasures:
    image_id: int
    category_id: int
    area: float
    boundary_px: float
    elongation: float


def measure_instance(mask: np.ndarray) -> tuple[float, float, float]:
    """(area, boundary length, elongation) of one binary mask; an empty mask is (0, 0, nan)."""
    import cv2

    mask = np.ascontiguousarray(mask, dtype=np.uint8)
    x0, y0, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return 0.0, 0.0, float("nan")
    crop = mask[y0 : y0 + h, x0 : x0 + w]
    # A one-pixel border so contours of masks touching the crop edge close properly.
    crop = cv2.copyMakeBorder(crop, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    contours, _ = cv2.findContours(crop, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    boundary = float(sum(cv2.arcLength(c, True) for c in contours))
    m = cv2.moments(crop, binaryImage=True)
    area = float(m["m00"])
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / max(m["m00"], 1.0)
    lo, hi = np.linalg.eigvalsh(cov)
    # A one-pixel-wide line has zero spread across it; a pixel has width 1, variance 1/12.
    elong = math.sqrt((hi + 1 / 12) / (max(lo, 0.0) + 1 / 12))
    return area, boundary, elong


def _as_splits(ds_or_splits: Dataset | dict[str, Dataset]) -> tuple[Dataset, dict[str, Dataset]]:
    if isinstance(ds_or_splits, Dataset):
        return ds_or_splits, {}
    if not isinstance(ds_or_splits, dict) or not ds_or_splits:
        raise LabglassError("expected a dataset or a non-empty {split: dataset} mapping")
    splits = dict(ds_or_splits)
    first = next(iter(splits.values()))
    images = []
    seen: set[int] = set()
    for name, sub in splits.items():
        if sub.taxonomy.ids != first.taxonomy.ids:
            raise LabglassError(f"split {name} has a different category list from the others")
        for img in sub.images:
            if img.id in seen:
                raise LabglassError(
                    f"image id {img.id} is in more than one split",
                    record=f"split {name}, {img.file_name}",
                )
            seen.add(img.id)
            images.append(img)
    return Dataset(images, first.taxonomy, dict(first.info)), splits


def compute_stats(ds_or_splits: Dataset | dict[str, Dataset]) -> dict[str, Any]:
    """Every number the card shows, as plain data (also written as ``dataset_stats.json``)."""
    ds, splits = _as_splits(ds_or_splits)
    tax = ds.taxonomy
    measures: list[InstanceMeasures] = []
    counts = ds.counts()  # every command's counts: a class-agnostic ignore region once
    box_only: Counter[int] = Counter()
    per_image: list[int] = []
    images_with: Counter[int] = Counter()
    co = np.zeros((len(tax), len(tax)), dtype=np.int64)
    col = {cid: k for k, cid in enumerate(tax.ids)}
    sizes: Counter[str] = Counter()
    for img in ds.images:
        sizes[f"{img.width}x{img.height}"] += 1
        n = 0
        present: set[int] = set()
        for inst in img.instances:
            if inst.iscrowd or inst.ignore:
                continue
            n += 1
            present.add(inst.category_id)
            if inst.box_only:  # an object without a mask: counted, not measured
                box_only[inst.category_id] += 1
                continue
            area, boundary, elong = measure_instance(inst.mask(img.height, img.width))
            measures.append(InstanceMeasures(img.id, inst.category_id, area, boundary, elong))
        per_image.append(n)
        images_with.update(present)
        idx = [col[c] for c in present if c in col]
        for a in idx:
            for b in idx:
                co[a, b] += 1

    def summary(values: list[float]) -> dict[str, float | None]:
        v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
        if v.size == 0:
            return {"n": 0, "mean": None, "median": None, "p10": None, "p90": None}
        return {
            "n": int(v.size),
            "mean": round(float(v.mean()), 3),
            "median": round(float(np.median(v)), 3),
            "p10": round(float(np.percentile(v, 10)), 3),
            "p90": round(float(np.percentile(v, 90)), 3),
        }

    categories = []
    for c in tax:
        ms = [m for m in measures if m.category_id == c.id]
        categories.append(
            {
                "id": c.id,
                "name": c.name,
                "slender": c.slender,
                "instances": len(ms) + box_only[c.id],
                "box_only_instances": box_only[c.id],
                "images": int(images_with[c.id]),
                "area": summary([m.area for m in ms]),
                "boundary_px": summary([m.boundary_px for m in ms]),
                "elongation": summary([m.elongation for m in ms]),
                "small": sum(m.area < SMALL for m in ms),
                "medium": sum(SMALL <= m.area < MEDIUM for m in ms),
                "large": sum(m.area >= MEDIUM for m in ms),
            }
        )
    split_counts = {}
    for name, sub in splits.items():
        split_counts[name] = {"images": len(sub.images), "instances": sub.instances_per_category()}
    prov = [img.provenance for img in ds.images]
    return {
        "images": len(ds.images),
        "instances": counts["instances"],
        "box_only_instances": counts["box_only"],
        "crowd_regions": counts["crowd_regions"],
        "ignore_regions": counts["ignore_regions"],
        "categories_present": sum(1 for c in categories if c["instances"]),
        "image_sizes": dict(sizes.most_common()),
        "instances_per_image": {
            **summary([float(x) for x in per_image]),
            "max": max(per_image, default=0),
            "histogram": {str(k): v for k, v in sorted(Counter(per_image).items())},
        },
        "area": summary([m.area for m in measures]),
        "boundary_px": summary([m.boundary_px for m in measures]),
        "elongation": summary([m.elongation for m in measures]),
        "categories": categories,
        "cooccurrence": {"names": tax.names, "matrix": co.tolist()},
        "splits": split_counts,
        "provenance": {
            "videos": len({p.video_id for p in prov if p.video_id is not None}),
            "scenes": len({p.scene_id for p in prov if p.scene_id is not None}),
            "clusters": len({p.cluster_id for p in prov if p.cluster_id is not None}),
        },
        "_measures": measures,
    }


# --------------------------------------------------------------------------- plots


def _horizontal(version: str) -> dict[str, Any]:
    major, minor = (int(p) for p in version.split(".")[:2])
    return {"orientation": "horizontal"} if (major, minor) >= (3, 10) else {"vert": False}


def _plots(stats: dict[str, Any], out: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    cats = [c for c in stats["categories"] if c["instances"]]
    names = [c["name"] for c in cats]
    files: dict[str, str] = {}

    def save(fig: Any, key: str) -> None:
        path = out / f"{key}.png"
        tmp = out / f".{key}.tmp.png"
        fig.savefig(tmp, dpi=100, metadata={"Software": None})
        plt.close(fig)
        tmp.replace(path)
        files[key] = f"{PLOTS_DIR}/{key}.png"

    if cats:
        y = np.arange(len(cats))
        fig, ax = plt.subplots(layout="constrained", figsize=(8, 0.32 * len(cats) + 1.2))
        ax.barh(y - 0.2, [c["instances"] for c in cats], 0.4, label="instances")
        ax.barh(y + 0.2, [c["images"] for c in cats], 0.4, label="images")
        ax.set_yticks(y, names)
        ax.invert_yaxis()
        ax.set_xlabel("count")
        ax.legend()
        ax.set_title("Instances and images per category")
        save(fig, "per_category")

    hist = stats["instances_per_image"]["histogram"]
    if hist:
        fig, ax = plt.subplots(layout="constrained", figsize=(6, 3.2))
        ax.bar([int(k) for k in hist], list(hist.values()))
        ax.set_xlabel("instances in the image")
        ax.set_ylabel("images")
        ax.set_title("Instances per image")
        save(fig, "instances_per_image")

    measures: list[InstanceMeasures] = stats["_measures"]
    if measures:
        fig, axes = plt.subplots(1, 2, layout="constrained", figsize=(10, 3.4))
        areas = np.array([m.area for m in measures if m.area > 0])
        bins = np.logspace(0, math.log10(max(areas.max(), 10)), 40)
        axes[0].hist(areas, bins=bins)
        axes[0].set_xscale("log")
        for edge, label in ((SMALL, "32²"), (MEDIUM, "96²")):
            axes[0].axvline(edge, color="k", ls="--", lw=0.8)
            axes[0].text(edge, axes[0].get_ylim()[1] * 0.9, label, ha="right", fontsize=8)
        axes[0].set_xlabel("mask area (px, log)")
        axes[0].set_ylabel("instances")
        axes[0].set_title("Mask area")
        axes[1].hist([m.boundary_px for m in measures], bins=40)
        axes[1].set_xlabel("boundary length (px)")
        axes[1].set_title("Boundary length")
        save(fig, "area_boundary")

        by_cat = [
            [
                m.elongation
                for m in measures
                if m.category_id == c["id"] and math.isfinite(m.elongation)
            ]
            for c in cats
        ]
        fig, ax = plt.subplots(layout="constrained", figsize=(8, 0.32 * len(cats) + 1.2))
        ax.boxplot(by_cat, showfliers=False, **_horizontal(matplotlib.__version__))
        ax.set_yticks(
            np.arange(1, len(cats) + 1),
            [n + (" *" if c["slender"] else "") for n, c in zip(names, cats)],
        )
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlabel("elongation sqrt(l1/l2) of the mask (1 = round; * = slender class)")
        ax.set_title("Slenderness per category")
        save(fig, "slenderness")

    co = np.array(stats["cooccurrence"]["matrix"])
    keep = [k for k, c in enumerate(stats["categories"]) if c["instances"]]
    if len(keep) > 1:
        sub = co[np.ix_(keep, keep)]
        fig, ax = plt.subplots(
            layout="constrained", figsize=(0.38 * len(keep) + 2.5, 0.38 * len(keep) + 2)
        )
        im = ax.imshow(sub, cmap="viridis")
        ax.set_xticks(range(len(keep)), names, rotation=90, fontsize=7)
        ax.set_yticks(range(len(keep)), names, fontsize=7)
        fig.colorbar(im, ax=ax, label="images with both")
        ax.set_title("Co-occurrence (diagonal: images with the category)")
        save(fig, "cooccurrence")

    if stats["splits"] and cats:
        split_names = list(stats["splits"])
        fig, ax = plt.subplots(layout="constrained", figsize=(8, 0.32 * len(cats) + 1.2))
        left = np.zeros(len(cats))
        for s in split_names:
            counts = np.array([stats["splits"][s]["instances"].get(n, 0) for n in names], float)
            share = counts / np.maximum([c["instances"] for c in cats], 1)
            ax.barh(np.arange(len(cats)), share, left=left, label=s)
            left += share
        ax.set_yticks(np.arange(len(cats)), names)
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_xlabel("share of the category's instances")
        ax.legend(loc="lower right")
        ax.set_title("Split balance")
        save(fig, "split_balance")
    return files


# --------------------------------------------------------------------------- markdown


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _spread(s: dict[str, Any], nd: int) -> str:
    if not s["n"]:
        return "-"
    return f"{_fmt(s['median'], nd)} ({_fmt(s['p10'], nd)}-{_fmt(s['p90'], nd)})"


def _sizes(sizes: dict[str, int], show: int = 5) -> str:
    items = list(sizes.items())
    text = ", ".join(f"{k} ({v})" for k, v in items[:show])
    if len(items) > show:
        text += f", and {len(items) - show} other sizes ({sum(v for _, v in items[show:])})"
    return text


def card_markdown(stats: dict[str, Any], plots: dict[str, str], title: str) -> str:
    lines = [f"# {title}", ""]
    ipi = stats["instances_per_image"]
    lines += [
        "| | |",
        "|---|---:|",
        f"| images | {stats['images']} |",
        f"| instances (crowd and ignore regions excluded) | {stats['instances']} |",
        f"| crowd regions / ignore regions | {stats['crowd_regions']} / "
        f"{stats['ignore_regions']} |",
        *(
            [
                f"| of the instances, box-only (no mask, not measured) | "
                f"{stats['box_only_instances']} |"
            ]
            if stats.get("box_only_instances")
            else []
        ),
        f"| categories with instances | {stats['categories_present']} |",
        f"| image sizes | {_sizes(stats['image_sizes'])} |",
        f"| instances per image: mean / median / max | {_fmt(ipi['mean'], 2)} / "
        f"{_fmt(ipi['median'])} / {ipi['max']} |",
        f"| videos / scenes / near-duplicate clusters | {stats['provenance']['videos']} / "
        f"{stats['provenance']['scenes']} / {stats['provenance']['clusters']} |",
        "",
    ]
    if "per_category" in plots:
        lines += [f"![per category]({plots['per_category']})", ""]
    lines += [
        "## Categories",
        "",
        "Area and boundary in pixels (median, 10th-90th percentile); elongation is "
        "sqrt(l1/l2) of the mask's second moments (1 = round); S/M/L are COCO's area bins.",
        "",
        "| id | category | images | instances | area median (p10-p90) | boundary median | "
        "elongation median (p10-p90) | S / M / L |",
        "|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for c in stats["categories"]:
        a, b, e = c["area"], c["boundary_px"], c["elongation"]
        name = c["name"] + (" (slender)" if c["slender"] else "")
        rng_a = _spread(a, 0)
        rng_e = _spread(e, 2)
        lines.append(
            f"| {c['id']} | {name} | {c['images']} | {c['instances']} | {rng_a} | "
            f"{_fmt(b['median'], 0)} | {rng_e} | {c['small']} / {c['medium']} / "
            f"{c['large']} |"
        )
    lines.append("")
    for key, caption in (
        ("instances_per_image", "Instances per image"),
        ("area_boundary", "Mask area and boundary length"),
        ("slenderness", "Slenderness per category"),
        ("cooccurrence", "Co-occurrence"),
    ):
        if key in plots:
            lines += [f"## {caption}", "", f"![{caption}]({plots[key]})", ""]
    co = np.array(stats["cooccurrence"]["matrix"])
    names = stats["cooccurrence"]["names"]
    pairs = [
        (int(co[i, j]), names[i], names[j])
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if co[i, j] > 0
    ]
    if pairs:
        lines += ["Most frequent pairs:", "", "| pair | images |", "|---|---:|"]
        for n, a, b in sorted(pairs, key=lambda t: (-t[0], t[1], t[2]))[:10]:
            lines.append(f"| {a} + {b} | {n} |")
        lines.append("")
    if stats["splits"]:
        split_names = list(stats["splits"])
        lines += [
            "## Split balance",
            "",
            "| category | " + " | ".join(split_names) + " |",
            "|---|" + "---:|" * len(split_names),
        ]
        lines.append(
            "| (images) | "
            + " | ".join(str(stats["splits"][s]["images"]) for s in split_names)
            + " |"
        )
        for c in stats["categories"]:
            if not c["instances"]:
                continue
            cells = []
            for s in split_names:
                n = stats["splits"][s]["instances"].get(c["name"], 0)
                cells.append(f"{n} ({100 * n / c['instances']:.0f}%)")
            lines.append(f"| {c['name']} | " + " | ".join(cells) + " |")
        lines.append("")
        if "split_balance" in plots:
            lines += [f"![split balance]({plots['split_balance']})", ""]
    return "\n".join(lines)


def write_dataset_card(
    ds_or_splits: Dataset | dict[str, Dataset],
    out_dir: str | Path,
    *,
    title: str = "Dataset card",
    overwrite: bool = False,
) -> Path:
    """Write ``dataset_card.md``, ``dataset_stats.json`` and ``plots/*.png`` into ``out_dir``;
    returns the card's path. Pass ``{split: dataset}`` to get the split-balance section.

    The folder is built beside ``out_dir`` and renamed into place when complete (no plots
    without a card after a full disk or a kill); a non-empty ``out_dir`` is refused unless
    ``overwrite``, which replaces it whole."""
    from .atomic import atomic_dir, check_folder_target

    out = Path(out_dir)
    check_folder_target(out, overwrite=overwrite)
    stats = compute_stats(ds_or_splits)
    with atomic_dir(out, overwrite=overwrite) as tmp:
        plots = _plots(stats, tmp / PLOTS_DIR)
        measures = stats.pop("_measures")
        del measures
        write_json(tmp / STATS_NAME, stats)
        write_text(tmp / CARD_NAME, card_markdown(stats, plots, title))
    return out / CARD_NAME
