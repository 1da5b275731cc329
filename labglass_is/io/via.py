"""VGG Image Annotator (VIA) JSON -> the canonical dataset (read only).

Accepted: VIA 1.x exports (``regions`` a dict keyed "0", "1", ...), VIA 2.x exports (``regions``
a list) and VIA 2.x project files (``_via_img_metadata`` inside). Region shapes ``polygon``,
``rect``, ``circle`` and ``ellipse`` are instances; ``point`` and ``polyline`` have no area and
are skipped (counted). VIA has no groups, so every region is one instance.

The label is a region attribute: ``label_attribute`` if given, else the only attribute, else
the first of ``label``, ``class``, ``name``, ``category``, ``type`` present. Regions that carry
no label (the Matterport balloon layout, copied by many one-class sets, has empty
``region_attributes``) take ``default_label``; without it they are an error naming the region
(no guessing of a class). VIA stores no image
size, so it comes from the image files (``images_dir``, default beside the JSON) or from file
attributes ``width``/``height``; a missing size is an error naming the file.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import source_taxonomy
from ._common import (
    Notes,
    check_dims,
    check_vertices,
    image_size,
    number,
    positive_int,
    read_json,
    source_category,
)
from .image_files import resolve_image_path

LABEL_KEYS = ("label", "class", "name", "category", "type")


def _label(
    region_attrs: Any, label_attribute: str | None, default_label: str | None, path: Path, rec: str
) -> tuple[str, bool]:
    """The region's label, and whether it is ``default_label`` for want of one."""
    if not isinstance(region_attrs, dict):
        raise LabglassError("region_attributes must be an object", path=path, record=rec)
    if label_attribute is not None:
        v = region_attrs.get(label_attribute)
    elif len(region_attrs) == 1:
        v = next(iter(region_attrs.values()))
    else:
        v = next((region_attrs[k] for k in LABEL_KEYS if k in region_attrs), None)
    if isinstance(v, dict):  # checkbox / dropdown attributes: {"beaker": true}
        chosen = [k for k, on in v.items() if on]
        v = chosen[0] if len(chosen) == 1 else None
    if isinstance(v, str) and v.strip():
        return v.strip(), False
    if default_label is not None:
        return default_label, True
    raise LabglassError(
        "no label in region_attributes (name the attribute with --label-attribute, or give "
        "every unlabelled region one with --default-label)",
        path=path,
        record=rec,
    )


def _attr_int(v: Any, path: Path, rec: str) -> int:
    """A size from ``file_attributes``, where VIA keeps every value as a string."""
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            raise LabglassError(
                f"file_attributes size {v[:20]!r} is not a number", path=path, record=rec
            ) from None
    return positive_int(v, path, rec, "file_attributes size")


def _shape(sa: Any, path: Path, rec: str) -> np.ndarray | None:
    if not isinstance(sa, dict) or "name" not in sa:
        raise LabglassError("shape_attributes needs a 'name'", path=path, record=rec)
    name = sa["name"]
    if name in ("polygon", "polyline"):
        xs, ys = sa.get("all_points_x"), sa.get("all_points_y")
        if not isinstance(xs, list) or not isinstance(ys, list) or len(xs) != len(ys):
            raise LabglassError(
                "all_points_x / all_points_y must be lists of equal length", path=path, record=rec
            )
        pts = np.array(
            [[number(x, path, rec, "x"), number(y, path, rec, "y")] for x, y in zip(xs, ys)],
            dtype=np.float64,
        ).reshape(-1, 2)
        return pts if name == "polygon" else None
    if name == "rect":
        x, y = number(sa.get("x"), path, rec, "x"), number(sa.get("y"), path, rec, "y")
        w, h = (
            number(sa.get("width"), path, rec, "width"),
            number(sa.get("height"), path, rec, "height"),
        )
        if w < 0 or h < 0:
            raise LabglassError(f"negative rect size {w}x{h}", path=path, record=rec)
        return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], dtype=np.float64)
    if name in ("circle", "ellipse"):
        cx, cy = number(sa.get("cx"), path, rec, "cx"), number(sa.get("cy"), path, rec, "cy")
        if name == "circle":
            rx = ry = number(sa.get("r"), path, rec, "r")
            theta = 0.0
        else:
            rx, ry = number(sa.get("rx"), path, rec, "rx"), number(sa.get("ry"), path, rec, "ry")
            theta = number(sa.get("theta", 0) or 0, path, rec, "theta")
        if rx < 0 or ry < 0:
            raise LabglassError("negative radius", path=path, record=rec)
        r = max(rx, ry)
        n = 8 if r <= 0.1 else max(8, math.ceil(math.pi / math.acos(1.0 - 0.1 / r)))
        t = np.arange(n) * (2 * math.pi / n)
        ex, ey = rx * np.cos(t), ry * np.sin(t)
        c, s = math.cos(theta), math.sin(theta)
        return np.stack([cx + c * ex - s * ey, cy + s * ex + c * ey], axis=1)
    if name == "point":
        return None
    raise LabglassError(f"unknown region shape {name!r}", path=path, record=rec)


def load_via(
    src: Path,
    *,
    images_dir: Path | None = None,
    label_attribute: str | None = None,
    default_label: str | None = None,
    allow_outside_root: bool = False,
) -> tuple[Dataset, Notes]:
    """Read a VIA 1.x/2.x JSON onto its own labels (see the module docstring). A file name that
    leads outside ``images_dir`` is refused unless ``allow_outside_root``."""
    path = Path(src)
    if default_label is not None and not default_label.strip():
        raise LabglassError("the default label must not be empty")
    default_label = None if default_label is None else default_label.strip()
    doc = read_json(path)
    if isinstance(doc, dict) and isinstance(doc.get("_via_img_metadata"), dict):
        doc = doc["_via_img_metadata"]
    if not isinstance(doc, dict):
        raise LabglassError("expected an object of images keyed by 'filename+size'", path=path)
    images_dir = Path(images_dir) if images_dir is not None else path.parent
    notes: Notes = Counter()
    labels: dict[str, int] = {}
    images: list[Image] = []
    for k, (key, entry) in enumerate(doc.items()):
        rec = f"{key!r}"
        if not isinstance(entry, dict) or not isinstance(entry.get("filename"), str):
            raise LabglassError("entry needs a 'filename'", path=path, record=rec)
        fname = entry["filename"]
        regions = entry.get("regions", [])
        if isinstance(regions, dict):  # VIA 1.x
            regions = [
                regions[r] for r in sorted(regions, key=lambda s: int(s) if str(s).isdigit() else 0)
            ]
        if not isinstance(regions, list):
            raise LabglassError(
                "'regions' must be a list (2.x) or an object (1.x)", path=path, record=rec
            )
        fa = entry.get("file_attributes") if isinstance(entry.get("file_attributes"), dict) else {}
        image_file = resolve_image_path(
            images_dir, fname, allow_outside=allow_outside_root, annotation=path, record=rec
        )
        size = image_size(image_file)
        if size is None and "width" in fa and "height" in fa:
            size = (_attr_int(fa["width"], path, rec), _attr_int(fa["height"], path, rec))
        if size is not None:
            check_dims(size[0], size[1], path, rec)
        if size is None:
            raise LabglassError(
                "image size unknown: VIA stores none and the image file is not readable "
                f"(looked in {images_dir}; pass --images)",
                path=path,
                record=rec,
            )
        instances: list[Instance] = []
        for j, reg in enumerate(regions):
            rrec = f"{rec}, regions[{j}]"
            if not isinstance(reg, dict):
                raise LabglassError("region is not an object", path=path, record=rrec)
            poly = _shape(reg.get("shape_attributes"), path, rrec)
            if poly is None:
                notes["non_area_shapes_skipped"] += 1
                continue
            check_vertices(poly, size[0], size[1], path, rrec)
            label, defaulted = _label(
                reg.get("region_attributes", {}), label_attribute, default_label, path, rrec
            )
            if defaulted:
                notes["regions_given_the_default_label"] += 1
            attrs = {
                a: v
                for a, v in reg.get("region_attributes", {}).items()
                if isinstance(v, (str, int, float, bool))
            }
            cid, crowd, ignore = source_category(label, labels, crowd=False, ignore=False)
            instances.append(
                Instance(
                    category_id=cid,
                    polygons=[poly],
                    iscrowd=crowd,
                    ignore=ignore,
                    attributes=attrs,
                    source_ref=rrec,
                )
            )
        img = Image(
            id=k + 1,
            file_name=fname,
            width=size[0],
            height=size[1],
            instances=instances,
            provenance=Provenance(source_file=path.name),
            source_image=image_file,
        )
        images.append(img)
    taxonomy = source_taxonomy(sorted(labels, key=labels.get))  # type: ignore[arg-type]
    return Dataset(images=images, taxonomy=taxonomy, info={"source_format": "via"}), notes
