"""Safety volumes: conservative axis-aligned boxes around triangulated objects (docs/geometry.md).

A box is centred at the estimate p̂, sized per category (taxonomy ``safety_box``, z up) and
grown on each side by ``k_sigma`` standard deviations of p̂ along that axis (from the
first-order covariance), so an uncertain estimate costs workspace instead of a collision.
Boxes export as MoveIt planning-scene collision objects (JSON and YAML) and as meshes.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..atomic import atomic_path, write_text
from ..errors import LabglassError
from ..taxonomy import Taxonomy, default_taxonomy
from ..userfiles import read_json, read_yaml

#: The authors' robot code adds one fixed 10 x 10 x 20 cm box for every object
#: (docs/authors_code.md §5).
AUTHORS_BOX_SIZE = (0.1, 0.1, 0.2)


@dataclass(frozen=True)
class SafetyBox:
    """An axis-aligned box in ``frame_id``: ``centre`` and full ``size`` (x, y, z) in metres;
    ``margin`` is the per-side growth added to ``base_size`` for uncertainty."""

    id: str
    category_id: int
    category_name: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    base_size: tuple[float, float, float]
    margin: tuple[float, float, float]
    frame_id: str = "base_link"

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.centre) - np.asarray(self.size) / 2

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.centre) + np.asarray(self.size) / 2

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "category_id": self.category_id,
            "category_name": self.category_name,
            "centre": list(self.centre),
            "size": list(self.size),
            "base_size": list(self.base_size),
            "margin": list(self.margin),
            "frame_id": self.frame_id,
        }


def safety_box(
    centre: np.ndarray,
    category_id: int,
    *,
    object_id: str,
    covariance: np.ndarray | None = None,
    k_sigma: float = 3.0,
    taxonomy: Taxonomy | None = None,
    fixed_size: Sequence[float] | None = None,
    centre_offset: Sequence[float] | None = None,
    yaw_known: bool = False,
    frame_id: str = "base_link",
) -> SafetyBox:
    """One box for an estimate. ``fixed_size`` overrides the per-category size (use
    :data:`AUTHORS_BOX_SIZE` to reproduce the authors' robot code). ``centre_offset`` (m) moves
    the box from the estimate to where the category's bounding box sits relative to its centroid
    (a flask's volume centroid is well below its mid-height); None centres it on the estimate.

    A centroid says nothing about the object's yaw, so unless ``yaw_known`` an object whose
    footprint is not round (size x != y in the taxonomy) gets a square footprint of its
    horizontal diagonal plus the category's handling margin: an axis-aligned box sized for the
    canonical orientation misses the corners of a rotated distillation flask."""
    tax = taxonomy or default_taxonomy()
    cat = tax.by_id(category_id)
    c = np.asarray(centre, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(c)):
        raise LabglassError(f"object {object_id}: estimate is not finite")
    if fixed_size is not None:
        base = np.asarray(fixed_size, dtype=np.float64).reshape(3)
    elif cat.safety_box is not None:
        base = np.asarray(cat.safety_box, dtype=np.float64)
        if not yaw_known and cat.size is not None and cat.size[0] != cat.size[1]:
            handling = max(base[0] - cat.size[0], base[1] - cat.size[1])
            side = float(np.hypot(cat.size[0], cat.size[1])) + handling
            base = np.array([side, side, base[2]])
    else:
        raise LabglassError(f"category {cat.name!r} has no safety_box size in the taxonomy")
    margin = np.zeros(3)
    if covariance is not None and k_sigma > 0:
        cov = np.asarray(covariance, dtype=np.float64).reshape(3, 3)
        if not np.all(np.isfinite(cov)):
            raise LabglassError(f"object {object_id}: covariance is not finite")
        margin = k_sigma * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    size = base + 2.0 * margin
    if centre_offset is not None:
        c = c + np.asarray(centre_offset, dtype=np.float64).reshape(3)
    return SafetyBox(
        id=object_id,
        category_id=int(cat.id),
        category_name=cat.name,
        centre=tuple(float(v) for v in c),
        size=tuple(float(v) for v in size),
        base_size=tuple(float(v) for v in base),
        margin=tuple(float(v) for v in margin),
        frame_id=frame_id,
    )


def unique_ids(boxes: Iterable[SafetyBox]) -> None:
    """Raise if two boxes share an id (the authors' time-stamped names collide,
    docs/authors_code.md §5)."""
    seen: set[str] = set()
    for b in boxes:
        if b.id in seen:
            raise LabglassError(f"duplicate collision object id {b.id!r}")
        seen.add(b.id)


# --------------------------------------------------------------------------------------------
# Enclosure against the true object
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Enclosure:
    """How well a box holds the true object: ``encloses`` is True when every mesh vertex lies
    inside (exact for the whole mesh, as the box is convex); ``fraction_inside`` of vertices;
    ``worst_outside_m`` the largest distance of a vertex beyond a face; ``volume_ratio`` box
    volume over the object's AABB volume (the workspace the box costs)."""

    encloses: bool
    fraction_inside: float
    worst_outside_m: float
    volume_ratio: float


def box_enclosure(box: SafetyBox, vertices: np.ndarray) -> Enclosure:
    """Enclosure test of ``box`` against the true object's (V, 3) mesh vertices."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        raise LabglassError(f"object {box.id}: true mesh has no vertices")
    lo, hi = box.lower, box.upper
    beyond = np.maximum(lo - v, 0.0) + np.maximum(v - hi, 0.0)
    out = beyond.max(axis=1)
    extent = v.max(axis=0) - v.min(axis=0)
    aabb = float(np.prod(np.maximum(extent, 1e-9)))
    return Enclosure(
        encloses=bool(np.all(out <= 0.0)),
        fraction_inside=float(np.mean(out <= 0.0)),
        worst_outside_m=float(out.max()),
        volume_ratio=box.volume / aabb,
    )


# --------------------------------------------------------------------------------------------
# MoveIt planning scene export
# --------------------------------------------------------------------------------------------

_BOX = 1  # shape_msgs/SolidPrimitive.BOX
_ADD = 0  # moveit_msgs/CollisionObject.ADD


def _pose(position: Sequence[float]) -> dict:
    return {
        "position": {"x": float(position[0]), "y": float(position[1]), "z": float(position[2])},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def planning_scene(boxes: Sequence[SafetyBox], *, name: str = "labglass_obstacles") -> dict:
    """A ``moveit_msgs/PlanningScene`` diff (as a plain dict) adding one BOX collision object
    per safety box. The object ``pose`` holds the box centre and the primitive pose is the
    identity, which both MoveIt 1 (Noetic) and MoveIt 2 read the same way."""
    unique_ids(boxes)
    frames = {b.frame_id for b in boxes}
    objects = []
    for b in boxes:
        objects.append(
            {
                "header": {"frame_id": b.frame_id},
                "id": b.id,
                "pose": _pose(b.centre),
                "primitives": [{"type": _BOX, "dimensions": [float(s) for s in b.size]}],
                "primitive_poses": [_pose((0.0, 0.0, 0.0))],
                "operation": _ADD,
            }
        )
    return {
        "name": name,
        "is_diff": True,
        "robot_model_name": "",
        "world": {"collision_objects": objects},
        "labglass": {
            "frames": sorted(frames),
            "objects": [b.to_dict() for b in boxes],
        },
    }


def write_planning_scene(boxes: Sequence[SafetyBox], path: str | Path) -> Path:
    """Write the planning scene as JSON (``.json``) or YAML (``.yaml``/``.yml``), atomically."""
    p = Path(path)
    doc = planning_scene(boxes)
    if p.suffix.lower() == ".json":
        write_text(p, json.dumps(doc, indent=2) + "\n")
    elif p.suffix.lower() in (".yaml", ".yml"):
        write_text(p, yaml.safe_dump(doc, sort_keys=False))
    else:
        raise LabglassError("planning scene must be written as .json or .yaml", path=p)
    return p


def read_planning_scene(path: str | Path) -> list[SafetyBox]:
    """Boxes back from a planning scene written by :func:`write_planning_scene` (or any
    PlanningScene diff with BOX primitives)."""
    p = Path(path)
    if not p.exists():
        raise LabglassError("planning scene not found", path=p)
    doc = read_json(p) if p.suffix.lower() == ".json" else read_yaml(p)
    try:
        objects = doc["world"]["collision_objects"]
    except (TypeError, KeyError):
        raise LabglassError("no world.collision_objects in planning scene", path=p) from None
    meta = {o["id"]: o for o in (doc.get("labglass") or {}).get("objects", [])}
    out = []
    for i, o in enumerate(objects):
        rec = f"collision_objects[{i}]"
        try:
            prim = o["primitives"][0]
            if prim["type"] != _BOX:
                raise LabglassError("only BOX primitives are supported", path=p, record=rec)
            pos = np.zeros(3)
            if "pose" in o:
                pos += [o["pose"]["position"][k] for k in "xyz"]
            pp = o.get("primitive_poses") or []
            if pp:
                pos += [pp[0]["position"][k] for k in "xyz"]
            size = tuple(float(s) for s in prim["dimensions"])
            m = meta.get(o["id"], {})
            out.append(
                SafetyBox(
                    id=str(o["id"]),
                    category_id=int(m.get("category_id", 0)),
                    category_name=str(m.get("category_name", "")),
                    centre=tuple(float(v) for v in pos),
                    size=size,  # type: ignore[arg-type]
                    base_size=tuple(m.get("base_size", size)),
                    margin=tuple(m.get("margin", (0.0, 0.0, 0.0))),
                    frame_id=str(o["header"]["frame_id"]),
                )
            )
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise LabglassError(
                f"malformed collision object ({exc!r})", path=p, record=rec
            ) from None
    unique_ids(out)
    return out


# --------------------------------------------------------------------------------------------
# Mesh export
# --------------------------------------------------------------------------------------------


def box_mesh(box: SafetyBox) -> tuple[np.ndarray, np.ndarray]:
    """(8, 3) vertices and (12, 3) outward-facing triangles of a box."""
    lo, hi = box.lower, box.upper
    corners = np.array(
        [[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)], dtype=np.float64
    )
    # corner index bits: x = 1, y = 2, z = 4
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = []
    for a, b, c, d in quads:
        faces += [(a, b, c), (a, c, d)]
    return corners, np.asarray(faces, dtype=np.int32)


def write_boxes_mesh(boxes: Sequence[SafetyBox], path: str | Path) -> Path:
    """All boxes as one mesh file (format from the suffix: .ply, .obj, .stl, .off), written by
    pymeshlab into a temporary sibling and renamed into place."""

    import pymeshlab

    p = Path(path)
    if not boxes:
        raise LabglassError("no boxes to export", path=p)
    verts, faces = [], []
    for b in boxes:
        v, f = box_mesh(b)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.vstack(verts), face_matrix=np.vstack(faces)))
    with atomic_path(p) as tmp:
        ms.save_current_mesh(str(tmp))
    return p
