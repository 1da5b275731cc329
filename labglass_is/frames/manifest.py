"""``manifest.jsonl``: one JSON object per kept frame, in video then frame order."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..atomic import write_text
from ..errors import LabglassError
from ..userfiles import parse_json, read_json_text

MANIFEST_NAME = "manifest.jsonl"


@dataclass
class ManifestEntry:
    """A kept frame.

    ``file`` is relative to the output folder; ``hash`` is the 64-bit pHash in hex;
    ``cluster_id`` is the near-duplicate cluster (a split group, unique across all videos);
    ``dropped_before`` counts, by reason, the frames dropped between the previous kept frame
    of the same video and this one; ``gate_score`` is the temporal-gate measure against the
    previous kept frame (max tile difference for ``block``, Hamming bits for ``phash``).
    """

    video_id: str
    video_path: str
    frame_index: int
    timestamp_s: float
    sharpness: float
    hash: str
    cluster_id: int
    file: str
    width: int = 0
    height: int = 0
    gate_score: float | None = None
    dropped_before: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        # by hand, not dataclasses.asdict: its deep copy was a third of writing a manifest
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["dropped_before"] = dict(self.dropped_before)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ManifestEntry:
        return cls(
            video_id=str(d["video_id"]),
            video_path=str(d["video_path"]),
            frame_index=int(d["frame_index"]),
            timestamp_s=float(d["timestamp_s"]),
            sharpness=float(d["sharpness"]),
            hash=str(d["hash"]),
            cluster_id=int(d["cluster_id"]),
            file=str(d["file"]),
            width=int(d.get("width", 0)),
            height=int(d.get("height", 0)),
            gate_score=None if d.get("gate_score") is None else float(d["gate_score"]),
            dropped_before={str(k): int(v) for k, v in (d.get("dropped_before") or {}).items()},
        )


_REQUIRED = (
    "video_id",
    "video_path",
    "frame_index",
    "timestamp_s",
    "sharpness",
    "hash",
    "cluster_id",
    "file",
)


def read_manifest(path: str | Path) -> list[ManifestEntry]:
    """Read a manifest; a folder means its ``manifest.jsonl``. Bad lines raise LabglassError."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST_NAME
    if not p.exists():
        raise LabglassError("manifest not found", path=p)
    lines = read_json_text(p).splitlines()
    out = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        rec = f"line {n}"
        d = parse_json(line, p, record=rec)
        if not isinstance(d, dict):
            raise LabglassError("not a JSON object", path=p, record=rec)
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise LabglassError(f"missing {', '.join(missing)}", path=p, record=rec)
        try:
            out.append(ManifestEntry.from_dict(d))
        except (TypeError, ValueError) as exc:
            raise LabglassError(f"bad field value ({exc})", path=p, record=rec) from None
    return out


def manifest_text(entries: list[ManifestEntry]) -> str:
    return "".join(json.dumps(e.to_dict(), ensure_ascii=False) + "\n" for e in entries)


def write_manifest(entries: list[ManifestEntry], path: str | Path) -> Path:
    """Write atomically: a reader sees the old manifest or the new one, never half of one."""
    return write_text(path, manifest_text(entries))
