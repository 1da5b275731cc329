"""Pinhole cameras and camera poses, OpenCV convention (x right, y down, z forward), metres.

``T_base_cam`` is a 4x4 rigid transform that maps camera coordinates to the robot base (world)
frame: ``X_base = T_base_cam @ [X_cam, 1]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LabglassError
from ..userfiles import parse_json, parse_yaml, read_json_text


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics with optional OpenCV distortion (k1, k2, p1, p2[, k3...])."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = field(default_factory=tuple)

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def to_dict(self) -> dict:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "distortion": list(self.distortion),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        return cls(
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            width=int(d["width"]),
            height=int(d["height"]),
            distortion=tuple(float(v) for v in d.get("distortion", ())),
        )


# RealSense D435i colour stream at 640x480, as in the authors' robot client.
D435I_640x480 = Intrinsics(fx=604.0, fy=603.7, cx=334.7, cy=250.7, width=640, height=480)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """``T_base_cam`` for an OpenCV camera at ``eye`` whose optical axis points at ``target``.

    ``up`` is the world direction that should appear upward in the image (default +z).
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up: pick any perpendicular
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y points down, i.e. against up
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    t = T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def world_to_camera(points: np.ndarray, T_base_cam: np.ndarray) -> np.ndarray:
    """(N, 3) base-frame points into the camera frame."""
    T = invert_pose(T_base_cam)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def project(
    points: np.ndarray, intr: Intrinsics, T_base_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) base-frame points; returns (uv (N, 2), depth z (N,)). No distortion."""
    pc = world_to_camera(points, T_base_cam)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * pc[:, 0] / z + intr.cx
        v = intr.fy * pc[:, 1] / z + intr.cy
    return np.stack([u, v], axis=1), z


# --------------------------------------------------------------------------------------------
# Distortion (OpenCV's Brown-Conrady model: k1, k2, p1, p2[, k3[, k4, k5, k6]])
# --------------------------------------------------------------------------------------------


def _dist_coeffs(distortion: Sequence[float] | np.ndarray | None) -> np.ndarray:
    """Distortion as an 8-vector (k1, k2, p1, p2, k3, k4, k5, k6); zeros where not given."""
    out = np.zeros(8, dtype=np.float64)
    if distortion is None:
        return out
    d = np.asarray(distortion, dtype=np.float64).reshape(-1)
    if d.size not in (0, 4, 5, 8):
        raise LabglassError(
            f"distortion must have 4, 5 or 8 coefficients (OpenCV k1 k2 p1 p2 [k3 [k4 k5 k6]]), "
            f"got {d.size}"
        )
    out[: d.size] = d
    return out


def has_distortion(distortion: Sequence[float] | np.ndarray | None) -> bool:
    return bool(np.any(_dist_coeffs(distortion) != 0.0))


def distort_normalized(
    xy: np.ndarray, distortion: Sequence[float] | np.ndarray | None
) -> np.ndarray:
    """Apply lens distortion to (N, 2) normalised image coordinates (x/z, y/z)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _dist_coeffs(distortion)
    xy = np.asarray(xy, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def undistort_normalized(
    xy_distorted: np.ndarray,
    distortion: Sequence[float] | np.ndarray | None,
    *,
    iterations: int = 30,
    tol: float = 1e-12,
) -> np.ndarray:
    """Invert :func:`distort_normalized` by fixed-point iteration (as OpenCV does, but to a tight
    tolerance instead of OpenCV's default 5 iterations)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = _dist_coeffs(distortion)
    xd = np.asarray(xy_distorted, dtype=np.float64)
    if not has_distortion(distortion):
        return xd.copy()
    x, y = xd[..., 0].copy(), xd[..., 1].copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        icdist = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x_new = (xd[..., 0] - dx) * icdist
        y_new = (xd[..., 1] - dy) * icdist
        step = max(
            float(np.max(np.abs(x_new - x), initial=0.0)),
            float(np.max(np.abs(y_new - y), initial=0.0)),
        )
        x, y = x_new, y_new
        if step < tol:
            break
    return np.stack([x, y], axis=-1)


def undistort_pixels(
    uv: np.ndarray, K: np.ndarray, distortion: Sequence[float] | np.ndarray | None
) -> np.ndarray:
    """Distorted pixel coordinates (N, 2) to ideal (undistorted) pixel coordinates, same K."""
    K = np.asarray(K, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    xy = np.stack([(uv[..., 0] - K[0, 2]) / K[0, 0], (uv[..., 1] - K[1, 2]) / K[1, 1]], axis=-1)
    xy = undistort_normalized(xy, distortion)
    return np.stack([xy[..., 0] * K[0, 0] + K[0, 2], xy[..., 1] * K[1, 1] + K[1, 2]], axis=-1)


def project_points(
    points: np.ndarray, intr: Intrinsics, T_base_cam: np.ndarray, *, distort: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`project`, but applies ``intr.distortion`` when ``distort`` (the real camera's
    pixel positions). Points behind the camera get NaN pixels."""
    pc = world_to_camera(points, T_base_cam)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = pc[:, :2] / z[:, None]
    xy[z <= 0] = np.nan
    if distort and has_distortion(intr.distortion):
        xy = distort_normalized(xy, intr.distortion)
    uv = np.stack([intr.fx * xy[:, 0] + intr.cx, intr.fy * xy[:, 1] + intr.cy], axis=1)
    return uv, z


# --------------------------------------------------------------------------------------------
# Camera-frame conventions
# --------------------------------------------------------------------------------------------
#
# opencv      x right, y down,  z forward (also ROS ``*_optical_frame``, COLMAP, this project)
# opengl      x right, y up,    z backward (also nerfstudio / NeRF ``transform_matrix``, Blender)
# ros_body    x forward, y left, z up (ROS REP-103 body frame, e.g. RealSense ``camera_link`` and
#             ``camera_color_frame``; the authors' client reads this frame by mistake,
#             docs/authors_code.md §5)
#
# Each matrix below is R_opencv_conv: its columns are the convention's axes written in OpenCV
# camera coordinates, so T_base_conv = T_base_opencv @ R_opencv_conv.

CONVENTIONS: tuple[str, ...] = ("opencv", "ros_optical", "opengl", "nerfstudio", "ros_body")

_R_OPENCV_FROM = {
    "opencv": np.eye(3),
    "ros_optical": np.eye(3),
    "opengl": np.diag([1.0, -1.0, -1.0]),
    "nerfstudio": np.diag([1.0, -1.0, -1.0]),
    # body x (forward) = optical z, body y (left) = -optical x, body z (up) = -optical y
    "ros_body": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
}


def _convention(name: str) -> np.ndarray:
    try:
        return _R_OPENCV_FROM[name]
    except KeyError:
        raise LabglassError(
            f"unknown camera convention {name!r}; expected one of {', '.join(CONVENTIONS)}"
        ) from None


def convert_pose(T_base_cam: np.ndarray, src: str, dst: str) -> np.ndarray:
    """Re-express a camera pose (camera -> base, 4x4 or (N, 4, 4)) from convention ``src`` to
    ``dst``. The camera centre is unchanged; only the camera's axes are relabelled."""
    T = np.asarray(T_base_cam, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise LabglassError(f"a pose must be 4x4, got shape {T.shape}")
    # T_base_dst = T_base_src @ T_src_dst, with T_src_dst = R_cv_src^T R_cv_dst.
    R = _convention(src).T @ _convention(dst)
    out = T.copy()
    out[..., :3, :3] = T[..., :3, :3] @ R
    return out


def opencv_to_opengl(T_base_cam: np.ndarray) -> np.ndarray:
    """OpenCV camera pose to OpenGL / nerfstudio (``transform_matrix``) convention."""
    return convert_pose(T_base_cam, "opencv", "opengl")


def opengl_to_opencv(T_base_cam: np.ndarray) -> np.ndarray:
    return convert_pose(T_base_cam, "opengl", "opencv")


def ros_body_to_optical(T_base_body: np.ndarray) -> np.ndarray:
    """Pose of a ROS body frame (x forward) to the pose of its ``*_optical_frame``."""
    return convert_pose(T_base_body, "ros_body", "ros_optical")


def ros_optical_to_body(T_base_optical: np.ndarray) -> np.ndarray:
    return convert_pose(T_base_optical, "ros_optical", "ros_body")


# --------------------------------------------------------------------------------------------
# Rotations and poses
# --------------------------------------------------------------------------------------------


def quaternion_to_matrix(q_xyzw: Sequence[float] | np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), ROS/tf order, to a 3x3 rotation (normalised first)."""
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(4)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise LabglassError(f"quaternion {q.tolist()} has zero or non-finite norm")
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """3x3 rotation to a unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def pose_from_translation_quaternion(
    t: Sequence[float] | np.ndarray, q_xyzw: Sequence[float] | np.ndarray
) -> np.ndarray:
    """4x4 pose from a translation and a (x, y, z, w) quaternion, as tf2 ``lookup_transform``
    gives them."""
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(q_xyzw)
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def rotation_about_axis(axis: Sequence[float] | np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation matrix."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    Kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * Kx + (1 - np.cos(angle_rad)) * Kx @ Kx


def is_rigid(T: np.ndarray, tol: float = 1e-6) -> bool:
    """True for a 4x4 proper rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1) < tol
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )


# --------------------------------------------------------------------------------------------
# Intrinsics files
# --------------------------------------------------------------------------------------------


def _num(doc: dict, keys: Sequence[str], path: Path, record: str) -> float | None:
    for k in keys:
        if k in doc:
            try:
                v = float(doc[k])
            except (TypeError, ValueError):
                raise LabglassError(
                    f"{k} must be a number, got {doc[k]!r}", path=path, record=record
                ) from None
            if not np.isfinite(v):
                raise LabglassError(f"{k} is not finite", path=path, record=record)
            return v
    return None


def intrinsics_from_mapping(
    doc: dict, *, path: str | Path = "<dict>", record: str = "intrinsics"
) -> Intrinsics:
    """Intrinsics from one of the common key layouts:

    - ClearGrasp YAML: ``xres, yres, fx, fy, cx, cy``;
    - RealSense (``rs2_intrinsics`` as pyrealsense2 / realsense-ros dump it):
      ``width, height, fx, fy, ppx, ppy, coeffs[, model]``;
    - ROS ``CameraInfo`` / camera_calibration YAML: ``image_width, image_height,
      camera_matrix.data`` (or ``K``/``k``), ``distortion_coefficients.data`` (or ``D``/``d``);
    - this project's :meth:`Intrinsics.to_dict`.
    """
    path = Path(path)
    if not isinstance(doc, dict):
        raise LabglassError("intrinsics must be a mapping", path=path, record=record)
    width = _num(doc, ("width", "xres", "image_width", "w"), path, record)
    height = _num(doc, ("height", "yres", "image_height", "h"), path, record)
    fx = _num(doc, ("fx", "fl_x"), path, record)
    fy = _num(doc, ("fy", "fl_y"), path, record)
    cx = _num(doc, ("cx", "ppx"), path, record)
    cy = _num(doc, ("cy", "ppy"), path, record)
    kmat = None
    for key in ("camera_matrix", "K", "k"):
        if key in doc:
            kmat = doc[key]["data"] if isinstance(doc[key], dict) else doc[key]
            break
    if kmat is not None and fx is None:
        try:
            Km = np.asarray(kmat, dtype=np.float64).reshape(3, 3)
        except (TypeError, ValueError):
            raise LabglassError(
                "camera matrix must have 9 numbers", path=path, record=record
            ) from None
        fx, fy, cx, cy = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]
    dist: Sequence[float] = ()
    for key in ("distortion", "coeffs", "distortion_coefficients", "D", "d", "dist_coeffs"):
        if key in doc:
            raw = doc[key]["data"] if isinstance(doc[key], dict) else doc[key]
            try:
                dist = tuple(float(v) for v in raw)
            except (TypeError, ValueError):
                raise LabglassError(
                    f"{key} must be a list of numbers", path=path, record=record
                ) from None
            break
    model = str(doc.get("model", doc.get("distortion_model", ""))).lower()
    if (
        dist
        and any(dist)
        and model
        and not any(m in model for m in ("brown", "plumb", "none", "opencv", "radtan", "rational"))
    ):
        # Kannala-Brandt / fisheye coefficients mean something else; refuse, never misread them.
        raise LabglassError(f"unsupported distortion model {model!r}", path=path, record=record)
    if "inverse_brown" in model and any(dist):
        raise LabglassError(
            "inverse Brown-Conrady coefficients (RealSense depth streams) are not supported",
            path=path,
            record=record,
        )
    missing = [
        n
        for n, v in (
            ("width", width),
            ("height", height),
            ("fx", fx),
            ("fy", fy),
            ("cx", cx),
            ("cy", cy),
        )
        if v is None
    ]
    if missing:
        raise LabglassError(
            f"missing intrinsics field(s): {', '.join(missing)}", path=path, record=record
        )
    if fx <= 0 or fy <= 0 or width <= 0 or height <= 0:
        raise LabglassError("fx, fy, width and height must be positive", path=path, record=record)
    _dist_coeffs(dist)  # validates the length
    return Intrinsics(
        fx=float(fx),
        fy=float(fy),
        cx=float(cx),
        cy=float(cy),
        width=int(round(width)),
        height=int(round(height)),
        distortion=tuple(dist),
    )


def load_intrinsics(path: str | Path, *, stream: str | None = None) -> Intrinsics:
    """Read intrinsics from a YAML or JSON file (layouts in :func:`intrinsics_from_mapping`).

    A RealSense-style JSON may hold several streams (``{"color": {...}, "depth": {...}}``); pick
    one with ``stream`` (default: ``color`` if present, else the only one).
    """
    p = Path(path)
    if not p.exists():
        raise LabglassError("intrinsics file not found", path=p)
    text = read_json_text(p)
    try:
        if p.suffix.lower() == ".json":
            doc = parse_json(text, p)
        else:
            # OpenCV FileStorage YAML starts with a %YAML:1.0 directive PyYAML rejects.
            lines = (ln for ln in text.splitlines() if not ln.startswith("%YAML"))
            doc = parse_yaml("\n".join(lines), p)
    except LabglassError as exc:
        raise LabglassError(f"cannot parse intrinsics ({exc.message})", path=p) from None
    if not isinstance(doc, dict):
        raise LabglassError("intrinsics file must hold a mapping", path=p)
    record = "intrinsics"
    for wrapper in ("intrinsics", "camera_intrinsics"):
        if isinstance(doc.get(wrapper), dict):
            doc, record = doc[wrapper], wrapper
    if not any(k in doc for k in ("fx", "fl_x", "camera_matrix", "K", "k")):
        streams = {k: v for k, v in doc.items() if isinstance(v, dict)}
        name = stream or ("color" if "color" in streams else None)
        if name is None and len(streams) == 1:
            name = next(iter(streams))
        if name is None or name not in streams:
            raise LabglassError(
                f"no intrinsics found; streams present: {sorted(streams) or 'none'}"
                + (f" (asked for {stream!r})" if stream else ""),
                path=p,
            )
        doc, record = streams[name], name
        if isinstance(doc.get("intrinsics"), dict):
            doc = doc["intrinsics"]
    return intrinsics_from_mapping(doc, path=p, record=record)
