"""COCO results files: streamed reading and validation before scoring.

A results file is a JSON array of ``{"image_id", "category_id", "segmentation" (RLE), "score"}``
(``bbox`` optional; box-only files, without ``segmentation``, are accepted for box mAP). The
file is parsed element by element (``json.JSONDecoder.raw_decode`` over fixed-size chunks), so a
large file is never held as one string next to its parsed form.

Every problem becomes a :class:`ResultsFinding` naming the entry (its index in the array, image
and category id): unknown image or category ids, masks of the wrong size, undecodable RLE
(including run lengths that do not add up to the image size, which would make pycocotools write
past its buffer), scores that are missing, NaN or outside [0, 1], malformed boxes, exact
duplicates, and GT images without any prediction. Polygon and uncompressed-RLE segmentations are
converted to compressed RLE, so scoring sees one form.

This module is the one reader of results files: ``labglass eval``, the benchmark runner, the
``coco-results`` adapter and QA all read them through :func:`validate_results`, so each refuses
the same entries with the same message (docs/metrics.md, "Results files").
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import masks as mask_ops
from ..errors import LabglassError
from ..io.coco import rle_counts_problem

_WS = " \t\r\n"
_DELIMITERS = _WS + ",]"


@dataclass(frozen=True)
class ResultsFinding:
    """One problem in a results file; ``index`` is the entry's position in the JSON array."""

    severity: str  # "error" | "warning"
    code: str
    message: str
    index: int | None = None
    image_id: int | None = None
    category_id: int | None = None

    @property
    def record(self) -> str:
        parts = []
        if self.index is not None:
            parts.append(f"results[{self.index}]")
        if self.image_id is not None:
            parts.append(f"image_id {self.image_id}")
        if self.category_id is not None:
            parts.append(f"category_id {self.category_id}")
        return " ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return {
            "severity": self.severity,
            "code": self.code,
            "message": self.message,
            "index": self.index,
            "image_id": self.image_id,
            "category_id": self.category_id,
        }


@dataclass
class ValidatedResults:
    """Normalised entries (compressed RLE with str counts, float score) and the findings."""

    entries: list[dict[str, Any]]
    findings: list[ResultsFinding]
    n_entries: int
    has_masks: bool
    source: str = "<results>"
    finding_counts: dict[str, int] = field(default_factory=dict)
    positions: list[int] = field(default_factory=list)  # each entry's index in the input array

    @property
    def errors(self) -> list[ResultsFinding]:
        return [f for f in self.findings if f.severity == "error"]

    @property
    def warnings(self) -> list[ResultsFinding]:
        return [f for f in self.findings if f.severity == "warning"]

    @property
    def n_errors(self) -> int:
        return sum(n for k, n in self.finding_counts.items() if k.startswith("error:"))

    def raise_for_errors(self) -> None:
        """Raise a one-line :class:`LabglassError` naming the first bad entry and the count."""
        errs = self.errors
        if not errs:
            return
        first = errs[0]
        more = self.n_errors - 1
        tail = f" (and {more} more error{'s' if more != 1 else ''})" if more > 0 else ""
        raise LabglassError(
            f"{first.message} [{first.code}]{tail}", path=self.source, record=first.record
        )

    def summary(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "n_entries": self.n_entries,
            "n_valid": len(self.entries),
            "has_masks": self.has_masks,
            "counts": dict(self.finding_counts),
            "findings": [f.to_dict() for f in self.findings],
        }


def iter_json_array(path: str | Path, *, chunk_size: int = 1 << 20) -> Iterator[Any]:
    """Yield the elements of a top-level JSON array in a file, parsing it chunk by chunk."""
    path = Path(path)
    decoder = json.JSONDecoder()
    try:
        fh = path.open("r", encoding="utf-8")
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    with fh:
        buf = ""
        pos = 0
        eof = False
        consumed = 0  # characters dropped from the front of buf, for error positions

        def fill() -> bool:
            nonlocal buf, pos, eof, consumed
            if eof:
                return False
            chunk = fh.read(chunk_size)
            if not chunk:
                eof = True
                return False
            consumed += pos
            buf = buf[pos:] + chunk
            pos = 0
            return True

        def skip_ws() -> None:
            nonlocal pos
            while True:
                while pos < len(buf) and buf[pos] in _WS:
                    pos += 1
                if pos < len(buf) or not fill():
                    return

        def bad(what: str) -> LabglassError:
            return LabglassError(
                f"not a JSON array of results: {what} at character {consumed + pos}", path=path
            )

        skip_ws()
        if pos >= len(buf) or buf[pos] != "[":
            raise bad("expected '['")
        pos += 1
        skip_ws()
        if pos < len(buf) and buf[pos] == "]":
            pos += 1
        else:
            while True:
                skip_ws()
                while True:
                    try:
                        obj, end = decoder.raw_decode(buf, pos)
                    except json.JSONDecodeError:
                        if fill():
                            continue
                        raise bad("invalid or truncated element") from None
                    # a number may be cut at the chunk end ("0" of "0.5"): accept an element
                    # only once the character after it, a delimiter, has been read (or at EOF)
                    if (end >= len(buf) or buf[end] not in _DELIMITERS) and fill():
                        continue
                    break
                pos = end
                yield obj
                skip_ws()
                if pos >= len(buf):
                    raise bad("unterminated array")
                if buf[pos] == ",":
                    pos += 1
                    continue
                if buf[pos] == "]":
                    pos += 1
                    break
                raise bad(f"expected ',' or ']' but found {buf[pos]!r}")
        skip_ws()
        if pos < len(buf):
            raise bad("trailing data after the array")


@dataclass(frozen=True)
class GtIndex:
    """What results are checked against: image sizes ``(height, width)`` by id, category ids."""

    sizes: dict[int, tuple[int, int]]
    category_ids: frozenset[int]


def gt_index(gt: Any) -> GtIndex:
    """Image sizes and category ids of a GT given as Dataset, COCO dict or path."""
    from ..dataset import Dataset
    from ..io.coco import dataset_from_coco, read_coco

    if isinstance(gt, GtIndex):
        return gt
    if isinstance(gt, (str, Path)):
        gt = read_coco(gt)
    elif isinstance(gt, Mapping):
        gt = dataset_from_coco(gt, "<gt>")
    if isinstance(gt, Dataset):
        return GtIndex(
            {im.id: (im.height, im.width) for im in gt.images}, frozenset(gt.taxonomy.ids)
        )
    raise TypeError(f"unsupported GT type {type(gt).__name__}")


def _as_int(v: Any) -> int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return None


class _Findings:
    """Findings as they are noted: all counted by ``severity:code``, the first few kept."""

    def __init__(self, max_per_code: int) -> None:
        self.max_per_code = max_per_code
        self.stored: list[ResultsFinding] = []
        self.counts: Counter[str] = Counter()

    def note(
        self,
        severity: str,
        code: str,
        message: str,
        index: int | None,
        image_id: int | None = None,
        category_id: int | None = None,
    ) -> None:
        key = f"{severity}:{code}"
        self.counts[key] += 1
        if self.counts[key] <= self.max_per_code:
            self.stored.append(
                ResultsFinding(severity, code, message, index, image_id, category_id)
            )


def _check_bbox(bbox: Any) -> list[float] | None:
    ok = (
        isinstance(bbox, list)
        and len(bbox) == 4
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in bbox)
        and all(math.isfinite(float(v)) for v in bbox)
        and float(bbox[2]) >= 0
        and float(bbox[3]) >= 0
    )
    return [float(v) for v in bbox] if ok else None


def _check_entry(
    e: Any, i: int, index: GtIndex | None, findings: _Findings
) -> tuple[dict[str, Any], str] | None:
    """One entry normalised, and its kind (``mask`` or ``box``); None after noting an error."""
    note = findings.note
    if not isinstance(e, dict):
        note("error", "not_object", f"entry is a {type(e).__name__}, not an object", i)
        return None
    img = _as_int(e.get("image_id"))
    cat = _as_int(e.get("category_id"))
    if img is None:
        note("error", "bad_image_id", f"image_id {e.get('image_id')!r} is not an integer", i)
        return None
    if index is not None and img not in index.sizes:
        note("error", "unknown_image_id", f"image_id {img} is not in the GT", i, img, cat)
        return None
    if cat is None:
        msg = f"category_id {e.get('category_id')!r} is not an integer"
        note("error", "bad_category_id", msg, i, img)
        return None
    if index is not None and cat not in index.category_ids:
        note("error", "unknown_category_id", f"category_id {cat} is not in the GT", i, img, cat)
        return None
    score = e.get("score")
    if isinstance(score, bool) or not isinstance(score, (int, float)):
        note("error", "bad_score", f"score {score!r} is not a number", i, img, cat)
        return None
    score = float(score)
    if not math.isfinite(score) or not 0.0 <= score <= 1.0:
        note("error", "bad_score", f"score {score!r} is outside [0, 1]", i, img, cat)
        return None
    out: dict[str, Any] = {"image_id": img, "category_id": cat, "score": score}
    bbox = e.get("bbox")
    if bbox is not None:
        checked = _check_bbox(bbox)
        if checked is None:
            note("error", "bad_bbox", f"bbox {bbox!r} is not [x, y, w>=0, h>=0]", i, img, cat)
            return None
        out["bbox"] = checked
    seg = e.get("segmentation")
    if seg is None:
        if bbox is None:
            note("error", "no_geometry", "entry has neither segmentation nor bbox", i, img, cat)
            return None
        return out, "box"
    size = None if index is None else index.sizes[img]
    problem, rle = _normalise_segmentation(seg, size)
    if problem is not None:
        note("error", problem[0], problem[1], i, img, cat)
        return None
    out["segmentation"] = rle
    return out, "mask"


def duplicate_key(entry: Mapping[str, Any]) -> tuple[Any, ...]:
    """What makes two normalised entries exact duplicates: image, category, score, geometry."""
    seg = entry.get("segmentation")
    geometry = seg["counts"] if seg is not None else tuple(entry.get("bbox") or ())
    return (entry["image_id"], entry["category_id"], float(entry["score"]), geometry)


def drop_exact_duplicates(entries: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], int]:
    """``entries`` without exact duplicates (the first of each kept) and how many were dropped.

    The validator refuses exact duplicates in a results file (they are almost always a writer's
    bug); a model can still emit them (two anchors converging on one mask), and they carry
    nothing but an extra false positive, so scoring one's own predictions keeps one of each.
    """
    seen: set[tuple[Any, ...]] = set()
    kept = []
    for e in entries:
        key = duplicate_key(e)
        if key not in seen:
            seen.add(key)
            kept.append(e)
    return kept, len(entries) - len(kept)


def validate_results(
    results: str | Path | Iterable[Any],
    gt: Any,
    *,
    max_findings_per_code: int = 20,
    max_dets_per_image: int = 100,
    chunk_size: int = 1 << 20,
) -> ValidatedResults:
    """Validate a COCO results file (path, streamed) or list against the GT; normalise entries.

    ``gt`` is a Dataset, COCO dict, path or :class:`GtIndex`; None checks each entry on its own
    (ids, score, box, RLE against its own ``size``; polygons then need a GT and are refused), for
    readers that see the images only later. Returns every finding (at most
    ``max_findings_per_code`` stored per code; all are counted in ``finding_counts``) and the
    valid entries. Callers that score decide whether to
    :meth:`~ValidatedResults.raise_for_errors`.
    """
    index = None if gt is None else gt_index(gt)
    source = str(results) if isinstance(results, (str, Path)) else "<results>"
    stream = (
        iter_json_array(results, chunk_size=chunk_size)
        if isinstance(results, (str, Path))
        else iter(results)
    )
    findings = _Findings(max_findings_per_code)
    entries: list[dict[str, Any]] = []
    positions: list[int] = []
    seen: dict[tuple, int] = {}
    per_image: Counter[int] = Counter()
    kinds: Counter[str] = Counter()
    n = 0
    for i, e in enumerate(stream):
        n += 1
        checked = _check_entry(e, i, index, findings)
        if checked is None:
            continue
        out, kind = checked
        kinds[kind] += 1
        key = duplicate_key(out)
        if key in seen:
            msg = f"exact duplicate of results[{seen[key]}]"
            findings.note("error", "duplicate", msg, i, out["image_id"], out["category_id"])
            continue
        seen[key] = i
        per_image[out["image_id"]] += 1
        entries.append(out)
        positions.append(i)
    _note_file_findings(findings, kinds, n, index, per_image, max_dets_per_image)
    return ValidatedResults(
        entries=entries,
        findings=findings.stored,
        n_entries=n,
        has_masks=kinds["mask"] > 0 or not kinds["box"],
        source=source,
        finding_counts=dict(findings.counts),
        positions=positions,
    )


def _note_file_findings(
    findings: _Findings,
    kinds: Counter[str],
    n: int,
    index: GtIndex | None,
    per_image: Counter[int],
    max_dets_per_image: int,
) -> None:
    """Findings about the file as a whole: mixed kinds, empty, images without predictions."""
    if kinds["box"] and kinds["mask"]:
        findings.note(
            "error",
            "mixed_kinds",
            f"{kinds['mask']} entries have a segmentation and {kinds['box']} only a bbox; "
            "a results file is either masks or boxes",
            None,
        )
    if n == 0:
        msg = "the results file has no entries: every GT counts as missed"
        findings.note("warning", "empty", msg, None)
    sizes = index.sizes if index is not None else {}
    missing = sorted(set(sizes) - set(per_image))
    if missing and n:
        shown = ", ".join(str(m) for m in missing[:10])
        more = f" and {len(missing) - 10} more" if len(missing) > 10 else ""
        findings.note(
            "warning",
            "missing_images",
            f"{len(missing)} of {len(sizes)} GT images have no prediction "
            f"(image_id {shown}{more}); their GT counts as missed",
            None,
        )
    for img, k in sorted(per_image.items()):
        if k > max_dets_per_image:
            findings.note(
                "warning",
                "too_many_detections",
                f"{k} detections; mAP keeps only the top {max_dets_per_image} per image",
                None,
                img,
            )


def _rle_size(size: Any, *, positive: bool) -> tuple[int, int] | None:
    if not (isinstance(size, list) and len(size) == 2):
        return None
    h, w = _as_int(size[0]), _as_int(size[1])
    if not (h and w) or (positive and (h < 0 or w < 0)):
        return None
    return h, w


def _normalise_segmentation(
    seg: Any, size: tuple[int, int] | None
) -> tuple[tuple[str, str] | None, dict[str, Any]]:
    if isinstance(seg, dict):
        # against a GT a negative size is reported as a size mismatch
        own = _rle_size(seg.get("size"), positive=size is None)
        counts = seg.get("counts")
        if own is None:
            return ("undecodable_rle", f"RLE size {seg.get('size')!r} is not [height, width]"), {}
        if size is not None and own != size:
            h, w = size
            return ("mask_size", f"mask size {seg['size']} differs from the image's [{h}, {w}]"), {}
        h, w = own
        if isinstance(counts, str):
            problem = rle_counts_problem(counts, h, w)
            if problem:
                return ("undecodable_rle", problem), {}
            return None, {"size": [h, w], "counts": counts}
        if isinstance(counts, list):
            if not all(_as_int(v) is not None and v >= 0 for v in counts):
                return ("undecodable_rle", "uncompressed RLE counts must be integers >= 0"), {}
            if sum(counts) != h * w:
                msg = f"RLE runs cover {sum(counts)} pixels, the image has {h * w}"
                return ("undecodable_rle", msg), {}
            return None, mask_ops.uncompressed_to_rle({"size": [h, w], "counts": counts})
        return ("undecodable_rle", "RLE counts must be a string or a list of integers"), {}
    if isinstance(seg, list):
        if size is None:
            msg = "a polygon segmentation needs the GT's image size; give an RLE instead"
            return ("bad_polygon", msg), {}
        polys = []
        for part in seg:
            if (
                not isinstance(part, list)
                or len(part) < 6
                or len(part) % 2
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in part)
            ):
                return ("bad_polygon", "polygon parts need an even number (>= 6) of numbers"), {}
            polys.append(mask_ops.as_polygon(part))
        if not polys:
            return ("bad_polygon", "empty polygon list"), {}
        return None, mask_ops.polygons_to_rle(polys, *size)
    return ("undecodable_rle", "segmentation must be an RLE dict or a polygon list"), {}


def load_results(results: str | Path | Iterable[Any], gt: Any, **kwargs: Any) -> ValidatedResults:
    """Validate and raise on any error: the entries are then safe to score."""
    v = validate_results(results, gt, **kwargs)
    v.raise_for_errors()
    return v
