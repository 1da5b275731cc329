"""Put the frames manifest's provenance back on annotated images, joined by file name.

``labglass frames`` records where every kept frame came from (video, frame index, timestamp,
near-duplicate cluster), but the tools the frames are then annotated in keep none of it: the
LabelMe tool writes ``imagePath`` and shapes, a hand-made COCO file ``file_name``. What survives
the annotation tool is the frame's file name, so that is the join key: an image matches the
manifest entry with the same base name (``vid_000123.jpg`` matches ``images/vid_000123.jpg``,
whatever folder the annotation tool saw it in). Where several entries share a base name, the
one whose path shares the most trailing folders with the image's wins; a tie is ambiguous and
left unmatched. Every count is reported, so a join that matched only part of the set is seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from ..dataset import Dataset
from ..errors import LabglassError
from .manifest import ManifestEntry, read_manifest

#: Unmatched file names listed in a summary (the report lists them all).
_SHOWN = 3


@dataclass
class ProvenanceJoin:
    """What :func:`join_manifest` did: images matched, and the names it could not place."""

    manifest: str
    images: int
    matched: int
    unmatched: list[str] = field(default_factory=list)
    ambiguous: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "manifest": self.manifest,
            "images": self.images,
            "matched": self.matched,
            "unmatched": list(self.unmatched),
            "ambiguous": list(self.ambiguous),
        }

    def summary(self) -> str:
        text = (
            f"provenance from {self.manifest}: {self.matched} of {self.images} images matched "
            "by file name"
        )
        missing = self.unmatched + self.ambiguous
        if missing:
            shown = ", ".join(missing[:_SHOWN]) + (", ..." if len(missing) > _SHOWN else "")
            text += f"; not matched: {shown}"
            if self.ambiguous:
                text += f" ({len(self.ambiguous)} ambiguous)"
        return text


def _common_suffix(a: tuple[str, ...], b: tuple[str, ...]) -> int:
    n = 0
    while n < min(len(a), len(b)) and a[-1 - n] == b[-1 - n]:
        n += 1
    return n


def _lookup(
    file_name: str, by_name: dict[str, list[ManifestEntry]]
) -> tuple[ManifestEntry | None, bool]:
    """The entry for ``file_name`` and whether the name was ambiguous."""
    parts = PurePosixPath(file_name.replace("\\", "/")).parts
    if not parts:
        return None, False
    cands = by_name.get(parts[-1], [])
    if len(cands) <= 1:
        return (cands[0] if cands else None), False
    scored = sorted(
        ((_common_suffix(parts, PurePosixPath(e.file).parts), k) for k, e in enumerate(cands)),
        reverse=True,
    )
    if scored[0][0] == scored[1][0]:
        return None, True
    return cands[scored[0][1]], False


def join_manifest(ds: Dataset, manifest: str | Path | list[ManifestEntry]) -> ProvenanceJoin:
    """Set each image's provenance from the manifest entry of the same file name, in place.

    ``manifest`` is a ``manifest.jsonl`` (or the folder holding it) or its entries. Matched
    images get the entry's video id, frame index, timestamp and cluster id (the video path and
    pHash go to ``provenance.extra``); their ``source_file`` stays the annotation file. A
    manifest that matches no image at all raises :class:`LabglassError`: that is always a wrong
    file, never a partial set.
    """
    if isinstance(manifest, list):
        entries, where = manifest, "the manifest"
    else:
        entries, where = read_manifest(manifest), str(manifest)
    by_name: dict[str, list[ManifestEntry]] = {}
    for e in entries:
        by_name.setdefault(PurePosixPath(e.file).name, []).append(e)
    report = ProvenanceJoin(manifest=where, images=len(ds.images), matched=0)
    for img in ds.images:
        entry, ambiguous = _lookup(img.file_name, by_name)
        if entry is None:
            (report.ambiguous if ambiguous else report.unmatched).append(img.file_name)
            continue
        prov = img.provenance
        prov.video_id = entry.video_id
        prov.frame_index = entry.frame_index
        prov.timestamp_s = entry.timestamp_s
        prov.cluster_id = entry.cluster_id
        prov.extra.update({"video_path": entry.video_path, "phash": entry.hash})
        report.matched += 1
    if ds.images and report.matched == 0:
        first = entries[0].file if entries else "none: the manifest is empty"
        raise LabglassError(
            f"no image matched the manifest by file name (first image {ds.images[0].file_name!r}, "
            f"first manifest file {first!r})",
            path=None if isinstance(manifest, list) else Path(manifest),
        )
    return report
