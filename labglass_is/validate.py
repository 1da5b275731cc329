"""Dataset validation: every problem a finding that names the file, the record and the image.

Checks (code -> severity):

* ``degenerate_polygon`` (error): a polygon part with < 3 vertices or zero area.
* ``self_intersection`` (warning): a polygon part whose edges cross (rasterises with holes).
* ``points_outside_image`` (warning): vertices outside ``[0, width] x [0, height]``.
* ``empty_mask`` (error): an instance that rasterises to no pixel.
* ``rle_size_mismatch`` (error): an RLE whose size is not the image size.
* ``unknown_category`` (error): a ``category_id`` not in the category set.
* ``image_missing`` / ``image_unreadable`` (error), ``image_size_mismatch`` (error): the
  annotated size disagrees with the image file *as displayed* (EXIF orientation applied, the
  frame annotation tools and Ultralytics place labels in).
* ``exif_orientation`` (warning): the image file's EXIF orientation turns or mirrors it, so its
  stored pixels differ from what is displayed (for orientations 5-8 the stored size is the
  displayed size transposed); tools that ignore EXIF see another frame.
* ``degenerate_box`` (error): a box-only instance whose bbox has no width or height.
* ``background_category`` / ``category_ids_shifted`` (warning): a COCO background category
  (labelme2coco's ``_background_``, id 0) was dropped, or ids below 1 were shifted up.
* ``duplicate_image_id`` / ``duplicate_annotation_id`` (error), ``duplicate_file_name``
  (warning).
* ``empty_image`` (warning): no instance at all (allowed, but often a forgotten frame).
* ``overlap`` (warning): two instances of one image with mask IoU above the threshold (the
  same object annotated twice, or a part drawn as its own instance).
* ``invalid_coordinates`` / ``coordinates_out_of_bounds`` (error): a COCO polygon with a
  value that is not a finite number, or a vertex more than ``limits.COORDINATE_MARGIN`` image
  sizes outside the image; ``invalid_rle`` (error): RLE counts that are not a valid compressed
  string or list of non-negative integers covering exactly ``height * width`` pixels;
  ``invalid_flag`` (error): ``iscrowd`` / ``ignore`` other than 0/1; ``negative_area``,
  ``invalid_number``, ``invalid_bbox``, ``invalid_segmentation`` (error). Each such annotation
  is left out of the other checks, which go on (COCO; other formats stop at the first, as
  ``unreadable_annotations``).
* ``unreadable_annotations`` (error): the file could not be read at all (the reader's message).

Errors make ``labglass validate`` exit 1; warnings alone exit 0.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from . import masks
from .dataset import Dataset, Image, Instance
from .errors import LabglassError
from .io._common import RecordError, image_source, probe_image, read_json
from .label_map import apply_categories
from .progress import Progress

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Finding:
    """One validation finding. ``image_id``/``file_name`` are set when it concerns one image."""

    severity: str
    file: str | None
    record: str | None
    code: str
    message: str
    image_id: int | None = None
    file_name: str | None = None
    annotation_id: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    def one_line(self) -> str:
        where = ": ".join(x for x in (self.file, self.record) if x)
        return f"{self.severity}: {where + ': ' if where else ''}{self.message} [{self.code}]"


def is_collinear(poly: np.ndarray) -> bool:
    """True if all vertices lie on one line (zero area). A bow-tie has zero *signed* area but is
    not degenerate, so the test is on the spread of the points, not the shoelace sum."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) < 3:
        return True
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(sv[1] <= 1e-9 * max(1.0, sv[0]))


#: Candidate edge pairs tested at once: bounds memory on a polygon whose edges all overlap.
_CROSS_BLOCK = 1 << 20


def _orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
        r[..., 0] - p[..., 0]
    )


def _segments_cross(poly: np.ndarray) -> int:
    """Number of properly crossing pairs of non-adjacent edges of a closed polygon.

    Only pairs whose x ranges overlap can cross: edges sorted by their left end, each is tested
    against the edges that start before its right end (a sweep), not against all n (traced
    contours have thousands of vertices, and all pairs made this O(n^2)). The test itself is
    the exact orientation test on the same values, so the count is unchanged.
    """
    n = len(poly)
    if n < 4:
        return 0
    a = np.asarray(poly, dtype=np.float64)
    b = np.roll(a, -1, axis=0)
    x_lo, x_hi = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    y_lo, y_hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    order = np.argsort(x_lo, kind="stable")
    ends = np.searchsorted(x_lo[order], x_hi[order], side="right")
    per_edge = np.maximum(ends - np.arange(1, n + 1), 0)  # later edges in the sweep window
    total = 0
    first = 0
    while first < n:
        cum = np.cumsum(per_edge[first:])
        last = first + max(1, int(np.searchsorted(cum, _CROSS_BLOCK, side="right")))
        k = per_edge[first:last]
        p = np.repeat(np.arange(first, last), k)
        # q runs p+1 .. ends[p]-1 for each p
        offsets = np.arange(p.size) - np.repeat(np.cumsum(k) - k, k)
        q = p + 1 + offsets
        i, j = order[p], order[q]
        keep = (np.abs(i - j) > 1) & (np.abs(i - j) != n - 1)  # adjacent edges share a vertex
        keep &= (y_lo[i] <= y_hi[j]) & (y_lo[j] <= y_hi[i])
        i, j = np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])
        A, B, C, D = a[i], b[i], a[j], b[j]
        cross = (_orient(A, B, C) * _orient(A, B, D) < 0) & (
            _orient(C, D, A) * _orient(C, D, B) < 0
        )
        total += int(np.count_nonzero(cross))
        first = last
    return total


def _polygon_findings(img: Image, inst: Instance, where: dict[str, Any], rec: str) -> list[Finding]:
    out: list[Finding] = []
    for k, poly in enumerate(inst.polygons):
        prec = f"{rec}, part {k}" if len(inst.polygons) > 1 else rec
        p = np.asarray(poly, dtype=np.float64)
        if len(p) < 3:
            out.append(
                Finding(
                    ERROR,
                    record=prec,
                    code="degenerate_polygon",
                    message=f"polygon has {len(p)} vertices (< 3)",
                    **where,
                )
            )
            continue
        if is_collinear(p):
            out.append(
                Finding(
                    ERROR,
                    record=prec,
                    code="degenerate_polygon",
                    message="polygon has zero area (collinear vertices)",
                    **where,
                )
            )
            continue
        crossings = _segments_cross(p)
        if crossings:
            out.append(
                Finding(
                    WARNING,
                    record=prec,
                    code="self_intersection",
                    message=f"polygon edges cross ({crossings} crossing pair(s))",
                    **where,
                )
            )
        outside = (p[:, 0] < 0) | (p[:, 1] < 0) | (p[:, 0] > img.width) | (p[:, 1] > img.height)
        if outside.any():
            worst = float(
                np.max(
                    np.maximum.reduce(
                        [-p[:, 0], -p[:, 1], p[:, 0] - img.width, p[:, 1] - img.height]
                    )
                )
            )
            out.append(
                Finding(
                    WARNING,
                    record=prec,
                    code="points_outside_image",
                    message=f"{int(outside.sum())} vertices outside the "
                    f"{img.width}x{img.height} image (up to {worst:.1f} px)",
                    **where,
                )
            )
    return out


def _image_findings(
    img: Image, images_dir: Path | None, check_pixels: bool, where: dict[str, Any]
) -> list[Finding]:
    path = image_source(img, images_dir)
    if path is None:
        return []
    rec = f"image {img.id} ({img.file_name})"
    if not path.is_file():
        return [
            Finding(
                ERROR,
                record=rec,
                code="image_missing",
                message=f"image file not found: {path}",
                **where,
            )
        ]
    try:
        probe = probe_image(path, decode=check_pixels)  # decoding catches truncated files
    except (OSError, ValueError, SyntaxError) as exc:
        return [
            Finding(
                ERROR,
                record=rec,
                code="image_unreadable",
                message=f"image cannot be read ({exc.__class__.__name__}: {exc})",
                **where,
            )
        ]
    out: list[Finding] = []
    stored = (probe.stored_width, probe.stored_height)
    shown = probe.size
    if probe.orientation != 1:
        turn = (
            f"stored {stored[0]}x{stored[1]}, displayed {shown[0]}x{shown[1]}"
            if probe.turned
            else "displayed turned or mirrored"
        )
        out.append(
            Finding(
                WARNING,
                record=rec,
                code="exif_orientation",
                message=f"EXIF orientation {probe.orientation}: {turn}; labels belong to the "
                "displayed frame, tools that ignore EXIF see another one",
                **where,
            )
        )
    if shown != (img.width, img.height):
        why = (
            ": the stored size, without the EXIF orientation applied"
            if probe.turned and stored == (img.width, img.height)
            else ""
        )
        out.insert(
            0,
            Finding(
                ERROR,
                record=rec,
                code="image_size_mismatch",
                message=f"annotation says {img.width}x{img.height}{why}, the image file is "
                f"{shown[0]}x{shown[1]} as displayed",
                **where,
            ),
        )
    return out


def _box_findings(img: Image, inst: Instance, where: dict[str, Any], rec: str) -> list[Finding]:
    x, y, w, h = inst.source_bbox  # type: ignore[misc]
    if w > 0 and h > 0:
        return []
    return [
        Finding(
            ERROR,
            record=rec,
            code="degenerate_box",
            message=f"box-only instance has an empty bbox [{x}, {y}, {w}, {h}]",
            **where,
        )
    ]


def validate_dataset(
    ds: Dataset,
    images_dir: Path | None = None,
    *,
    overlap_threshold: float = 0.5,
    check_pixels: bool = True,
    source: str | Path | None = None,
) -> list[Finding]:
    """Check a dataset (see the module docstring); returns findings, errors first per image.

    Image files are looked up at ``images_dir/file_name``, else where the reader found them
    (LabelMe ``imagePath``); with neither, image checks are skipped (one warning says so).
    ``overlap_threshold`` is the mask IoU above which two instances of one image are flagged.
    """
    file = None if source is None else str(source)
    findings: list[Finding] = []
    cat_ids = set(ds.taxonomy.ids)
    seen_img: dict[int, int] = {}
    seen_name: dict[str, int] = {}
    seen_ann: dict[int, int] = {}
    unchecked = 0
    per_image_files = source is not None and Path(source).is_dir()
    for img in Progress(len(ds.images), "validate", unit="img", silent_if_quick=True).wrap(
        ds.images
    ):
        img_file = file
        if per_image_files and img.provenance.source_file:
            # per-image formats (LabelMe, mask PNGs): name the image's own annotation file
            img_file = str(Path(source) / img.provenance.source_file)  # type: ignore[arg-type]
        where = {"file": img_file, "image_id": img.id, "file_name": img.file_name}
        irec = f"image {img.id} ({img.file_name})"
        if img.id in seen_img:
            findings.append(
                Finding(
                    ERROR,
                    record=irec,
                    code="duplicate_image_id",
                    message=f"image id {img.id} used twice",
                    **where,
                )
            )
        seen_img[img.id] = 1
        if img.file_name in seen_name:
            findings.append(
                Finding(
                    WARNING,
                    record=irec,
                    code="duplicate_file_name",
                    message=f"file name also used by image {seen_name[img.file_name]}",
                    **where,
                )
            )
        seen_name.setdefault(img.file_name, img.id)
        if image_source(img, images_dir) is None:
            unchecked += 1
        else:
            findings.extend(_image_findings(img, images_dir, check_pixels, where))
        if not img.instances:
            findings.append(
                Finding(
                    WARNING,
                    record=irec,
                    code="empty_image",
                    message="image has no instances",
                    **where,
                )
            )
        rles: list[dict] = []
        owners: list[tuple[str, Instance]] = []
        for k, inst in enumerate(img.instances):
            rec = f"{irec}, {inst.source_ref or f'instance {k}'}"
            iw = dict(where, annotation_id=inst.id)
            if inst.id is not None:
                if inst.id in seen_ann:
                    findings.append(
                        Finding(
                            ERROR,
                            record=rec,
                            code="duplicate_annotation_id",
                            message=f"annotation id {inst.id} used twice",
                            **iw,
                        )
                    )
                seen_ann[inst.id] = 1
            if inst.category_id not in cat_ids and not inst.ignore_all:
                findings.append(
                    Finding(
                        ERROR,
                        record=rec,
                        code="unknown_category",
                        message=f"category_id {inst.category_id} not in the category set",
                        **iw,
                    )
                )
            if inst.box_only:
                findings.extend(_box_findings(img, inst, iw, rec))
                continue
            if inst.polygons:
                findings.extend(_polygon_findings(img, inst, iw, rec))
                rle = masks.polygons_to_rle(inst.polygons, img.height, img.width)
            else:
                size = [int(v) for v in inst.rle["size"]]  # type: ignore[index]
                if size != [img.height, img.width]:
                    findings.append(
                        Finding(
                            ERROR,
                            record=rec,
                            code="rle_size_mismatch",
                            message=f"RLE size {size} is not the image size "
                            f"[{img.height}, {img.width}]",
                            **iw,
                        )
                    )
                    continue
                rle = inst.rle  # type: ignore[assignment]
            if masks.rle_area(rle) == 0:
                findings.append(
                    Finding(
                        ERROR,
                        record=rec,
                        code="empty_mask",
                        message="instance covers no pixel",
                        **iw,
                    )
                )
                continue
            if not (inst.iscrowd or inst.ignore):
                rles.append(masks._rle_bytes(rle))
                owners.append((rec, inst))
        if len(rles) > 1:
            iou = np.asarray(mask_utils.iou(rles, rles, [0] * len(rles)))
            ii, jj = np.nonzero(np.triu(iou, k=1) > overlap_threshold)
            for i, j in zip(ii.tolist(), jj.tolist()):
                findings.append(
                    Finding(
                        WARNING,
                        record=f"{owners[i][0]} / {owners[j][0]}",
                        code="overlap",
                        message=f"instances overlap with mask "
                        f"IoU {iou[i, j]:.3f} > {overlap_threshold}",
                        annotation_id=owners[i][1].id,
                        **where,
                    )
                )
    if unchecked:
        findings.append(
            Finding(
                WARNING,
                file=file,
                record=None,
                code="images_not_checked",
                message=f"{unchecked} image(s) not checked: no image folder (pass --images)",
            )
        )
    return findings


def _coco_duplicates(path: Path, doc: Any) -> tuple[Any, list[Finding]]:
    """Report duplicate ids in a raw COCO document and drop the later copies, so the rest of
    the file can still be read and checked."""
    findings: list[Finding] = []
    if not isinstance(doc, dict):
        return doc, findings
    for key, code in (("images", "duplicate_image_id"), ("annotations", "duplicate_annotation_id")):
        entries = doc.get(key)
        if not isinstance(entries, list):
            continue
        seen: set[Any] = set()
        kept = []
        for k, e in enumerate(entries):
            eid = e.get("id") if isinstance(e, dict) else None
            if not isinstance(eid, (int, float, str)):
                eid = None  # not an id at all: the reader names it
            if eid is not None and eid in seen:
                findings.append(
                    Finding(
                        ERROR,
                        str(path),
                        f"{key}[{k}]",
                        code,
                        f"id {eid} used twice (later copy skipped)",
                        image_id=eid if key == "images" else e.get("image_id"),
                    )
                )
                continue
            seen.add(eid)
            kept.append(e)
        doc = dict(doc, **{key: kept})
    return doc, findings


def validate_path(
    path: str | Path,
    *,
    fmt: str | None = None,
    images_dir: str | Path | None = None,
    overlap_threshold: float = 0.5,
    check_pixels: bool = True,
) -> tuple[Dataset | None, list[Finding]]:
    """Read an annotation set in any format and validate it; reading failures become findings."""
    from .io.coco import dataset_from_coco
    from .io.formats import detect_format, get_format, read_dataset
    from .io.options import MaskPngReadOptions, ReadOptions, ViaReadOptions

    path = Path(path)
    images = None if images_dir is None else Path(images_dir)
    try:
        name = get_format(fmt if fmt else detect_format(path), need="read").name
        pre: list[Finding] = []
        if name == "coco":
            # read leniently, so duplicate ids and short polygons become findings, not a stop
            doc, pre = _coco_duplicates(path, read_json(path, expect=dict))
            notes: Counter = Counter()
            problems: list[RecordError] = []
            ds = dataset_from_coco(doc, path, strict=False, notes=notes, problems=problems)
            pre.extend(_category_findings(path, notes))
            pre.extend(_record_findings(problems))
        else:
            # the readers that look at image files need the folder (VIA for sizes)
            opts: ReadOptions | None = None
            if name == "via":
                opts = ViaReadOptions(images_dir=images)
            elif name == "mask_png":
                opts = MaskPngReadOptions(images_dir=images)
            raw, _ = read_dataset(name, path, opts)
            # the source's own categories; a class-agnostic ignore region stays one instance
            ds, _ = apply_categories(raw, keep_categories=True, source=path)
    except LabglassError as exc:
        return None, [
            Finding(ERROR, exc.path or str(path), exc.record, "unreadable_annotations", exc.message)
        ]
    found = validate_dataset(
        ds, images, overlap_threshold=overlap_threshold, check_pixels=check_pixels, source=path
    )
    return ds, pre + found


def _record_findings(problems: list[RecordError]) -> list[Finding]:
    """Annotations the lenient read left out for a bad value, as errors with the value's code
    (``invalid_coordinates``, ``coordinates_out_of_bounds``, ``invalid_rle``, ``invalid_flag``,
    ``negative_area``, ...)."""
    return [Finding(ERROR, p.path, p.record, p.code, p.message) for p in problems]


def _category_findings(path: Path, notes: Counter) -> list[Finding]:
    """The COCO reader's category repairs, as warnings: the file is read, but not as stored."""
    out = []
    for key, n in sorted(notes.items()):
        if key.startswith("background_category_dropped:"):
            what = key.split(":", 1)[1]
            out.append(
                Finding(
                    WARNING,
                    str(path),
                    "categories",
                    "background_category",
                    f"background category {what} dropped: a background class is not a category",
                )
            )
        elif key.startswith("category_ids_shifted_by:"):
            out.append(
                Finding(
                    WARNING,
                    str(path),
                    "categories",
                    "category_ids_shifted",
                    f"category ids start below 1 (0 is never a category): {n} ids shifted by "
                    f"{key.split(':', 1)[1]}",
                )
            )
    return out


def summarize(findings: list[Finding]) -> dict[str, Any]:
    by_code = Counter(f.code for f in findings)
    return {
        "errors": sum(f.severity == ERROR for f in findings),
        "warnings": sum(f.severity == WARNING for f in findings),
        "by_code": dict(sorted(by_code.items())),
    }
