"""Instance mask PNGs -> the canonical dataset (read only); every instance becomes an RLE.

Two layouts:

* **VOC-style instance + class rasters** (labelme's ``labelme2voc`` output): a folder with
  ``SegmentationObject/*.png`` (pixel value = instance id, 0 background, 255 void) and
  ``SegmentationClass/*.png`` (pixel value = class index) plus ``class_names.txt`` (line k =
  class k). Each instance's class is the majority class under it; void pixels (255 in the class
  raster) form one class-agnostic ignore region per image. Images are looked up in
  ``JPEGImages/`` or ``images_dir`` by stem.
* **Mask PNGs** (e.g. ClearGrasp ``*-mask.png``): one PNG per image. A binary mask (one
  foreground value) yields one instance per connected component (8-connected by default);
  a PNG with several foreground values is an instance-id map (one instance per value). All get
  the category ``label``. Components smaller than ``min_area`` pixels are dropped (counted). The
  image of ``X-mask.png`` is the non-mask image whose stem is ``X`` or starts with ``X-``/``X_``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from .. import masks
from ..dataset import Dataset, Image, Instance, Provenance
from ..errors import LabglassError
from ..label_map import IGNORE_ALL_ID, source_taxonomy
from ._common import IMAGE_SUFFIXES, Notes, decode_utf8, read_user_bytes, rel_posix
from .image_files import check_inside_root, decode_image_file

MASK_SUFFIXES = ("-mask", "_mask", ".mask", "-masks", "_masks")
VOID = 255


def _read_png(path: Path) -> np.ndarray:
    # checked (an image, within the size limits) before decoding; palette PNGs keep their
    # indices, which are the ids, so never convert to RGB
    arr = decode_image_file(path)
    if arr.ndim == 3:
        if arr.shape[2] in (3, 4) and np.all(arr[..., 0:1] == arr[..., :3]):
            arr = arr[..., 0]  # grey stored as RGB
        else:
            raise LabglassError(
                "colour mask PNGs are not supported (expected grey or palette indices)", path=path
            )
    return arr


def _find_image(key: str, folder: Path) -> Path | None:
    if not folder.is_dir():
        return None
    cands = sorted(
        p
        for p in folder.iterdir()
        if p.is_file()
        and p.suffix.lower() in IMAGE_SUFFIXES
        and not any(p.stem.lower().endswith(s) for s in MASK_SUFFIXES)
        and (p.stem == key or p.stem.startswith(key + "-") or p.stem.startswith(key + "_"))
    )
    # found by listing the folder, so only a symlink can lead out of it
    return check_inside_root(cands[0], folder, record=f"image for {key!r}") if cands else None


def components(mask: np.ndarray, *, connectivity: int = 8) -> list[np.ndarray]:
    """Connected components of a binary mask as separate 0/1 masks, largest first."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=connectivity)
    order = sorted(range(1, n), key=lambda i: -int(stats[i, cv2.CC_STAT_AREA]))
    return [(lab == i).astype(np.uint8) for i in order]


def _voc(
    root: Path, images_dir: Path | None, class_names: Path | None, notes: Notes
) -> tuple[list[Image], list[str]]:
    names_file = class_names or root / "class_names.txt"
    if not names_file.is_file():
        raise LabglassError("class_names.txt not found (pass class_names=)", path=names_file)
    text = decode_utf8(read_user_bytes(names_file), names_file)
    names = [ln.strip() for ln in text.splitlines() if ln.strip()]
    images: list[Image] = []
    used: list[str] = []
    obj_files = sorted((root / "SegmentationObject").glob("*.png"))
    if not obj_files:
        raise LabglassError("no PNGs in SegmentationObject/", path=root)
    for k, of in enumerate(obj_files):
        cf = root / "SegmentationClass" / of.name
        obj = _read_png(of)
        if not cf.is_file():
            raise LabglassError("class raster missing for this instance raster", path=cf)
        cls = _read_png(cf)
        if cls.shape != obj.shape:
            raise LabglassError(
                f"class raster {cls.shape} and instance raster {obj.shape} differ", path=cf
            )
        h, w = obj.shape
        insts: list[Instance] = []
        for v in sorted(int(x) for x in np.unique(obj) if x not in (0, VOID)):
            m = obj == v
            vals, counts = np.unique(cls[m], return_counts=True)
            keep = vals != VOID
            if not keep.any():
                notes["instances_without_class_skipped"] += 1
                continue
            c = int(vals[keep][np.argmax(counts[keep])])
            if c >= len(names) or c == 0:
                raise LabglassError(
                    f"class index {c} not in class_names.txt", path=cf, record=f"instance {v}"
                )
            used.append(names[c])
            insts.append(
                Instance(category_id=-1 - c, rle=masks.mask_to_rle(m), source_ref=f"instance {v}")
            )
        void = (cls == VOID) | (obj == VOID)
        if void.any():
            insts.append(
                Instance(
                    category_id=IGNORE_ALL_ID,
                    rle=masks.mask_to_rle(void),
                    iscrowd=True,
                    ignore=True,
                    source_ref="void pixels",
                )
            )
        img_path = _find_image(of.stem, root / "JPEGImages") or (
            _find_image(of.stem, images_dir) if images_dir else None
        )
        file_name = rel_posix(img_path, images_dir or root) if img_path else f"{of.stem}.jpg"
        if img_path is None:
            notes["images_not_found"] += 1
        images.append(
            Image(
                id=k + 1,
                file_name=file_name,
                width=w,
                height=h,
                instances=insts,
                provenance=Provenance(source_file=rel_posix(of, root)),
                source_image=img_path,
            )
        )
    # category ids were parked as -1 - class index; renumber to first-seen label order
    order = list(dict.fromkeys(used))
    for img in images:
        for inst in img.instances:
            if inst.category_id < 0:
                inst.category_id = order.index(names[-1 - inst.category_id]) + 1
    return images, order


def load_mask_png(
    src: Path,
    *,
    images_dir: Path | None = None,
    label: str = "object",
    min_area: int = 0,
    connectivity: int = 8,
    class_names: Path | None = None,
) -> tuple[Dataset, Notes]:
    """Read mask PNGs onto their own labels (see the module docstring for both layouts)."""
    src = Path(src)
    notes: Notes = Counter()
    if src.is_dir() and (src / "SegmentationObject").is_dir():
        images, labels = _voc(src, images_dir, class_names, notes)
        tax = source_taxonomy(labels)
        return Dataset(images=images, taxonomy=tax, info={"source_format": "mask_png"}), notes
    if connectivity not in (4, 8):
        raise LabglassError(f"connectivity must be 4 or 8, got {connectivity}")
    if src.is_file():
        files, root = [src], src.parent
    elif src.is_dir():
        pngs = sorted(p for p in src.iterdir() if p.suffix.lower() == ".png")
        marked = [p for p in pngs if any(p.stem.lower().endswith(s) for s in MASK_SUFFIXES)]
        files, root = (marked or pngs), src
    else:
        raise LabglassError("no such file or folder (expected mask PNGs)", path=src)
    if not files:
        raise LabglassError("no mask PNGs found", path=src)
    img_dir = Path(images_dir) if images_dir is not None else root
    images: list[Image] = []
    for k, f in enumerate(files):
        arr = _read_png(f)
        h, w = arr.shape
        values = [int(v) for v in np.unique(arr) if v != 0]
        if len(values) <= 1:
            parts = components(arr, connectivity=connectivity)
        else:
            parts = [(arr == v).astype(np.uint8) for v in values if v != VOID]
            notes["instance_id_maps"] += 1
        insts = []
        for j, m in enumerate(parts):
            if int(m.sum()) < min_area:
                notes["small_components_dropped"] += 1
                continue
            insts.append(
                Instance(category_id=1, rle=masks.mask_to_rle(m), source_ref=f"component {j}")
            )
        stem = f.stem
        for s in MASK_SUFFIXES:
            if stem.lower().endswith(s):
                stem = stem[: -len(s)]
                break
        img_path = _find_image(stem, img_dir)
        if img_path is None:
            notes["images_not_found"] += 1
        images.append(
            Image(
                id=k + 1,
                file_name=rel_posix(img_path, img_dir) if img_path else f.name,
                width=w,
                height=h,
                instances=insts,
                provenance=Provenance(source_file=rel_posix(f, root)),
                source_image=img_path,
            )
        )
    tax = source_taxonomy([label])
    return Dataset(images=images, taxonomy=tax, info={"source_format": "mask_png"}), notes
