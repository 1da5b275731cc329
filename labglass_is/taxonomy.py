"""The LabGlass-IS taxonomy: 21 categories, ids 1..21, from ``annotations/categories.yaml``."""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import LabglassError
from .userfiles import read_yaml

_PACKAGED = Path(__file__).parent / "data" / "categories.yaml"


@dataclass(frozen=True)
class Category:
    """One category. ``size`` and ``safety_box`` are (x, y, z) in metres, or None if unknown."""

    id: int
    name: str
    slender: bool = False
    size: tuple[float, float, float] | None = None
    safety_box: tuple[float, float, float] | None = None
    supercategory: str = "glassware"

    def to_coco(self) -> dict:
        return {"id": self.id, "name": self.name, "supercategory": self.supercategory}


@dataclass(frozen=True)
class Taxonomy:
    categories: tuple[Category, ...]

    def __post_init__(self) -> None:
        ids = [c.id for c in self.categories]
        names = [c.name for c in self.categories]
        if len(set(ids)) != len(ids):
            raise LabglassError("duplicate category ids in taxonomy")
        if len(set(names)) != len(names):
            raise LabglassError("duplicate category names in taxonomy")
        if any(i <= 0 for i in ids):
            raise LabglassError("category ids must be >= 1 (0 is never a category)")

    def __len__(self) -> int:
        return len(self.categories)

    def __iter__(self):
        return iter(self.categories)

    @functools.cached_property
    def _by_id(self) -> dict[int, Category]:
        return {c.id: c for c in self.categories}

    @functools.cached_property
    def _by_name(self) -> dict[str, Category]:
        return {c.name: c for c in self.categories}

    def by_id(self, category_id: int) -> Category:
        try:
            return self._by_id[int(category_id)]
        except KeyError:
            raise LabglassError(f"unknown category id {category_id}") from None

    def by_name(self, name: str) -> Category:
        try:
            return self._by_name[name]
        except KeyError:
            raise LabglassError(f"unknown category name {name!r}") from None

    def has_name(self, name: str) -> bool:
        return name in self._by_name

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.categories]

    @property
    def ids(self) -> list[int]:
        return [c.id for c in self.categories]

    def slender_ids(self) -> set[int]:
        return {c.id for c in self.categories if c.slender}

    def to_coco(self) -> list[dict]:
        return [c.to_coco() for c in self.categories]

    @classmethod
    def from_coco(cls, categories: list[dict]) -> Taxonomy:
        """A taxonomy from a COCO ``categories`` list (any dataset, nothing is slender)."""
        return cls(
            tuple(
                Category(
                    id=int(c["id"]),
                    name=str(c["name"]),
                    supercategory=str(c.get("supercategory", "")),
                )
                for c in categories
            )
        )


def _triple(value, path: Path, name: str, key: str) -> tuple[float, float, float] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise LabglassError(f"{key} must be a list of 3 numbers", path=path, record=name)
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise LabglassError(f"{key} must be a list of 3 numbers", path=path, record=name) from None
    if any(v <= 0 for v in out):
        raise LabglassError(f"{key} entries must be positive", path=path, record=name)
    return out  # type: ignore[return-value]


def _read_packaged(p: Path) -> Any:
    """The categories file shipped with the package, through libyaml where PyYAML has it: 1 ms
    instead of 11, once per process (every ``labglass eval`` pays it). Only for this file: the
    C loader crashes the process on a deeply nested document, so user files go through
    :func:`read_yaml`."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    return yaml.load(p.read_text(encoding="utf-8"), Loader=loader)  # noqa: S506 (safe loader)


def load_taxonomy(path: str | Path | None = None) -> Taxonomy:
    """Load a categories YAML (``categories: [{id, name, slender, size, safety_box}, ...]``)."""
    p = Path(path) if path is not None else _PACKAGED
    if not p.exists():
        raise LabglassError("categories file not found", path=p)
    doc = _read_packaged(p) if path is None else read_yaml(p)
    entries = doc.get("categories") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise LabglassError("expected a non-empty 'categories' list", path=p)
    cats = []
    for i, e in enumerate(entries):
        rec = f"categories[{i}]"
        if not isinstance(e, dict) or "id" not in e or "name" not in e:
            raise LabglassError("each category needs 'id' and 'name'", path=p, record=rec)
        try:
            cid = int(e["id"])
        except (TypeError, ValueError):
            raise LabglassError("id must be an integer", path=p, record=rec) from None
        name = str(e["name"])
        cats.append(
            Category(
                id=cid,
                name=name,
                slender=bool(e.get("slender", False)),
                size=_triple(e.get("size"), p, name, "size"),
                safety_box=_triple(e.get("safety_box"), p, name, "safety_box"),
                supercategory=str(e.get("supercategory", "glassware")),
            )
        )
    return Taxonomy(tuple(cats))


@functools.lru_cache(maxsize=1)
def default_taxonomy() -> Taxonomy:
    """The 21 LabGlass-IS categories."""
    return load_taxonomy()


# ``name: value`` of the packaged file, flow or block style: the category names it declares,
# read without PyYAML (checked against load_taxonomy in the tests)
_NAME_FIELD = re.compile(r"\bname:\s*['\"]?([A-Za-z0-9_.\-]+)")


@functools.lru_cache(maxsize=1)
def _packaged_names() -> frozenset[str]:
    return frozenset(_NAME_FIELD.findall(_PACKAGED.read_text(encoding="utf-8")))


def default_slender_among(names: Iterable[str]) -> set[str]:
    """Those of ``names`` that the packaged taxonomy marks slender. The file is parsed only
    when one of them is a category name in it: ``labglass eval`` of data with other categories
    (COCO's, a user's) then never imports PyYAML, 10-40 ms of a 0.4 s evaluation."""
    wanted = set(names)
    if not wanted & _packaged_names():
        return set()
    return {c.name for c in default_taxonomy() if c.slender} & wanted


def slender_names(taxonomy: Taxonomy | None = None) -> set[str]:
    tax = taxonomy or default_taxonomy()
    return {c.name for c in tax if c.slender}
