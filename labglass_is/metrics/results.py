"""COCO results files: streamed reading and validation before scoring.

A results file is a JSON array of ``{"image_id", "category_id", "segmentation" (RLE), "score"}``
(``bbox`` optional; box-only files, without ``segmentation``, are accepted for box mAP). The
file is parsed element by element (``json.JSONDecoder.raw_decode`` over fixed-size chunks of
UTF-8 decoded text), so a large file is never held as one string next to its parsed form, and
each valid entry goes straight into a :class:`ResultsTable`, one column per field, instead of a
dict per entry: a million predictions cost their RLE strings and a few arrays.

Every problem becomes a :class:`ResultsFinding` naming the entry (its index in the array, image
and category id): unknown image or category ids, masks of the wrong size, undecodable RLE
(including run lengths that do not add up to the image size, which would make pycocotools write
past its buffer), scores that are missing, NaN or outside [0, 1], malformed boxes, exact
duplicates, and GT images without any prediction. A file that cannot be parsed at all (not
UTF-8, not a JSON array, nested deeper than the parser goes, a folder) is one
:class:`LabglassError` naming the file and the element. Polygon and uncompressed-RLE
segmentations are converted to compressed RLE, so scoring sees one form. Compressed RLE strings
are checked a batch at a time (:mod:`.rle_check`); only those that fail there are looked at one
by one, for the message.

This module is the one reader of results files: ``labglass eval``, the benchmark runner, the
``coco-results`` adapter and QA all read them through :func:`validate_results`, so each refuses
the same entries with the same message (docs/metrics.md, "Results files").
"""

from __future__ import annotations

import codecs
import json
import math
from array import array
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks as mask_ops
from ..errors import LabglassError
from ..limits import COORDINATE_MARGIN, check_image_size
from ..masks import rle_counts_problem
from .rle_check import rle_counts_ok

_WS = " \t\r\n"
_DELIMITERS = _WS + ",]"
#: Entries whose RLE strings are checked together: large enough to amortise numpy's per-call
#: cost, small enough that the batch's arrays stay in cache.
_RLE_BATCH = 96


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
class ResultsTable:
    """The valid entries of a results file, one column per field, rows in file order.

    ``bboxes`` rows are NaN where ``has_bbox`` is False; ``counts`` is the compressed RLE string
    (None for a box-only entry) of a ``heights[k]`` x ``widths[k]`` mask; ``positions`` is each
    row's index in the input array.
    """

    image_ids: np.ndarray
    category_ids: np.ndarray
    scores: np.ndarray
    bboxes: np.ndarray
    has_bbox: np.ndarray
    counts: list[str | None]
    heights: np.ndarray
    widths: np.ndarray
    positions: np.ndarray

    def __len__(self) -> int:
        return len(self.counts)

    def entry(self, k: int) -> dict[str, Any]:
        """Row ``k`` as a normalised COCO result dict (what :attr:`ValidatedResults.entries`
        holds): ids, float score, ``bbox`` if given, ``segmentation`` with str counts."""
        out: dict[str, Any] = {
            "image_id": int(self.image_ids[k]),
            "category_id": int(self.category_ids[k]),
            "score": float(self.scores[k]),
        }
        if self.has_bbox[k]:
            out["bbox"] = self.bboxes[k].tolist()
        counts = self.counts[k]
        if counts is not None:
            out["segmentation"] = {
                "size": [int(self.heights[k]), int(self.widths[k])],
                "counts": counts,
            }
        return out

    def rows_by_image(self) -> dict[int, np.ndarray]:
        """Row numbers of each image's entries, in file order."""
        if not len(self):
            return {}
        order = np.argsort(self.image_ids, kind="stable")
        ids = self.image_ids[order]
        cut = np.flatnonzero(np.diff(ids)) + 1
        return {
            int(rows_img): rows
            for rows_img, rows in zip(ids[np.concatenate(([0], cut))], np.split(order, cut))
        }

    @classmethod
    def from_entries(cls, entries: Iterable[Mapping[str, Any]]) -> ResultsTable:
        """A table of already normalised result dicts (``counts`` as str or bytes)."""
        b = _TableBuilder()
        for k, e in enumerate(entries):
            seg = e.get("segmentation")
            counts, h, w = None, 0, 0
            if seg is not None:
                c = seg["counts"]
                counts = c.decode("ascii") if isinstance(c, bytes) else c
                h, w = int(seg["size"][0]), int(seg["size"][1])
            img, cat, score = int(e["image_id"]), int(e["category_id"]), float(e["score"])
            b.add(img, cat, score, e.get("bbox"), counts, h, w, k)
        return b.finish()


class _TableBuilder:
    """Columns grown row by row (compact typed arrays), frozen into a :class:`ResultsTable`."""

    def __init__(self) -> None:
        self.image_ids = array("q")
        self.category_ids = array("q")
        self.scores = array("d")
        self.bboxes = array("d")
        self.has_bbox = bytearray()
        self.counts: list[str | None] = []
        self.heights = array("q")
        self.widths = array("q")
        self.positions = array("q")

    def add(
        self,
        image_id: int,
        category_id: int,
        score: float,
        bbox: list[float] | None,
        counts: str | None,
        h: int,
        w: int,
        position: int,
    ) -> None:
        self.image_ids.append(image_id)
        self.category_ids.append(category_id)
        self.scores.append(score)
        if bbox is None:
            self.bboxes.extend(_NAN_BOX)
            self.has_bbox.append(0)
        else:
            self.bboxes.extend(bbox)
            self.has_bbox.append(1)
        self.counts.append(counts)
        self.heights.append(h)
        self.widths.append(w)
        self.positions.append(position)

    def finish(self) -> ResultsTable:
        return ResultsTable(
            image_ids=np.array(self.image_ids, dtype=np.int64),
            category_ids=np.array(self.category_ids, dtype=np.int64),
            scores=np.array(self.scores, dtype=np.float64),
            bboxes=np.array(self.bboxes, dtype=np.float64).reshape(-1, 4),
            has_bbox=np.frombuffer(bytes(self.has_bbox), dtype=np.uint8).astype(bool),
            counts=self.counts,
            heights=np.array(self.heights, dtype=np.int64),
            widths=np.array(self.widths, dtype=np.int64),
            positions=np.array(self.positions, dtype=np.int64),
        )


_NAN_BOX = (math.nan,) * 4


@dataclass
class ValidatedResults:
    """The valid entries (a :class:`ResultsTable`) and the findings.

    ``entries`` (normalised dicts: compressed RLE with str counts, float score) and
    ``positions`` (each entry's index in the input array) are built from the table on first use.
    """

    table: ResultsTable
    findings: list[ResultsFinding]
    n_entries: int
    has_masks: bool
    source: str = "<results>"
    finding_counts: dict[str, int] = field(default_factory=dict)

    @cached_property
    def entries(self) -> list[dict[str, Any]]:
        return [self.table.entry(k) for k in range(len(self.table))]

    @property
    def positions(self) -> list[int]:
        return self.table.positions.tolist()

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
            "n_valid": len(self.table),
            "has_masks": self.has_masks,
            "counts": dict(self.finding_counts),
            "findings": [f.to_dict() for f in self.findings],
        }


def _open_results(path: Path) -> Any:
    """The file opened for binary reading; LabglassError for what cannot be opened."""
    try:
        return path.open("rb")
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    except IsADirectoryError:
        raise LabglassError("is a folder, not a results file", path=path) from None
    except PermissionError:
        raise LabglassError("cannot be read (permission denied)", path=path) from None
    except OSError as exc:
        raise LabglassError(f"cannot be read ({exc.strerror or exc})", path=path) from None


def iter_json_array(path: str | Path, *, chunk_size: int = 1 << 20) -> Iterator[Any]:
    """Yield the elements of a top-level JSON array in a file, parsing it chunk by chunk.

    Every failure is a one-line :class:`LabglassError` naming the file and, once inside the
    array, the element (``results[i]``): bytes that are not UTF-8, invalid or truncated JSON,
    nesting deeper than the parser goes (never a RecursionError), a folder.
    """
    path = Path(path)
    decoder = json.JSONDecoder()
    text = codecs.getincrementaldecoder("utf-8-sig")("strict")
    fh = _open_results(path)
    with fh:
        buf = ""
        pos = 0
        eof = False
        consumed = 0  # characters dropped from the front of buf, for error positions
        n_read = 0  # bytes read so far, for the position of a byte that is not UTF-8
        n_done = 0  # elements yielded: the next one is results[n_done]

        def record() -> str | None:
            return f"results[{n_done}]" if n_done or inside else None

        not_utf8: list[str] = []  # the message, once a byte that is not UTF-8 is read

        def fill(want: int = chunk_size) -> bool:
            nonlocal buf, pos, eof, consumed, n_read
            if not_utf8:  # the elements before the bad byte are read: now name the one in it
                raise LabglassError(not_utf8[0], path=path, record=record())
            if eof:
                return False
            raw = fh.read(want)
            try:
                chunk = text.decode(raw, final=not raw)
            except UnicodeDecodeError as exc:
                byte = exc.object[exc.start : exc.start + 1].hex()
                not_utf8.append(
                    f"not UTF-8 text: byte 0x{byte} at byte offset {n_read + exc.start} "
                    "(save the file as UTF-8)"
                )
                codec = "utf-8-sig" if n_read == 0 else "utf-8"
                chunk = exc.object[: exc.start].decode(codec, "ignore")
                raw = raw or b" "
            n_read += len(raw)
            if not raw:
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
                f"not a JSON array of results: {what} at character {consumed + pos}",
                path=path,
                record=record(),
            )

        inside = False
        skip_ws()
        if pos >= len(buf) or buf[pos] != "[":
            raise bad("expected '['")
        pos += 1
        inside = True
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
                        # an element longer than what is read: read as much again, so a huge
                        # element costs a few passes, not one per chunk
                        if fill(max(chunk_size, len(buf) - pos)):
                            continue
                        raise bad("invalid or truncated element") from None
                    except RecursionError:
                        raise bad("nested too deeply to be a result") from None
                    # a number may be cut at the chunk end ("0" of "0.5"): accept an element
                    # only once the character after it, a delimiter, has been read (or at EOF)
                    if (end >= len(buf) or buf[end] not in _DELIMITERS) and fill():
                        continue
                    break
                pos = end
                yield obj
                n_done += 1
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
        inside = False
        n_done = 0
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
    if type(v) is int:  # the common case first
        return v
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


def _finite(v: Any) -> bool:
    """A JSON number that is finite as a float (a 400-digit integer is not: float() overflows)."""
    if type(v) is float:
        return math.isfinite(v)
    if type(v) is int:
        return -1e300 < v < 1e300
    return False


def _check_bbox(bbox: Any) -> list[float] | None:
    if type(bbox) is list and len(bbox) == 4:
        x, y, w, h = bbox
        if (
            type(x) is float
            and type(y) is float
            and type(w) is float
            and type(h) is float
            and math.isfinite(x + y + w + h)
        ):  # what writers write: four finite floats
            return bbox if w >= 0 and h >= 0 else None
    ok = (
        isinstance(bbox, list)
        and len(bbox) == 4
        and all(_finite(v) for v in bbox)
        and float(bbox[2]) >= 0
        and float(bbox[3]) >= 0
    )
    return [float(v) for v in bbox] if ok else None


Note = Callable[..., None]


@dataclass
class _Row:
    """One entry that passed the per-entry checks; its RLE may still await the batch check."""

    index: int
    image_id: int
    category_id: int
    score: float
    bbox: list[float] | None
    counts: str | None
    height: int
    width: int
    unchecked_rle: bool

    @property
    def kind(self) -> str:
        return "box" if self.counts is None else "mask"

    def key(self) -> tuple[Any, ...]:
        """:func:`duplicate_key` of the normalised entry."""
        geometry = self.counts if self.counts is not None else tuple(self.bbox or ())
        return (self.image_id, self.category_id, self.score, geometry)


def _check_entry(e: Any, i: int, index: GtIndex | None, note: Note) -> _Row | None:
    """One entry checked and normalised; None after noting its error."""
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
        note("error", "bad_score", f"score {_short(score)} is not a number", i, img, cat)
        return None
    if not _finite(score) or not 0.0 <= score <= 1.0:
        note("error", "bad_score", f"score {_short(score)} is outside [0, 1]", i, img, cat)
        return None
    score = float(score)
    bbox = e.get("bbox")
    checked = None
    if bbox is not None:
        checked = _check_bbox(bbox)
        if checked is None:
            msg = f"bbox {_short(bbox)} is not [x, y, w>=0, h>=0]"
            note("error", "bad_bbox", msg, i, img, cat)
            return None
    seg = e.get("segmentation")
    if seg is None:
        if bbox is None:
            note("error", "no_geometry", "entry has neither segmentation nor bbox", i, img, cat)
            return None
        return _Row(i, img, cat, score, checked, None, 0, 0, False)
    size = None if index is None else index.sizes[img]
    problem, rle, deferred = _normalise_segmentation(seg, size)
    if problem is not None:
        note("error", problem[0], problem[1], i, img, cat)
        return None
    h, w = rle["size"]
    counts = rle["counts"]
    if isinstance(counts, bytes):
        counts = counts.decode("ascii")
    return _Row(i, img, cat, score, checked, counts, h, w, deferred)


def _short(v: Any, limit: int = 80) -> str:
    """``repr`` of a bad value, cut so one line stays one line."""
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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


class _Collector:
    """Entries checked one by one, their RLE strings a batch at a time, into a table.

    Notes are held per batch and handed on sorted by entry index, so the findings come out in
    file order exactly as if every entry were checked completely before the next (each entry
    has at most one finding).
    """

    def __init__(self, index: GtIndex | None, findings: _Findings) -> None:
        self.index = index
        self.findings = findings
        self.table = _TableBuilder()
        self.kinds: Counter[str] = Counter()
        self.per_image: Counter[int] = Counter()
        # duplicates by hash of their key (a tuple per entry would cost more than the entry);
        # a hash shared by different keys falls back to the keys themselves
        self.seen: dict[int, int] = {}
        self.seen_keys: dict[tuple[Any, ...], int] = {}
        self.rows: list[_Row] = []  # this batch
        self.accepted: list[_Row] = []  # rows by table position, for duplicate checks
        self.notes: list[tuple[Any, ...]] = []

    def note(self, *args: Any) -> None:
        self.notes.append(args)

    def add(self, i: int, e: Any) -> None:
        row = _check_entry(e, i, self.index, self.note)
        if row is not None:
            self.rows.append(row)
        if len(self.rows) >= _RLE_BATCH:
            self.flush()

    def flush(self) -> None:
        rows = self._rows_with_valid_rle()
        for row in rows:
            self.kinds[row.kind] += 1
            key = row.key()
            first = self._first_with(key)
            if first is not None:
                msg = f"exact duplicate of results[{first}]"
                self.note("error", "duplicate", msg, row.index, row.image_id, row.category_id)
                continue
            self.per_image[row.image_id] += 1
            self.table.add(
                row.image_id,
                row.category_id,
                row.score,
                row.bbox,
                row.counts,
                row.height,
                row.width,
                row.index,
            )
        self.rows = []
        self.notes.sort(key=lambda a: a[3])  # (severity, code, message, index, ...)
        for args in self.notes:
            self.findings.note(*args)
        self.notes = []

    def _rows_with_valid_rle(self) -> list[_Row]:
        pending = [r for r in self.rows if r.unchecked_rle]
        if not pending:
            return self.rows
        ok = rle_counts_ok([r.counts for r in pending], [r.height * r.width for r in pending])
        if ok.all():
            return self.rows
        refused: set[int] = set()
        for r, good in zip(pending, ok.tolist()):
            if good:
                continue
            problem = rle_counts_problem(r.counts, r.height, r.width)  # type: ignore[arg-type]
            if problem:
                self.note("error", "undecodable_rle", problem, r.index, r.image_id, r.category_id)
                refused.add(r.index)
        return [r for r in self.rows if r.index not in refused]

    def _first_with(self, key: tuple[Any, ...]) -> int | None:
        """The index of an earlier accepted entry with this key (recording this one if none)."""
        h = hash(key)
        k = self.seen.get(h)
        if k is None:
            self.seen[h] = len(self.table.counts)
            return None
        if self._row_key(k) == key:
            return self.table.positions[k]
        k = self.seen_keys.get(key)
        if k is not None:
            return self.table.positions[k]
        self.seen_keys[key] = len(self.table.counts)
        return None

    def _row_key(self, k: int) -> tuple[Any, ...]:
        t = self.table
        counts = t.counts[k]
        geometry = counts if counts is not None else tuple(t.bboxes[4 * k : 4 * k + 4])
        return (t.image_ids[k], t.category_ids[k], t.scores[k], geometry)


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
    collector = _Collector(index, findings)
    n = 0
    for i, e in enumerate(stream):
        n += 1
        collector.add(i, e)
    collector.flush()
    kinds = collector.kinds
    _note_file_findings(findings, kinds, n, index, collector.per_image, max_dets_per_image)
    return ValidatedResults(
        table=collector.table.finish(),
        findings=findings.stored,
        n_entries=n,
        has_masks=kinds["mask"] > 0 or not kinds["box"],
        source=source,
        finding_counts=dict(findings.counts),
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


def _own_size_problem(h: int, w: int) -> str | None:
    """Without a GT, the RLE's own size is what gets decoded: it must be a size an image has."""
    try:
        check_image_size(w, h)
    except LabglassError as exc:
        return f"RLE size [{h}, {w}]: {exc.message}"
    return None


def _polygon_problem(part: Any, h: int, w: int) -> str | None:
    if not isinstance(part, list) or len(part) < 6 or len(part) % 2:
        return "polygon parts need an even number (>= 6) of numbers"
    if not all(_finite(v) for v in part):
        return "polygon parts need an even number (>= 6) of numbers"
    # a vertex far outside the image would make the rasteriser walk (and allocate) the whole
    # line to it
    xs, ys = part[0::2], part[1::2]
    mx, my = COORDINATE_MARGIN * w, COORDINATE_MARGIN * h
    if min(xs) < -mx or max(xs) > w + mx or min(ys) < -my or max(ys) > h + my:
        return (
            f"polygon vertex lies more than {COORDINATE_MARGIN:g} image size(s) outside the "
            f"{w}x{h} image"
        )
    return None


def _normalise_segmentation(
    seg: Any, size: tuple[int, int] | None
) -> tuple[tuple[str, str] | None, dict[str, Any], bool]:
    """(problem, normalised RLE, whether its compressed counts still await the batch check)."""
    if isinstance(seg, dict):
        # against a GT a negative size is reported as a size mismatch
        own = _rle_size(seg.get("size"), positive=size is None)
        counts = seg.get("counts")
        if own is None:
            msg = f"RLE size {_short(seg.get('size'))} is not [height, width]"
            return ("undecodable_rle", msg), {}, False
        if size is not None and own != size:
            h, w = size
            msg = f"mask size {_short(seg['size'])} differs from the image's [{h}, {w}]"
            return ("mask_size", msg), {}, False
        h, w = own
        if size is None:
            problem = _own_size_problem(h, w)
            if problem:
                return ("undecodable_rle", problem), {}, False
        if isinstance(counts, str):
            return None, {"size": [h, w], "counts": counts}, True
        if isinstance(counts, list):
            if not all(_as_int(v) is not None and v >= 0 for v in counts):
                msg = "uncompressed RLE counts must be integers >= 0"
                return ("undecodable_rle", msg), {}, False
            if sum(counts) != h * w:
                msg = f"RLE runs cover {sum(counts)} pixels, the image has {h * w}"
                return ("undecodable_rle", msg), {}, False
            rle = mask_ops.uncompressed_to_rle({"size": [h, w], "counts": counts})
            return None, rle, False
        msg = "RLE counts must be a string or a list of integers"
        return ("undecodable_rle", msg), {}, False
    if isinstance(seg, list):
        if size is None:
            msg = "a polygon segmentation needs the GT's image size; give an RLE instead"
            return ("bad_polygon", msg), {}, False
        polys = []
        for part in seg:
            problem = _polygon_problem(part, *size)
            if problem:
                return ("bad_polygon", problem), {}, False
            polys.append(mask_ops.as_polygon(part))
        if not polys:
            return ("bad_polygon", "empty polygon list"), {}, False
        return None, mask_ops.polygons_to_rle(polys, *size), False
    msg = "segmentation must be an RLE dict or a polygon list"
    return ("undecodable_rle", msg), {}, False


def load_results(results: str | Path | Iterable[Any], gt: Any, **kwargs: Any) -> ValidatedResults:
    """Validate and raise on any error: the entries are then safe to score."""
    v = validate_results(results, gt, **kwargs)
    v.raise_for_errors()
    return v
