"""Bounds on what one input file may ask of the machine (docs/reliability.md).

A hostile or broken file can declare an image of 1e9 x 1e9 pixels, a vertex at 1e308 or a
109 KB PNG that decodes to gigabytes; each of those would reach a rasteriser or a decoder and
exhaust memory or crash it. Every reader checks its input against these bounds first and refuses
what lies beyond them with one line naming the file and the record.

The pixel bound can be raised for a run with the environment variable
``LABGLASS_MAX_IMAGE_PIXELS`` (a positive integer), for users with very large images.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import LabglassError

#: Default largest image, in pixels (width x height): 100 megapixels, well above any camera
#: frame this field uses (a RealSense frame is 0.3 MP, a phone photo 12-50 MP) and far below
#: what would exhaust a 24 GiB machine when a mask of that size is decoded.
DEFAULT_MAX_IMAGE_PIXELS = 100_000_000
#: Largest width or height: JPEG's own limit, and more than any image tool writes.
MAX_IMAGE_SIDE = 65_535
#: A polygon vertex may lie at most this many image widths (heights) outside the image: tools
#: place vertices a little beyond the border when a user clicks past it, and those are clipped
#: when the mask is drawn; anything further is an error in the file.
COORDINATE_MARGIN = 1.0
#: Deepest JSON nesting any reader accepts: annotation files nest about 6 levels.
MAX_JSON_DEPTH = 64

ENV_MAX_PIXELS = "LABGLASS_MAX_IMAGE_PIXELS"


def max_image_pixels() -> int:
    """The pixel bound in force: ``LABGLASS_MAX_IMAGE_PIXELS`` if set, else the default."""
    raw = os.environ.get(ENV_MAX_PIXELS)
    if raw is None or not raw.strip():
        return DEFAULT_MAX_IMAGE_PIXELS
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value <= 0:
        raise LabglassError(f"{ENV_MAX_PIXELS} must be a positive integer, got {raw!r}")
    return value


def check_image_size(
    width: int, height: int, *, path: str | Path | None = None, record: str | None = None
) -> None:
    """Refuse an image size beyond the bounds (before anything is allocated for it)."""
    if width <= 0 or height <= 0:
        raise LabglassError(
            f"image size {width}x{height} is not positive", path=path, record=record
        )
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE:
        raise LabglassError(
            f"image size {width}x{height} exceeds the largest side of {MAX_IMAGE_SIDE} px",
            path=path,
            record=record,
        )
    limit = max_image_pixels()
    if width * height > limit:
        raise LabglassError(
            f"image size {width}x{height} exceeds the limit of {limit:,} pixels "
            f"(raise it with {ENV_MAX_PIXELS})",
            path=path,
            record=record,
        )
