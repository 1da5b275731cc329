"""Every knob of frame extraction in one object, with the defaults documented in one place."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from ..errors import LabglassError

GateKind = Literal["block", "phash", "off"]
IMAGE_FORMATS = ("jpg", "png", "webp")


def _setting(
    default: Any, flag: str, group: str, help: str, *, choices: tuple[str, ...] | None = None
) -> Any:
    """A settings field with the metadata a command line needs (see ``settings_flags``)."""
    return field(
        default=default, metadata={"flag": flag, "group": group, "help": help, "choices": choices}
    )


@dataclass(frozen=True)
class FrameFilterConfig:
    """Settings of :func:`labglass_is.frames.extract_frames`.

    Stages, in the order a frame meets them (the first that rejects it names the drop reason):

    1. ``stride`` / ``start_s`` / ``end_s``: only every ``stride``-th frame inside the time
       range is considered (others are grabbed, never converted: cheap). Defaults: 1, whole video.
    2. ``min_interval_s`` (default 0.2 s, i.e. at most 5 kept frames a second): frames closer
       than this to the last kept frame are skipped without being converted.
    3. Temporal gate against the last kept frame (``gate``, default ``"block"``):
       ``"block"`` is ffmpeg mpdecimate's rule on 8x8 tiles of the analysis image: similar when
       no tile's mean absolute difference exceeds ``gate_hi`` and fewer than ``gate_frac`` of
       the tiles exceed ``gate_lo``. The defaults (64, 10, 0.2) are dataset-scale ("under a
       fifth of the picture changed"); ffmpeg's own (12, 5, 0.33 per pixel) remove only
       near-identical frames and keep almost every frame of a hand-held camera;
       ``"phash"`` calls a frame similar within ``gate_hamming`` (default 6) bits of pHash;
       ``"off"`` disables the gate. Similar frames are dropped as ``temporal``.
    4. Sharpness floor on the variance of the Laplacian of the analysis image, for frames that
       passed the gate: a frame is ``blur`` when below ``min_sharpness`` (absolute, default
       0 = off, because the scale depends on the scene) or below ``relative_sharpness``
       (default 0.5) times the median sharpness over the previous ``sharpness_window_s``
       (default 1 s) of the frames accepted as sharp plus a few samples a second of frames the
       gate dropped, which catches motion blur whatever the scene's texture.
    5. Global near-duplicate pass over the kept frames of all videos: pairs within
       ``dup_hamming`` (default 8) bits of pHash whose SSIM on ``ssim_width`` (default 128) px
       wide thumbnails is at least ``dup_ssim`` (default 0.9) are duplicates; the sharpest of
       each set stays, the others are dropped as ``duplicate``. A frame is compared with at
       most ``dup_neighbours`` (default 8; 0 = all) of the kept frames within ``dup_hamming``,
       the most alike first (docs/frames.md, "Near-duplicates").

    Kept frames are grouped into near-duplicate clusters (the split groups): frames within
    ``cluster_hamming`` (default 8) bits of pHash, linked transitively. ``analysis_width``
    (default 320 px) is the width every measure is taken at. Output images are
    ``name_template`` (fields ``video_id``, ``frame``, ``ext``) in ``image_format`` at
    ``jpeg_quality`` (``webp`` uses it too; png is lossless).
    """

    # Each setting carries its command-line flag and help text, so `labglass frames` builds its
    # options from this class and a new setting cannot be forgotten there.
    stride: int = _setting(1, "--stride", "decoding", "consider every Nth frame")
    start_s: float = _setting(0.0, "--start", "decoding", "start time, s")
    end_s: float | None = _setting(None, "--end", "decoding", "end time, s")
    min_interval_s: float = _setting(
        0.2, "--min-interval", "filters", "seconds between kept frames of a video"
    )
    min_sharpness: float = _setting(
        0.0, "--min-sharpness", "filters", "absolute variance-of-Laplacian floor (0 = off)"
    )
    relative_sharpness: float = _setting(
        0.5,
        "--relative-sharpness",
        "filters",
        "drop frames below this times the recent median sharpness (0 = off)",
    )
    sharpness_window_s: float = _setting(
        1.0, "--sharpness-window", "filters", "seconds of history for that median"
    )
    gate: GateKind = _setting(
        "block",
        "--gate",
        "filters",
        "temporal gate against the last kept frame",
        choices=("block", "phash", "off"),
    )
    gate_hi: float = _setting(
        64.0, "--gate-hi", "filters", "block gate: any tile above this differs (ffmpeg: 12)"
    )
    gate_lo: float = _setting(
        10.0, "--gate-lo", "filters", "block gate: tile change threshold (ffmpeg: 5)"
    )
    gate_frac: float = _setting(
        0.2, "--gate-frac", "filters", "block gate: changed-tile fraction (ffmpeg: 0.33)"
    )
    gate_hamming: int = _setting(
        6, "--gate-hamming", "filters", "phash gate: similar within N bits"
    )
    dup_hamming: int = _setting(
        8, "--dup-hamming", "filters", "global pass: pHash candidate distance in bits"
    )
    dup_ssim: float = _setting(
        0.9, "--dup-ssim", "filters", "global pass: SSIM that confirms a duplicate"
    )
    dup_neighbours: int = _setting(
        8,
        "--dup-neighbours",
        "filters",
        "global pass: kept frames compared per frame, most alike first (0 = all)",
    )
    ssim_width: int = _setting(
        128, "--ssim-width", "filters", "global pass: thumbnail width for SSIM, px"
    )
    cluster_hamming: int = _setting(
        8, "--cluster-hamming", "filters", "cluster link distance in pHash bits"
    )
    analysis_width: int = _setting(
        320, "--analysis-width", "filters", "width the measures are taken at, px"
    )
    image_format: str = _setting(
        "jpg", "--format", "output", "image format of kept frames", choices=IMAGE_FORMATS
    )
    jpeg_quality: int = _setting(95, "--quality", "output", "jpg/webp quality (1-100)")
    name_template: str = _setting(
        "{video_id}_{frame:06d}.{ext}",
        "--name-template",
        "output",
        "file name of a kept frame; fields {video_id}, {frame}, {ext}",
    )

    def __post_init__(self) -> None:
        def bad(field: str, why: str) -> LabglassError:
            return LabglassError(
                f"invalid frame filter setting {field}={getattr(self, field)!r}: {why}"
            )

        if self.stride < 1:
            raise bad("stride", "must be >= 1")
        if self.start_s < 0:
            raise bad("start_s", "must be >= 0")
        if self.end_s is not None and self.end_s <= self.start_s:
            raise bad("end_s", "must be after start_s")
        if self.min_interval_s < 0:
            raise bad("min_interval_s", "must be >= 0")
        if self.min_sharpness < 0:
            raise bad("min_sharpness", "must be >= 0")
        if not 0 <= self.relative_sharpness < 1:
            raise bad("relative_sharpness", "must be in [0, 1)")
        if self.sharpness_window_s <= 0:
            raise bad("sharpness_window_s", "must be > 0")
        if self.gate not in ("block", "phash", "off"):
            raise bad("gate", "must be block, phash or off")
        if not 0 <= self.gate_lo <= self.gate_hi:
            raise bad("gate_lo", "must satisfy 0 <= gate_lo <= gate_hi")
        if not 0 < self.gate_frac <= 1:
            raise bad("gate_frac", "must be in (0, 1]")
        for name in ("gate_hamming", "dup_hamming", "cluster_hamming"):
            if not 0 <= getattr(self, name) <= 64:
                raise bad(name, "must be in 0..64 bits")
        if not -1 <= self.dup_ssim <= 1:
            raise bad("dup_ssim", "must be in [-1, 1]")
        if self.dup_neighbours < 0:
            raise bad("dup_neighbours", "must be >= 0 (0 = compare with every candidate)")
        if self.ssim_width < 16:
            raise bad("ssim_width", "must be >= 16 px")
        if self.analysis_width < 32:
            raise bad("analysis_width", "must be >= 32 px")
        if self.image_format not in IMAGE_FORMATS:
            raise bad("image_format", f"must be one of {', '.join(IMAGE_FORMATS)}")
        if not 1 <= self.jpeg_quality <= 100:
            raise bad("jpeg_quality", "must be in 1..100")
        try:
            self.file_name("v", 0)
        except (KeyError, IndexError, ValueError) as exc:
            raise bad("name_template", f"unusable ({exc})") from None
        if "{frame" not in self.name_template or "{video_id" not in self.name_template:
            raise bad("name_template", "must contain {video_id} and {frame}, or names collide")

    def file_name(self, video_id: str, frame_index: int) -> str:
        return self.name_template.format(
            video_id=video_id, frame=frame_index, ext=self.image_format
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FrameFilterConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def fingerprint(self) -> str:
        """Stable digest of every setting; a resumed run must use the same one."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SettingFlag:
    """How one setting appears on a command line."""

    field: str
    flag: str
    group: str
    help: str
    default: Any
    type: type
    choices: tuple[str, ...] | None


def settings_flags() -> list[SettingFlag]:
    """Every setting of :class:`FrameFilterConfig` as a command-line flag, in declaration order."""
    kinds = {"int": int, "float": float, "str": str, "GateKind": str}
    out = []
    for f in fields(FrameFilterConfig):
        meta = f.metadata
        base = str(f.type).split("|")[0].strip()
        out.append(
            SettingFlag(
                field=f.name,
                flag=meta["flag"],
                group=meta["group"],
                help=meta["help"],
                default=f.default,
                type=kinds[base],
                choices=meta["choices"],
            )
        )
    return out
