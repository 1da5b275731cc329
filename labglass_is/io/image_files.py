"""Image files and embedded image bytes, checked before anything decodes, copies or embeds them.

Annotation files name their images, and a hostile one can name anything: ``../../etc/hostname``,
``/home/user/private.jpg``, a symlink out of the dataset, a text file called ``a.jpg``, or a
109 KB PNG that declares 30000 x 30000 pixels and decodes to gigabytes. Two rules hold for
every image the project touches (docs/reliability.md):

* **Inside the root.** A path taken from an annotation must stay inside the image root it is
  relative to: no ``..`` escape, no absolute path elsewhere, no symlink whose real path is
  elsewhere (:func:`check_inside_root`), unless the user passed ``--allow-outside-root``.
* **An image, of a size within the limits.** Before a file is copied, linked, embedded or
  decoded, its first bytes must be a JPEG, PNG, BMP, TIFF or WebP signature and its header (read
  by Pillow, restricted to that one format so no other decoder is ever tried) must declare a
  size within :func:`labglass_is.limits.check_image_size` (:func:`probe_image_file`,
  :func:`probe_image_bytes`). Only then are pixels decoded (:func:`decode_image_file`,
  :func:`decode_image_bytes`, :func:`read_image_cv2`).

Every refusal is an :class:`ImageFileError`: a :class:`LabglassError` (one line naming the
file and the record) that is also a ``ValueError``, so code that reports unreadable images as
findings (``labglass validate``) keeps doing so. Pillow's own decompression-bomb check is
switched off inside these functions only because the size check here runs first, with the
project's limit (which ``LABGLASS_MAX_IMAGE_PIXELS`` can raise); its error and warning never
reach the user.
"""

from __future__ import annotations

import io
import os
import struct
import threading
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LabglassError
from ..limits import check_image_size

#: Bytes read to recognise a file: enough for every signature below (WebP's is at 8..12).
HEAD_BYTES = 16

#: The EXIF tag that says how the stored pixels are to be turned for display.
EXIF_ORIENTATION = 0x0112
#: Orientations that turn the picture by 90 degrees, so the displayed width is the stored height.
TRANSPOSING_ORIENTATIONS = (5, 6, 7, 8)

ALLOW_HINT = "pass --allow-outside-root to use it"

#: Set by a command given ``--allow-outside-root`` (:func:`outside_root_allowed`), for the
#: code paths (split audit, validate) that take no options object.
_ALLOW_OUTSIDE: ContextVar[bool] = ContextVar("labglass_allow_outside_root", default=False)

# Pillow's bomb limit is a module global; it is lifted only while this module holds the lock
_PIL_LOCK = threading.RLock()


class ImageFileError(LabglassError, ValueError):
    """An image file or embedded image that is refused (outside the root, not an image, too
    large, undecodable). A ``ValueError`` too, so image findings stay findings."""


class ImageTooLargeError(ImageFileError):
    """An image whose header declares a size beyond :mod:`labglass_is.limits`."""


def image_kind(head: bytes) -> str | None:
    """The Pillow format name of these first bytes, or None when they are no accepted image."""
    if head[:3] == b"\xff\xd8\xff":
        return "JPEG"
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        return "PNG"
    if head[:2] == b"BM":
        return "BMP"
    if head[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF"
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "WEBP"
    return None


@dataclass(frozen=True)
class ImageProbe:
    """An image's stored pixel size, its EXIF orientation (1 when it has none) and format."""

    stored_width: int
    stored_height: int
    orientation: int = 1
    kind: str = ""

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) as displayed: what annotation tools, browsers, OpenCV's ``imread``
        and Ultralytics place labels in (EXIF orientation applied)."""
        if self.orientation in TRANSPOSING_ORIENTATIONS:
            return self.stored_height, self.stored_width
        return self.stored_width, self.stored_height

    @property
    def turned(self) -> bool:
        return self.size != (self.stored_width, self.stored_height)


# --------------------------------------------------------------------------- paths


@contextmanager
def outside_root_allowed(allowed: bool = True) -> Iterator[None]:
    """Within the block, image paths may leave their root (a command's ``--allow-outside-root``)."""
    token = _ALLOW_OUTSIDE.set(bool(allowed))
    try:
        yield
    finally:
        _ALLOW_OUTSIDE.reset(token)


def _within(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def check_inside_root(
    path: str | Path,
    root: str | Path,
    *,
    allow_outside: bool = False,
    annotation: str | Path | None = None,
    record: str | None = None,
    follow_links: bool = False,
) -> Path:
    """``path`` itself, after checking that it lies inside ``root``; refused otherwise.

    Lexically first (``..`` and absolute paths), then, for a path that exists, by its real path
    (a symlink out of the root), unless ``follow_links`` (a layout whose links this project
    writes itself, YOLO-seg ``--link-images``). A lexical escape that names no file is let
    through: nothing can be read from it, and callers report it as missing, as before.
    ``allow_outside`` (or :func:`outside_root_allowed`) turns the check off.
    """
    path = Path(path)
    if allow_outside or _ALLOW_OUTSIDE.get():
        return path
    absolute = os.path.abspath(path)
    if not os.path.lexists(absolute):
        return path
    root_abs = os.path.abspath(root)
    if not _within(absolute, root_abs):
        raise ImageFileError(
            f"image path {str(path)!r} leads outside the image root {root_abs} ({ALLOW_HINT})",
            path=annotation,
            record=record,
        )
    if follow_links:
        return path
    real, real_root = os.path.realpath(absolute), os.path.realpath(root_abs)
    if not _within(real, real_root):
        raise ImageFileError(
            f"image path {str(path)!r} is a link to {real}, outside the image root "
            f"{root_abs} ({ALLOW_HINT})",
            path=annotation,
            record=record,
        )
    return path


def resolve_image_path(
    root: str | Path,
    name: str | Path,
    *,
    allow_outside: bool = False,
    annotation: str | Path | None = None,
    record: str | None = None,
) -> Path:
    """``root/name`` (an annotation's image name under its root), refused if it leaves the
    root (see :func:`check_inside_root`)."""
    return check_inside_root(
        Path(root) / name,
        root,
        allow_outside=allow_outside,
        annotation=annotation,
        record=record,
    )


# --------------------------------------------------------------------------- probing


@contextmanager
def _pil_unbounded() -> Iterator[Any]:
    # Pillow would warn (or raise) on large images by its own limit; the project's own, checked
    # before any pixel is decoded, replaces it for the duration of the call
    from PIL import Image as PILImage

    with _PIL_LOCK:
        saved = PILImage.MAX_IMAGE_PIXELS
        PILImage.MAX_IMAGE_PIXELS = None
        try:
            yield PILImage
        finally:
            PILImage.MAX_IMAGE_PIXELS = saved


#: What a Pillow image plugin raises on a header it cannot parse.
_PIL_ERRORS = (OSError, ValueError, SyntaxError, EOFError, IndexError, TypeError, struct.error)


def _pil_open(PILImage: Any, fh: Any, kind: str) -> Any:
    # The one plugin of the sniffed format, called directly: ``Image.open`` would try others
    # (EPS runs Ghostscript), and packages such as Ultralytics replace ``Image.open`` with a
    # wrapper that tries to pip-install a HEIF plugin when a file is not recognised.
    if kind not in PILImage.OPEN:
        PILImage.preinit()
    if kind not in PILImage.OPEN:
        PILImage.init()
    factory, _accept = PILImage.OPEN[kind]
    return factory(fh, "")


def _orientation(im: Any) -> int:
    try:
        value = im.getexif().get(EXIF_ORIENTATION, 1)
    except (OSError, ValueError, SyntaxError, TypeError, KeyError, EOFError):
        return 1  # a broken EXIF block: the pixels are shown as stored
    return int(value) if isinstance(value, int) and 1 <= value <= 8 else 1


def _refuse(message: str, path: str | Path | None, record: str | None) -> ImageFileError:
    return ImageFileError(message, path=path, record=record)


@contextmanager
def _opened(
    source: Path | bytes, path: str | Path | None, record: str | None
) -> Iterator[tuple[Any, str]]:
    """The Pillow image of an accepted file or bytes (header read, size checked, nothing
    decoded yet), with its format name."""
    if isinstance(source, bytes):
        head = source[:HEAD_BYTES]
        fh_cm: Any = nullcontext(io.BytesIO(source))
    else:
        try:
            fh = open(source, "rb")  # noqa: SIM115 (closed by the with block below)
        except FileNotFoundError:
            raise _refuse("image file not found", path, record) from None
        except (IsADirectoryError, PermissionError, OSError) as exc:
            raise _refuse(f"image file cannot be opened ({exc.strerror})", path, record) from None
        head = fh.read(HEAD_BYTES)
        fh.seek(0)
        fh_cm = fh
    kind = image_kind(head)
    with fh_cm as fh_open:
        if kind is None:
            what = "image data" if isinstance(source, bytes) else "file"
            raise _refuse(
                f"{what} is not an image (no JPEG, PNG, BMP, TIFF or WebP signature)", path, record
            )
        with _pil_unbounded() as PILImage:
            try:
                im = _pil_open(PILImage, fh_open, kind)
            except _PIL_ERRORS as exc:
                raise _refuse(
                    f"{kind} header cannot be read ({exc.__class__.__name__})", path, record
                ) from None
            with im:
                w, h = (int(v) for v in im.size)
                try:
                    check_image_size(w, h)
                except LabglassError as exc:
                    raise ImageTooLargeError(exc.message, path=path, record=record) from None
                yield im, kind


def _probe(
    source: Path | bytes, path: str | Path | None, record: str | None, decode: bool, exif: bool
) -> ImageProbe:
    with _opened(source, path, record) as (im, kind):
        orientation = _orientation(im) if exif else 1
        if decode:
            _load(im, kind, path, record)
        return ImageProbe(int(im.size[0]), int(im.size[1]), orientation, kind)


def _load(im: Any, kind: str, path: str | Path | None, record: str | None) -> None:
    try:
        im.load()
    except (OSError, ValueError, SyntaxError, EOFError) as exc:
        raise _refuse(
            f"{kind} data is truncated or corrupt ({exc.__class__.__name__})", path, record
        ) from None


def probe_image_file(
    path: str | Path, *, record: str | None = None, decode: bool = False, exif: bool = True
) -> ImageProbe:
    """Size, orientation and format of an image file, refused unless it is an image within the
    limits. ``decode`` also decodes the pixels (catches truncated files); ``exif=False`` skips
    the orientation (a PNG's EXIF may sit after its pixels, which Pillow then decodes)."""
    return _probe(Path(path), path, record, decode, exif)


def probe_image_bytes(
    data: bytes,
    *,
    path: str | Path | None = None,
    record: str | None = None,
    decode: bool = False,
    exif: bool = True,
) -> ImageProbe:
    """As :func:`probe_image_file`, for image bytes (e.g. LabelMe ``imageData``); ``path`` and
    ``record`` name where the bytes came from."""
    if not isinstance(data, bytes):
        data = bytes(data)
    return _probe(data, path, record, decode, exif)


# --------------------------------------------------------------------------- decoding


def _pixels(source: Path | bytes, path: str | Path | None, record: str | None) -> np.ndarray:
    with _opened(source, path, record) as (im, kind):
        _load(im, kind, path, record)
        # as stored: palette PNGs keep their indices (instance ids), grey stays grey
        return np.array(im)


def decode_image_file(path: str | Path, *, record: str | None = None) -> np.ndarray:
    """The pixels of an image file as stored (grey, palette indices or RGB(A)), after the checks
    of :func:`probe_image_file`."""
    return _pixels(Path(path), path, record)


def decode_image_bytes(
    data: bytes, *, path: str | Path | None = None, record: str | None = None
) -> np.ndarray:
    """As :func:`decode_image_file`, for image bytes."""
    return _pixels(bytes(data), path, record)


def read_image_cv2(path: str | Path, flags: int, *, record: str | None = None) -> np.ndarray | None:
    """``cv2.imread(path, flags)`` of a checked image file: None when the file is missing or
    OpenCV cannot decode it (callers word that themselves), :class:`ImageFileError` when it is
    no image or too large, before OpenCV allocates anything."""
    import cv2

    if not Path(path).is_file():
        return None
    probe_image_file(path, record=record, exif=False)
    return cv2.imread(str(path), flags)


def decode_image_cv2(
    data: bytes | np.ndarray,
    flags: int,
    *,
    path: str | Path | None = None,
    record: str | None = None,
) -> np.ndarray | None:
    """``cv2.imdecode`` of checked image bytes (None when OpenCV cannot decode them)."""
    import cv2

    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    probe_image_bytes(raw, path=path, record=record, exif=False)
    return cv2.imdecode(np.frombuffer(raw, np.uint8), flags)


def displayed_image_bytes(
    data: bytes, *, path: str | Path | None = None, record: str | None = None
) -> tuple[bytes, bool]:
    """The image with its EXIF orientation applied to the pixels, and whether it changed.

    Embedded image data is decoded without looking at EXIF (labelme checks ``imageHeight``
    against the decoded size), so a turned image is stored turned, as labelme itself does:
    re-encoded as JPEG at quality 95, or PNG where there is alpha. Unturned bytes stay as they
    are. The bytes are checked first (:func:`probe_image_bytes`).
    """
    from PIL import ImageOps

    with _opened(bytes(data), path, record) as (im, kind):
        if _orientation(im) == 1:
            return data, False
        _load(im, kind, path, record)
        turned = ImageOps.exif_transpose(im)
        buf = io.BytesIO()
        if "A" in turned.mode:
            turned.save(buf, format="PNG")
        else:
            turned.convert("RGB").save(buf, format="JPEG", quality=95)
    return buf.getvalue(), True
