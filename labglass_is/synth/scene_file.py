"""The scene file: the 3D ground truth of one synthetic scene, as JSON.

Contract: ``write_scene(path, scene, intr, poses, ...)`` and ``read_scene(path) -> SceneRecord``.
Layout (``format: "labglass_synth_scene"``, ``version: 1``; metres, OpenCV camera, base frame
with the table top at z = 0)::

    {"format", "version", "scene_id", "seed", "mesh_generator",
     "intrinsics": {fx, fy, cx, cy, width, height, distortion},
     "table": {"z": 0.0, "center": [x, y, z]}, "backdrop": {...},
     "objects": [{"index", "category_id", "category", "pose_kind", "T_base_obj" (4x4),
                  "centroid" (true volume centroid, base), "aabb_min", "aabb_max", "extent",
                  "volume_m3", "mesh": {"category", "generator", "file" (or null)}}],
     "frames": [{"index", "file_name", "timestamp_s", "trajectory", "T_base_cam" (4x4),
                 "objects": [{"object_index", "visible_px", "mask_centroid_px" [u, v] or null,
                              "projected_centroid_px" [u, v], "depth_m"}]}]}

``mask_centroid_px`` is the mean (col, row) of the visible mask; ``projected_centroid_px`` the
true centroid projected with the true pose; their difference is the centroid bias floor that
triangulation inherits (docs/synth.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_json
from ..errors import LabglassError
from ..geometry.camera import Intrinsics, project
from ..geometry.centroids import mask_centroid
from ..taxonomy import Taxonomy, default_taxonomy
from ..userfiles import read_json
from .meshes import MESH_GENERATOR, build_mesh
from .scene import Backdrop, Scene, SceneObject

FORMAT = "labglass_synth_scene"
VERSION = 1


@dataclass
class FrameObjectRecord:
    object_index: int
    visible_px: int
    mask_centroid_px: tuple[float, float] | None
    projected_centroid_px: tuple[float, float]
    depth_m: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "object_index": self.object_index,
            "visible_px": self.visible_px,
            "mask_centroid_px": None
            if self.mask_centroid_px is None
            else [float(v) for v in self.mask_centroid_px],
            "projected_centroid_px": [float(v) for v in self.projected_centroid_px],
            "depth_m": float(self.depth_m),
        }


@dataclass
class FrameRecord:
    index: int
    T_base_cam: np.ndarray
    file_name: str | None = None
    timestamp_s: float | None = None
    trajectory: str = ""
    objects: list[FrameObjectRecord] = field(default_factory=list)


@dataclass
class ObjectRecord:
    index: int
    category_id: int
    category: str
    T_base_obj: np.ndarray
    centroid: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    volume_m3: float
    pose_kind: str = "upright"
    mesh_file: str | None = None
    mesh_generator: str = MESH_GENERATOR

    @property
    def extent(self) -> np.ndarray:
        return self.aabb_max - self.aabb_min


@dataclass
class SceneRecord:
    """A parsed scene file."""

    scene_id: str
    seed: int
    intrinsics: Intrinsics
    objects: list[ObjectRecord]
    frames: list[FrameRecord]
    backdrop: dict[str, Any]
    table_center: np.ndarray
    path: Path | None = None

    @property
    def poses(self) -> list[np.ndarray]:
        """``T_base_cam`` of every frame, in order."""
        return [f.T_base_cam for f in self.frames]

    def scene(self, taxonomy: Taxonomy | None = None) -> Scene:
        """Rebuild the renderable :class:`Scene` (meshes regenerated from their categories)."""
        tax = taxonomy or default_taxonomy()
        objs = []
        for o in self.objects:
            if o.mesh_generator != MESH_GENERATOR:
                raise LabglassError(
                    f"mesh generator {o.mesh_generator!r} differs from this version's "
                    f"{MESH_GENERATOR!r}; the scene cannot be rebuilt exactly",
                    path=self.path,
                    record=f"objects[{o.index}]",
                )
            objs.append(
                SceneObject(
                    index=o.index,
                    category_id=o.category_id,
                    category=o.category,
                    mesh=build_mesh(o.category, tax),
                    T_base_obj=o.T_base_obj,
                    pose_kind=o.pose_kind,
                )
            )
        return Scene(
            scene_id=self.scene_id,
            seed=self.seed,
            objects=objs,
            backdrop=Backdrop.from_dict(self.backdrop),
            center=self.table_center.copy(),
        )


def frame_object_stats(
    scene: Scene, intr: Intrinsics, T_base_cam: np.ndarray, masks: list[np.ndarray]
) -> list[FrameObjectRecord]:
    """Per object: visible pixels, mask centroid and projected true centroid (px)."""
    centroids = np.array([o.centroid for o in scene.objects]).reshape(-1, 3)
    uv, z = project(centroids, intr, T_base_cam)
    out = []
    for k, m in enumerate(masks):
        visible = int(np.count_nonzero(m))
        mc = None
        if visible:
            u, v = mask_centroid(m)
            mc = (float(u), float(v))
        out.append(
            FrameObjectRecord(
                object_index=k,
                visible_px=visible,
                mask_centroid_px=mc,
                projected_centroid_px=(float(uv[k, 0]), float(uv[k, 1])),
                depth_m=float(z[k]),
            )
        )
    return out


def _mat(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=np.float64)]


def write_scene(
    path: str | Path,
    scene: Scene,
    intr: Intrinsics,
    poses: list[np.ndarray],
    *,
    file_names: list[str | None] | None = None,
    timestamps: list[float | None] | None = None,
    trajectory: str = "",
    frame_objects: list[list[FrameObjectRecord]] | None = None,
    mesh_files: dict[str, str] | None = None,
) -> Path:
    """Write a scene file (atomically). ``frame_objects`` are per-frame per-object statistics."""
    n = len(poses)
    for name, seq in (
        ("file_names", file_names),
        ("timestamps", timestamps),
        ("frame_objects", frame_objects),
    ):
        if seq is not None and len(seq) != n:
            raise ValueError(f"{name} has {len(seq)} entries for {n} poses")
    frames = []
    for k, T in enumerate(poses):
        frames.append(
            {
                "index": k,
                "file_name": None if file_names is None else file_names[k],
                "timestamp_s": None if timestamps is None else timestamps[k],
                "trajectory": trajectory,
                "T_base_cam": _mat(T),
                "objects": [] if frame_objects is None else [o.to_dict() for o in frame_objects[k]],
            }
        )
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "scene_id": scene.scene_id,
        "seed": scene.seed,
        "mesh_generator": MESH_GENERATOR,
        "intrinsics": intr.to_dict(),
        "table": {"z": 0.0, "center": _vec(scene.center)},
        "backdrop": scene.backdrop.to_dict(),
        "objects": [
            {
                "index": o.index,
                "category_id": o.category_id,
                "category": o.category,
                "pose_kind": o.pose_kind,
                "T_base_obj": _mat(o.T_base_obj),
                "centroid": _vec(o.centroid),
                "aabb_min": _vec(o.aabb_min),
                "aabb_max": _vec(o.aabb_max),
                "extent": _vec(o.extent),
                "volume_m3": float(o.mesh.volume),
                "mesh": {
                    "category": o.category,
                    "generator": MESH_GENERATOR,
                    "file": None if mesh_files is None else mesh_files.get(o.category),
                },
            }
            for o in scene.objects
        ],
        "frames": frames,
    }
    return write_json(path, doc, indent=1)


# ---------------------------------------------------------------- reading, with validation


class _Reader:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, record: str, message: str) -> LabglassError:
        return LabglassError(message, path=self.path, record=record)

    def get(self, d: Any, key: str, record: str) -> Any:
        if not isinstance(d, dict):
            raise self.fail(record, "expected a JSON object")
        if key not in d:
            raise self.fail(record, f"missing '{key}'")
        return d[key]

    def number(self, v: Any, record: str, what: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(record, f"{what} must be a finite number, got {v!r}")
        return float(v)

    def vector(self, v: Any, n: int, record: str, what: str) -> np.ndarray:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(record, f"{what} must be a list of {n} numbers")
        return np.array([self.number(x, record, what) for x in v])

    def rigid(self, v: Any, record: str, what: str) -> np.ndarray:
        if not isinstance(v, list) or len(v) != 4:
            raise self.fail(record, f"{what} must be a 4x4 matrix")
        T = np.stack([self.vector(row, 4, record, what) for row in v])
        R = T[:3, :3]
        if (
            not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9)
            or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            or np.linalg.det(R) < 0
        ):
            raise self.fail(record, f"{what} is not a rigid transform (rotation + translation)")
        return T


def read_scene(path: str | Path) -> SceneRecord:
    """Read and validate a scene file; any problem raises LabglassError naming the record."""
    p = Path(path)
    rd = _Reader(p)
    if not p.exists():
        raise LabglassError("scene file not found", path=p)
    doc = read_json(p)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise LabglassError(f"not a scene file (format is not {FORMAT!r})", path=p)
    if doc.get("version") != VERSION:
        raise LabglassError(f"unsupported scene file version {doc.get('version')!r}", path=p)
    try:
        intr = Intrinsics.from_dict(rd.get(doc, "intrinsics", "intrinsics"))
    except (KeyError, TypeError, ValueError):
        raise rd.fail("intrinsics", "needs numeric fx, fy, cx, cy, width, height") from None
    if intr.width <= 0 or intr.height <= 0 or intr.fx <= 0 or intr.fy <= 0:
        raise rd.fail("intrinsics", "width, height, fx, fy must be positive")
    table = rd.get(doc, "table", "table")
    center = rd.vector(rd.get(table, "center", "table"), 3, "table", "center")
    objs_raw = rd.get(doc, "objects", "objects")
    if not isinstance(objs_raw, list):
        raise rd.fail("objects", "must be a list")
    tax = default_taxonomy()
    objects = []
    for k, o in enumerate(objs_raw):
        rec = f"objects[{k}]"
        name = rd.get(o, "category", rec)
        cid = rd.get(o, "category_id", rec)
        if not isinstance(name, str) or not tax.has_name(name):
            raise rd.fail(rec, f"unknown category {name!r}")
        if cid != tax.by_name(name).id:
            raise rd.fail(rec, f"category_id {cid!r} does not match category {name!r}")
        mesh = rd.get(o, "mesh", rec)
        lo = rd.vector(rd.get(o, "aabb_min", rec), 3, rec, "aabb_min")
        hi = rd.vector(rd.get(o, "aabb_max", rec), 3, rec, "aabb_max")
        if np.any(hi < lo):
            raise rd.fail(rec, "aabb_max is below aabb_min")
        objects.append(
            ObjectRecord(
                index=k,
                category_id=int(cid),
                category=name,
                T_base_obj=rd.rigid(rd.get(o, "T_base_obj", rec), rec, "T_base_obj"),
                centroid=rd.vector(rd.get(o, "centroid", rec), 3, rec, "centroid"),
                aabb_min=lo,
                aabb_max=hi,
                volume_m3=rd.number(rd.get(o, "volume_m3", rec), rec, "volume_m3"),
                pose_kind=str(o.get("pose_kind", "upright")),
                mesh_file=mesh.get("file") if isinstance(mesh, dict) else None,
                mesh_generator=str(mesh.get("generator", "")) if isinstance(mesh, dict) else "",
            )
        )
    frames_raw = rd.get(doc, "frames", "frames")
    if not isinstance(frames_raw, list):
        raise rd.fail("frames", "must be a list")
    frames = []
    for k, f in enumerate(frames_raw):
        rec = f"frames[{k}]"
        stats = []
        for j, s in enumerate(f.get("objects", []) if isinstance(f, dict) else []):
            srec = f"{rec}.objects[{j}]"
            oi = rd.get(s, "object_index", srec)
            if not isinstance(oi, int) or not 0 <= oi < len(objects):
                raise rd.fail(srec, f"object_index {oi!r} is not an object of this scene")
            mc = s.get("mask_centroid_px")
            stats.append(
                FrameObjectRecord(
                    object_index=oi,
                    visible_px=int(rd.number(rd.get(s, "visible_px", srec), srec, "visible_px")),
                    mask_centroid_px=None
                    if mc is None
                    else tuple(rd.vector(mc, 2, srec, "mask_centroid_px")),  # type: ignore[arg-type]
                    projected_centroid_px=tuple(  # type: ignore[arg-type]
                        rd.vector(rd.get(s, "projected_centroid_px", srec), 2, srec, "projected")
                    ),
                    depth_m=rd.number(rd.get(s, "depth_m", srec), srec, "depth_m"),
                )
            )
        ts = f.get("timestamp_s") if isinstance(f, dict) else None
        frames.append(
            FrameRecord(
                index=k,
                T_base_cam=rd.rigid(rd.get(f, "T_base_cam", rec), rec, "T_base_cam"),
                file_name=f.get("file_name"),
                timestamp_s=None if ts is None else rd.number(ts, rec, "timestamp_s"),
                trajectory=str(f.get("trajectory", "")),
                objects=stats,
            )
        )
    return SceneRecord(
        scene_id=str(rd.get(doc, "scene_id", "scene_id")),
        seed=int(rd.number(rd.get(doc, "seed", "seed"), "seed", "seed")),
        intrinsics=intr,
        objects=objects,
        frames=frames,
        backdrop=dict(rd.get(doc, "backdrop", "backdrop")),
        table_center=center,
        path=p,
    )
