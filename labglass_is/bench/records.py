"""Results records: one JSON file per model x hardware x split in ``leaderboard/results/``.

A record is what ``labglass bench run`` writes and the leaderboard renders. It carries the
headline numbers (:class:`~labglass_is.metrics.headline.Headline`, under its names and in
percent) and the full metrics report, the timing, the model's metadata (framework,
version, parameter count, FLOPs, weights hash), the environment, hashes of the data, where the
prediction file is (so ``labglass leaderboard verify`` can re-score it), and the command that
reproduces it. Paths inside a record are relative to the record's own folder.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import LabglassError
from ..metrics.headline import headline_problem

# /2: the headline carries the metrics' own names (Headline), where /1 had its own short names
SCHEMA = "labglass_is.bench.record/2"

_REQUIRED: dict[str, type | tuple[type, ...]] = {
    "schema": str,
    "name": str,
    "adapter": str,
    "created": str,
    "command": str,
    "model": dict,
    "data": dict,
    "predictions": dict,
    "evaluation": dict,
    "headline": dict,
    "metrics": dict,
    "timing": dict,
    "environment": dict,
}


def _num_or_none(v: Any) -> bool:
    return v is None or (
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))
    )


def validate_record(doc: Any, path: str | Path) -> dict[str, Any]:
    """Check a record's structure; LabglassError naming the file and the offending key."""
    if not isinstance(doc, dict):
        raise LabglassError("a results record is a JSON object", path=path)
    for key, typ in _REQUIRED.items():
        if key not in doc:
            raise LabglassError(f"missing key {key!r}", path=path, record=key)
        if not isinstance(doc[key], typ):
            raise LabglassError(
                f"{key!r} must be {getattr(typ, '__name__', typ)}, got {type(doc[key]).__name__}",
                path=path,
                record=key,
            )
    if doc["schema"] != SCHEMA:
        raise LabglassError(f"unknown schema {doc['schema']!r} (expected {SCHEMA})", path=path)
    problem = headline_problem(doc["headline"])
    if problem is not None:
        raise LabglassError(problem[1], path=path, record=f"headline.{problem[0]}")
    for part, keys in (("data", ("gt", "gt_sha256")), ("predictions", ("path", "sha256"))):
        for k in keys:
            if not isinstance(doc[part].get(k), str) or not doc[part][k]:
                raise LabglassError(
                    f"{part}.{k} must be a non-empty string", path=path, record=f"{part}.{k}"
                )
    ev = doc["evaluation"]
    for k in ("bf_tolerance", "score_threshold"):
        if not _num_or_none(ev.get(k)) or ev.get(k) is None:
            raise LabglassError(
                f"evaluation.{k} must be a number", path=path, record=f"evaluation.{k}"
            )
    for k in ("end_to_end_ms", "model_only_ms"):
        t = doc["timing"].get(k)
        if t is not None and not (isinstance(t, dict) and _num_or_none(t.get("median"))):
            raise LabglassError(
                f"timing.{k} must be null or have a numeric median", path=path, record=f"timing.{k}"
            )
    params = doc["model"].get("params")
    if params is not None and (not isinstance(params, int) or params < 0):
        raise LabglassError(
            "model.params must be a non-negative integer", path=path, record="model.params"
        )
    return doc


def read_record(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise LabglassError(f"cannot read record: {exc.strerror}", path=p) from exc
    except json.JSONDecodeError as exc:
        raise LabglassError(f"not valid JSON: {exc}", path=p) from exc
    return validate_record(doc, p)


def is_record_file(path: Path) -> bool:
    """Records are ``*.json`` in ``results/``, except the prediction files stored beside them."""
    return (
        path.suffix == ".json"
        and not path.name.endswith(".predictions.json")
        and not path.name.startswith(".")
    )


def iter_record_paths(results_dir: str | Path) -> Iterator[Path]:
    d = Path(results_dir)
    if not d.is_dir():
        raise LabglassError("results folder not found", path=d)
    yield from sorted(p for p in d.iterdir() if p.is_file() and is_record_file(p))


@dataclass
class LoadedRecord:
    path: Path
    doc: dict[str, Any]

    def resolve(self, rel: str) -> Path:
        p = Path(rel)
        return p if p.is_absolute() else (self.path.parent / p).resolve()

    @property
    def predictions_path(self) -> Path:
        """The predictions as plain COCO results JSON (see :func:`plain_json`)."""
        return plain_json(self.resolve(self.doc["predictions"]["path"]))

    @property
    def gt_path(self) -> Path:
        """The GT as plain COCO JSON, whatever it is stored as (see :func:`plain_json`)."""
        return plain_json(self.resolve(self.doc["data"]["gt"]))


# (path, size, mtime) -> the unpacked file: a stored GT that changes is unpacked again
_UNPACKED: dict[tuple[Path, int, int], Path] = {}


def plain_json(path: Path) -> Path:
    """``path``, or for a stored ``.gz`` (a board keeps a large test GT or prediction file
    compressed: 7.6 MB of GT polygons pack into 1.1 MB) its content unpacked into a temporary
    file, once per process and version of the file. A record's ``gt_sha256`` and predictions
    ``sha256`` are of the plain JSON, so they check the unpacked bytes."""
    if path.suffix != ".gz" or not path.is_file():
        return path
    st = path.stat()
    key = (path.resolve(), st.st_size, st.st_mtime_ns)
    if key not in _UNPACKED:
        import atexit
        import gzip
        import shutil
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix="labglass_unpacked_"))
        atexit.register(shutil.rmtree, folder, True)
        plain = folder / path.stem  # name.json.gz -> name.json
        with gzip.open(path, "rb") as src, plain.open("wb") as dst:
            shutil.copyfileobj(src, dst)
        _UNPACKED[key] = plain
    return _UNPACKED[key]


#: prediction files larger than this are stored compressed on a board (tracked files stay small)
PACK_BYTES = 4 * 1024 * 1024


def pack_predictions(record: Path, min_bytes: int = PACK_BYTES) -> Path | None:
    """Store the predictions of ``record`` as ``.gz`` beside it when they are larger than
    ``min_bytes``; returns the new file, or None when nothing was packed.

    Compressed reproducibly (no timestamp), the record then names the ``.gz`` and keeps the
    sha256 of the plain JSON, which :func:`plain_json` unpacks for every reader. The plain
    file goes last, after the record names the packed one, so an interruption leaves a
    record that names an existing file."""
    import hashlib

    from ..atomic import write_gzip, write_json

    rec = LoadedRecord(record, read_record(record))
    where = rec.resolve(rec.doc["predictions"]["path"])
    if where.suffix == ".gz" or not where.is_file() or where.stat().st_size <= min_bytes:
        return None
    data = where.read_bytes()
    if hashlib.sha256(data).hexdigest() != rec.doc["predictions"]["sha256"]:
        raise LabglassError("predictions changed since they were scored", path=where)
    packed = write_gzip(where.with_name(where.name + ".gz"), data)
    doc = dict(rec.doc)
    doc["predictions"] = {**doc["predictions"], "path": relative_to(packed, record.parent)}
    write_json(record, doc)
    where.unlink()
    return packed


def load_records(results_dir: str | Path) -> list[LoadedRecord]:
    return [LoadedRecord(p, read_record(p)) for p in iter_record_paths(results_dir)]


def relative_to(path: str | Path, start: str | Path) -> str:
    """``path`` relative to folder ``start`` (with ``..`` as needed), POSIX separators."""
    import os

    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


def numeric_leaves(doc: Any, prefix: str = "") -> Iterator[tuple[str, float | None]]:
    """Every number (or null) in a nested dict/list with a dotted path, for verification."""
    if isinstance(doc, Mapping):
        for k, v in doc.items():
            yield from numeric_leaves(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(doc, list | tuple):
        for i, v in enumerate(doc):
            yield from numeric_leaves(v, f"{prefix}[{i}]")
    elif doc is None:
        yield prefix, None
    elif isinstance(doc, bool):
        yield prefix, float(doc)
    elif isinstance(doc, int | float):
        yield prefix, float(doc)
