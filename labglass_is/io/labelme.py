"""LabelMe JSON (one file per image) <-> the canonical dataset.

Reading: ``polygon``, ``rectangle``, ``circle`` and ``mask`` shapes are instances; shapes with
the same ``(label, group_id)`` (``group_id`` not null) are the parts of one instance, as in
labelme's own ``labelme2coco``; ``__ignore__`` is a class-agnostic ignore region; a shape flag
``ignore`` or ``iscrowd`` makes a class-specific crowd/ignore region. ``point``, ``line``,
``linestrip`` and ``points`` shapes have no area and are skipped (counted). ``imageData`` is
carried along (so a conversion can write the image out) but never required.

Writing: one JSON per image at ``out_dir/<file_name with .json>``, multi-part instances as one
``group_id``, RLE instances as labelme ``mask`` shapes (lossless; labelme >= 5.3) or, with
``rle_as="polygon"``, traced outlines (holes counted). labelme opens the image from
``imageData``, else from ``imagePath`` relative to the JSON, so ``imagePath`` is the real image
relative to the JSON wherever that is; an image known only by its bytes stays embedded; an
image found nowhere is counted as ``images_unresolved`` (the file cannot be opened). Embedded
images are stored with their EXIF orientation applied, as labelme does, because labelme checks
``imageHeight``/``imageWidth`` against the decoded bytes. Box-only instances are left out
(counted): a labelme rectangle is read back as a polygon, i.e. a mask.
The image id, instance ids and provenance travel in extra keys that labelme keeps when it
re-saves a file, so COCO -> LabelMe -> COCO keeps them.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks
from ..atomic import write_text
from ..dataset import Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import (
    IGNORE_LABEL,
    collapse_ignore_regions,
    public_attributes,
    source_taxonomy,
)
from ..progress import Progress
from ._common import (
    Notes,
    WriteReport,
    check_dims,
    check_vertices,
    common_root,
    decode_image_bytes,
    displayed_image_bytes,
    image_source,
    list_files,
    number,
    parts_geometry,
    png_bytes,
    points_array,
    positive_int,
    read_json,
    rel_posix,
    source_category,
    without_box_only,
)
from .image_files import check_inside_root, probe_image_bytes, probe_image_file

LABELME_VERSION = "5.4.1"
AREA_SHAPES = ("polygon", "rectangle", "circle", "mask")
NON_AREA_SHAPES = ("point", "points", "line", "linestrip")


def circle_to_polygon(
    center: np.ndarray, edge: np.ndarray, *, max_error: float = 0.1
) -> np.ndarray:
    """The circle as an inscribed regular polygon, within ``max_error`` px of the true outline.

    labelme stores a circle as its centre and one point on it. The vertex count is the smallest
    that keeps each chord's sagitta under ``max_error`` pixels.
    """
    r = float(np.hypot(*(edge - center)))
    if r <= max_error:
        n = 8
    else:
        n = max(8, math.ceil(math.pi / math.acos(1.0 - max_error / r)))
    t = np.arange(n) * (2.0 * math.pi / n)
    return np.stack([center[0] + r * np.cos(t), center[1] + r * np.sin(t)], axis=1)


def rectangle_to_polygon(p: np.ndarray) -> np.ndarray:
    (x0, y0), (x1, y1) = p.min(axis=0), p.max(axis=0)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _mask_shape(shape: dict, pts: np.ndarray, h: int, w: int, path: Path, rec: str) -> np.ndarray:
    data = shape.get("mask")
    if not isinstance(data, str):
        raise LabglassError("mask shape without a base64 'mask'", path=path, record=rec)
    try:
        raw = base64.b64decode(data, validate=False)
    except (binascii.Error, ValueError):
        raise LabglassError("mask is not valid base64", path=path, record=rec) from None
    crop = decode_image_bytes(raw, path, rec)
    if crop.ndim == 3:
        crop = crop[..., 0]
    full = np.zeros((h, w), dtype=np.uint8)
    x0 = int(round(pts[:, 0].min()))
    y0 = int(round(pts[:, 1].min()))
    ch, cw = crop.shape
    ys0, xs0 = max(0, y0), max(0, x0)
    ys1, xs1 = min(h, y0 + ch), min(w, x0 + cw)
    if ys1 > ys0 and xs1 > xs0:
        full[ys0:ys1, xs0:xs1] = crop[ys0 - y0 : ys1 - y0, xs0 - x0 : xs1 - x0] > 0
    return full


def _shape_parts(
    shape: dict, h: int, w: int, path: Path, rec: str
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(polygon, None) or (None, bitmap) for one area shape."""
    stype = shape.get("shape_type") or "polygon"
    pts = points_array(shape.get("points"), path, rec)
    check_vertices(pts, w, h, path, rec)
    if stype == "polygon":
        return pts, None
    if stype == "rectangle":
        if len(pts) != 2 and len(pts) != 4:
            raise LabglassError(f"rectangle needs 2 points, has {len(pts)}", path=path, record=rec)
        return rectangle_to_polygon(pts), None
    if stype == "circle":
        if len(pts) != 2:
            raise LabglassError(f"circle needs 2 points, has {len(pts)}", path=path, record=rec)
        return circle_to_polygon(pts[0], pts[1]), None
    if len(pts) < 1:
        raise LabglassError("mask shape needs its top-left point", path=path, record=rec)
    return None, _mask_shape(shape, pts, h, w, path, rec)


def _read_one(
    path: Path, root: Path, labels: dict[str, int], notes: Notes
) -> tuple[Image, int | None]:
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise LabglassError("top level must be a JSON object (a LabelMe file)", path=path)
    if not isinstance(doc.get("shapes", []), list):
        raise LabglassError("'shapes' must be a list", path=path)
    for key in ("shapes", "imageHeight", "imageWidth"):
        if key not in doc:
            raise LabglassError(f"missing '{key}' (not a LabelMe file?)", path=path)
    h = positive_int(doc["imageHeight"], path, "imageHeight", "imageHeight")
    w = positive_int(doc["imageWidth"], path, "imageWidth", "imageWidth")
    check_dims(w, h, path, "imageWidth/imageHeight")
    image_path = doc.get("imagePath")
    if not isinstance(image_path, str) or not image_path:
        raise LabglassError("missing or empty 'imagePath'", path=path)
    image_path = image_path.replace("\\", "/")  # files saved by labelme on Windows
    shapes = doc["shapes"]
    if not isinstance(shapes, list):
        raise LabglassError("'shapes' must be a list", path=path)
    # (label, group key) -> list of parts, in first-seen order
    groups: dict[tuple[str, Any], dict[str, Any]] = {}
    for k, shape in enumerate(shapes):
        rec = f"shapes[{k}]"
        if not isinstance(shape, dict):
            raise LabglassError("shape is not an object", path=path, record=rec)
        label = shape.get("label")
        if not isinstance(label, str) or not label:
            raise LabglassError("shape needs a non-empty string 'label'", path=path, record=rec)
        rec = f"shapes[{k}] ({label!r})"
        stype = shape.get("shape_type") or "polygon"
        if stype in NON_AREA_SHAPES:
            notes[f"non_area_shapes_skipped:{stype}"] += 1
            points_array(shape.get("points"), path, rec)  # still refuse garbage
            continue
        if stype not in AREA_SHAPES:
            raise LabglassError(f"unknown shape_type {stype!r}", path=path, record=rec)
        if stype == "circle":
            notes["circles_as_polygons"] += 1
        gid = shape.get("group_id")
        if gid is not None and (isinstance(gid, bool) or not isinstance(gid, (int, str))):
            raise LabglassError("group_id must be an integer or null", path=path, record=rec)
        poly, bitmap = _shape_parts(shape, h, w, path, rec)
        key = (label, ("g", gid) if gid is not None else ("s", k))
        flags = shape.get("flags") if isinstance(shape.get("flags"), dict) else {}
        g = groups.setdefault(
            key,
            {"label": label, "polys": [], "bitmaps": [], "flags": {}, "rec": rec, "extra": {}},
        )
        if poly is not None:
            g["polys"].append(poly)
        else:
            g["bitmaps"].append(bitmap)
        g["flags"].update(flags)
        if isinstance(shape.get("description"), str) and shape["description"]:
            g["extra"]["description"] = shape["description"]
        if isinstance(shape.get("attributes"), dict):
            g["extra"].update(shape["attributes"])
        if "labglass_instance_id" in shape and "id" not in g:
            g["id"] = int(number(shape["labglass_instance_id"], path, rec, "labglass_instance_id"))
        if gid is not None:
            g["extra"]["group_id"] = gid
    instances: list[Instance] = []
    for g in groups.values():
        flags = g["flags"]
        attrs = {k: v for k, v in flags.items() if k not in ("iscrowd", "crowd", "ignore")}
        attrs.update(g["extra"])
        attrs.pop("group_id", None)
        cid, crowd, ignore = source_category(
            g["label"],
            labels,
            crowd=bool(flags.get("iscrowd") or flags.get("crowd")),
            ignore=bool(flags.get("ignore")),
        )
        geom = parts_geometry(g["polys"], g["bitmaps"], h, w, notes)
        instances.append(
            Instance(
                category_id=cid,
                iscrowd=crowd,
                ignore=ignore,
                id=g.get("id"),
                attributes=attrs,
                source_ref=g["rec"],
                **geom,
            )
        )
    img_file = Path(os.path.normpath(os.path.join(os.path.abspath(path.parent), image_path)))
    prov = doc.get("labglass_provenance")
    provenance = (
        Provenance.from_dict(prov)
        if isinstance(prov, dict)
        else Provenance(source_file=rel_posix(path, root))
    )
    attrs = doc.get("labglass_image_attributes")
    img = Image(
        id=0,
        file_name=rel_posix(img_file, root),
        width=w,
        height=h,
        instances=instances,
        provenance=provenance,
        attributes=dict(attrs) if isinstance(attrs, dict) else {},
        source_image=img_file,
    )
    if doc.get("flags") and isinstance(doc["flags"], dict):
        img.attributes.setdefault("flags", dict(doc["flags"]))
    data = doc.get("imageData")
    if isinstance(data, str) and data:
        try:
            img.image_bytes = base64.b64decode(data, validate=False)
        except (binascii.Error, ValueError):
            raise LabglassError("imageData is not valid base64", path=path) from None
        notes["embedded_images"] += 1
    want_id = doc.get("labglass_image_id")
    if want_id is not None:
        want_id = int(number(want_id, path, "labglass_image_id", "labglass_image_id"))
    return img, want_id


def load_labelme(
    src: Path | list[Path], *, image_root: Path | None = None, allow_outside_root: bool = True
) -> tuple[Dataset, Notes]:
    """Read LabelMe files onto their own label set (ids 1..N in first-seen order).

    ``src`` is a file, a list of files, or a folder (searched recursively, sorted). Image
    ``file_name`` values are relative to ``image_root`` (default: the folder, or the common
    folder of the files). Image ids come from ``labglass_image_id`` when every file has a
    distinct one (files written by :func:`write_labelme`), else 1..N in file order. An
    ``imagePath`` that leads to a file outside ``image_root`` (``..``, an absolute path, a
    symlink) is refused when ``allow_outside_root`` is False. It is True by default: labelme
    saves ``../images/a.jpg`` for a JSON kept apart from its image (this project's synthetic
    scenes are laid out so), and reading only names the file; the conversion turns it off where
    the writer would pull the file's bytes into the output (docs/reliability.md).
    """
    files = list_files(src, (".json",), "LabelMe JSON files")
    if image_root is None:
        image_root = (
            Path(src) if not isinstance(src, (list, tuple)) and Path(src).is_dir() else None
        )
        image_root = image_root or common_root(files)
    labels: dict[str, int] = {}
    notes: Notes = Counter()
    images: list[Image] = []
    wanted: list[int | None] = []
    for f in Progress(len(files), "read labelme", unit="file", silent_if_quick=True).wrap(files):
        img, want = _read_one(f, image_root, labels, notes)
        if img.source_image is not None:
            check_inside_root(
                img.source_image,
                image_root,
                allow_outside=allow_outside_root,
                annotation=f,
                record=f"imagePath ({img.file_name})",
            )
        images.append(img)
        wanted.append(want)
    use_wanted = all(w is not None for w in wanted) and len(set(wanted)) == len(wanted)
    for k, img in enumerate(images):
        img.id = wanted[k] if use_wanted else k + 1  # type: ignore[assignment]
    taxonomy = source_taxonomy(sorted(labels, key=labels.get))  # type: ignore[arg-type]
    ds = Dataset(images=images, taxonomy=taxonomy, info={"source_format": "labelme"})
    return ds, notes


def _json_path(out_dir: Path, file_name: str) -> Path:
    rel = Path(file_name)
    if rel.is_absolute() or ".." in rel.parts:
        rel = Path(rel.name)
    return out_dir / rel.with_suffix(".json")


def _polygon_shapes(
    label: str, polys: list[np.ndarray], group: int | None, flags: dict, extra: dict
) -> list[dict]:
    out = []
    for poly in polys:
        s: dict[str, Any] = {
            "label": label,
            "points": [[float(x), float(y)] for x, y in np.asarray(poly)],
            "group_id": group,
            "description": extra.get("description", ""),
            "shape_type": "polygon",
            "flags": dict(flags),
            "mask": None,
        }
        out.append(s)
    return out


def _mask_shape_dict(
    label: str, bitmap: np.ndarray, bounds: tuple[int, int, int, int], flags: dict
) -> dict:
    x0, y0, x1, y1 = bounds  # labelme's two points are the first and last pixel, inclusive
    crop = bitmap[y0 : y1 + 1, x0 : x1 + 1]
    return {
        "label": label,
        "points": [[float(x0), float(y0)], [float(x1), float(y1)]],
        "group_id": None,
        "description": "",
        "shape_type": "mask",
        "flags": dict(flags),
        "mask": base64.b64encode(png_bytes(crop)).decode("ascii"),
    }


def _instance_shapes(
    ds: Dataset, img: Image, inst: Instance, label: str, group: int, rle_as: str, rep: WriteReport
) -> tuple[list[dict], bool]:
    """Shapes for one instance; returns (shapes, used_group)."""
    attrs = public_attributes(inst)
    flags: dict[str, Any] = {k: v for k, v in attrs.items() if isinstance(v, bool)}
    extra = {k: v for k, v in attrs.items() if not isinstance(v, bool)}
    if label != IGNORE_LABEL:
        if inst.iscrowd:
            flags["iscrowd"] = True
        if inst.ignore:
            flags["ignore"] = True
    if inst.polygons:
        parts = inst.polygons
        gid = group if len(parts) > 1 else None
        shapes = _polygon_shapes(label, parts, gid, flags, extra)
    else:
        bitmap = masks.rle_to_mask(inst.rle)  # type: ignore[arg-type]
        bounds = masks.mask_pixel_bounds(bitmap)
        if bounds is None:
            rep.lossy["empty_masks_skipped"] += 1
            return [], False
        if rle_as == "mask":
            shapes = [_mask_shape_dict(label, bitmap, bounds, flags)]
            gid = None
        else:
            res = masks.mask_to_polygons_exact(bitmap)
            rep.lossy["rle_to_polygon"] += 1
            rep.lossy["holes_dropped"] += res.holes_dropped
            rep.lossy["tiny_parts_dropped"] += res.tiny_parts_dropped
            if not res.polygons:
                rep.lossy["empty_masks_skipped"] += 1
                return [], False
            gid = group if len(res.polygons) > 1 else None
            shapes = _polygon_shapes(label, res.polygons, gid, flags, extra)
    if shapes:
        if inst.id is not None:
            shapes[0]["labglass_instance_id"] = int(inst.id)
        other = {k: v for k, v in extra.items() if k != "description"}
        if other:
            shapes[0]["attributes"] = other
    return shapes, gid is not None


def write_labelme(
    ds: Dataset,
    out_dir: Path,
    *,
    image_root: Path | None = None,
    embed_images: bool = False,
    rle_as: str = "mask",
    allow_outside_root: bool = False,
) -> WriteReport:
    """Write one LabelMe JSON per image into ``out_dir``; returns the paths and what was lossy.

    The JSON of image ``file_name`` is ``out_dir/<file_name>.json`` (sub-folders kept).
    ``imagePath`` is ``image_root/file_name``, else the file the reader found, relative to the
    JSON. ``embed_images`` stores the image bytes in ``imageData`` (the source's own embedded
    bytes, else the file); without it, an image that exists only as the source's embedded bytes
    is embedded all the same, and one that exists nowhere keeps its bare name as ``imagePath``
    and is counted (``images.missing``, lossy ``images_unresolved``). ``rle_as`` writes RLE
    instances as ``mask`` shapes or traced ``polygon`` outlines. Each file is written
    atomically. Before anything is written, ``image_root/file_name`` must stay inside
    ``image_root`` (unless ``allow_outside_root``) and every image to embed must be an image
    within the size limits (:mod:`~labglass_is.io.image_files`).
    """
    if rle_as not in ("mask", "polygon"):
        raise LabglassError(f"rle_as must be 'mask' or 'polygon', got {rle_as!r}")
    out_dir = Path(out_dir)
    names = {c.id: c.name for c in ds.taxonomy}
    rep = WriteReport()
    ds, n_box_only = without_box_only(ds)
    if n_box_only:
        rep.lossy["box_only_dropped"] += n_box_only
    targets: dict[Path, int] = {}
    for img in ds.images:
        jp = _json_path(out_dir, img.file_name)
        if jp in targets:
            raise LabglassError(
                f"images {targets[jp]} and {img.id} would both be written to {jp.name}",
                record=f"image {img.id} ({img.file_name})",
            )
        targets[jp] = img.id
        rec = f"image {img.id} ({img.file_name})"
        src = image_source(img, image_root, allow_outside=allow_outside_root)
        if embed_images and img.image_bytes is None:
            if src is None or not src.is_file():
                raise LabglassError(
                    "cannot embed image: file not found (give the image folder)",
                    path=src,
                    record=rec,
                )
            probe_image_file(src, record=rec, exif=False)
        elif img.image_bytes is not None and (embed_images or src is None or not src.is_file()):
            probe_image_bytes(img.image_bytes, record=f"{rec}, embedded image data", exif=False)
    bar = Progress(len(ds.images), "write labelme", unit="file", silent_if_quick=True)
    for img in bar.wrap(ds.images):
        jp = _json_path(out_dir, img.file_name)
        found = image_source(img, image_root, allow_outside=allow_outside_root)
        embed = embed_images
        if found is not None and found.is_file():
            image_path = rel_posix(found, jp.parent)
            rep.images["referenced"] += 1
        else:
            image_path = Path(img.file_name).name
            if img.image_bytes is not None:
                embed = True  # the source's own bytes are the only copy of the image
                rep.images["embedded_from_source"] += 1
            elif not embed_images:
                rep.images["missing"] += 1
                rep.lossy["images_unresolved"] += 1
        ordinary, regions = collapse_ignore_regions(img)
        shapes: list[dict] = []
        group = 1
        for inst in ordinary:
            label = names.get(inst.category_id)
            if label is None:
                raise LabglassError(
                    f"category_id {inst.category_id} is not in the dataset's categories",
                    record=f"image {img.id}, {inst.source_ref or 'instance'}",
                )
            s, used = _instance_shapes(ds, img, inst, label, group, rle_as, rep)
            shapes.extend(s)
            group += int(used)
        for inst in regions:
            s, used = _instance_shapes(ds, img, inst, IGNORE_LABEL, group, rle_as, rep)
            shapes.extend(s)
            group += int(used)
        data = None
        if embed:
            raw = img.image_bytes
            if raw is None:
                raw = found.read_bytes()  # type: ignore[union-attr]
            raw, turned = displayed_image_bytes(
                raw, path=found, record=f"image {img.id} ({img.file_name})"
            )
            if turned:
                rep.images["embedded_exif_applied"] += 1
            data = base64.b64encode(raw).decode("ascii")
        doc: dict[str, Any] = {
            "version": LABELME_VERSION,
            "flags": dict(img.attributes.get("flags", {})),
            "shapes": shapes,
            "imagePath": image_path,
            "imageData": data,
            "imageHeight": img.height,
            "imageWidth": img.width,
            "labglass_image_id": img.id,
        }
        prov = img.provenance.to_dict()
        if prov:
            doc["labglass_provenance"] = prov
        other_attrs = {k: v for k, v in img.attributes.items() if k != "flags"}
        if other_attrs:
            doc["labglass_image_attributes"] = other_attrs
        text = json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
        rep.paths.append(write_text(jp, text))
    return rep
