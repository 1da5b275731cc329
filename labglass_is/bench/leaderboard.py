"""``leaderboard/README.md`` and the Pareto plot, rendered from the records and the paper's rows.

Measured rows (``leaderboard/results/*.json``) and the paper's reported rows
(``leaderboard/reported_in_paper.yaml``) are two separate tables and never share one: they come
from different data (the real LabGlass-IS split vs this project's benchmark) and different
hardware. Both use the paper's Table I columns (BF, slender BF, mAP50, mAP75, mAP50:95, FPS, ms,
params), sorted by BF; every measured row states its hardware and the command that reproduces it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..atomic import write_json, write_text
from ..errors import LabglassError
from ..metrics.headline import LABELS, SCORE_KEYS, Headline
from .records import LoadedRecord, load_records

REPORTED_FILE = "reported_in_paper.yaml"
#: Columns of the paper's rows besides the scores (which carry the headline names).
REPORTED_EXTRA_COLUMNS = ("model", "note", "fps", "ms", "params_as_printed", "gflops")
PLOT_FILE = "pareto.png"
MISSING = "–"


@dataclass
class Row:
    """One leaderboard row (``headline`` in percent; ``ms`` end-to-end median)."""

    name: str
    headline: Headline
    fps: float | None
    ms: float | None
    ms_iqr: float | None
    params_m: float | None
    gflops: float | None
    hardware: str
    data: str
    command: str = ""
    source: str = ""
    note: str = ""
    training: str = ""  # how the training ended, in one line (records that carry one)
    # set when no prediction reaches the score threshold: its zeros measure the budget, not
    # the model's boundary or mask quality
    nothing: str = ""


def training_line(t: Mapping[str, Any] | None) -> str:
    """How a record's training ended: stop reason, epochs or iterations done, seconds, the
    load it ran under (the campaign's records; docs/benchmark_track.md)."""
    if not t or not t.get("stop_reason"):
        return ""
    parts = [f"stopped: {t['stop_reason']}"]
    if t.get("epochs_completed") is not None:
        planned = t.get("epochs_planned")
        parts.append(
            f"{t['epochs_completed']}" + (f"/{planned}" if planned is not None else "") + " epochs"
        )
    elif t.get("iterations") is not None:
        parts.append(f"{t['iterations']} iterations")
    if t.get("elapsed_s") is not None:
        val = t.get("val_s")
        parts.append(
            f"{float(t['elapsed_s']) - float(val or 0):.0f} s training"
            + (f" + {float(val):.0f} s validation" if val else "")
        )
    if t.get("core_s") is not None:
        parts.append(f"{t['core_s']} core-s")
    load = t.get("load_1min")
    if isinstance(load, Mapping) and load.get("samples"):
        parts.append(f"load {load['mean']} mean, {load['max']} max")
    curve = t.get("curve") or []
    if curve:
        parts.append(f"learning curve: {len(curve)} points in the record")
    return "; ".join(parts)


#: The paper's Table I score columns, in its order.
TABLE_SCORES = ("BF", "slender_BF", "mAP50", "mAP75", "mAP50_95")


def _f(v: Any, nd: int = 1) -> str:
    return MISSING if v is None else f"{float(v):.{nd}f}"


def row_from_record(rec: LoadedRecord) -> Row:
    d = rec.doc
    h = d["headline"]
    e2e = d["timing"].get("end_to_end_ms") or {}
    ms = e2e.get("median")
    params = d["model"].get("params")
    return Row(
        name=d["name"],
        headline=Headline.from_dict(h),
        fps=None if not ms else 1000.0 / ms,
        ms=ms,
        ms_iqr=e2e.get("iqr"),
        params_m=None if params is None else params / 1e6,
        gflops=d["model"].get("flops_g"),
        # the hardware (threads, load) describes a timing: a row without one ran nowhere in
        # particular
        hardware=(d.get("hardware") or "unknown") if ms else "not timed",
        data=d["data"].get("name") or Path(d["data"]["gt"]).name,
        command=d["command"],
        source=rec.path.name,
        note="; ".join(d.get("notes") or []),
        training=training_line(d.get("training")),
        nothing=_nothing_line(d),
    )


def _nothing_line(d: Mapping[str, Any]) -> str:
    p = d.get("predictions") or {}
    if p.get("n_at_threshold") != 0:
        return ""
    thr = (d.get("evaluation") or {}).get("score_threshold")
    return (
        f"measures nothing: none of its {p.get('n', 0)} predictions reaches the score "
        f"threshold {thr}, so every score is 0 by construction"
    )


def load_reported(path: Path) -> dict[str, Any]:
    """The paper's numbers, as printed; LabglassError naming the file on a bad structure."""
    if not path.is_file():
        return {}
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise LabglassError(f"not valid YAML: {exc}", path=path) from exc
    if not isinstance(doc, dict):
        raise LabglassError("expected a mapping", path=path)
    for key in ("table_I", "table_II"):
        t = doc.get(key)
        if t is None:
            continue
        if not isinstance(t, dict) or not isinstance(t.get("rows"), list):
            raise LabglassError(f"{key} must have a 'rows' list", path=path, record=key)
        for i, r in enumerate(t["rows"]):
            if not isinstance(r, dict) or not isinstance(r.get("model"), str):
                raise LabglassError(
                    "each row needs a 'model' name", path=path, record=f"{key}.rows[{i}]"
                )
            for k, v in r.items():
                if k not in SCORE_KEYS and k not in REPORTED_EXTRA_COLUMNS:
                    raise LabglassError(
                        f"unknown column {k!r} (scores use the headline names: "
                        f"{', '.join(SCORE_KEYS)})",
                        path=path,
                        record=f"{key}.rows[{i}].{k}",
                    )
                if k in ("model", "note") or v is None:
                    continue
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise LabglassError(
                        f"{k} must be a number or null (as printed in the paper)",
                        path=path,
                        record=f"{key}.rows[{i}].{k}",
                    )
    return doc


def reported_rows(doc: dict[str, Any]) -> list[Row]:
    t = doc.get("table_I") or {}
    out = []
    for r in t.get("rows", []):
        ms = r.get("ms")
        out.append(
            Row(
                name=r["model"],
                headline=Headline.from_dict({k: r[k] for k in SCORE_KEYS if k in r}),
                fps=r.get("fps"),
                ms=ms,
                ms_iqr=None,
                params_m=r.get("params_as_printed"),
                gflops=r.get("gflops"),
                hardware=str(t.get("hardware") or "as stated in the paper"),
                data="LabGlass-IS test (paper)",
                note=str(r.get("note") or ""),
            )
        )
    return out


#: The paper's Table II columns (headline names), in its order.
ABLATION_SCORES = ("BF", "mAP50", "mAP50_95", "mIoU_reference")


def reported_ablation_table(doc: dict[str, Any]) -> list[str]:
    """The paper's Table II as printed, in its own row order (modules added in turn)."""
    t = doc.get("table_II") or {}
    rows = t.get("rows") or []
    if not rows:
        return []
    head = "| Config | " + " | ".join(LABELS[k] for k in ABLATION_SCORES) + " |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        cells = " | ".join(_f(r.get(k), 2) for k in ABLATION_SCORES)
        lines.append(f"| {r['model']} *(reported in the paper)* | {cells} |")
    if t.get("note"):
        lines += ["", f"Table II note: {t['note']}."]
    return lines


def _sort_key(r: Row) -> tuple[int, float, float, float]:
    """By BF, best first; ties (e.g. rows that all score BF 0) by mAP50:95, then mAP50."""
    h = r.headline
    return (0 if h.BF is not None else 1, -(h.BF or 0.0), -(h.mAP50_95 or 0.0), -(h.mAP50 or 0.0))


#: Marks a measured cell whose paired difference from row 1 is not significant.
NOT_SIGNIFICANT = "ⁿˢ"


def _score_cell(r: Row, key: str, nd: int, iv: dict[str, Any] | None) -> str:
    value = getattr(r.headline, key)
    cell = _f(value, nd)
    if value is None or iv is None:
        return cell
    bounds = iv["intervals"].get(key)
    if bounds:
        cell += f" [{bounds[0]:.{nd}f}, {bounds[1]:.{nd}f}]"
    diff = iv["difference"].get(key)
    if diff is not None and not diff["significant"]:
        cell += NOT_SIGNIFICANT
    return cell


def _table(
    rows: list[Row], *, measured: bool, intervals: dict[str, dict[str, Any]] | None = None
) -> list[str]:
    scores = " | ".join(LABELS[k] for k in TABLE_SCORES)
    head = f"| # | Model | {scores} | FPS | ms | Params (M) | GFLOPs | Hardware |"
    if not measured:
        head = head.replace("Params (M)", "Params (as printed)")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    # the paper's numbers keep the two decimals they were printed with
    nd = 1 if measured else 2
    for i, r in enumerate(sorted(rows, key=_sort_key), 1):
        ms = (
            _f(r.ms, nd) if r.ms_iqr is None or r.ms is None else f"{r.ms:.1f} ± {r.ms_iqr / 2:.1f}"
        )
        name = r.name + ("" if measured else " *(reported in the paper)*")
        name += " ⁰" if measured and r.nothing else ""
        iv = (intervals or {}).get(r.name)
        cells = " | ".join(_score_cell(r, k, nd, iv) for k in TABLE_SCORES)
        lines.append(
            f"| {i} | {name} | {cells} | {_f(r.fps, nd)} | {ms} | {_f(r.params_m, 2)} "
            f"| {_f(r.gflops, 1)} | {r.hardware} |"
        )
    return lines


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of points no other point beats on both lower latency and higher accuracy."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best = [], float("-inf")
    for i in order:
        if points[i][1] > best:
            front.append(i)
            best = points[i][1]
    return front


def ranked(rows: list[Row]) -> list[tuple[int, Row]]:
    """Rows with their table numbers (the ``#`` column: sorted by BF, best first)."""
    return list(enumerate(sorted(rows, key=_sort_key), 1))


def _scatter_panel(ax: Any, rows: list[tuple[int, Row]], *, hollow: bool, title: str) -> None:
    """One panel: each point is labelled with its table number (names would overlap)."""
    pts = [(r.ms, r.headline.BF, i) for i, r in rows if r.ms and r.headline.BF is not None]
    ax.set_title(title, fontsize=8)
    ax.set_xscale("log")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("end-to-end latency per image, ms (log)", fontsize=8)
    # BF lives in [0, 100]: the axis starts at 0 and points on it are drawn unclipped
    ax.set_ylim(0.0, 102.0)
    if not pts:
        ax.text(0.5, 0.5, "no row with a latency and a BF", ha="center", transform=ax.transAxes)
        return
    colour = "grey" if hollow else "tab:blue"
    ax.scatter(
        [p[0] for p in pts],
        [p[1] for p in pts],
        facecolors="none" if hollow else colour,
        edgecolors=colour,
        marker="s" if hollow else "o",
        zorder=3,
        clip_on=False,
    )
    for x, y, i in pts:
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
    front = pareto_front([(p[0], p[1]) for p in pts])
    ax.step(
        [pts[i][0] for i in front],
        [pts[i][1] for i in front],
        where="post",
        color=colour,
        alpha=0.5,
        label="Pareto front",
    )
    ax.legend(fontsize=7, loc="upper right")


def render_pareto(measured: list[Row], reported: list[Row], out: Path) -> Path | None:
    """BF against end-to-end latency: measured rows and the paper's rows in separate panels
    (different data and hardware share no axis); points carry their table numbers."""
    timed = [r for r in measured + reported if r.ms and r.headline.BF is not None]
    if not timed:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("measured here (table above; see its hardware column)", measured, False)]
    if reported:
        panels.append(("reported in the paper (its data, its GPU)", reported, True))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 4.0), dpi=110)
    axes = list(axes) if len(panels) > 1 else [axes]
    for ax, (title, rows, hollow) in zip(axes, panels, strict=True):
        _scatter_panel(ax, ranked(rows), hollow=hollow, title=title)
    axes[0].set_ylabel("BF (boundary F, θ=2 px) ×100")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    from ..atomic import write_bytes

    return write_bytes(out, buf.getvalue())


@dataclass
class LeaderboardBuild:
    readme: Path
    plot: Path | None
    n_measured: int
    n_reported: int


def _shown(root: Path) -> str:
    """The board's folder as its README names it: relative to the working directory where it
    lies inside it (no machine's absolute path in a committed file), else its name."""
    if root.is_absolute():
        try:
            root = root.relative_to(Path.cwd())
        except ValueError:
            root = Path(root.name)
    return root.as_posix().rstrip("/") + "/"


def build_leaderboard(root: str | Path) -> LeaderboardBuild:
    """Render ``root/README.md`` (+ ``root/pareto.png``) from ``root/results/*.json``."""
    root = Path(root)
    recs = load_records(root / "results")
    measured = [row_from_record(r) for r in recs]
    from .intervals import INTERVALS_FILE, board_intervals, row_intervals

    order = [r.name for _, r in ranked(measured)]
    iv_doc = board_intervals(recs, reference_of=lambda names: min(names, key=order.index))
    write_json(root / INTERVALS_FILE, iv_doc)
    intervals = row_intervals(iv_doc)
    reported_doc = load_reported(root / REPORTED_FILE)
    reported = reported_rows(reported_doc)
    plot = render_pareto(measured, reported, root / PLOT_FILE)
    board = _shown(root)
    lines = [
        "# LabGlass-IS leaderboard",
        "",
        f"Rendered by `labglass leaderboard build {board}` from `{board}results/*.json`;",
        f"do not edit by hand. `labglass leaderboard verify {board}` re-scores every stored",
        "prediction file and fails on any metric that differs from its record.",
        "",
        "Metrics (docs/metrics.md): BF = Σ F over matched pairs / (TP + ½FP + ½FN), boundary",
        "tolerance θ in pixels, matching one-to-one per class at mask IoU ≥ 0.5 above the stated",
        "score threshold; slender BF = the same on the slender categories; mAP = pycocotools",
        "segm. All ×100. FPS = 1000 / median end-to-end ms (batch 1: decode, preprocess, forward,",
        "NMS, masks at native resolution); ms shown as median ± half the IQR. Params =",
        "`sum(p.numel())` in millions.",
        "",
        "## Measured on this project's benchmark",
        "",
    ]
    if measured:
        lines += _table(measured, measured=True, intervals=intervals)
        data_names = sorted({r.data for r in measured})
        lines += [
            "",
            f"Scores with their {iv_doc['level']:.0f} % bootstrap interval in brackets "
            f"({iv_doc['resamples']} resamples of the test images, seed {iv_doc['seed']}; "
            f"`{INTERVALS_FILE}`, docs/metrics.md). {NOT_SIGNIFICANT}: the paired difference "
            "from the best row on the same test images has an interval that contains 0 (not "
            "significant). A score the bootstrap could not reproduce from the record's "
            "per-image parts has no interval."
            + (
                " ⁰: no prediction of the row reaches the score threshold; its zeros say "
                "that its budget did not train it to a detection, not how good its masks are."
                if any(r.nothing for r in measured)
                else ""
            ),
            "",
            f"Data: {', '.join(data_names)}. Measured rows are synthetic-benchmark results",
            "unless their data says otherwise; they are not comparable to the paper's numbers.",
        ]
    else:
        lines.append("*(no measured records yet)*")
    if plot is not None:
        lines += ["", f"![Pareto plot: BF against latency]({PLOT_FILE})"]
    else:
        untimed = [r.name for r in measured if not r.ms]
        why = f" (not timed: {', '.join(untimed)})" if untimed else ""
        lines += ["", f"No Pareto plot: no row has both a latency and a BF{why}."]
    lines += ["", "### How each measured row was produced", ""]
    for r in sorted(measured, key=_sort_key):
        extra = f" — {r.note}" if r.note else ""
        lines += [
            f"- **{r.name}** (`results/{r.source}`, {r.data}){extra}:",
            "",
            "  ```",
            f"  {r.command}",
            "  ```",
        ]
        if r.training:
            lines += ["", f"  Training: {r.training}."]
        if r.nothing:
            lines += ["", f"  ⁰ This row {r.nothing}."]
    lines += ["", "## Reported in the paper (not measured here)", ""]
    if reported:
        lines += [*_table(reported, measured=False), ""]
        for c in reported_doc.get("caveats", []) or []:
            lines.append(f"- {c}")
        src = reported_doc.get("source")
        if src:
            lines += ["", f"Source: {src}"]
        lines.append(
            f"`{MISSING}`: not printed in the paper (or not transcribed in `{REPORTED_FILE}`)."
        )
        ablation_rows = reported_ablation_table(reported_doc)
        if ablation_rows:
            lines += ["", "### The paper's ablation (Table II, as printed)", "", *ablation_rows]
    else:
        lines.append(f"*(none: `{REPORTED_FILE}` absent)*")
    ablation = root / "ablation.md"
    if ablation.is_file():
        lines += ["", "## Ablation (synthetic benchmark)", "", "See [ablation.md](ablation.md)."]
    readme = write_text(root / "README.md", "\n".join(lines) + "\n")
    return LeaderboardBuild(readme, plot, len(measured), len(reported))
