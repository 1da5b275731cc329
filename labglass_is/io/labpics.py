"""LabPics V2 -> the canonical dataset (read only).

LabPics V2 (Eppel et al.; LabPics Chemistry and LabPics Medical, each with ``Train/`` and
``Test/``) keeps one folder per image::

    <sample>/Image.jpg             the photo
    <sample>/Data.json             "Vessels" and "MaterialsAndParts": instance id -> record
    <sample>/Vessels/<id>.png      one mask per vessel instance ("MaskFilePath": "/Vessels/1.png")
    <sample>/MaterialsAndParts/    masks of liquids, solids, caps, labels, ...
    <sample>/SemanticMaps/         per-class semantic masks
    <sample>/Ignore.png            the regions the annotators left out

Read: every vessel is an instance (an RLE of its mask; mask pixels are small integers, an
instance is every pixel ``> 0``, over all colour channels of a colour PNG). Its label is its
most specific vessel type: ``VesselType_ClassNames`` lists the generic ``Vessel`` and parent
types beside the specific one (``["Vessel", "RoundFlask", "Flask"]``), so the first of
:data:`VESSEL_TYPE_ORDER` present wins, then any type not in that list, then ``Vessel``; all
of them are kept as the attribute ``labpics_types``, ``IsTransparent`` as ``transparent``.
``annotations/label_maps/labpics.yaml`` maps the types onto the glassware taxonomy.
``Ignore.png`` becomes a class-agnostic ignore region. Materials, parts and the semantic maps
are not glassware instances: skipped, and counted. Vessel records marked ``IsPart`` and empty
masks are skipped, counted. The top folder (``Train``/``Test``) is the image's ``subset``.

``src`` is the LabPics folder (searched recursively for ``Data.json``), one split folder, one
sample folder, or a ``Data.json``; ``file_name`` values are relative to it.

The data is CC BY-NC-ND: the project ships none of it; tests build folders in its layout.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .. import masks
from ..dataset import Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import IGNORE_LABEL, source_taxonomy
from ._common import Notes, image_size, read_json, rel_posix, source_category
from .image_files import ImageFileError, check_inside_root, decode_image_file

DATA_NAME = "Data.json"
IMAGE_NAME = "Image.jpg"
IGNORE_NAME = "Ignore.png"
SPLIT_FOLDERS = ("Train", "Test")

#: LabPics vessel types, most specific first: a vessel's label is the first of these it has.
#: Parent types (``Flask``, ``Funnel``) come after their children and ``Vessel`` last.
VESSEL_TYPE_ORDER: tuple[str, ...] = (
    "RoundFlask",
    "Erlenmeyer",
    "SeparatoryFunnel",
    "Cylinder",
    "Tube",
    "Beaker",
    "Condenser",
    "Jar",
    "Dish",
    "Pippete",
    "Burete",
    "ChromatographyColumn",
    "Syringe",
    "Vial",
    "Bottle",
    "Bowl",
    "Connector",
    "HeatingVessel",
    "Funnel",
    "Flask",
    "Vessel",
)
_RANK = {t: k for k, t in enumerate(VESSEL_TYPE_ORDER)}
_GENERIC = "Vessel"


def vessel_label(types: list[str]) -> str:
    """The most specific of a vessel's types (see the module docstring)."""
    known = [t for t in types if t in _RANK and t != _GENERIC]
    if known:
        return min(known, key=_RANK.__getitem__)
    return next((t for t in types if t != _GENERIC), _GENERIC)


def _read_mask(path: Path, size: tuple[int, int], data: Path, rec: str) -> np.ndarray:
    # MaskFilePath is relative to the sample folder and must stay in it
    check_inside_root(path, data.parent, annotation=data, record=rec)
    if not path.is_file():
        raise LabglassError(f"mask file not found: {path}", path=data, record=rec)
    try:
        # checked (an image, within the size limits) before any pixel is decoded
        arr = decode_image_file(path)
    except ImageFileError as exc:
        raise LabglassError(f"mask {path}: {exc.message}", path=data, record=rec) from None
    if arr.ndim == 3:  # colour PNG: the instance is wherever any colour channel is set
        arr = arr[:, :, : min(arr.shape[2], 3)].max(axis=2)
    if (arr.shape[1], arr.shape[0]) != size:
        raise LabglassError(
            f"mask {path.name} is {arr.shape[1]}x{arr.shape[0]}, the image {size[0]}x{size[1]}",
            path=data,
            record=rec,
        )
    return (arr > 0).astype(np.uint8)


def _types(v: Any, data: Path, rec: str) -> list[str]:
    if v is None:
        return []
    if not isinstance(v, list) or not all(isinstance(t, str) for t in v):
        raise LabglassError("VesselType_ClassNames must be a list of names", path=data, record=rec)
    return [t.strip() for t in v if t.strip()]


def _sample_dirs(src: Path) -> tuple[list[Path], Path]:
    """The sample folders to read, and the folder ``file_name`` values are relative to."""
    if src.is_file():
        if src.name != DATA_NAME:
            raise LabglassError(f"expected a LabPics {DATA_NAME} or folder", path=src)
        return [src.parent], src.parent.parent
    if not src.is_dir():
        raise LabglassError("no such file or folder (expected a LabPics folder)", path=src)
    found = sorted(p.parent for p in src.rglob(DATA_NAME) if p.is_file())
    if not found:
        raise LabglassError(f"no LabPics sample folders ({DATA_NAME}) found", path=src)
    return found, src.parent if found == [src] else src


def _record_order(item: tuple[str, Any]) -> tuple[bool, int, str]:
    # instance ids are "1", "2", ..., "10": numeric order is the annotators' order
    key = item[0]
    numeric = key.isascii() and key.isdigit()  # "²".isdigit() too, which int() refuses
    return (not numeric, int(key) if numeric else 0, key)


def _read_sample(
    d: Path, root: Path, labels: dict[str, int], notes: Notes
) -> tuple[list[Instance], tuple[int, int]]:
    data = d / DATA_NAME
    doc = read_json(data)
    if not isinstance(doc, dict):
        raise LabglassError("top level must be a JSON object", path=data)
    vessels = doc.get("Vessels")
    if not isinstance(vessels, dict):
        raise LabglassError("missing 'Vessels' (not a LabPics V2 Data.json?)", path=data)
    parts = doc.get("MaterialsAndParts", {})
    if not isinstance(parts, dict):
        raise LabglassError("'MaterialsAndParts' must be an object", path=data)
    check_inside_root(d / IMAGE_NAME, root, annotation=data, record=IMAGE_NAME)  # no link out
    size = image_size(d / IMAGE_NAME)
    if size is None:
        raise LabglassError(f"{IMAGE_NAME} is missing or unreadable", path=d)
    instances: list[Instance] = []
    for key, v in sorted(vessels.items(), key=_record_order):
        rec = f"Vessels[{key!r}]"
        if not isinstance(v, dict) or not isinstance(v.get("MaskFilePath"), str):
            raise LabglassError("vessel record needs a 'MaskFilePath'", path=data, record=rec)
        if v.get("IsPart"):
            notes["vessel_parts_skipped"] += 1
            continue
        types = _types(v.get("VesselType_ClassNames"), data, rec)
        mask = _read_mask(d / v["MaskFilePath"].lstrip("/\\"), size, data, rec)
        if not mask.any():
            notes["empty_masks_skipped"] += 1
            continue
        cid, crowd, ignore = source_category(vessel_label(types), labels, crowd=False, ignore=False)
        attrs: dict[str, Any] = {"labpics_id": key, "labpics_types": ", ".join(types)}
        if "IsTransparent" in v:
            attrs["transparent"] = bool(v["IsTransparent"])
        instances.append(
            Instance(
                category_id=cid,
                rle=masks.mask_to_rle(mask),
                iscrowd=crowd,
                ignore=ignore,
                attributes=attrs,
                source_ref=f"{rel_posix(data, root)}: {rec}",
            )
        )
    if parts:
        notes["materials_and_parts_skipped"] += len(parts)
    if (d / IGNORE_NAME).is_file():
        ignored = _read_mask(d / IGNORE_NAME, size, data, IGNORE_NAME)
        if ignored.any():
            cid, crowd, ignore = source_category(IGNORE_LABEL, labels, crowd=True, ignore=True)
            instances.append(
                Instance(
                    category_id=cid,
                    rle=masks.mask_to_rle(ignored),
                    iscrowd=crowd,
                    ignore=ignore,
                    source_ref=f"{rel_posix(d / IGNORE_NAME, root)}",
                )
            )
    return instances, size


def load_labpics(src: Path) -> tuple[Dataset, Notes]:
    """Read LabPics V2 sample folders onto their own vessel types (see the module docstring)."""
    dirs, root = _sample_dirs(Path(src))
    notes: Notes = Counter()
    labels: dict[str, int] = {}
    images: list[Image] = []
    for k, d in enumerate(dirs):
        instances, (w, h) = _read_sample(d, root, labels, notes)
        attrs = {"subset": d.parent.name.lower()} if d.parent.name in SPLIT_FOLDERS else {}
        images.append(
            Image(
                id=k + 1,
                file_name=rel_posix(d / IMAGE_NAME, root),
                width=w,
                height=h,
                instances=instances,
                provenance=Provenance(source_file=rel_posix(d / DATA_NAME, root)),
                attributes=attrs,
                source_image=d / IMAGE_NAME,
            )
        )
    taxonomy = source_taxonomy(sorted(labels, key=labels.get))  # type: ignore[arg-type]
    return Dataset(images=images, taxonomy=taxonomy, info={"source_format": "labpics"}), notes
