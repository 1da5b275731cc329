"""Ultralytics YOLO-seg (``images/<split>/``, ``labels/<split>/*.txt``, ``data.yaml``).

Ultralytics finds an image's label by replacing the *last* ``/images/`` of the image path with
``/labels/`` (:func:`label_path_for`), so every label is written exactly there: a flat
``file_name`` ``x.jpg`` gets ``labels/train/x.txt``, while a nested one that has an ``images``
folder of its own (``train/images/x.jpg``, as Roboflow lays out) gets
``images/train/train/labels/x.txt``, beside the image, where Ultralytics looks.

A label line is ``class x1 y1 x2 y2 ...`` with coordinates normalised by the image width and
height; the class index is the category's position in the taxonomy (for LabGlass-IS: id - 1).

YOLO-seg has one polygon per object and no crowd or ignore regions, so writing is lossy in
three ways, each counted in the report and never silent: multi-part instances are *bridged*
into one polygon through zero-width corridors between the nearest vertices of consecutive
parts (the rasterised area does not change; overlapping parts are first retraced as their
union); RLE instances are traced exactly into polygons, holes included (bridged into the same
even-odd polygon, which pycocotools and Ultralytics' ``cv2.fillPoly`` both rasterise back to
the exact mask, tested); crowd and ignore regions are left out (a class-agnostic ignore region
counted once), and so are box-only instances. Points outside the image are clipped to [0, 1]
(counted).

Beside ``data.yaml`` the writer leaves ``labglass_index.json`` (image ids, original file
names, sizes, provenance, categories), so YOLO-seg -> COCO restores ids and names, and labels
can be read back even where the images were not copied. Without it, sizes come from the image
files as displayed (EXIF orientation applied, as Ultralytics places labels) and ids are 1..N in
file order.
"""

from __future__ import annotations

import os
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .. import limits, masks
from ..atomic import write_bytes, write_json, write_text
from ..dataset import Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import collapse_ignore_regions
from ..progress import Progress
from ..taxonomy import Category, Taxonomy
from ._common import (
    IMAGE_SUFFIXES,
    Notes,
    WriteReport,
    check_dims,
    decode_utf8,
    image_size,
    image_source,
    read_json,
    read_user_bytes,
    read_yaml,
    without_box_only,
)
from .image_files import check_inside_root, probe_image_bytes, probe_image_file

INDEX_FILE = "labglass_index.json"
SPLITS = ("train", "val", "test")


def bridge_parts(parts: list[np.ndarray]) -> np.ndarray:
    """Join polygon parts into one closed polygon through zero-width corridors.

    Consecutive parts are joined at their closest pair of vertices; the path walks each part
    once and comes back along the same corridor, so the corridors enclose no area.
    """
    parts = [np.asarray(p, dtype=np.float64) for p in parts if len(p) >= 3]
    if not parts:
        raise ValueError("no polygon part with 3 or more vertices")
    if len(parts) == 1:
        return parts[0]

    def walk(i: int, start: int) -> list[np.ndarray]:
        p = parts[i]
        loop = np.roll(p, -start, axis=0)
        if i + 1 == len(parts):
            return [loop, loop[:1]]
        nxt = parts[i + 1]
        d = ((loop[:, None, :] - nxt[None, :, :]) ** 2).sum(axis=2)
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        # around this part to the exit vertex a, into the next part at b, back to a, finish
        return [loop[: a + 1], *walk(i + 1, int(b)), loop[a:], loop[:1]]

    return np.concatenate(walk(0, 0), axis=0)


def _disjoint_parts(parts: list[np.ndarray], h: int, w: int, rep: WriteReport) -> list[np.ndarray]:
    """Parts that overlap would cancel out in one even-odd polygon: retrace their union."""
    rles = [masks.polygons_to_rle([p], h, w) for p in parts]
    union = masks._rle_str(masks.mask_utils.merge([masks._rle_bytes(r) for r in rles]))
    if masks.rle_area(union) == sum(masks.rle_area(r) for r in rles):
        return parts
    outers, holes = masks.mask_outlines_exact(masks.rle_to_mask(union))
    rep.lossy["overlapping_parts_retraced"] += 1
    rep.lossy["holes_bridged"] += len(holes)
    return (outers + holes) or parts


def _split_of(img: Image) -> str:
    s = img.attributes.get("split")
    return s if s in SPLITS else "train"


def _format_line(cls: int, poly: np.ndarray, w: int, h: int) -> tuple[str, int]:
    norm = poly / np.array([w, h], dtype=np.float64)
    clipped = int(np.count_nonzero((norm < 0) | (norm > 1)))
    norm = np.clip(norm, 0.0, 1.0)
    # 8 decimals: 1e-8 of the image size, so pixel coordinates with up to 4 decimals are
    # restored exactly by the reader's rounding (see _parse_labels)
    flat = norm.reshape(-1)
    return f"{cls} " + ("%.8f " * len(flat) % tuple(flat.tolist()))[:-1], clipped


def _relative_name(img: Image) -> Path:
    rel = Path(img.file_name)
    return Path(rel.name) if rel.is_absolute() or ".." in rel.parts else rel


def write_yolo_seg(
    ds: Dataset,
    out_dir: Path,
    *,
    image_root: Path | None = None,
    link: bool = False,
    labels_only: bool = False,
    allow_outside_root: bool = False,
) -> WriteReport:
    """Write the dataset in the Ultralytics YOLO-seg layout; returns paths and lossy counts.

    Images are copied from ``image_root/file_name``, else from where the reader found them
    (symlinked with ``link``; embedded LabelMe image bytes are written out). An image with no
    file to copy is an error naming it, unless ``labels_only`` (then only labels are written,
    counted as ``images.not_written``): Ultralytics cannot train on labels alone. Images go to
    ``images/<split>/`` with ``split`` taken from the image attribute ``split`` (default
    ``train``); ``val`` falls back to the train images when no image is in ``val``, as
    Ultralytics needs a val set (noted in the report). Every image is checked before anything
    is written: ``image_root/file_name`` must stay inside ``image_root`` (unless
    ``allow_outside_root``), and each file or embedded image must be an image within the size
    limits (:mod:`~labglass_is.io.image_files`).
    """
    out_dir = Path(out_dir)
    rep = WriteReport()
    ds, n_box_only = without_box_only(ds)
    if n_box_only:
        rep.lossy["box_only_dropped"] += n_box_only
    cls_index = {c.id: k for k, c in enumerate(ds.taxonomy)}
    # Preflight: every label path unique and every image readable, before writing anything.
    targets: dict[Path, int] = {}
    no_file: list[str] = []
    for img in ds.images:
        rel = _relative_name(img)
        lbl = label_path_for(Path("images") / _split_of(img) / rel)
        if lbl in targets:
            raise LabglassError(
                f"images {targets[lbl]} and {img.id} would share the label file {lbl.as_posix()}",
                record=f"image {img.id} ({img.file_name})",
            )
        targets[lbl] = img.id
        if labels_only:
            continue
        rec = f"image {img.id} ({img.file_name})"
        if img.image_bytes is not None:
            probe_image_bytes(img.image_bytes, record=f"{rec}, embedded image data", exif=False)
            continue
        src = image_source(img, image_root, allow_outside=allow_outside_root)
        if src is None:
            no_file.append(img.file_name)
        elif not src.is_file():
            raise LabglassError(
                "image file not found (check --images)", path=src, record=f"image {img.id}"
            )
        else:
            probe_image_file(src, record=rec, exif=False)  # copied or linked only if an image
    if no_file:
        shown = ", ".join(no_file[:5]) + (
            f", ... ({len(no_file)} in all)" if len(no_file) > 5 else ""
        )
        raise LabglassError(
            f"no image file to copy for {len(no_file)} image(s): {shown}; give the image "
            "folder (--images), or --labels-only to write the labels without images"
        )
    index_images: list[dict[str, Any]] = []
    splits_used: Counter = Counter()
    bar = Progress(len(ds.images), "write yolo_seg", unit="img", silent_if_quick=True)
    for img in bar.wrap(ds.images):
        split = _split_of(img)
        splits_used[split] += 1
        rel = _relative_name(img)
        img_dst = out_dir / "images" / split / rel
        lbl_dst = out_dir / label_path_for(Path("images") / split / rel)
        ordinary, regions = collapse_ignore_regions(img)
        rep.lossy["ignore_regions_dropped"] += len(regions)
        lines: list[str] = []
        for inst in ordinary:
            if inst.iscrowd or inst.ignore:
                rep.lossy["ignore_regions_dropped" if inst.ignore else "crowd_regions_dropped"] += 1
                continue
            parts = [p for p in inst.polygons if len(p) >= 3]
            if inst.rle is not None:
                outers, holes = masks.mask_outlines_exact(masks.rle_to_mask(inst.rle))
                rep.lossy["rle_to_polygon"] += 1
                # holes survive: bridged into the one even-odd polygon, they stay unfilled
                rep.lossy["holes_bridged"] += len(holes)
                parts = outers + holes
            elif len(parts) < len(inst.polygons):
                rep.lossy["degenerate_parts_dropped"] += len(inst.polygons) - len(parts)
            if not parts:
                rep.lossy["empty_instances_dropped"] += 1
                continue
            if len(parts) > 1 and inst.rle is None:
                parts = _disjoint_parts(parts, img.height, img.width, rep)
            if len(parts) > 1:
                rep.lossy["parts_bridged"] += 1
            line, clipped = _format_line(
                cls_index[inst.category_id], bridge_parts(parts), img.width, img.height
            )
            rep.lossy["points_clipped"] += clipped
            lines.append(line)
        rep.paths.append(write_text(lbl_dst, "".join(ln + "\n" for ln in lines)))
        data = img.image_bytes
        if labels_only:
            rep.images["not_written"] += 1
        elif data is not None:
            write_bytes(img_dst, data)
            rep.images["written_from_embedded"] += 1
        else:
            src_path = image_source(img, image_root, allow_outside=allow_outside_root)
            src = Path(os.path.abspath(src_path))  # type: ignore[arg-type]
            img_dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = img_dst.with_name(f".{img_dst.name}.tmp")
            if link:
                if tmp.is_symlink() or tmp.exists():
                    tmp.unlink()
                os.symlink(src, tmp)
                rep.images["linked"] += 1
            else:
                shutil.copyfile(src, tmp)
                rep.images["copied"] += 1
            os.replace(tmp, img_dst)
        entry: dict[str, Any] = {
            "id": img.id,
            "file": (Path("images") / split / rel).as_posix(),
            "file_name": img.file_name,
            "split": split,
            "width": img.width,
            "height": img.height,
        }
        prov = img.provenance.to_dict()
        if prov:
            entry["provenance"] = prov
        attrs = {k: v for k, v in img.attributes.items() if k != "split"}
        if attrs:
            entry["attributes"] = attrs
        index_images.append(entry)
    names = {k: c.name for k, c in enumerate(ds.taxonomy)}
    doc: dict[str, Any] = {}
    for split in SPLITS:
        if splits_used[split]:
            doc[split] = f"images/{split}"
    if "val" not in doc:
        doc["val"] = "images/train"
        rep.notes.append("no image in split 'val': data.yaml val points at the train images")
    if "train" not in doc:
        doc["train"] = doc["val"]
    if labels_only:
        rep.notes.append(
            f"labels only: {rep.images['not_written']} image(s) not written; put each image at "
            "images/<split>/<file_name> before training"
        )
    doc["nc"] = len(names)
    doc["names"] = names
    header = (
        "# Ultralytics YOLO-seg dataset written by labglass_is.\n"
        "# No 'path' key: Ultralytics then resolves train/val/test against this file's folder.\n"
    )
    yaml_text = header + yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)
    rep.paths.append(write_text(out_dir / "data.yaml", yaml_text))
    index = {
        "format": "labglass_yolo_index/1",
        "categories": ds.taxonomy.to_coco(),
        "images": index_images,
    }
    rep.paths.append(write_json(out_dir / INDEX_FILE, index, indent=None))
    return rep


def _names(doc: dict, path: Path) -> list[str]:
    names = doc.get("names")
    if isinstance(names, list):
        return [str(n) for n in names]
    if isinstance(names, dict):
        try:
            keys = sorted(int(k) for k in names)
        except (TypeError, ValueError):
            raise LabglassError("'names' keys must be class indices", path=path) from None
        if keys != list(range(len(keys))):
            raise LabglassError("'names' must cover class indices 0..nc-1", path=path)
        return [str(names.get(k, names.get(str(k)))) for k in keys]
    raise LabglassError("missing 'names' (a list or an index -> name mapping)", path=path)


def _split_images(root: Path, spec: Any, yaml_path: Path, split: str) -> list[Path]:
    specs = spec if isinstance(spec, list) else [spec]
    out: list[Path] = []
    for s in specs:
        p = (root / str(s)).resolve()
        if p.is_dir():
            out.extend(
                sorted(
                    f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES
                )
            )
        elif p.is_file() and p.suffix == ".txt":
            for ln in decode_utf8(read_user_bytes(p), p).splitlines():
                if ln.strip():
                    f = Path(ln.strip())
                    out.append((f if f.is_absolute() else root / f).resolve())
        else:
            raise LabglassError(
                f"split {split!r} points at {s!r}, which does not exist", path=yaml_path
            )
    return out


def label_path_for(image_path: Path) -> Path:
    """Ultralytics' rule: replace the last ``images`` folder by ``labels``, suffix by ``.txt``."""
    parts = list(image_path.parts)
    for k in range(len(parts) - 2, -1, -1):
        if parts[k] == "images":
            parts[k] = "labels"
            break
    return Path(*parts).with_suffix(".txt")


def _parse_labels(path: Path, w: int, h: int, nc: int, notes: Notes) -> list[Instance]:
    if not path.is_file():
        return []
    check_dims(w, h, path, "image size")
    out: list[Instance] = []
    text = decode_utf8(read_user_bytes(path), path)
    for n, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        rec = f"line {n}"
        try:
            cls = int(fields[0])
            vals = np.array([float(v) for v in fields[1:]], dtype=np.float64)
        except ValueError:
            raise LabglassError(
                "class or coordinate is not a number", path=path, record=rec
            ) from None
        if cls < 0 or cls >= nc:
            raise LabglassError(f"class index {cls} outside 0..{nc - 1}", path=path, record=rec)
        if not np.all(np.isfinite(vals)):
            raise LabglassError("coordinate is not finite", path=path, record=rec)
        # normalised: the margin is 1 image size either side of [0, 1]
        if vals.size and (
            vals.min() < -limits.COORDINATE_MARGIN or vals.max() > 1 + limits.COORDINATE_MARGIN
        ):
            raise LabglassError(
                f"coordinate {vals[np.argmax(np.abs(vals - 0.5))]:.6g} lies more than "
                f"{limits.COORDINATE_MARGIN:g} image size(s) outside the image (YOLO coordinates "
                "are normalised to [0, 1])",
                path=path,
                record=rec,
            )
        if len(vals) == 4:  # a detection line: cx cy w h
            cx, cy, bw, bh = vals
            poly = np.array(
                [
                    [cx - bw / 2, cy - bh / 2],
                    [cx + bw / 2, cy - bh / 2],
                    [cx + bw / 2, cy + bh / 2],
                    [cx - bw / 2, cy + bh / 2],
                ]
            )
            notes["box_lines_as_polygons"] += 1
        elif len(vals) % 2 or len(vals) < 6:
            raise LabglassError(
                f"a polygon needs an even number (>= 6) of coordinates, got {len(vals)}",
                path=path,
                record=rec,
            )
        else:
            poly = vals.reshape(-1, 2)
        # undo the float noise of normalising: coordinates written with <= 4 decimals come back
        # exactly, so a pixel centre lying on an edge is not flipped by 1e-12 px
        poly = np.round(poly * np.array([w, h], dtype=np.float64), 4)
        out.append(Instance(category_id=cls + 1, polygons=[poly], source_ref=rec))
    return out


def load_yolo_seg(
    src: Path, *, image_root: Path | None = None, allow_outside_root: bool = False
) -> tuple[Dataset, Notes]:
    """Read a YOLO-seg dataset (``data.yaml`` or its folder) onto its own class names. An image
    file outside the dataset root (a split list naming another folder, a symlink out) is
    refused unless ``allow_outside_root``."""
    src = Path(src)
    yaml_path = src / "data.yaml" if src.is_dir() else src
    if not yaml_path.is_file():
        cands = sorted(src.glob("*.yaml")) if src.is_dir() else []
        if len(cands) != 1:
            raise LabglassError("no data.yaml found", path=src)
        yaml_path = cands[0]
    doc = read_yaml(yaml_path)
    if not isinstance(doc, dict):
        raise LabglassError("data.yaml must be a mapping", path=yaml_path)
    names = _names(doc, yaml_path)
    root = yaml_path.parent
    if doc.get("path"):
        p = Path(str(doc["path"]))
        root = p if p.is_absolute() else (yaml_path.parent / p)
    root = root.resolve()
    notes: Notes = Counter()
    images: list[Image] = []
    index_path = yaml_path.parent / INDEX_FILE
    taxonomy = Taxonomy(
        tuple(Category(id=k + 1, name=n, supercategory="") for k, n in enumerate(names))
    )
    if index_path.is_file():
        index = read_json(index_path)
        entries = index.get("images") if isinstance(index, dict) else None
        if not isinstance(entries, list):
            raise LabglassError("'images' must be a list", path=index_path)
        cats = index.get("categories")
        if isinstance(cats, list) and [str(c.get("name")) for c in cats] == names:
            # the real category ids (not just positions) came along
            taxonomy = Taxonomy.from_coco(cats)
        id_of_pos = [c.id for c in taxonomy]
        for k, e in enumerate(entries):
            rec = f"images[{k}]"
            try:
                f = yaml_path.parent / e["file"]
                w, h = int(e["width"]), int(e["height"])
                iid = int(e["id"])
                attrs = dict(e.get("attributes", {}))
                provenance = Provenance.from_dict(e.get("provenance"))
            except (KeyError, TypeError, ValueError, AttributeError, OverflowError):
                raise LabglassError(
                    "entry needs file, id, width, height (and an object of attributes)",
                    path=index_path,
                    record=rec,
                ) from None
            check_dims(w, h, index_path, rec)
            check_inside_root(
                f,
                yaml_path.parent,
                allow_outside=allow_outside_root,
                annotation=index_path,
                record=rec,
                follow_links=True,  # images linked in by write_yolo_seg(link=True)
            )
            insts = _parse_labels(label_path_for(f), w, h, len(names), notes)
            for inst in insts:
                inst.category_id = id_of_pos[inst.category_id - 1]
            attrs["split"] = e.get("split", "train")
            images.append(
                Image(
                    id=iid,
                    file_name=str(e.get("file_name", e["file"])),
                    width=w,
                    height=h,
                    instances=insts,
                    provenance=provenance,
                    attributes=attrs,
                    # labels can be read back where the images were not copied
                    source_image=f if f.is_file() else None,
                )
            )
        notes["index_used"] = 1
    else:
        seen: set[Path] = set()
        for split in SPLITS:
            if not doc.get(split):
                continue
            for f in _split_images(root, doc[split], yaml_path, split):
                if f in seen:
                    continue
                seen.add(f)
                check_inside_root(
                    f,
                    root,
                    allow_outside=allow_outside_root,
                    annotation=yaml_path,
                    record=f"split {split!r}",
                    follow_links=True,  # images linked in by write_yolo_seg(link=True)
                )
                size = image_size(f)
                if size is None:
                    raise LabglassError("image cannot be read (needed for its size)", path=f)
                w, h = size
                insts = _parse_labels(label_path_for(f), w, h, len(names), notes)
                images.append(
                    Image(
                        id=len(images) + 1,
                        file_name=os.path.relpath(f, image_root or root).replace(os.sep, "/"),
                        width=w,
                        height=h,
                        instances=insts,
                        provenance=Provenance(source_file=os.path.relpath(f, root)),
                        attributes={"split": split},
                        source_image=f,
                    )
                )
    info = {"source_format": "yolo_seg"}
    return Dataset(images=images, taxonomy=taxonomy, info=info), notes
