"""The 3D view: camera frustum per frame, rays, true and triangulated centroids, safety boxes.

A scene (from a scene file of the synthetic benchmark, or any source giving the same facts) is
seen through :class:`SceneView`: intrinsics, the camera pose ``T_base_cam`` (OpenCV camera,
metres, camera -> base) of each frame, the objects' true centroids and boxes, and the table.
Frames are tied to a scene by ``Image.provenance.scene_id`` (else ``video_id``) and
``frame_index``.

Per frame, the camera entity gets a ``Transform3D`` (pose) and the image entity a ``Pinhole``, so
the frame and all its 2D overlays appear inside the frustum; rays from the camera centre through
each GT mask centroid show where the masks point. Per scene, logged when the recording enters
it: the table, the true centroids and boxes, the camera trajectory, every GT ray of the scene,
the centroids triangulated from those rays (labelled with their error against the truth) and a
safety box per object (the category's ``safety_box`` size, at the triangulated centroid when
there is one, else at the true centroid), marked when it fails to enclose the object's true
box. A geometry result (a planning scene from ``labglass geometry``) adds its estimates and
replaces those boxes with its own.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset, Image
from ..errors import LabglassError
from ..geometry.camera import Intrinsics, project
from ..synth.scene_file import read_scene
from ..taxonomy import Taxonomy
from . import entities as E

RAY_COLOR = (250, 230, 80, 255)
TRUTH_COLOR = (60, 220, 90, 255)
ESTIMATE_COLOR = (255, 60, 200, 255)
PRED_ESTIMATE_COLOR = (0, 220, 255, 255)
SAFETY_COLOR = (255, 120, 40, 255)
UNSAFE_COLOR = (255, 0, 0, 255)
TABLE_COLOR = (140, 110, 80, 255)


@dataclass
class SceneObject:
    """One object of a scene, with its exact 3D truth (base frame, metres)."""

    category_id: int
    centroid: np.ndarray
    aabb_min: np.ndarray | None = None
    aabb_max: np.ndarray | None = None
    key: str = ""


@dataclass
class Estimate:
    """A 3D centroid estimate of one object (e.g. from ``labglass geometry``)."""

    category_id: int
    position: np.ndarray
    object_key: str | None = None
    safety_size: np.ndarray | None = None
    label: str = ""


@dataclass
class SceneView:
    """What the 3D view needs to know of a scene."""

    scene_id: str
    intrinsics: Intrinsics
    poses: dict[int, np.ndarray]  # frame index -> T_base_cam (4x4)
    objects: list[SceneObject] = field(default_factory=list)
    table_z: float | None = None
    table_extent: tuple[float, float, float, float] | None = None  # xmin, xmax, ymin, ymax
    estimates: list[Estimate] = field(default_factory=list)
    files: dict[str, int] = field(default_factory=dict)  # image base name -> frame index


# --------------------------------------------------------------------------- reading scenes


def _get(obj: Any, *names: str, default: Any = None) -> Any:
    for n in names:
        if isinstance(obj, Mapping) and n in obj:
            return obj[n]
        if not isinstance(obj, Mapping) and hasattr(obj, n):
            return getattr(obj, n)
    return default


def _intrinsics(value: Any, path: Path) -> Intrinsics:
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, Mapping):
        try:
            return Intrinsics.from_dict(dict(value))
        except (KeyError, TypeError, ValueError):
            raise LabglassError("bad intrinsics", path=path, record="intrinsics") from None
    raise LabglassError("scene has no intrinsics", path=path)


def _pose(value: Any, path: Path, rec: str) -> np.ndarray:
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise LabglassError("T_base_cam must be a finite 4x4 matrix", path=path, record=rec)
    return T


def scene_view_from_record(
    record: Any, taxonomy: Taxonomy, path: str | Path = "<scene>"
) -> SceneView:
    """A :class:`SceneView` from a scene record (the synthetic scene file's reader) or a dict."""
    path = Path(path)
    scene_id = _get(record, "scene_id", "id", "name")
    if scene_id is None:
        raise LabglassError("scene has no scene_id", path=path)
    intr = _intrinsics(_get(record, "intrinsics", "camera"), path)
    poses: dict[int, np.ndarray] = {}
    files: dict[str, int] = {}
    frames = _get(record, "frames", "poses", default=[])
    if isinstance(frames, Mapping):
        frames = [{"frame_index": k, "T_base_cam": v} for k, v in frames.items()]
    for i, fr in enumerate(frames):
        rec = f"frames[{i}]"
        idx = _get(fr, "frame_index", "index", default=i)
        T = _get(fr, "T_base_cam", "pose")
        if T is None:
            raise LabglassError("frame has no T_base_cam", path=path, record=rec)
        poses[int(idx)] = _pose(T, path, rec)
        name = _get(fr, "file_name", default=None)
        if name:
            files[Path(str(name)).name] = int(idx)
    objects = []
    for i, ob in enumerate(_get(record, "objects", default=[])):
        rec = f"objects[{i}]"
        cid = _get(ob, "category_id")
        if cid is None:
            name = _get(ob, "category", "category_name", "name")
            if name is None:
                raise LabglassError("object has no category", path=path, record=rec)
            cid = taxonomy.by_name(str(name)).id
        c = _get(ob, "centroid", "true_centroid", "volume_centroid")
        if c is None:
            raise LabglassError("object has no true centroid", path=path, record=rec)
        lo = _get(ob, "aabb_min")
        hi = _get(ob, "aabb_max")
        aabb = _get(ob, "aabb")
        if lo is None and aabb is not None:
            lo, hi = _get(aabb, "min", default=None), _get(aabb, "max", default=None)
            if lo is None and not isinstance(aabb, Mapping):
                lo, hi = aabb[0], aabb[1]
        objects.append(
            SceneObject(
                category_id=int(cid),
                centroid=np.asarray(c, dtype=np.float64).reshape(3),
                aabb_min=None if lo is None else np.asarray(lo, dtype=np.float64).reshape(3),
                aabb_max=None if hi is None else np.asarray(hi, dtype=np.float64).reshape(3),
                key=str(_get(ob, "index", "object_index", "object_id", "key", default=i)),
            )
        )
    table = _get(record, "table")
    table_z = _get(table, "z", "height", default=None) if table is not None else None
    extent = _get(table, "extent", default=None) if table is not None else None
    if table_z is None:
        table_z = _get(record, "table_z", "table_height")
    if table_z is None and _get(record, "table_center") is not None:
        table_z = float(np.asarray(_get(record, "table_center"), dtype=np.float64).reshape(3)[2])
    return SceneView(
        scene_id=str(scene_id),
        intrinsics=intr,
        poses=poses,
        objects=objects,
        table_z=None if table_z is None else float(table_z),
        table_extent=None if extent is None else tuple(float(v) for v in extent),  # type: ignore[arg-type]
        files=files,
    )


def load_scene(path: str | Path, taxonomy: Taxonomy) -> SceneView:
    """Read one scene file of the synthetic benchmark (:func:`labglass_is.synth.read_scene`)."""
    path = Path(path)
    if not path.is_file():
        raise LabglassError("scene file not found", path=path)
    return scene_view_from_record(read_scene(path), taxonomy, path)


def scene_key(image: Image) -> tuple[str | None, int | None]:
    """(scene id, frame index) that ties an image to a scene's camera pose."""
    p = image.provenance
    sid = p.scene_id if p.scene_id is not None else p.video_id
    return sid, p.frame_index


def index_scenes(scenes: Iterable[SceneView], ds: Dataset) -> dict[int, tuple[SceneView, int]]:
    """Image id -> (scene, frame index) for every image whose pose a scene gives.

    An image whose file name a scene frame records is that frame; otherwise the image's
    provenance (scene id, else video id, and frame index) decides. When a single scene is given
    and images carry no scene id, frame indices alone decide.
    """
    scenes = list(scenes)
    by_id = {s.scene_id: s for s in scenes}
    by_file = {name: (s, fi) for s in scenes for name, fi in s.files.items()}
    out: dict[int, tuple[SceneView, int]] = {}
    for img in ds.images:
        hit = by_file.get(Path(img.file_name).name)
        if hit is not None and hit[1] in hit[0].poses:
            out[img.id] = hit
            continue
        sid, fi = scene_key(img)
        if fi is None:
            continue
        s = by_id.get(sid) if sid is not None else (scenes[0] if len(scenes) == 1 else None)
        if s is not None and fi in s.poses:
            out[img.id] = (s, fi)
    return out


# --------------------------------------------------------------------------- scene geometry


@dataclass
class SceneRays:
    """GT mask-centroid rays of a scene, assigned to its objects."""

    origins: list[np.ndarray] = field(default_factory=list)
    directions: list[np.ndarray] = field(default_factory=list)
    object_index: list[int] = field(default_factory=list)
    image_ids: list[int] = field(default_factory=list)


def assign_to_objects(
    view: SceneView,
    T: np.ndarray,
    centroids_uv: np.ndarray,
    category_ids: list[int],
    object_keys: list[str | None] | None = None,
) -> list[int]:
    """The scene object of each mask: the one its instance names (``object_keys``, from the
    instance's ``object_index`` attribute), else the object of the same category whose
    projected true centroid is nearest (-1 when the scene has no such object in view)."""
    if not view.objects or len(centroids_uv) == 0:
        return [-1] * len(centroids_uv)
    pts = np.stack([o.centroid for o in view.objects])
    uv, z = project(pts, view.intrinsics, T)
    by_key = {o.key: j for j, o in enumerate(view.objects)}
    keys = object_keys or [None] * len(centroids_uv)
    out = []
    for c, cid, key in zip(centroids_uv, category_ids, keys):
        if key is not None and key in by_key and view.objects[by_key[key]].category_id == cid:
            out.append(by_key[key])
            continue
        best, best_d = -1, np.inf
        for j, o in enumerate(view.objects):
            if o.category_id != cid or z[j] <= 0:
                continue
            d = float(np.linalg.norm(uv[j] - c))
            if d < best_d:
                best, best_d = j, d
        out.append(best)
    return out


def frame_rays(
    view: SceneView, T: np.ndarray, centroids_uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rays (origins, unit directions) in the base frame through pixel centroids."""
    from ..geometry.rays import pixel_rays

    if len(centroids_uv) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return pixel_rays(view.intrinsics.K, T, centroids_uv, view.intrinsics.distortion or None)


def triangulate_objects(view: SceneView, rays: SceneRays) -> dict[int, np.ndarray]:
    """Least-squares centroid of each object from its GT rays (objects with a usable ray set)."""
    from ..geometry.triangulation import triangulate_rays

    out: dict[int, np.ndarray] = {}
    if not rays.origins:
        return out
    O = np.stack(rays.origins)
    D = np.stack(rays.directions)
    idx = np.asarray(rays.object_index)
    for j in sorted(set(idx.tolist()) - {-1}):
        sel = idx == j
        if sel.sum() < 2:
            continue
        res = triangulate_rays(O[sel], D[sel], on_degenerate="nan")
        p = np.asarray(res.points).reshape(3)
        if np.all(np.isfinite(p)):
            out[j] = p
    return out


# --------------------------------------------------------------------------- logging


def log_world_axes(rec) -> None:
    """The base frame: right-handed, z up, metres."""
    import rerun as rr

    rec.log(E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def log_camera(rec, view: SceneView, T: np.ndarray) -> None:
    """This frame's camera: pose on the camera entity, pinhole on the image entity.

    The principal point is shifted by half a pixel: the intrinsics use OpenCV's convention
    (pixel centres at integers), Rerun's image space puts them at +0.5.
    """
    import rerun as rr

    intr = view.intrinsics
    K = intr.K.copy()
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    rec.log(E.CAMERA, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
    rec.log(
        E.IMAGE,
        rr.Pinhole(
            image_from_camera=K,
            resolution=[intr.width, intr.height],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=0.08,
        ),
    )


def clear_camera(rec) -> None:
    """A frame outside every scene: no pose, no pinhole, no scene content."""
    import rerun as rr

    rec.log(E.CAMERA, rr.Transform3D.cleared())
    rec.log(E.IMAGE, rr.Pinhole.cleared())
    rec.log(E.SCENE, rr.Clear(recursive=True))
    rec.log(E.FRAME_RAYS, rr.Clear(recursive=True))
    rec.log(E.FRAME_PRED_RAYS, rr.Clear(recursive=True))


def log_frame_rays(
    rec,
    view: SceneView,
    T: np.ndarray,
    centroids_uv: np.ndarray,
    category_ids: list[int],
    taxonomy: Taxonomy,
    object_keys: list[str | None] | None = None,
    *,
    entity: str = E.FRAME_RAYS,
    color: tuple[int, int, int, int] | None = None,
) -> None:
    """Rays of this frame's mask centroids (GT, or predictions on ``entity``), reaching just
    past their object."""
    import rerun as rr

    origins, dirs = frame_rays(view, T, centroids_uv)
    if len(origins) == 0:
        rec.log(entity, rr.Clear(recursive=False))
        return
    owner = assign_to_objects(view, T, centroids_uv, category_ids, object_keys)
    lengths = []
    for o, d, j in zip(origins, dirs, owner):
        if j >= 0:
            lengths.append(1.25 * float(np.dot(view.objects[j].centroid - o, d)))
        else:
            lengths.append(1.0)
    vectors = dirs * np.clip(np.asarray(lengths), 0.05, 5.0)[:, None]
    rec.log(
        entity,
        rr.Arrows3D(
            origins=origins,
            vectors=vectors,
            colors=color,
            class_ids=category_ids,
            labels=[taxonomy.by_id(c).name for c in category_ids],
            radii=0.0015,
            show_labels=False,
        ),
    )


def _safety_size(taxonomy: Taxonomy, category_id: int) -> np.ndarray | None:
    cat = taxonomy.by_id(category_id)
    return None if cat.safety_box is None else np.asarray(cat.safety_box, dtype=np.float64)


def log_scene(
    rec,
    view: SceneView,
    rays: SceneRays,
    triangulated: Mapping[int, np.ndarray],
    taxonomy: Taxonomy,
    triangulated_pred: Mapping[int, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Log a scene's fixed content (at the current time; it holds until the next scene).

    ``triangulated`` holds the centroids from the GT masks' rays, ``triangulated_pred`` those
    from the predictions' (what the robot would see). Returns the figures shown: per object
    the triangulation errors in mm, and counts.
    """
    import rerun as rr

    rec.log(E.SCENE, rr.Clear(recursive=True))
    objs = view.objects
    summary: dict[str, Any] = {"scene_id": view.scene_id, "objects": len(objs), "errors_mm": {}}
    if view.table_z is not None:
        if view.table_extent is not None:
            x0, x1, y0, y1 = view.table_extent
        else:
            pts = [o.centroid[:2] for o in objs] + [T[:2, 3] for T in view.poses.values()]
            lo = np.min(pts, axis=0) - 0.15 if pts else np.array([-0.5, -0.5])
            hi = np.max(pts, axis=0) + 0.15 if pts else np.array([0.5, 0.5])
            x0, y0, x1, y1 = lo[0], lo[1], hi[0], hi[1]
        rec.log(
            E.TABLE,
            rr.Boxes3D(
                centers=[[(x0 + x1) / 2, (y0 + y1) / 2, view.table_z - 0.005]],
                sizes=[[x1 - x0, y1 - y0, 0.01]],
                colors=TABLE_COLOR,
                fill_mode="solid",
                labels=["table"],
            ),
        )
    if objs:
        names = [taxonomy.by_id(o.category_id).name for o in objs]
        rec.log(
            E.TRUE_CENTROIDS,
            rr.Points3D(
                [o.centroid for o in objs],
                colors=TRUTH_COLOR,
                radii=0.004,
                labels=[f"true {n}" for n in names],
            ),
        )
        boxed = [o for o in objs if o.aabb_min is not None and o.aabb_max is not None]
        if boxed:
            rec.log(
                E.TRUE_BOXES,
                rr.Boxes3D(
                    mins=[o.aabb_min for o in boxed],
                    sizes=[o.aabb_max - o.aabb_min for o in boxed],  # type: ignore[operator]
                    class_ids=[o.category_id for o in boxed],
                    radii=0.0008,
                ),
            )
    centres = np.array([T[:3, 3] for _, T in sorted(view.poses.items())])
    if len(centres):
        rec.log(E.TRAJECTORY, rr.LineStrips3D([centres], colors=(180, 180, 255, 255), radii=0.0008))
    if rays.origins:
        O = np.stack(rays.origins)
        D = np.stack(rays.directions)
        ends = []
        for o, d, j in zip(O, D, rays.object_index):
            reach = 1.25 * float(np.dot(objs[j].centroid - o, d)) if j >= 0 else 1.0
            ends.append(o + d * float(np.clip(reach, 0.05, 5.0)))
        rec.log(
            E.SCENE_RAYS,
            rr.LineStrips3D(
                [np.stack([o, e]) for o, e in zip(O, ends)],
                colors=RAY_COLOR[:3] + (70,),
                radii=0.0004,
            ),
        )
    if triangulated_pred:
        pts, labels = [], []
        for j, p in sorted(triangulated_pred.items()):
            o = objs[j]
            err = float(np.linalg.norm(p - o.centroid) * 1000.0)
            summary.setdefault("errors_pred_mm", {})[o.key] = err
            pts.append(p)
            labels.append(f"from predictions {taxonomy.by_id(o.category_id).name}: {err:.1f} mm")
        rec.log(
            E.TRIANGULATED_PRED,
            rr.Points3D(pts, colors=PRED_ESTIMATE_COLOR, radii=0.005, labels=labels),
        )
    est_points, est_labels = [], []
    for j, p in sorted(triangulated.items()):
        o = objs[j]
        err = float(np.linalg.norm(p - o.centroid) * 1000.0)
        summary["errors_mm"][o.key] = err
        est_points.append(p)
        est_labels.append(f"triangulated {taxonomy.by_id(o.category_id).name}: {err:.1f} mm")
    for est in view.estimates:
        j = _object_of_estimate(view, est)
        name = taxonomy.by_id(est.category_id).name
        if j is None:
            est_labels.append(est.label or f"estimate {name}")
        else:
            err = float(np.linalg.norm(est.position - objs[j].centroid) * 1000.0)
            summary.setdefault("estimate_errors_mm", {})[objs[j].key] = err
            est_labels.append(est.label or f"estimate {name}: {err:.1f} mm")
        est_points.append(est.position)
    if est_points:
        rec.log(
            E.TRIANGULATED,
            rr.Points3D(est_points, colors=ESTIMATE_COLOR, radii=0.005, labels=est_labels),
        )
    boxes = _safety_boxes(view, triangulated, taxonomy)
    if boxes:
        rec.log(
            E.SAFETY_BOXES,
            rr.Boxes3D(
                centers=[b[0] for b in boxes],
                sizes=[b[1] for b in boxes],
                colors=[SAFETY_COLOR if b[3] is not False else UNSAFE_COLOR for b in boxes],
                radii=0.001,
                labels=[b[2] for b in boxes],
                show_labels=False,
            ),
        )
        judged = [b[3] for b in boxes if b[3] is not None]
        if judged:
            summary["enclosure_rate"] = float(np.mean(judged))
    summary["triangulated"] = len(triangulated)
    return summary


def _object_of_estimate(view: SceneView, est: Estimate) -> int | None:
    """The scene object an estimate stands for: by key, else the nearest of its category."""
    for j, o in enumerate(view.objects):
        if est.object_key is not None and o.key == est.object_key:
            return j
    same = [j for j, o in enumerate(view.objects) if o.category_id == est.category_id]
    if not same:
        return None
    return min(same, key=lambda j: float(np.linalg.norm(view.objects[j].centroid - est.position)))


def encloses(centre: np.ndarray, size: np.ndarray, obj: SceneObject) -> bool | None:
    """Whether the box contains the object's true AABB (None when the AABB is unknown)."""
    if obj.aabb_min is None or obj.aabb_max is None:
        return None
    lo = centre - size / 2
    hi = centre + size / 2
    return bool(np.all(lo <= obj.aabb_min + 1e-9) and np.all(hi >= obj.aabb_max - 1e-9))


def _safety_boxes(
    view: SceneView, triangulated: Mapping[int, np.ndarray], taxonomy: Taxonomy
) -> list[tuple[np.ndarray, np.ndarray, str, bool | None]]:
    """(centre, size, label, encloses-the-truth) of every safety box to draw.

    Given estimates (e.g. a planning scene from ``labglass geometry``) bring their own boxes;
    otherwise each object gets its category's ``safety_box`` at its triangulated centroid (at
    the true centroid when it could not be triangulated).
    """
    out = []
    if view.estimates:
        for est in view.estimates:
            size = (
                est.safety_size
                if est.safety_size is not None
                else _safety_size(taxonomy, est.category_id)
            )
            if size is None:
                continue
            j = _object_of_estimate(view, est)
            ok = None if j is None else encloses(est.position, size, view.objects[j])
            name = taxonomy.by_id(est.category_id).name
            out.append((est.position, size, _box_label(name, "estimate", ok), ok))
        return out
    for j, o in enumerate(view.objects):
        size = _safety_size(taxonomy, o.category_id)
        if size is None:
            continue
        centre = triangulated.get(j, o.centroid)
        where = "triangulated centroid" if j in triangulated else "true centroid"
        ok = encloses(centre, size, o)
        out.append((centre, size, _box_label(taxonomy.by_id(o.category_id).name, where, ok), ok))
    return out


def _box_label(name: str, where: str, ok: bool | None) -> str:
    tail = (
        "" if ok is None else ("; encloses the true box" if ok else "; MISSES part of the object")
    )
    return f"safety box {name} (at {where}){tail}"


def load_estimates(path: str | Path, taxonomy: Taxonomy) -> list[Estimate]:
    """3D estimates with their safety boxes from a MoveIt planning scene (``labglass geometry``).

    Each BOX collision object becomes an estimate at its centre with its size (category's box
    plus the uncertainty margin); the category comes from the file's ``labglass`` metadata.
    """
    from ..geometry.safety import read_planning_scene

    out = []
    for i, b in enumerate(read_planning_scene(path)):
        cid = int(b.category_id)
        if cid not in taxonomy.ids:
            if b.category_name and taxonomy.has_name(b.category_name):
                cid = taxonomy.by_name(b.category_name).id
            else:
                raise LabglassError(
                    f"collision object {b.id!r} has no category of this dataset",
                    path=path,
                    record=f"collision_objects[{i}]",
                )
        out.append(
            Estimate(
                category_id=cid,
                position=np.asarray(b.centre, dtype=np.float64),
                object_key=None,
                safety_size=np.asarray(b.size, dtype=np.float64),
            )
        )
    return out
