"""Readers and writers, one module per annotation format; all meet in :mod:`labglass_is.dataset`.

The way in is :func:`read_dataset` / :func:`write_dataset` with a format name and that format's
options (:mod:`labglass_is.io.options`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports
from .options import (
    CocoReadOptions,
    CocoWriteOptions,
    CvatReadOptions,
    CvatWriteOptions,
    LabelmeReadOptions,
    LabelmeWriteOptions,
    LabpicsReadOptions,
    MaskPngReadOptions,
    ReadOptions,
    ViaReadOptions,
    WriteOptions,
    YoloSegReadOptions,
    YoloSegWriteOptions,
)

if TYPE_CHECKING:
    from ._common import Notes, WriteReport
    from .formats import FORMATS, detect_format, get_format, read_dataset, write_dataset

# The registry imports every format module (OpenCV, YAML, ...); importing it only when one of
# these names is used keeps ``from labglass_is.io.coco import ...`` as light as it was.
_LAZY = {
    "FORMATS": ".formats",
    "detect_format": ".formats",
    "get_format": ".formats",
    "read_dataset": ".formats",
    "write_dataset": ".formats",
    "Notes": "._common",
    "WriteReport": "._common",
}


__getattr__ = lazy_exports(__name__, _LAZY, globals())


__all__ = [
    "FORMATS",
    "CocoReadOptions",
    "CocoWriteOptions",
    "CvatReadOptions",
    "CvatWriteOptions",
    "LabelmeReadOptions",
    "LabelmeWriteOptions",
    "LabpicsReadOptions",
    "MaskPngReadOptions",
    "Notes",
    "ReadOptions",
    "ViaReadOptions",
    "WriteOptions",
    "WriteReport",
    "YoloSegReadOptions",
    "YoloSegWriteOptions",
    "detect_format",
    "get_format",
    "read_dataset",
    "write_dataset",
]
