"""Per-format settings for :func:`~labglass_is.io.formats.read_dataset` and
:func:`~labglass_is.io.formats.write_dataset`: one frozen dataclass per format and direction.

Each field is a keyword of that format's reader or writer, with the same name and default, so
an options object says exactly what the format can be told. Formats with nothing to set still
have their (empty) class, so that passing another format's options is always an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Literal


def _store_paths(options: ReadOptions | WriteOptions) -> None:
    # folders arrive as str as often as Path; readers and writers join on them, so keep Paths
    for f in fields(options):
        value = getattr(options, f.name)
        if "Path" in str(f.type) and isinstance(value, (str, os.PathLike)):
            object.__setattr__(options, f.name, Path(value))


@dataclass(frozen=True)
class ReadOptions:
    """Base of every format's read options (never passed itself)."""

    def __post_init__(self) -> None:
        _store_paths(self)


@dataclass(frozen=True)
class WriteOptions:
    """Base of every format's write options (never passed itself)."""

    def __post_init__(self) -> None:
        _store_paths(self)


@dataclass(frozen=True)
class CocoReadOptions(ReadOptions):
    """``images_dir``: where the images that ``file_name`` names are (remembered per image, so
    a writer that copies or embeds images finds them). ``allow_outside_root``: accept a
    ``file_name`` that leads outside ``images_dir`` (``..``, an absolute path, a symlink out)."""

    images_dir: Path | None = None
    allow_outside_root: bool = False


@dataclass(frozen=True)
class CocoWriteOptions(WriteOptions):
    """``indent``: JSON indentation (None: one line, the smallest file)."""

    indent: int | None = None


@dataclass(frozen=True)
class LabelmeReadOptions(ReadOptions):
    """``image_root``: the folder image ``file_name`` values are made relative to (default: the
    source folder, or the common folder of the files). ``allow_outside_root``: accept an
    ``imagePath`` that leads outside it (``..``, an absolute path, a symlink out)."""

    image_root: Path | None = None
    # True: reading only names an image; convert turns it off where the writer pulls the bytes
    allow_outside_root: bool = True


@dataclass(frozen=True)
class LabelmeWriteOptions(WriteOptions):
    """``image_root``: where the images are (``imagePath`` points there, relative to each JSON;
    None: beside the JSON). ``embed_images`` stores the bytes in ``imageData``. ``rle_as``:
    RLE instances as labelme ``mask`` shapes (lossless) or traced ``polygon`` outlines.
    ``allow_outside_root``: accept a ``file_name`` that leads outside ``image_root``."""

    image_root: Path | None = None
    embed_images: bool = False
    rle_as: Literal["mask", "polygon"] = "mask"
    allow_outside_root: bool = False


@dataclass(frozen=True)
class CvatReadOptions(ReadOptions):
    """``images_dir``: where the images that ``name`` names are (as for COCO), and
    ``allow_outside_root`` as for COCO."""

    images_dir: Path | None = None
    allow_outside_root: bool = False


@dataclass(frozen=True)
class CvatWriteOptions(WriteOptions):
    """CVAT for images 1.1 has nothing to set."""


@dataclass(frozen=True)
class ViaReadOptions(ReadOptions):
    """``images_dir``: where the images are (VIA stores no image size; default beside the JSON).
    ``label_attribute``: the region attribute holding the label (default: guessed).
    ``default_label``: the label of regions that have none (e.g. one-class sets with empty
    ``region_attributes``; None: such a region is an error). ``allow_outside_root``: accept a
    file name that leads outside ``images_dir`` (``..``, an absolute path, a symlink out)."""

    images_dir: Path | None = None
    label_attribute: str | None = None
    default_label: str | None = None
    allow_outside_root: bool = False


@dataclass(frozen=True)
class LabpicsReadOptions(ReadOptions):
    """LabPics V2 has nothing to set (images and masks sit in each sample folder)."""


@dataclass(frozen=True)
class YoloSegReadOptions(ReadOptions):
    """``image_root``: the folder image ``file_name`` values are made relative to (default: the
    dataset root of ``data.yaml``). ``allow_outside_root``: accept image files outside the
    dataset root (split lists naming other folders, symlinks out)."""

    image_root: Path | None = None
    allow_outside_root: bool = False


@dataclass(frozen=True)
class YoloSegWriteOptions(WriteOptions):
    """``image_root``: where to copy the images from (None: where the reader located them; an
    image with no file is an error). ``link`` symlinks instead of copying. ``labels_only``
    writes the labels without any image (counted). ``allow_outside_root``: accept a
    ``file_name`` that leads outside ``image_root``."""

    image_root: Path | None = None
    link: bool = False
    labels_only: bool = False
    allow_outside_root: bool = False


@dataclass(frozen=True)
class MaskPngReadOptions(ReadOptions):
    """``images_dir``: where the images are, looked up by stem. ``label``: the category of every
    binary-mask component. ``min_area``: smaller components are dropped (counted).
    ``connectivity``: 4 or 8. ``class_names``: the VOC layout's class list (default
    ``class_names.txt`` in the folder)."""

    images_dir: Path | None = None
    label: str = "object"
    min_area: int = 0
    connectivity: int = 8
    class_names: Path | None = None
