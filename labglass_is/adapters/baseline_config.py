"""``baselines/*.yaml``: one file per baseline, data not code.

Keys::

    name: solo                    # row name on the leaderboard
    adapter: solo                 # registry name (labglass bench list)
    framework: mmdet 3.3.0
    upstream: {repository: ..., version: ..., config: ...}   # where the model comes from
    model_config: path/to/framework/config.py                # mmdet / detectron2 config (if any)
    weights: weights/solo_labglass.pth                       # expected weights file
    settings: {...}               # adapter settings used in the paper's comparison
    paper: {table: I, row: SOLO}  # which reported row it corresponds to
    notes: [...]

Relative paths are resolved against the current working directory (the repository root when
following the README); ``--weights`` / ``--model-config`` on the command line override them.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import LabglassError

_KNOWN = {
    "name",
    "adapter",
    "framework",
    "upstream",
    "model_config",
    "weights",
    "settings",
    "paper",
    "notes",
}


@dataclass
class BaselineConfig:
    path: Path
    name: str
    adapter: str
    framework: str = ""
    upstream: dict[str, Any] = field(default_factory=dict)
    model_config: str | None = None
    weights: str | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    paper: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def weights_path(self) -> Path | None:
        return None if not self.weights else Path(self.weights).expanduser()

    def model_config_path(self) -> Path | None:
        return None if not self.model_config else Path(self.model_config).expanduser()

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "name": self.name,
            "adapter": self.adapter,
            "framework": self.framework,
            "upstream": self.upstream,
            "model_config": self.model_config,
            "weights": self.weights,
            "settings": self.settings,
            "paper": self.paper,
        }


def parse_baseline_config(path: str | Path, known_adapters: Collection[str]) -> BaselineConfig:
    """Read and check one baseline yaml; LabglassError naming the file and the key.

    ``known_adapters`` are the names its ``adapter`` may take (the registry's: see
    :func:`labglass_is.adapters.registry.load_baseline_config`).
    """
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise LabglassError(f"cannot read baseline config: {exc.strerror}", path=p) from exc
    except yaml.YAMLError as exc:
        raise LabglassError(f"not valid YAML: {exc}", path=p) from exc
    if not isinstance(doc, dict):
        raise LabglassError("a baseline config is a YAML mapping", path=p)
    unknown = set(doc) - _KNOWN
    if unknown:
        raise LabglassError(f"unknown key(s) {sorted(unknown)}; known: {sorted(_KNOWN)}", path=p)
    for key in ("name", "adapter"):
        if not isinstance(doc.get(key), str) or not doc[key]:
            raise LabglassError(f"{key!r} must be a non-empty string", path=p, record=key)
    for key in ("upstream", "settings", "paper"):
        if doc.get(key) is not None and not isinstance(doc[key], dict):
            raise LabglassError(f"{key!r} must be a mapping", path=p, record=key)
    notes = doc.get("notes") or []
    if isinstance(notes, str):
        notes = [notes]
    if doc["adapter"] not in known_adapters:
        raise LabglassError(
            f"unknown adapter {doc['adapter']!r}; known: {', '.join(known_adapters)}",
            path=p,
            record="adapter",
        )
    return BaselineConfig(
        path=p,
        name=doc["name"],
        adapter=doc["adapter"],
        framework=str(doc.get("framework") or ""),
        upstream=dict(doc.get("upstream") or {}),
        model_config=None if doc.get("model_config") is None else str(doc["model_config"]),
        weights=None if doc.get("weights") is None else str(doc["weights"]),
        settings=dict(doc.get("settings") or {}),
        paper=dict(doc.get("paper") or {}),
        notes=[str(n) for n in notes],
    )
