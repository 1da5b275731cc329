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
(``width = right - left + 1``), row-major, starting with a run of background pixels. Real CVAT
exports often stop before the box ends (the trailing background run left out); such a mask is
padded with background, as CVAT's own decoder (cvat-core ``rle2Mask``, a zero-filled box)
reads it, and counted (``short_masks_padded``, a lossy step in the conversion report).
Datumaro passes the short runs to pycocotools, whose decoder leaves the rest of the box unset
(not reliably zero). Runs that overflow the box are an error.

A task export's images carry no ``subset``; the task's ``<subset>`` (when not ``default``) is
the subset of all of them. A project export's images carry ``subset`` (and ``task_id``).

Write: one ``annotations.xml`` in the layout CVAT itself exports, so that CVAT and Datumaro's
CVAT importer read it. Images on one subset (or none) make a *task* export
(``<meta><task>``, images without ``subset``); images on several subsets make a *project*
export (``<meta><project>`` with one task per subset, each image with ``subset`` and
``task_id``). Datumaro reads a task file as one subset and skips every image whose ``subset``
differs from it, so the two must not be mixed. Labels declare the attributes their shapes carry.
No timestamps or owners are written: the same dataset gives the same bytes. Multi-part
instances are shapes with a shared ``group_id``, RLE instances ``<mask>`` (lossless),
crowd/ignore attributes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path
from typing import Any
from xml.parsers import expat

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
from ._common import (
    Notes,
    WriteReport,
    check_dims,
    check_vertices,
    parts_geometry,
    read_user_bytes,
    source_category,
)

AREA_TAGS = ("polygon", "box", "mask", "ellipse")
NON_AREA_TAGS = ("polyline", "points", "cuboid", "skeleton", "tag")
_TRUE = ("1", "true", "yes")
#: CVAT's name for "no subset" (a task's ``<subset>`` when none was set).
DEFAULT_SUBSET = "default"
#: Attributes written as CVAT checkboxes; every other attribute is declared as text.
_CHECKBOX_ATTRIBUTES = ("iscrowd", "ignore")


def cvat_rle_decode(counts: list[int], width: int, height: int, *, pad: bool = False) -> np.ndarray:
    """CVAT mask RLE (row-major, background first) to a ``(height, width)`` 0/1 array.

    Runs that do not fill the box raise ``ValueError`` unless ``pad``, which fills the rest
    with background (as CVAT decodes them); runs that overflow it always raise.
    """
    total = width * height
    covered = sum(counts)
    if covered > total or covered < total and not pad:
        raise ValueError(f"runs sum to {covered}, box has {total} pixels")
    values = np.zeros(len(counts), dtype=np.uint8)
    values[1::2] = 1
    flat = np.repeat(values, counts)
    if covered < total:
        flat = np.concatenate([flat, np.zeros(total - covered, dtype=np.uint8)])
    return flat.reshape(height, width)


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


def _rotation(el: ET.Element, path: Path, rec: str) -> float:
    return _f(el, "rotation", path, rec) if el.get("rotation") else 0.0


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


def _geometry(
    el: ET.Element, h: int, w: int, path: Path, rec: str, notes: Notes
) -> tuple[Any, str]:
    tag = el.tag
    if tag == "polygon":
        poly = _points(el.get("points"), path, rec)
        check_vertices(poly, w, h, path, rec)
        return poly, "poly"
    if tag == "box":
        x0, y0 = _f(el, "xtl", path, rec), _f(el, "ytl", path, rec)
        x1, y1 = _f(el, "xbr", path, rec), _f(el, "ybr", path, rec)
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
        check_vertices(poly, w, h, path, rec)
        return _rotate(poly, _rotation(el, path, rec)), "poly"
    if tag == "ellipse":
        cx, cy = _f(el, "cx", path, rec), _f(el, "cy", path, rec)
        rx, ry = _f(el, "rx", path, rec), _f(el, "ry", path, rec)
        if rx < 0 or ry < 0:
            raise LabglassError("negative ellipse radius", path=path, record=rec)
        corners = np.array([[cx - rx, cy - ry], [cx + rx, cy + ry]], dtype=np.float64)
        check_vertices(corners, w, h, path, rec)
        return _ellipse(cx, cy, rx, ry, _rotation(el, path, rec)), "poly"
    # mask
    box = [_f(el, k, path, rec) for k in ("left", "top", "width", "height")]
    # the runs are expanded over the box: it must be of this image, and of an image's size;
    # checked as floats first, since int() of 1e308 is exact and then overflows a float
    check_vertices(
        np.array([[box[0], box[1]], [box[0] + box[2], box[1] + box[3]]]), w, h, path, rec
    )
    left, top, bw, bh = (int(v) for v in box)
    if bw <= 0 or bh <= 0:
        raise LabglassError(f"mask box {bw}x{bh} is empty or negative", path=path, record=rec)
    check_vertices(np.array([[left, top], [left + bw, top + bh]], float), w, h, path, rec)
    check_dims(bw, bh, path, rec)
    try:
        counts = [int(c) for c in (el.get("rle") or "").replace(" ", "").split(",") if c != ""]
        if any(c < 0 for c in counts):
            raise ValueError("negative run")
        crop = cvat_rle_decode(counts, bw, bh, pad=True)
    except ValueError as exc:
        raise LabglassError(f"bad mask 'rle' ({exc})", path=path, record=rec) from None
    if sum(counts) < bw * bh:
        notes["short_masks_padded"] += 1
    full = np.zeros((h, w), dtype=np.uint8)
    ys0, xs0 = max(0, top), max(0, left)
    ys1, xs1 = min(h, top + bh), min(w, left + bw)
    if ys1 > ys0 and xs1 > xs0:
        full[ys0:ys1, xs0:xs1] = crop[ys0 - top : ys1 - top, xs0 - left : xs1 - left]
    return full, "mask"


class _RootReached(Exception):
    """Stops the declaration scan at the root element: nothing after it can declare."""


def _refuse_declarations(data: bytes, path: Path) -> None:
    """Refuse a DOCTYPE (and so any entity declaration) before the tree is built: an entity
    that expands to gigabytes ("billion laughs") or names a file would reach the parser."""

    def doctype(*_: Any) -> None:
        raise LabglassError(
            "XML with a DOCTYPE or entity declaration is refused (CVAT never writes one; "
            "entities can expand without bound)",
            path=path,
        )

    def root(*_: Any) -> None:
        raise _RootReached

    scan = expat.ParserCreate()
    scan.StartDoctypeDeclHandler = doctype
    scan.EntityDeclHandler = doctype
    scan.StartElementHandler = root
    try:
        scan.Parse(data, True)
    except (_RootReached, expat.ExpatError):
        pass  # a syntax error is reported by the real parse, with its position
    except (LookupError, ValueError) as exc:  # an encoding Python does not know
        raise LabglassError(f"not readable XML ({exc})", path=path) from None


def _xml_problem(data: bytes, exc: ET.ParseError) -> str:
    """Why the parse failed, in words: expat's reason and position, and for an undeclared
    encoding that is not UTF-8 the first bad byte."""
    line, col = exc.position
    reason = expat.ErrorString(exc.code) if isinstance(exc.code, int) else str(exc)
    text = f"not well-formed XML (line {line}, column {col}: {reason})"
    head = data[:200].lower()
    if b"encoding=" not in head and not data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as bad:
            text += (
                f"; the file is not UTF-8 (byte 0x{data[bad.start]:02x} at offset {bad.start}) "
                "and declares no other encoding"
            )
    return text


def _parse_xml(path: Path) -> ET.Element:
    data = read_user_bytes(path)
    _refuse_declarations(data, path)
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise LabglassError(_xml_problem(data, exc), path=path) from None
    except (LookupError, ValueError) as exc:  # e.g. an encoding expat does not know
        raise LabglassError(f"not readable XML ({exc})", path=path) from None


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
    task_subset = (root.findtext("./meta/task/subset") or "").strip()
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
        check_dims(w, h, path, rec)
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
            geom, kind = _geometry(el, h, w, path, srec, notes)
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
                g["attrs"]["group_id"] = int(gid) if gid.isascii() and gid.isdigit() else gid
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
            if inst_id not in (None, "") and not (inst_id.isascii() and inst_id.isdigit()):
                raise LabglassError(
                    f"labglass_instance_id must be an integer, got {inst_id[:20]!r}",
                    path=path,
                    record=g["rec"],
                )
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
        elif task_subset and task_subset != DEFAULT_SUBSET:
            attrs["subset"] = task_subset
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
) -> tuple[list[ET.Element], dict[str, str]]:
    """The shapes of one instance, and the attributes they carry (name -> text)."""
    attrs = public_attributes(inst)
    source = str(attrs.pop("source", "manual"))
    occluded = "1" if attrs.pop("occluded", False) in (True, "1", "true") else "0"
    z_order = str(int(attrs.pop("z_order", 0) or 0))
    attrs.pop("group_id", None)
    extra = {str(k): v if isinstance(v, str) else str(v) for k, v in attrs.items()}
    if label != IGNORE_LABEL:
        if inst.iscrowd:
            extra["iscrowd"] = "true"
        if inst.ignore:
            extra["ignore"] = "true"
    if inst.id is not None:
        extra["labglass_instance_id"] = str(inst.id)
    # attribute order as CVAT writes it: label, source, occluded, geometry, z_order, group_id
    common = {"label": label, "source": source, "occluded": occluded}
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
            return [], extra
        x0, y0, x1, y1 = bounds  # inclusive: CVAT's box is right - left + 1 wide
        el = ET.Element("mask", dict(common))
        el.set("rle", ", ".join(str(r) for r in cvat_rle_encode(bitmap[y0 : y1 + 1, x0 : x1 + 1])))
        el.set("left", str(x0))
        el.set("top", str(y0))
        el.set("width", str(x1 - x0 + 1))
        el.set("height", str(y1 - y0 + 1))
        els.append(el)
    for el in els:
        el.set("z_order", z_order)
        if len(els) > 1:
            el.set("group_id", str(group))
        for k, v in extra.items():
            ET.SubElement(el, "attribute", {"name": k}).text = v
    return els, extra


def _text(parent: ET.Element, tag: str, text: str = "") -> ET.Element:
    el = ET.SubElement(parent, tag)
    el.text = text
    return el


def _labels_element(names: list[str], attributes: dict[str, list[str]]) -> ET.Element:
    labels = ET.Element("labels")
    for n in names:
        lab = ET.SubElement(labels, "label")
        _text(lab, "name", n)
        _text(lab, "type", "any")
        specs = _text(lab, "attributes")
        for a in attributes.get(n, []):
            spec = ET.SubElement(specs, "attribute")
            checkbox = a in _CHECKBOX_ATTRIBUTES
            _text(spec, "name", a)
            _text(spec, "mutable", "False")
            _text(spec, "input_type", "checkbox" if checkbox else "text")
            _text(spec, "default_value", "false" if checkbox else "")
            _text(spec, "values", "false" if checkbox else "")
    return labels


def _task_element(task_id: int, name: str, size: int, subset: str) -> ET.Element:
    task = ET.Element("task")
    for tag, text in (
        ("id", str(task_id)),
        ("name", name),
        ("size", str(size)),
        ("mode", "annotation"),
        ("overlap", "0"),
        ("bugtracker", ""),
        ("subset", subset),
        ("start_frame", "0"),
        ("stop_frame", str(max(size - 1, 0))),
        ("frame_filter", ""),
    ):
        _text(task, tag, text)
    segment = ET.SubElement(_text(task, "segments"), "segment")
    for tag, text in (("id", str(task_id)), ("start", "0"), ("stop", str(max(size - 1, 0)))):
        _text(segment, tag, text)
    _text(segment, "url")
    return task


def write_cvat(ds: Dataset, dst: Path) -> WriteReport:
    """Write CVAT for images 1.1 XML to ``dst`` (a ``.xml`` path, or ``dst/annotations.xml``),
    as a task export or, for images on several subsets, a project export (module docstring)."""
    dst = Path(dst)
    path = dst if dst.suffix.lower() == ".xml" else dst / "annotations.xml"
    rep = WriteReport()
    names = {c.id: c.name for c in ds.taxonomy}
    subset_of = [str(img.attributes.get("subset") or DEFAULT_SUBSET) for img in ds.images]
    subsets = list(dict.fromkeys(subset_of))  # first-seen order
    as_project = len(subsets) > 1
    task_of = {s: k + 1 for k, s in enumerate(subsets)}
    label_attrs: dict[str, dict[str, None]] = {}
    image_els: list[ET.Element] = []
    has_ignore = False
    for img, subset in zip(ds.images, subset_of):
        im = ET.Element("image", {"id": str(img.id), "name": img.file_name})
        if as_project:
            im.set("subset", subset)
            im.set("task_id", str(task_of[subset]))
        im.set("width", str(img.width))
        im.set("height", str(img.height))
        ordinary, regions = collapse_ignore_regions(img)
        has_ignore = has_ignore or bool(regions)
        group = 1
        for inst, label in [(i, names[i.category_id]) for i in ordinary] + [
            (r, IGNORE_LABEL) for r in regions
        ]:
            els, extra = _shape_elements(inst, label, group, img.height, img.width)
            if not els:
                rep.lossy["empty_masks_skipped"] += 1
                continue
            label_attrs.setdefault(label, {}).update(dict.fromkeys(extra))
            im.extend(els)
            group += int(len(els) > 1)
        image_els.append(im)

    root = ET.Element("annotations")
    _text(root, "version", "1.1")
    meta = ET.SubElement(root, "meta")
    label_names = [*ds.taxonomy.names, *([IGNORE_LABEL] if has_ignore else [])]
    labels = _labels_element(label_names, {k: list(v) for k, v in label_attrs.items()})
    name = str(ds.info.get("name") or "labglass")
    if as_project:
        project = ET.SubElement(meta, "project")
        _text(project, "id", "1")
        _text(project, "name", name)
        _text(project, "bugtracker")
        project.append(labels)
        tasks = ET.SubElement(project, "tasks")
        for s in subsets:
            tasks.append(_task_element(task_of[s], s, subset_of.count(s), s))
        _text(project, "subsets", "\n".join(subsets))
    else:
        task = _task_element(1, name, len(ds.images), subsets[0] if subsets else DEFAULT_SUBSET)
        task.append(labels)
        meta.append(task)
    root.extend(image_els)
    ET.indent(root, space="  ")
    # CVAT writes every element open and closed (<bugtracker></bugtracker>), never self-closed
    body = ET.tostring(root, encoding="unicode", short_empty_elements=False)
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + body + "\n"
    rep.paths.append(write_text(path, text))
    return rep
