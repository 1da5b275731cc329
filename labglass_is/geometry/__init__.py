"""Cameras, poses, centroids, triangulation, tracking and safety volumes (docs/geometry.md).

The geometry core, re-exported here. The studies built on it with the synthetic scenes (the
Table III suite, the avoidance simulation and their plots) are in :mod:`labglass_is.studies`.
"""

from .camera import (
    CONVENTIONS,
    D435I_640x480,
    Intrinsics,
    convert_pose,
    load_intrinsics,
    look_at,
    project,
    project_points,
)
from .centroids import box_centre, mask_box_centre, mask_centroid, mask_centroids
from .rays import pixel_rays
from .safety import SafetyBox, box_enclosure, safety_box, write_boxes_mesh, write_planning_scene
from .tracking import Tracker, TrackerConfig
from .triangulation import (
    DegenerateRaysError,
    Triangulation,
    triangulate_rays,
    triangulate_rays_irls,
    triangulate_rays_ransac,
    triangulate_rays_robust,
)

__all__ = [
    "CONVENTIONS",
    "D435I_640x480",
    "DegenerateRaysError",
    "Intrinsics",
    "SafetyBox",
    "Tracker",
    "TrackerConfig",
    "Triangulation",
    "box_centre",
    "box_enclosure",
    "convert_pose",
    "load_intrinsics",
    "look_at",
    "mask_box_centre",
    "mask_centroid",
    "mask_centroids",
    "pixel_rays",
    "project",
    "project_points",
    "safety_box",
    "triangulate_rays",
    "triangulate_rays_irls",
    "triangulate_rays_ransac",
    "triangulate_rays_robust",
    "write_boxes_mesh",
    "write_planning_scene",
]
