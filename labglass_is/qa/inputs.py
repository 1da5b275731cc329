"""What a QA recording is built from, besides the dataset: predictions, findings, the manifest.

Each loader turns a user file (or in-memory objects from another stage) into small typed records
keyed by image id, and raises :class:`LabglassError` naming the file and the entry when the input
is wrong, so that ``labglass qa`` fails in one line before it writes anything.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from .. import masks as mask_ops
from ..dataset import Dataset, Image
from ..errors import LabglassError
from ..frames import read_manifest
from ..io._common import read_json
from ..predictions import InstancePredictions

PredictionsLike = str | Path | list[dict[str, Any]] | Mapping[int, InstancePredictions]


# --------------------------------------------------------------------------- predictions


class PredictionSource:
    """Predictions per image, decoded only when a frame asks for them (bounded memory).

    Built from a COCO results file / list (``image_id, category_id, segmentation (RLE),
    score``) or from a mapping ``image_id -> InstancePredictions`` produced in memory.
    """

    def __init__(
        self,
        by_image: Mapping[int, list[dict[str, Any]]] | None = None,
        decoded: Mapping[int, InstancePredictions] | None = None,
    ) -> None:
        self._raw = dict(by_image or {})
        self._decoded = dict(decoded or {})

    def __len__(self) -> int:
        return sum(len(v) for v in self._raw.values()) + sum(len(v) for v in self._decoded.values())

    def for_matching(self, image: Image) -> InstancePredictions | list[dict[str, Any]]:
        """The image's predictions in the cheapest form the matcher takes (RLE dicts from a
        file are matched without decoding them); same order as :meth:`for_image`."""
        if image.id in self._decoded:
            return self._decoded[image.id]
        return list(self._raw.get(image.id, []))

    def for_image(self, image: Image) -> InstancePredictions:
        """All predictions of ``image`` at its native size (empty when it has none)."""
        if image.id in self._decoded:
            return self._decoded[image.id]
        entries = self._raw.get(image.id, [])
        if not entries:
            return InstancePredictions.empty(image.height, image.width)
        ms = np.stack([mask_ops.rle_to_mask(e["segmentation"]).astype(bool) for e in entries])
        # the RLE's own extent: the same box as masks.mask_box_xyxy, without scanning the pixels
        xywh = np.array([mask_ops.rle_bbox(e["segmentation"]) for e in entries]).reshape(-1, 4)
        boxes = np.concatenate([xywh[:, :2], xywh[:, :2] + xywh[:, 2:]], axis=1)
        return InstancePredictions(
            masks=ms,
            scores=np.array([float(e["score"]) for e in entries]),
            category_ids=np.array([int(e["category_id"]) for e in entries]),
            boxes=boxes,
            extra={"result_index": [int(e["_index"]) for e in entries]},
        )


def load_predictions(source: PredictionsLike, ds: Dataset) -> PredictionSource:
    """Predictions from a COCO results file/list, or from in-memory ``InstancePredictions``.

    Files and lists go through the benchmark's own results validation
    (:func:`labglass_is.metrics.results.load_results`), so QA refuses exactly what scoring
    refuses, naming the offending entry.
    """
    if isinstance(source, Mapping):
        images = ds.image_by_id()
        for iid, pred in source.items():
            if int(iid) not in images:
                raise LabglassError(f"predictions for image id {iid}, which is not in the dataset")
            img = images[int(iid)]
            if len(pred) and pred.image_size != (img.height, img.width):
                raise LabglassError(
                    f"predictions of image {iid} are {pred.image_size}, "
                    f"the image is {(img.height, img.width)}"
                )
        return PredictionSource(decoded={int(k): v for k, v in source.items()})
    from ..metrics.results import load_results

    src: Any = str(source) if isinstance(source, Path) else source
    validated = load_results(src, ds)
    if validated.entries and not validated.has_masks:
        raise LabglassError(
            "the results have boxes only; QA needs mask predictions (segmentation RLEs)",
            path=validated.source,
        )
    by_image: dict[int, list[dict[str, Any]]] = {}
    for i, e in enumerate(validated.entries):
        by_image.setdefault(int(e["image_id"]), []).append({**e, "_index": i})
    return PredictionSource(by_image=by_image)


# --------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class QAFinding:
    """One validation finding, attached to a frame (``image_id``) or to the whole dataset."""

    severity: str
    code: str
    message: str
    image_id: int | None = None
    file_name: str | None = None
    record: str | None = None

    @property
    def level(self) -> str:
        """The Rerun text-log level for the severity."""
        return {"error": "ERROR", "warning": "WARN", "info": "INFO"}.get(
            self.severity.lower(), "INFO"
        )

    def text(self) -> str:
        where = f" [{self.record}]" if self.record else ""
        return f"{self.severity.upper()} {self.code}{where}: {self.message}"


def _finding_from_mapping(d: Mapping[str, Any], rec: str, path: Path) -> QAFinding:
    if "message" not in d:
        raise LabglassError("a finding needs a 'message'", path=path, record=rec)
    iid = d.get("image_id")
    try:
        iid = None if iid is None else int(iid)
    except (TypeError, ValueError):
        raise LabglassError("image_id must be an integer", path=path, record=rec) from None
    return QAFinding(
        severity=str(d.get("severity", "warning")),
        code=str(d.get("code", "finding")),
        message=str(d["message"]),
        image_id=iid,
        # ``file_name`` is the image; ``file`` the annotation file, which names an image only
        # for per-image formats whose file carries the image's name
        file_name=next((str(d[k]) for k in ("file_name", "file") if d.get(k) is not None), None),
        record=None if d.get("record") is None else str(d["record"]),
    )


def load_findings(source: str | Path | Iterable[Any]) -> list[QAFinding]:
    """Findings from a ``labglass validate --json`` report or from ``validate_dataset`` objects.

    A JSON file may be a list of findings or an object with a ``findings`` list; each finding has
    ``severity``, ``code``, ``message`` and, when it concerns one frame, ``image_id`` (or the
    image's ``file_name``), as :class:`labglass_is.validate.Finding` writes them.
    """
    if isinstance(source, (str, Path)):
        path = Path(source)
        doc = read_json(path)
        if isinstance(doc, dict):
            doc = doc.get("findings")
        if not isinstance(doc, list):
            raise LabglassError("expected a list of findings (or {'findings': [...]})", path=path)
        out = []
        for i, d in enumerate(doc):
            if not isinstance(d, dict):
                raise LabglassError("finding is not an object", path=path, record=f"findings[{i}]")
            out.append(_finding_from_mapping(d, f"findings[{i}]", path))
        return out
    out = []
    for i, f in enumerate(source):
        if isinstance(f, Mapping):
            d = f
        elif hasattr(f, "to_dict"):
            d = f.to_dict()
        else:
            d = getattr(f, "__dict__", None)
        if d is None:
            raise LabglassError(f"finding {i} is neither a mapping nor a Finding object")
        out.append(_finding_from_mapping(d, f"findings[{i}]", Path("<findings>")))
    return out


def _name_keys(name: str) -> list[str]:
    p = PurePosixPath(str(name).replace("\\", "/"))
    return [str(p), p.name]


def attach_findings(
    findings: list[QAFinding], ds: Dataset
) -> tuple[dict[int, list[QAFinding]], list[QAFinding]]:
    """Split findings into those of one frame (by image id, else file name) and the rest."""
    images = ds.image_by_id()
    by_name: dict[str, int] = {}
    for img in ds.images:
        for key in _name_keys(img.file_name):
            by_name.setdefault(key, img.id)
    per_frame: dict[int, list[QAFinding]] = {}
    rest: list[QAFinding] = []
    for f in findings:
        iid = f.image_id if f.image_id in images else None
        if iid is None and f.file_name:
            iid = next((by_name[k] for k in _name_keys(f.file_name) if k in by_name), None)
        if iid is None:
            rest.append(f)
        else:
            per_frame.setdefault(iid, []).append(f)
    return per_frame, rest


# --------------------------------------------------------------------------- manifest / timelines


@dataclass(frozen=True)
class FrameTime:
    """Where a frame sits in its video: the per-video timeline of the recording."""

    video_id: str | None
    frame_index: int | None
    timestamp_s: float | None


def frame_times(ds: Dataset, manifest: str | Path | None = None) -> dict[int, FrameTime]:
    """Video id, frame index and timestamp per image: from the manifest, else the provenance.

    Manifest rows are matched to images by their ``file`` (relative path, else base name); a
    manifest row's values win over the image's provenance because the manifest is what the frame
    extraction actually recorded.
    """
    out: dict[int, FrameTime] = {}
    for img in ds.images:
        p = img.provenance
        vid = p.video_id if p.video_id is not None else p.scene_id
        out[img.id] = FrameTime(vid, p.frame_index, p.timestamp_s)
    if manifest is None:
        return out
    path = Path(manifest)
    by_name: dict[str, int] = {}
    for img in ds.images:
        for key in _name_keys(img.file_name):
            by_name.setdefault(key, img.id)
    for n, entry in enumerate(read_manifest(path), start=1):
        if not entry.file:
            raise LabglassError("manifest row has no 'file'", path=path, record=f"line {n}")
        iid = next((by_name[k] for k in _name_keys(entry.file) if k in by_name), None)
        if iid is None:
            continue  # frames the dataset dropped (or not annotated yet)
        out[iid] = FrameTime(entry.video_id, entry.frame_index, entry.timestamp_s)
    return out
