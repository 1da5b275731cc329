"""CVAT for images 1.1 XML <-> the canonical dataset.

Read: ``<polygon>``, ``<box>`` (``rotation`` honoured), ``<ellipse>`` and ``<mask>`` are
instances; ``<polyline>``, ``<points>``, ``<cuboid>``, ``<skeleton>`` and ``<tag>`` have no area
and are skipped (counted). Shapes sharing a ``group_id`` *and* label are the parts of one
instance (a CVAT group may also tie different labels together; those stay separate instances
and keep ``group_id`` as an attribute). ``occluded``, ``z_order``, ``source`` and every
``<attribute>`` child become instance attributes; attributes ``iscrowd`` / ``ignore`` (true)
make crowd/ignore regions, and the label ``__ignore__`` a class-agnostic ignore region.
Declared labels (``<meta>//<labels>``) form the source category set, in declaration order.

CVAT mask RLE: comma-separated run lengths over the ``width x height`` box at ``left, top``
(``width = right - left + 1``), row-major, starting with a run of background pixels.

Write: one ``annotations.xml``; multi-part instances as shapes with a shared ``group_id``,
RLE instances as ``<mask>`` (lossless), crowd/ignore as attributes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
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
from ._common import Notes, WriteReport, parts_geometry, source_category

AREA_TAGS = ("polygon", "box", "mask", "ellipse")
NON_AREA_TAGS = ("polyline", "points", "cuboid", "skeleton", "tag")
_TRUE = ("1", "true", "yes")


def cvat_rle_decode(counts: list[int], width: int, height: int) -> np.ndarray:
    """CVAT mask RLE (row-major, background first) to a ``(height, width)`` 0/1 array."""
    total = width * height
    if sum(counts) != total:
        raise ValueError(f"runs sum to {sum(counts)}, box has {total} pixels")
    values = np.zeros(len(counts), dtype=np.uint8)
    values[1::2] = 1
    return np.repeat(values, counts).reshape(height, width)


def cvat_rle_encode(crop: np.ndarray) -> list[int]:
    """Row-major run lengths of a 0/1 array, starting with background (possibly 0)."""
    flat = (np.asarray(crop) > 0).astype(np.int8).reshape(-1)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat.size and flat[0] == 1:
        runs = [0, *runs]
    return [int(r) for r in runs]


def _f(el: ET.Element, key: str, path: Path, rec: str) -> float:
    v = el.get(key)
    if v is None:
        raise LabglassError(f"missing attribute '{key}'", path=path, record=rec)
    try:
        x = float(v)
    except ValueError:
        raise LabglassError(f"'{key}' is not a number: {v!r}", path=path, record=rec) from None
    if not math.isfinite(x):
        raise LabglassError(f"'{key}' is not finite", path=path, record=rec)
    return x


def _points(s: str | None, path: Path, rec: str) -> np.ndarray:
    if not s:
        raise LabglassError("missing 'points'", path=path, record=rec)
    try:
        pts = [tuple(float(c) for c in p.split(",")) for p in s.strip().split(";") if p.strip()]
    except ValueError:
        raise LabglassError(
            "'points' holds something that is not a number", path=path, record=rec
        ) from None
    if any(len(p) != 2 for p in pts):
        raise LabglassError("'points' must be 'x,y;x,y;...'", path=path, record=rec)
    arr = np.array(pts, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(arr)):
        raise LabglassError("'points' holds a non-finite value", path=path, record=rec)
    return arr


def _rotate(poly: np.ndarray, degrees: float) -> np.ndarray:
    if not degrees:
        return poly
    c = poly.mean(axis=0)
    t = math.radians(degrees)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return (poly - c) @ rot.T + c


def _ellipse(cx: float, cy: float, rx: float, ry: float, deg: float) -> np.ndarray:
    r = max(rx, ry, 1e-6)
    n = max(8, math.ceil(math.pi / math.acos(max(-1.0, 1.0 - 0.1 / r)))) if r > 0.1 else 8
    t = np.arange(n) * (2 * math.pi / n)
    poly = np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t)], axis=1)
    return _rotate(poly, deg)


def _geometry(el: ET.Element, h: int, w: int, path: Path, rec: str) -> tuple[Any, str]:
    tag = el.tag
    if tag == "polygon":
        return _points(el.get("points"), path, rec), "poly"
    if tag == "box":
        x0, y0 = _f(el, "xtl", path, rec), _f(el, "ytl", path, rec)
        x1, y1 = _f(el, "xbr", path, rec), _f(el, "ybr", path, rec)
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
        return _rotate(poly, float(el.get("rotation", 0) or 0)), "poly"
    if tag == "ellipse":
        cx, cy = _f(el, "cx", path, rec), _f(el, "cy", path, rec)
        rx, ry = _f(el, "rx", path, rec), _f(el, "ry", path, rec)
        return _ellipse(cx, cy, rx, ry, float(el.get("rotation", 0) or 0)), "poly"
    # mask
    left, top = int(_f(el, "left", path, rec)), int(_f(el, "top", path, rec))
    bw, bh = int(_f(el, "width", path, rec)), int(_f(el, "height", path, rec))
    if bw <= 0 or bh <= 0:
        raise LabglassError(f"mask box {bw}x{bh} is empty or negative", path=path, record=rec)
    try:
        counts = [int(c) for c in (el.get("rle") or "").replace(" ", "").split(",") if c != ""]
        if any(c < 0 for c in counts):
            raise ValueError("negative run")
        crop = cvat_rle_decode(counts, bw, bh)
    except ValueError as exc:
        raise LabglassError(f"bad mask 'rle' ({exc})", path=path, record=rec) from None
    full = np.zeros((h, w), dtype=np.uint8)
    ys0, xs0 = max(0, top), max(0, left)
    ys1, xs1 = min(h, top + bh), min(w, left + bw)
    if ys1 > ys0 and xs1 > xs0:
        full[ys0:ys1, xs0:xs1] = crop[ys0 - top : ys1 - top, xs0 - left : xs1 - left]
    return full, "mask"


def _parse_xml(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    except ET.ParseError as exc:
        line, col = exc.position
        raise LabglassError(f"not well-formed XML (line {line}, column {col})", path=path) from None


def load_cvat(src: Path) -> tuple[Dataset, Notes]:
    """Read a CVAT for images 1.1 XML (or a folder holding ``annotations.xml``) onto its own
    labels: the declared ones in declaration order, then any others first seen first."""
    src = Path(src)
    path = src / "annotations.xml" if src.is_dir() else src
    root = _parse_xml(path)
    if root.tag != "annotations":
        raise LabglassError(f"root element is <{root.tag}>, expected <annotations>", path=path)
    notes: Notes = Counter()
    declared = [el.text.strip() for el in root.iterfind("./meta//labels/label/name") if el.text]
    labels: dict[str, int] = {}
    for name in declared:
        labels.setdefault(name, len(labels) + 1)
    if root.find("track") is not None:
        raise LabglassError(
            "this is CVAT for video (<track>); export 'CVAT for images 1.1'", path=path
        )
    images: list[Image] = []
    seen_ids: set[int] = set()
    for k, im in enumerate(root.iterfind("image")):
        rec = f"image[{k}]"
        name = im.get("name")
        if not name:
            raise LabglassError("image without 'name'", path=path, record=rec)
        rec = f"image[{k}] ({name})"
        w = int(_f(im, "width", path, rec))
        h = int(_f(im, "height", path, rec))
        if w <= 0 or h <= 0:
            raise LabglassError(f"non-positive image size {w}x{h}", path=path, record=rec)
        iid = int(_f(im, "id", path, rec)) if im.get("id") is not None else k
        if iid in seen_ids:
            raise LabglassError(f"duplicate image id {iid}", path=path, record=rec)
        seen_ids.add(iid)
        groups: dict[tuple[str, Any], dict[str, Any]] = {}
        for j, el in enumerate(im):
            srec = f"{rec}, <{el.tag}> #{j}"
            if el.tag in NON_AREA_TAGS:
                notes[f"non_area_shapes_skipped:{el.tag}"] += 1
                continue
            if el.tag not in AREA_TAGS:
                notes[f"unknown_elements_skipped:{el.tag}"] += 1
                continue
            label = el.get("label")
            if not label:
                raise LabglassError("shape without 'label'", path=path, record=srec)
            geom, kind = _geometry(el, h, w, path, srec)
            attrs: dict[str, Any] = {}
            for a in el.iterfind("attribute"):
                if a.get("name"):
                    attrs[a.get("name")] = (a.text or "").strip()
            attrs["occluded"] = el.get("occluded", "0").strip().lower() in _TRUE
            if el.get("z_order") is not None:
                attrs["z_order"] = int(_f(el, "z_order", path, srec))
            gid = el.get("group_id")
            key = (label, ("g", gid)) if gid not in (None, "", "0") else (label, ("s", j))
            g = groups.setdefault(
                key, {"label": label, "polys": [], "bitmaps": [], "attrs": {}, "rec": srec}
            )
            (g["polys"] if kind == "poly" else g["bitmaps"]).append(geom)
            # parts of one instance: occluded if any part is, drawn at the highest z_order,
            # other attributes from the first part that has them
            for ak, av in attrs.items():
                if ak == "occluded":
                    g["attrs"][ak] = bool(g["attrs"].get(ak, False) or av)
                elif ak == "z_order":
                    g["attrs"][ak] = max(int(g["attrs"].get(ak, av)), int(av))
                else:
                    g["attrs"].setdefault(ak, av)
            if gid not in (None, "", "0"):
                g["attrs"]["group_id"] = int(gid) if gid.isdigit() else gid
        instances = []
        for g in groups.values():
            attrs = g["attrs"]
            cid, crowd, ignore = source_category(
                g["label"],
                labels,
                crowd=str(attrs.pop("iscrowd", "")).lower() in _TRUE,
                ignore=str(attrs.pop("ignore", "")).lower() in _TRUE,
            )
            geom_kw = parts_geometry(g["polys"], g["bitmaps"], h, w, notes)
            inst_id = attrs.pop("labglass_instance_id", None)
            instances.append(
                Instance(
                    category_id=cid,
                    iscrowd=crowd,
                    ignore=ignore,
                    id=int(inst_id) if inst_id not in (None, "") else None,
                    attributes=attrs,
                    source_ref=g["rec"],
                    **geom_kw,
                )
            )
        attrs = {}
        if im.get("subset"):
            attrs["subset"] = im.get("subset")
        images.append(
            Image(
                id=iid,
                file_name=name,
                width=w,
                height=h,
                instances=instances,
                provenance=Provenance(source_file=path.name),
                attributes=attrs,
            )
        )
    taxonomy = source_taxonomy(sorted(labels, key=labels.get))  # type: ignore[arg-type]
    return Dataset(images=images, taxonomy=taxonomy, info={"source_format": "cvat"}), notes


def _fmt(v: float) -> str:
    return repr(float(v))  # shortest round-trip form: COCO -> CVAT -> COCO keeps every digit


def _shape_elements(
    inst: Instance, label: str, group: int, h: int, w: int
) -> tuple[list[ET.Element], bool]:
    attrs = public_attributes(inst)
    common = {
        "label": label,
        "source": str(attrs.pop("source", "manual")),
        "occluded": "1" if attrs.pop("occluded", False) in (True, "1", "true") else "0",
        "z_order": str(int(attrs.pop("z_order", 0) or 0)),
    }
    attrs.pop("group_id", None)
    extra = dict(attrs)
    if label != IGNORE_LABEL:
        if inst.iscrowd:
            extra["iscrowd"] = "true"
        if inst.ignore:
            extra["ignore"] = "true"
    if inst.id is not None:
        extra["labglass_instance_id"] = str(inst.id)
    els: list[ET.Element] = []
    if inst.polygons:
        for poly in inst.polygons:
            el = ET.Element("polygon", dict(common))
            el.set("points", ";".join(f"{_fmt(x)},{_fmt(y)}" for x, y in poly))
            els.append(el)
    else:
        bitmap = masks.rle_to_mask(inst.rle)  # type: ignore[arg-type]
        bounds = masks.mask_pixel_bounds(bitmap)
        if bounds is None:
            return [], False
        x0, y0, x1, y1 = bounds  # inclusive: CVAT's box is right - left + 1 wide
        el = ET.Element("mask", dict(common))
        el.set("rle", ", ".join(str(r) for r in cvat_rle_encode(bitmap[y0 : y1 + 1, x0 : x1 + 1])))
        el.set("left", str(x0))
        el.set("top", str(y0))
        el.set("width", str(x1 - x0 + 1))
        el.set("height", str(y1 - y0 + 1))
        els.append(el)
    grouped = len(els) > 1
    for el in els:
        if grouped:
            el.set("group_id", str(group))
        for k, v in extra.items():
            a = ET.SubElement(el, "attribute", {"name": str(k)})
            a.text = v if isinstance(v, str) else str(v)
    return els, grouped


def write_cvat(ds: Dataset, dst: Path) -> WriteReport:
    """Write CVAT for images 1.1 XML to ``dst`` (a ``.xml`` path, or ``dst/annotations.xml``)."""
    dst = Path(dst)
    path = dst if dst.suffix.lower() == ".xml" else dst / "annotations.xml"
    rep = WriteReport()
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    meta = ET.SubElement(root, "meta")
    task = ET.SubElement(meta, "task")
    ET.SubElement(task, "size").text = str(len(ds.images))
    ET.SubElement(task, "mode").text = "annotation"
    labels_el = ET.SubElement(task, "labels")
    names = {c.id: c.name for c in ds.taxonomy}
    has_ignore = any(
        inst.attributes.get("ignore_scope") == "all" for _, inst in ds.iter_instances()
    )
    for n in [*ds.taxonomy.names, *([IGNORE_LABEL] if has_ignore else [])]:
        lab = ET.SubElement(labels_el, "label")
        ET.SubElement(lab, "name").text = n
        ET.SubElement(lab, "type").text = "any"
    for img in ds.images:
        im = ET.SubElement(
            root,
            "image",
            {
                "id": str(img.id),
                "name": img.file_name,
                "width": str(img.width),
                "height": str(img.height),
            },
        )
        if img.attributes.get("subset"):
            im.set("subset", str(img.attributes["subset"]))
        ordinary, regions = collapse_ignore_regions(img)
        group = 1
        for inst, label in [(i, names[i.category_id]) for i in ordinary] + [
            (r, IGNORE_LABEL) for r in regions
        ]:
            els, grouped = _shape_elements(inst, label, group, img.height, img.width)
            if not els:
                rep.lossy["empty_masks_skipped"] += 1
            im.extend(els)
            group += int(grouped)
    ET.indent(root, space="  ")
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    rep.paths.append(write_text(path, text))
    return rep
