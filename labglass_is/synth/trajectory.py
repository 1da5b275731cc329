"""Eye-in-hand camera trajectories; every pose is a 4x4 ``T_base_cam`` (OpenCV camera).

* :func:`default_start_pose` looks at the scene centre from the robot's side.
* :func:`grid_trajectory` is the authors' 3x3x3 grid of offsets in {-step, 0, +step} (1 cm),
  here sampled *around the start pose* (each offset from the start, not from the previous pose,
  which makes the authors' arm drift; docs/authors_code.md §5), orientation kept.
* :func:`arc_trajectory` orbits a target at fixed radius and elevation.
* :func:`free_trajectory` is a smooth seeded random path that keeps looking near the target.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..errors import LabglassError
from ..geometry.camera import look_at


def _eye_on_sphere(target: np.ndarray, distance: float, elevation: float, azimuth: float):
    return target + distance * np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )


def default_start_pose(
    target: np.ndarray,
    *,
    distance: float = 0.6,
    elevation_deg: float = 40.0,
    azimuth_deg: float = 180.0,
) -> np.ndarray:
    """``T_base_cam`` at ``distance`` from ``target`` (azimuth 180 deg: from the robot's side)."""
    t = np.asarray(target, dtype=np.float64)
    eye = _eye_on_sphere(t, distance, np.radians(elevation_deg), np.radians(azimuth_deg))
    return look_at(eye, t)


def grid_trajectory(
    start_T_base_cam: np.ndarray, step: float = 0.01, *, frame: str = "base"
) -> list[np.ndarray]:
    """The 27 poses of the 3x3x3 grid of offsets around the start (start itself included).

    Offsets are taken along the base axes (``frame="base"``, as the authors' Cartesian moves) or
    the camera axes (``frame="camera"``); order is ``itertools.product`` over (dx, dy, dz), dz
    fastest. The orientation is the start's.
    """
    if frame not in ("base", "camera"):
        raise LabglassError(f"grid frame must be 'base' or 'camera', got {frame!r}")
    start = np.asarray(start_T_base_cam, dtype=np.float64)
    R = start[:3, :3] if frame == "camera" else np.eye(3)
    poses = []
    for d in itertools.product((-step, 0.0, step), repeat=3):
        T = start.copy()
        T[:3, 3] = start[:3, 3] + R @ np.asarray(d)
        poses.append(T)
    return poses


def arc_trajectory(
    target: np.ndarray,
    *,
    n: int = 30,
    distance: float = 0.6,
    elevation_deg: float = 40.0,
    azimuth_start_deg: float = 150.0,
    azimuth_end_deg: float = 210.0,
) -> list[np.ndarray]:
    """``n`` poses on a horizontal arc around ``target``, all looking at it."""
    if n < 1:
        raise LabglassError(f"an arc needs n >= 1 poses, got {n}")
    t = np.asarray(target, dtype=np.float64)
    el = np.radians(elevation_deg)
    return [
        look_at(_eye_on_sphere(t, distance, el, np.radians(az)), t)
        for az in np.linspace(azimuth_start_deg, azimuth_end_deg, n)
    ]


def free_trajectory(
    start_T_base_cam: np.ndarray,
    target: np.ndarray,
    *,
    n: int = 30,
    seed: int = 0,
    max_step: float = 0.012,
    look_jitter: float = 0.02,
    min_distance: float = 0.3,
) -> list[np.ndarray]:
    """A smooth seeded random path from the start, always looking near ``target``.

    The eye's velocity is a low-pass filtered random walk capped at ``max_step`` metres per
    frame; the look-at point wanders by up to ``look_jitter`` metres; the eye keeps at least
    ``min_distance`` from the target and above the table.
    """
    if n < 1:
        raise LabglassError(f"a path needs n >= 1 poses, got {n}")
    rng = np.random.default_rng(seed)
    t = np.asarray(target, dtype=np.float64)
    eye = np.asarray(start_T_base_cam, dtype=np.float64)[:3, 3].copy()
    vel = np.zeros(3)
    aim = np.zeros(3)
    poses = []
    for k in range(n):
        if k > 0:
            vel = 0.8 * vel + 0.2 * rng.normal(0.0, max_step, 3)
            speed = np.linalg.norm(vel)
            if speed > max_step:
                vel *= max_step / speed
            eye = eye + vel
            away = eye - t
            dist = np.linalg.norm(away)
            if dist < min_distance:
                eye = t + away / dist * min_distance
            eye[2] = max(eye[2], 0.15)
            aim = 0.9 * aim + 0.1 * rng.normal(0.0, look_jitter, 3)
            aim = np.clip(aim, -look_jitter, look_jitter)
        poses.append(look_at(eye, t + aim))
    return poses
