"""Source labels -> target categories: label maps, category files, and the remapping stage.

Every reader builds its dataset against the *source's own* label set (the labels it found or the
source declared), so reading never fails on a label. :func:`apply_categories` then maps that
dataset onto the target category set (the glassware taxonomy by default, any ``--categories``
file, or the source's own with ``keep_categories``), through an optional label map. Unknown
labels stop the run with every unknown label and its count, unless ``drop_unknown`` is given,
in which case they are dropped and counted.

Class-agnostic ignore regions (LabelMe ``__ignore__``, the VOC void colour, a CVAT
``__ignore__`` label) have no category in the source, and keep none: each stays *one* crowd+ignore
instance with ``category_id`` :data:`~labglass_is.dataset.IGNORE_ALL_ID`, the attribute
``ignore_scope: "all"`` and a per-image index ``ignore_region``, so every command counts it once.
Only the COCO writer spells it out once per category (the one form pycocotools' COCOeval honours
for every class; its reader folds the copies back into one region); docs/conventions.md, "The
canonical dataset".
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .dataset import IGNORE_ALL_ID, Dataset, Image, Instance
from .errors import LabglassError
from .taxonomy import Category, Taxonomy, default_taxonomy, load_taxonomy
from .userfiles import read_json, read_json_text, read_yaml

#: The label that marks a region to be ignored for every category.
IGNORE_LABEL = "__ignore__"
#: labelme's background label in ``labels.txt`` files: never a category.
BACKGROUND_LABELS = frozenset({"_background_", "__background__", "background"})
#: A label map value that drops the label on purpose (counted, never an error).
DROP = "__drop__"


def source_taxonomy(labels: list[str]) -> Taxonomy:
    """A taxonomy from labels in first-seen order (ids 1..N), ignore/background labels left out."""
    names: list[str] = []
    seen: set[str] = set()
    for lab in labels:
        if lab in seen or lab == IGNORE_LABEL or lab in BACKGROUND_LABELS:
            continue
        seen.add(lab)
        names.append(lab)
    return Taxonomy(
        tuple(Category(id=i + 1, name=n, supercategory="") for i, n in enumerate(names))
    )


def load_label_map(path: str | Path | None) -> dict[str, str | None]:
    """Read a label map YAML/JSON: ``{source_label: category_name}`` (optionally under ``map:``).

    A value of ``null`` or ``__drop__`` drops that label on purpose; ``__ignore__`` turns it into
    a class-agnostic ignore region.
    """
    if path is None:
        return {}
    p = Path(path)
    if not p.exists():
        raise LabglassError("label map file not found", path=p)
    doc = read_yaml(p)  # YAML is a superset of JSON
    if isinstance(doc, dict) and isinstance(doc.get("map"), dict):
        doc = doc["map"]
    if not isinstance(doc, dict):
        raise LabglassError("a label map is a mapping 'source label: category name'", path=p)
    out: dict[str, str | None] = {}
    for k, v in doc.items():
        if v is not None and not isinstance(v, str):
            raise LabglassError(
                f"target must be a category name or null, got {type(v).__name__}",
                path=p,
                record=f"label {k!r}",
            )
        out[str(k)] = None if v in (None, DROP) else v
    return out


def load_categories(path: str | Path) -> Taxonomy:
    """A category set from a file: categories YAML, COCO JSON (a document or its list), or TXT.

    A ``.txt`` file is labelme's ``labels.txt``: one name per line, ``__ignore__`` and
    ``_background_`` lines skipped, ids 1..N in line order (so the VOC ``class_names.txt`` gives
    the VOC ids).
    """
    p = Path(path)
    if not p.is_file():
        raise LabglassError("categories file not found", path=p)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_taxonomy(p)
    if suffix == ".json":
        doc = read_json(p)
        cats = doc.get("categories") if isinstance(doc, dict) else doc
        if not isinstance(cats, list) or not cats:
            raise LabglassError("expected a non-empty 'categories' list", path=p)
        return coco_categories(cats, p)[0]
    text = read_json_text(p)
    names = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    kept = [n for n in names if n != IGNORE_LABEL and n not in BACKGROUND_LABELS]
    if not kept:
        raise LabglassError("no category names in the file", path=p)
    if len(set(kept)) != len(kept):
        raise LabglassError("duplicate category names", path=p)
    return Taxonomy(tuple(Category(id=i + 1, name=n, supercategory="") for i, n in enumerate(kept)))


def coco_categories(
    cats: list[Any], path: Path, notes: Counter | None = None
) -> tuple[Taxonomy, dict[int, int | None]]:
    """A COCO ``categories`` list as a taxonomy, and the map from its ids to the taxonomy's.

    labelme2coco writes ``_background_`` with id 0, and some exporters number classes from 0:
    a background category (by name, any id) is dropped (its id maps to None), and when an id
    below 1 is left every id is shifted up by the same amount, so the order and gaps stay. Both
    are counted in ``notes``.
    """
    good = [c for c in cats if isinstance(c, dict) and "id" in c and "name" in c]
    if len(good) != len(cats):
        raise LabglassError("each category needs 'id' and 'name'", path=path)
    ids: list[int] = []
    for c in good:
        v = c["id"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v):
            raise LabglassError(
                f"category ids must be integers, got {v!r}", path=path, record=f"{c['name']!r}"
            )
        ids.append(int(v))
    notes = Counter() if notes is None else notes
    id_map: dict[int, int | None] = {}
    kept: list[tuple[int, dict]] = []
    for cid, c in zip(ids, good):
        if str(c["name"]) in BACKGROUND_LABELS:
            id_map[cid] = None
            notes[f"background_category_dropped:{c['name']} (id {cid})"] += 1
        else:
            kept.append((cid, c))
    shift = max(0, 1 - min((cid for cid, _ in kept), default=1))
    if shift:
        notes[f"category_ids_shifted_by:+{shift}"] += len(kept)
    for cid, _ in kept:
        id_map[cid] = cid + shift
    try:
        taxonomy = Taxonomy(
            tuple(
                Category(
                    id=cid + shift,
                    name=str(c["name"]),
                    supercategory=str(c.get("supercategory") or ""),
                )
                for cid, c in kept
            )
        )
    except LabglassError as exc:
        raise LabglassError(exc.message, path=path) from None
    return taxonomy, id_map


@dataclass
class RemapReport:
    """What the remapping did: labels mapped, dropped on request, or dropped as unknown."""

    mapped: dict[str, str] = field(default_factory=dict)  # source label -> target name (if !=)
    dropped_by_map: Counter = field(default_factory=Counter)
    dropped_unknown: Counter = field(default_factory=Counter)
    ignore_regions: int = 0  # class-agnostic regions, each counted once

    def to_dict(self) -> dict[str, Any]:
        return {
            "mapped": dict(self.mapped),
            "dropped_by_map": dict(self.dropped_by_map),
            "dropped_unknown": dict(self.dropped_unknown),
            "ignore_regions": self.ignore_regions,
        }


def _clone(inst: Instance, category_id: int, **changes: Any) -> Instance:
    return Instance(
        category_id=category_id,
        polygons=[p.copy() for p in inst.polygons],
        rle=None if inst.rle is None else dict(inst.rle),
        iscrowd=changes.get("iscrowd", inst.iscrowd),
        ignore=changes.get("ignore", inst.ignore),
        id=changes.get("id", inst.id),
        score=inst.score,
        source_area=inst.source_area,
        source_bbox=None if inst.source_bbox is None else list(inst.source_bbox),
        attributes=changes.get("attributes", dict(inst.attributes)),
        source_ref=inst.source_ref,
    )


def _ignore_region(inst: Instance, region: int) -> Instance:
    attrs = dict(inst.attributes)
    attrs["ignore_scope"] = "all"
    attrs["ignore_region"] = region
    return _clone(inst, IGNORE_ALL_ID, iscrowd=True, ignore=True, attributes=attrs)


def apply_categories(
    ds: Dataset,
    target: Taxonomy | None = None,
    *,
    label_map: dict[str, str | None] | None = None,
    keep_categories: bool = False,
    drop_unknown: bool = False,
    source: str | Path | None = None,
) -> tuple[Dataset, RemapReport]:
    """Map a dataset built on its source's labels onto ``target`` (glassware by default).

    Instances whose ``category_id`` is :data:`IGNORE_ALL_ID`, or whose label the map sends to
    ``__ignore__``, are class-agnostic ignore regions and stay one instance each (see the module
    docstring). Instance ids are kept
    where the source had them. Raises :class:`LabglassError` listing every unknown label with
    its count unless ``drop_unknown``.
    """
    label_map = dict(label_map or {})
    if keep_categories:
        if target is not None:
            raise LabglassError("give either a category file or keep_categories, not both")
        target = ds.taxonomy
    elif target is None:
        target = default_taxonomy()
    report = RemapReport()
    # source category id -> target id, None (drop by map), or IGNORE_ALL_ID
    resolve: dict[int, int | None] = {}
    unknown_ids: set[int] = set()
    for cat in ds.taxonomy:
        name = cat.name
        dest: str | None = label_map.get(name, name) if name in label_map else name
        if name in label_map and label_map[name] is None:
            resolve[cat.id] = None
            continue
        if dest == IGNORE_LABEL:
            resolve[cat.id] = IGNORE_ALL_ID
            continue
        if dest is not None and target.has_name(dest):
            resolve[cat.id] = target.by_name(dest).id
            if dest != name:
                report.mapped[name] = dest
        elif name in label_map:
            raise LabglassError(
                f"label map sends {name!r} to {dest!r}, which is not a category of the target "
                f"set ({', '.join(target.names[:6])}{', ...' if len(target) > 6 else ''})",
                path=source,
            )
        else:
            unknown_ids.add(cat.id)
    unknown_counts: Counter = Counter()
    for _, inst in ds.iter_instances():
        if inst.category_id in unknown_ids:
            unknown_counts[ds.taxonomy.by_id(inst.category_id).name] += 1
    if unknown_counts and not drop_unknown:
        listing = ", ".join(f"{lab!r} x{n}" for lab, n in sorted(unknown_counts.items()))
        raise LabglassError(
            f"{len(unknown_counts)} unknown label(s) not in the target categories: {listing} "
            "(map them with --label-map, use --keep-categories or --categories FILE, "
            "or pass --drop-unknown)",
            path=source,
        )
    report.dropped_unknown = unknown_counts
    images: list[Image] = []
    for img in ds.images:
        new: list[Instance] = []
        region = 0
        for inst in img.instances:
            cid = inst.category_id
            if cid == IGNORE_ALL_ID or resolve.get(cid, -1) == IGNORE_ALL_ID:
                new.append(_ignore_region(inst, region))
                region += 1
                report.ignore_regions += 1
                continue
            if cid in unknown_ids:
                continue
            dest_id = resolve.get(cid)
            if dest_id is None:
                report.dropped_by_map[ds.taxonomy.by_id(cid).name] += 1
                continue
            new.append(inst if dest_id == cid else _clone(inst, dest_id))
        # replace(), not a new Image: every other field (the located image file, embedded
        # bytes, provenance, attributes) carries over as it is
        images.append(replace(img, instances=new))
    return Dataset(images=images, taxonomy=target, info=dict(ds.info)), report


def collapse_ignore_regions(img: Image) -> tuple[list[Instance], list[Instance]]:
    """Split an image's instances into (ordinary, class-agnostic ignore regions).

    Writers of formats with an ``__ignore__`` label write one shape per region, those without
    one drop it (counted once).
    """
    ordinary = [inst for inst in img.instances if not inst.ignore_all]
    return ordinary, [inst for inst in img.instances if inst.ignore_all]


def public_attributes(inst: Instance) -> dict[str, Any]:
    """Instance attributes without the bookkeeping keys of class-agnostic ignore regions."""
    return {k: v for k, v in inst.attributes.items() if k not in ("ignore_scope", "ignore_region")}
