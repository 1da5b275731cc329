"""COCO instances JSON <-> the canonical dataset (the pivot format).

This module is the one reader of COCO ground-truth files: conversion, validation, training, the
benchmark and the evaluator all start from the :class:`~labglass_is.dataset.Dataset` it builds.
Reading is fast on what COCO files hold in bulk: compressed RLE strings are kept as they are and
checked by a vectorised decode of their run lengths (which also refuses runs that do not cover
the image, on which pycocotools would write past its buffer), and polygon parts are checked per
part with numpy rather than per number (traced contours have one vertex per boundary pixel).

Three things real exporters write are read, counted in the notes: ``"segmentation": []`` with a
``bbox`` (CVAT's COCO export of a rectangle) is a *box-only* instance; a background category
(labelme2coco's ``_background_``, id 0) is dropped and ids below 1 are shifted up
(:func:`~labglass_is.label_map.coco_categories`), as are annotation ids below 1 (labelme2coco
starts at 0, which COCOeval takes for "no match"); and the per-category copies of a class-agnostic
ignore region that :func:`dataset_to_coco` writes (``attributes.ignore_scope == "all"``) are
folded back into the one region they stand for (docs/conventions.md).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks
from ..atomic import write_json
from ..dataset import IGNORE_ALL_ID, Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import coco_categories


def _num(v: Any, path: Path, rec: str, what: str) -> float:
    if type(v) is float or type(v) is int:  # the common case, without isinstance's generality
        return float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise LabglassError(
            f"{what} must be a number, got {type(v).__name__}", path=path, record=rec
        )
    return float(v)


def _int(v: Any, path: Path, rec: str, what: str) -> int:
    if type(v) is int:
        return v
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or float(v) != int(v)
    ):
        raise LabglassError(f"{what} must be an integer, got {v!r}", path=path, record=rec)
    return int(v)


def _bbox(v: Any, path: Path, rec: str) -> list[float] | None:
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 4:
        raise LabglassError("bbox must be [x, y, w, h]", path=path, record=rec)
    if all(type(x) is float or type(x) is int for x in v):
        return [float(x) for x in v]
    return [_num(x, path, rec, "bbox value") for x in v]


def rle_run_lengths(counts: str) -> np.ndarray:
    """Decode COCO's compressed RLE string into run lengths (pycocotools ``rleFrString``).

    Raises ValueError on characters outside the alphabet or a truncated last value.
    """
    raw = np.frombuffer(counts.encode("ascii"), dtype=np.uint8).astype(np.int64) - 48
    if raw.size == 0:
        return np.zeros(0, dtype=np.int64)
    if raw.min() < 0 or raw.max() > 63:
        raise ValueError("character outside the RLE alphabet")
    more = (raw & 0x20) != 0
    if more[-1]:
        raise ValueError("truncated last run")
    ends = np.flatnonzero(~more)
    starts = np.concatenate(([0], ends[:-1] + 1))
    lengths = ends - starts + 1
    if lengths.max() > 12:
        raise ValueError("run value too long")
    within = np.arange(raw.size) - np.repeat(starts, lengths)
    vals = np.add.reduceat((raw & 0x1F) << (5 * within), starts)
    negative = (raw[ends] & 0x10) != 0
    vals = np.where(negative, vals - (np.int64(1) << (5 * lengths)), vals)
    # entries from index 3 on are deltas against the entry two before
    out = vals.copy()
    if out.size > 3:
        odd = out[1::2]
        out[1::2] = np.cumsum(odd)
        even_tail = out[2::2]
        out[2::2] = np.cumsum(even_tail)
    return out


def rle_counts_problem(counts: str, h: int, w: int) -> str | None:
    """Why a compressed RLE string is not a valid ``h`` x ``w`` mask, or None when it is."""
    try:
        runs = rle_run_lengths(counts)
    except (ValueError, UnicodeEncodeError) as exc:
        return f"undecodable RLE counts ({exc})"
    if runs.size and runs.min() < 0:
        return "undecodable RLE counts (negative run length)"
    total = int(runs.sum())
    if total != h * w:
        return f"RLE runs cover {total} pixels, the image has {h}x{w} = {h * w}"
    return None


def _parse_polygon(seg: list, path: Path, rec: str, strict: bool) -> dict[str, Any]:
    if not seg:
        raise LabglassError("empty segmentation list", path=path, record=rec)
    polys = []
    for k, part in enumerate(seg):
        if not isinstance(part, list):
            raise LabglassError(f"polygon part {k} is not a list", path=path, record=rec)
        if len(part) % 2 or len(part) < (6 if strict else 2):
            raise LabglassError(
                f"polygon part {k} needs an even number (>= 6) of coordinates, has {len(part)}",
                path=path,
                record=rec,
            )
        try:
            arr = np.asarray(part)
        except ValueError:  # nested lists of uneven length
            arr = np.asarray([], dtype=object)
        # one array per part; a list of plain numbers has a numeric dtype (bools excepted, which
        # numpy would also call numeric, so the first value is looked at)
        kind = arr.dtype.kind
        if (
            kind not in "iuf"
            or not (arr.ndim == 1 or (arr.ndim == 2 and arr.shape[1] == 2))
            or type(part[0]) is bool
            or (kind == "f" and not np.isfinite(arr).all())
        ):
            raise LabglassError(
                f"polygon part {k} has a coordinate that is not a finite number",
                path=path,
                record=rec,
            )
        polys.append(arr.astype(np.float64, copy=False).reshape(-1, 2))
    return {"polygons": polys}


def _parse_rle(seg: dict, path: Path, rec: str, h: int, w: int) -> dict[str, Any]:
    if "counts" not in seg or "size" not in seg:
        raise LabglassError("RLE needs 'counts' and 'size'", path=path, record=rec)
    size, counts = seg["size"], seg["counts"]
    if not (isinstance(size, list) and len(size) == 2):
        raise LabglassError("RLE 'size' must be [height, width]", path=path, record=rec)
    if [_int(size[0], path, rec, "RLE height"), _int(size[1], path, rec, "RLE width")] != [h, w]:
        raise LabglassError(
            f"RLE size {size} disagrees with image size [{h}, {w}]", path=path, record=rec
        )
    if isinstance(counts, str):
        problem = rle_counts_problem(counts, h, w)
        if problem:
            raise LabglassError(problem, path=path, record=rec)
        return {"rle": {"size": [h, w], "counts": counts}}
    if isinstance(counts, list):
        runs = np.asarray(counts) if counts else np.zeros(0, dtype=np.int64)
        ok = runs.ndim == 1 and runs.dtype.kind in "iu" and (runs.size == 0 or runs.min() >= 0)
        if not ok or int(runs.sum()) != h * w:
            raise LabglassError(
                "uncompressed RLE counts do not cover the image", path=path, record=rec
            )
        return {"rle": masks.uncompressed_to_rle({"size": [h, w], "counts": counts})}
    raise LabglassError("undecodable RLE 'counts'", path=path, record=rec)


def _parse_segmentation(
    seg: Any, path: Path, rec: str, h: int, w: int, strict: bool = True, has_bbox: bool = False
) -> dict[str, Any]:
    if isinstance(seg, list) and not seg and has_bbox:
        return {}  # box-only: the bbox is the whole annotation
    if isinstance(seg, list):
        return _parse_polygon(seg, path, rec, strict)
    if isinstance(seg, dict):
        return _parse_rle(seg, path, rec, h, w)
    raise LabglassError("segmentation must be a polygon list or an RLE dict", path=path, record=rec)


def check_coco_layout(doc: Any, path: Path) -> None:
    """Refuse a document that is not a COCO instances object (images, annotations, categories)."""
    if not isinstance(doc, dict):
        raise LabglassError("top level must be a JSON object", path=path)
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise LabglassError(f"missing or non-list '{key}'", path=path)


def dataset_from_coco(
    doc: Any, path: str | Path = "<coco>", *, strict: bool = True, notes: Counter | None = None
) -> Dataset:
    """Build the canonical dataset from a parsed COCO instances document.

    ``strict=False`` (used by validation) keeps polygon parts with fewer than 3 vertices, so
    they can be reported as findings instead of stopping the read. ``notes`` receives what was
    read differently from how it is stored (see the module docstring).
    """
    path = Path(path)
    notes = Counter() if notes is None else notes
    check_coco_layout(doc, path)
    taxonomy, id_map = coco_categories(doc["categories"], path, notes)
    images: dict[int, Image] = {}
    for i, im in enumerate(doc["images"]):
        rec = f"images[{i}]"
        if not isinstance(im, dict):
            raise LabglassError("image entry is not an object", path=path, record=rec)
        for key in ("id", "width", "height", "file_name"):
            if key not in im:
                raise LabglassError(f"missing '{key}'", path=path, record=rec)
        iid = _int(im["id"], path, rec, "id")
        w = _int(im["width"], path, rec, "width")
        h = _int(im["height"], path, rec, "height")
        if w <= 0 or h <= 0:
            raise LabglassError(f"non-positive image size {w}x{h}", path=path, record=rec)
        if iid in images:
            raise LabglassError(f"duplicate image id {iid}", path=path, record=rec)
        attrs = {
            k: v
            for k, v in im.items()
            if k not in ("id", "width", "height", "file_name", "labglass_provenance")
        }
        images[iid] = Image(
            id=iid,
            file_name=str(im["file_name"]),
            width=w,
            height=h,
            provenance=Provenance.from_dict(im.get("labglass_provenance")),
            attributes=attrs,
        )
    seen_ann: set[int] = set()
    for i, ann in enumerate(doc["annotations"]):
        rec = f"annotations[{i}]"
        if not isinstance(ann, dict):
            raise LabglassError("annotation entry is not an object", path=path, record=rec)
        for key in ("image_id", "category_id", "segmentation"):
            if key not in ann:
                raise LabglassError(f"missing '{key}'", path=path, record=rec)
        if "id" in ann:
            aid = _int(ann["id"], path, rec, "id")
            rec = f"annotations[{i}] (id {aid})"
            if aid in seen_ann:
                raise LabglassError(f"duplicate annotation id {aid}", path=path, record=rec)
            seen_ann.add(aid)
        else:
            aid = None
        iid = _int(ann["image_id"], path, rec, "image_id")
        if iid not in images:
            raise LabglassError(f"unknown image_id {iid}", path=path, record=rec)
        raw_cid = _int(ann["category_id"], path, rec, "category_id")
        if raw_cid not in id_map:
            raise LabglassError(f"unknown category_id {raw_cid}", path=path, record=rec)
        cid = id_map[raw_cid]
        if cid is None:
            notes["background_annotations_dropped"] += 1
            continue
        img = images[iid]
        has_bbox = ann.get("bbox") is not None
        seg = _parse_segmentation(
            ann["segmentation"], path, rec, img.height, img.width, strict, has_bbox
        )
        if not seg:
            notes["box_only_instances"] += 1
        attrs = dict(ann.get("attributes", {})) if isinstance(ann.get("attributes"), dict) else {}
        img.instances.append(
            Instance(
                category_id=cid,
                iscrowd=bool(ann.get("iscrowd", 0)),
                ignore=bool(ann.get("ignore", 0)),
                id=aid,
                score=float(ann["score"]) if "score" in ann else None,
                source_area=_num(ann["area"], path, rec, "area") if "area" in ann else None,
                source_bbox=_bbox(ann.get("bbox"), path, rec),
                attributes=attrs,
                source_ref=rec,
                **seg,
            )
        )
    low = min(seen_ann, default=1)
    if low < 1:
        # COCOeval keeps a match as the GT's id and reads 0 as "unmatched": a GT with id 0
        # (labelme2coco numbers from 0) could never be found, so ids move up, in order
        shift = 1 - low
        notes[f"annotation_ids_shifted_by:+{shift}"] += len(seen_ann)
        for img in images.values():
            for inst in img.instances:
                if inst.id is not None:
                    inst.id += shift
    for img in images.values():
        _fold_ignore_copies(img, notes)
    info = doc.get("info", {}) if isinstance(doc.get("info"), dict) else {}
    return Dataset(images=list(images.values()), taxonomy=taxonomy, info=dict(info))


def _fold_ignore_copies(img: Image, notes: Counter) -> None:
    """The per-category copies of one class-agnostic ignore region become that one region, at
    the place of its first copy (the writer's layout, so COCO round-trips)."""
    kept: list[Instance] = []
    seen: set[Any] = set()
    for inst in img.instances:
        if inst.ignore and inst.attributes.get("ignore_scope") == "all":
            key = inst.attributes.get("ignore_region")
            if key in seen:
                notes["ignore_region_copies_folded"] += 1
                continue
            seen.add(key)
            inst.category_id = IGNORE_ALL_ID
            inst.iscrowd = True
        kept.append(inst)
    img.instances = kept


def read_coco(path: str | Path, notes: Counter | None = None) -> Dataset:
    """Read a COCO instances file; LabglassError naming the file (and record) when it is bad."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LabglassError(
            f"not valid JSON (line {exc.lineno}, column {exc.colno})", path=path
        ) from None
    return dataset_from_coco(doc, path, notes=notes)


def dataset_to_coco(ds: Dataset) -> dict[str, Any]:
    """Serialise to a COCO instances document.

    Polygonal instances keep their polygons, RLE instances their compressed RLE, box-only
    instances ``"segmentation": []`` (as CVAT writes them); ``area`` is the pycocotools
    rasterisation, ``bbox`` as COCO computes it. A class-agnostic ignore region is written once
    per category, crowd and ignore, the copies sharing ``attributes.ignore_region``: COCOeval
    ignores a region only for the category it carries. Annotation ids are kept when every
    instance has one, otherwise renumbered 1..N in image order; the copies of a region take
    consecutive ids from the region's own id where those are free (so a file this function
    wrote reads back and writes again with the same ids), else new ids after the largest.
    """
    images = []
    anns = []
    keep_ids = all(inst.id is not None for _, inst in ds.iter_instances())
    next_id = 1
    n_copies = len(ds.taxonomy)
    used = {inst.id for _, inst in ds.iter_instances() if not inst.ignore_all}
    spare = max((i for i in used if i is not None), default=0) + 1
    for img in ds.images:
        entry: dict[str, Any] = {
            "id": img.id,
            "file_name": img.file_name,
            "width": img.width,
            "height": img.height,
        }
        entry.update(img.attributes)
        prov = img.provenance.to_dict()
        if prov:
            entry["labglass_provenance"] = prov
        images.append(entry)
        for inst in img.instances:
            if inst.polygons:
                seg: Any = [masks.polygon_to_coco(p) for p in inst.polygons]
            elif inst.rle is not None:
                seg = dict(inst.rle)
            else:
                seg = []
            ann: dict[str, Any] = {
                "id": inst.id if keep_ids else next_id,
                "image_id": img.id,
                "category_id": inst.category_id,
                "segmentation": seg,
                "area": inst.area(img.height, img.width),
                "bbox": inst.bbox(img.height, img.width),
                "iscrowd": int(inst.iscrowd),
            }
            if inst.ignore:
                ann["ignore"] = 1
            if inst.attributes:
                ann["attributes"] = dict(inst.attributes)
            if not inst.ignore_all:
                anns.append(ann)
                next_id += 1
                continue
            if not keep_ids:
                ids = list(range(next_id, next_id + n_copies))
                next_id += n_copies
            else:
                ids = list(range(inst.id, inst.id + n_copies))  # type: ignore[arg-type]
                if used.intersection(ids):
                    ids = list(range(spare, spare + n_copies))
                used.update(ids)
                spare = max(spare, ids[-1] + 1) if ids else spare
            for ann_id, cat in zip(ids, ds.taxonomy):
                anns.append(dict(ann, id=ann_id, category_id=cat.id, iscrowd=1))
    return {
        "info": dict(ds.info),
        "images": images,
        "annotations": anns,
        "categories": ds.taxonomy.to_coco(),
    }


def write_coco(ds: Dataset, path: str | Path, *, indent: int | None = None) -> Path:
    return write_json(path, dataset_to_coco(ds), indent=indent)


def load_coco(path: str | Path) -> tuple[Dataset, Counter]:
    """:func:`read_coco` for the format registry: the dataset on its own categories, and notes."""
    notes: Counter = Counter()
    ds = read_coco(path, notes)
    for _, inst in ds.iter_instances():
        if inst.ignore_all:
            notes["ignore_regions"] += 1
        elif inst.iscrowd:
            notes["crowd_regions"] += 1
        if inst.rle is not None:
            notes["rle_instances"] += 1
    return ds, notes


def coco_output_path(dst: str | Path) -> Path:
    """A COCO destination: a ``.json`` path as given, else ``DST/annotations.json``."""
    dst = Path(dst)
    return dst if dst.suffix.lower() == ".json" else dst / "annotations.json"
