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
from ..masks import rle_counts_problem, rle_run_lengths
from ._common import RecordError, check_dims, check_vertices, flag01, number, read_json

__all__ = ["rle_counts_problem", "rle_run_lengths"]  # re-exported: their home is masks


def _num(v: Any, path: Path, rec: str, what: str) -> float:
    if type(v) is float and math.isfinite(v):  # the common case, without isinstance's generality
        return v
    return number(v, path, rec, what)


def _int(v: Any, path: Path, rec: str, what: str) -> int:
    if type(v) is int:
        return v
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or float(v) != int(v)
    ):
        raise RecordError(
            f"{what} must be an integer, got {repr(v)[:20]}",
            code="invalid_number",
            path=path,
            record=rec,
        )
    return int(v)


def _bbox(v: Any, path: Path, rec: str) -> list[float] | None:
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 4:
        raise RecordError("bbox must be [x, y, w, h]", code="invalid_bbox", path=path, record=rec)
    return [_num(x, path, rec, "bbox value") for x in v]


def _area(v: Any, path: Path, rec: str) -> float:
    area = _num(v, path, rec, "area")
    if area < 0:
        raise RecordError(
            f"area must not be negative, got {area:g}", code="negative_area", path=path, record=rec
        )
    return area


def _parse_polygon(seg: list, path: Path, rec: str, strict: bool, h: int, w: int) -> dict[str, Any]:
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
        ):
            raise RecordError(
                f"polygon part {k} has a coordinate that is not a finite number",
                code="invalid_coordinates",
                path=path,
                record=rec,
            )
        pts = arr.astype(np.float64, copy=False).reshape(-1, 2)
        # NaN, inf and far-off vertices: pycocotools would allocate by the coordinate span
        check_vertices(pts, w, h, path, f"{rec}, polygon part {k}")
        polys.append(pts)
    return {"polygons": polys}


def _parse_rle(seg: dict, path: Path, rec: str, h: int, w: int) -> dict[str, Any]:
    if "counts" not in seg or "size" not in seg:
        raise RecordError(
            "RLE needs 'counts' and 'size'", code="invalid_rle", path=path, record=rec
        )
    problem = masks.rle_problem(seg, h, w)
    if problem:
        code = "rle_size_mismatch" if problem.startswith("RLE size") else "invalid_rle"
        raise RecordError(problem, code=code, path=path, record=rec)
    if isinstance(seg["counts"], list):
        return {"rle": masks.uncompressed_to_rle({"size": [h, w], "counts": seg["counts"]})}
    return {"rle": {"size": [h, w], "counts": seg["counts"]}}


def _parse_segmentation(
    seg: Any, path: Path, rec: str, h: int, w: int, strict: bool = True, has_bbox: bool = False
) -> dict[str, Any]:
    if isinstance(seg, list) and not seg and has_bbox:
        return {}  # box-only: the bbox is the whole annotation
    if isinstance(seg, list):
        return _parse_polygon(seg, path, rec, strict, h, w)
    if isinstance(seg, dict):
        return _parse_rle(seg, path, rec, h, w)
    raise RecordError(
        "segmentation must be a polygon list or an RLE dict",
        code="invalid_segmentation",
        path=path,
        record=rec,
    )


def check_coco_layout(doc: Any, path: Path) -> None:
    """Refuse a document that is not a COCO instances object (images, annotations, categories)."""
    if not isinstance(doc, dict):
        raise LabglassError("top level must be a JSON object", path=path)
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise LabglassError(f"missing or non-list '{key}'", path=path)


def dataset_from_coco(
    doc: Any,
    path: str | Path = "<coco>",
    *,
    strict: bool = True,
    notes: Counter | None = None,
    problems: list[RecordError] | None = None,
) -> Dataset:
    """Build the canonical dataset from a parsed COCO instances document.

    ``strict=False`` (used by validation) keeps polygon parts with fewer than 3 vertices, so
    they can be reported as findings instead of stopping the read. ``notes`` receives what was
    read differently from how it is stored (see the module docstring). With ``problems`` (also
    validation's), an annotation with a bad value (:class:`~labglass_is.io._common.RecordError`:
    coordinates, RLE, flags, area) is left out and its error appended there, instead of
    stopping the read; every value is checked either way, before any of it is rasterised.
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
        check_dims(w, h, path, rec)
        if not isinstance(im["file_name"], str) or not im["file_name"]:
            raise LabglassError("file_name must be a non-empty string", path=path, record=rec)
        if iid in images:
            raise LabglassError(f"duplicate image id {iid}", path=path, record=rec)
        attrs = {
            k: v
            for k, v in im.items()
            if k not in ("id", "width", "height", "file_name", "labglass_provenance")
        }
        images[iid] = Image(
            id=iid,
            file_name=im["file_name"],
            width=w,
            height=h,
            provenance=_provenance(im.get("labglass_provenance"), path, rec),
            attributes=attrs,
        )
    seen_ann: set[int] = set()
    for i, ann in enumerate(doc["annotations"]):
        if problems is None:
            _read_annotation(ann, i, path, images, id_map, seen_ann, strict, notes)
            continue
        try:
            _read_annotation(ann, i, path, images, id_map, seen_ann, strict, notes)
        except RecordError as exc:
            problems.append(exc)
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


def _provenance(d: Any, path: Path, rec: str) -> Provenance:
    if d is not None and not isinstance(d, dict):
        raise LabglassError("labglass_provenance must be an object", path=path, record=rec)
    try:
        return Provenance.from_dict(d)
    except (TypeError, ValueError, OverflowError) as exc:
        raise LabglassError(f"bad labglass_provenance ({exc})", path=path, record=rec) from None


def _read_annotation(
    ann: Any,
    i: int,
    path: Path,
    images: dict[int, Image],
    id_map: dict[int, int | None],
    seen_ann: set[int],
    strict: bool,
    notes: Counter,
) -> None:
    """Check one annotation record and append its instance to its image."""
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
        return
    img = images[iid]
    has_bbox = ann.get("bbox") is not None
    seg = _parse_segmentation(
        ann["segmentation"], path, rec, img.height, img.width, strict, has_bbox
    )
    if not seg:
        notes["box_only_instances"] += 1
    attrs = dict(ann["attributes"]) if isinstance(ann.get("attributes"), dict) else {}
    img.instances.append(
        Instance(
            category_id=cid,
            iscrowd=flag01(ann.get("iscrowd", 0), path, rec, "iscrowd"),
            ignore=flag01(ann.get("ignore", 0), path, rec, "ignore"),
            id=aid,
            score=_num(ann["score"], path, rec, "score") if "score" in ann else None,
            source_area=_area(ann["area"], path, rec) if "area" in ann else None,
            source_bbox=_bbox(ann.get("bbox"), path, rec),
            attributes=attrs,
            source_ref=rec,
            **seg,
        )
    )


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
    return dataset_from_coco(read_json(path, expect=dict), path, notes=notes)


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
