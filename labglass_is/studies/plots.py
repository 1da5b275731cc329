"""Plots of the triangulation suite and the avoidance simulation (matplotlib, Agg, PNG)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..atomic import atomic_open

if TYPE_CHECKING:
    from .table3 import Table3Report


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def table3_plots(report: Table3Report, out_dir: Path) -> list[Path]:
    """Per-scene bars (mean/max, depth/lateral), error against pixel and pose noise, and
    error against baseline and number of views for the view-plan study."""
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 3.6))
    names = [n for n, _ in report.scene_rows]
    x = np.arange(len(names))
    w = 0.2
    vals = {
        "mean": [r.mean_mm for _, r in report.scene_rows],
        "max": [r.max_mm for _, r in report.scene_rows],
        "depth": [r.depth_mm for _, r in report.scene_rows],
        "lateral": [r.lateral_mm for _, r in report.scene_rows],
    }
    for k, (label, v) in enumerate(vals.items()):
        ax.bar(x + (k - 1.5) * w, v, w, label=label)
    ax.axhline(38.0, color="k", ls="--", lw=0.8, label="paper mean 38.0 mm")
    ax.set_xticks(x, names)
    ax.set_ylabel("centroid error (mm)")
    ax.set_title(f"Table III (synthetic), {report.main_plan}")
    ax.legend(fontsize=7, ncol=3)
    paths.append(_save(fig, out_dir / "table3_scenes.png"))

    by_study: dict[str, list] = defaultdict(list)
    for r in report.studies:
        by_study[r.study].append(r)

    for study, key, xlabel, fname in (
        ("pixel noise", "noise_px", "centroid noise σ (px)", "error_vs_pixel_noise.png"),
        (
            "pose noise",
            "pose_noise_mm",
            "pose noise σ (mm; deg = mm/10)",
            "error_vs_pose_noise.png",
        ),
    ):
        rows = by_study.get(study, [])
        if not rows:
            continue
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for plan in dict.fromkeys(r.plan for r in rows):
            pr = sorted((r for r in rows if r.plan == plan), key=lambda r: r.setting[key])
            ax.plot([r.setting[key] for r in pr], [r.summary.mean_mm for r in pr], "o-", label=plan)
        ax.axhline(5.0, color="g", ls=":", lw=1, label="5 mm")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean error (mm)")
        ax.legend(fontsize=7)
        paths.append(_save(fig, out_dir / fname))

    rows = by_study.get("view plan", [])
    if rows:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
        for centroid, marker in (("mask", "o"), ("true", "s")):
            # plans that lost objects (tracks split below N_min) would flatter the mean
            sel = [
                r
                for r in rows
                if r.setting["centroid"] == centroid and r.summary.localised == r.summary.n_objects
            ]
            axes[0].scatter(
                [r.baseline_m * 100 for r in sel],
                [max(r.summary.mean_mm, 1e-2) for r in sel],
                marker=marker,
                label=f"{centroid} centroid + 0.5 px",
            )
            for family in dict.fromkeys(r.plan.split(" (")[0] for r in sel):
                fr = sorted(
                    (r for r in sel if r.plan.split(" (")[0] == family), key=lambda r: r.n_views
                )
                if len(fr) > 1:
                    axes[1].plot(
                        [r.n_views for r in fr],
                        [max(r.summary.mean_mm, 1e-2) for r in fr],
                        marker=marker,
                        label=f"{family}, {centroid}",
                    )
        for ax in axes:
            ax.axhline(5.0, color="g", ls=":", lw=1)
            ax.set_yscale("log")
            ax.set_ylabel("mean error (mm)")
        axes[0].set_xscale("log")
        ticks = [3, 5, 10, 20, 50]
        axes[0].set_xticks(ticks, [str(t) for t in ticks])
        axes[0].minorticks_off()
        axes[0].set_xlabel("baseline: largest camera-centre distance (cm)")
        axes[0].set_title("plans that localised every object", fontsize=9)
        axes[1].set_xlabel("number of views")
        for ax, size in ((axes[0], 7), (axes[1], 6)):
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=size)
        paths.append(_save(fig, out_dir / "error_vs_view_plan.png"))
    return paths


def avoid_plots(summary: dict, trials: list[dict], out_dir: Path) -> list[Path]:
    """Success rate per difficulty and the top view of the first trial of each difficulty."""
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    levels = list(summary["per_level"])
    ax.bar(levels, [summary["per_level"][k]["success_rate"] * 100 for k in levels])
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.set_title("simulated Table IV")
    paths.append(_save(fig, out_dir / "avoid_success.png"))

    shown = {}
    for t in trials:
        shown.setdefault(t["level"], t)
    if shown:
        fig, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 3.8), squeeze=False)
        for ax, (level, t) in zip(axes[0], shown.items()):
            for lo, hi in t["true_aabbs"]:
                ax.add_patch(
                    plt.Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], color="0.6")
                )
            for b in t["boxes"]:
                lo = np.asarray(b["centre"]) - np.asarray(b["size"]) / 2
                ax.add_patch(
                    plt.Rectangle(
                        (lo[0], lo[1]), b["size"][0], b["size"][1], fill=False, ec="r", lw=1
                    )
                )
            path = np.asarray(t["executed_path"])
            if len(path):
                ax.plot(path[:, 0], path[:, 1], "b-", lw=1.2)
            ax.plot(*t["start"][:2], "go")
            ax.plot(*t["goal"][:2], "k*")
            ax.set_aspect("equal")
            ax.set_title(f"{level}: {'ok' if t['success'] else 'collision'}")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        paths.append(_save(fig, out_dir / "avoid_paths.png"))
    return paths
