"""Back-projection of pixels to rays in the base frame (docs/geometry.md, Definitions).

d = R · normalize(K⁻¹ [u v 1]ᵀ) from the camera centre C = t, where (R, t) is ``T_base_cam``
in the OpenCV convention. Pixels are undistorted first when distortion coefficients are given.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import LabglassError
from .camera import has_distortion, undistort_normalized


def pixel_rays(
    K: np.ndarray,
    T_base_cam: np.ndarray,
    uv: np.ndarray,
    distortion: Sequence[float] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rays through pixels ``uv`` (N, 2) (or one (2,) pixel).

    ``T_base_cam`` is one 4x4 pose for all pixels or (N, 4, 4), one per pixel (a track's rays
    come from different views). Returns ``(origins (N, 3), directions (N, 3))`` with unit
    directions, in the base frame.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise LabglassError(f"K must be 3x3, got shape {K.shape}")
    uv = np.asarray(uv, dtype=np.float64)
    single = uv.ndim == 1
    uv = uv.reshape(-1, 2)
    if not np.all(np.isfinite(uv)):
        raise LabglassError("pixel coordinates must be finite")
    T = np.asarray(T_base_cam, dtype=np.float64)
    if T.shape == (4, 4):
        T = np.broadcast_to(T, (len(uv), 4, 4))
    elif T.shape != (len(uv), 4, 4):
        raise LabglassError(f"T_base_cam must be 4x4 or ({len(uv)}, 4, 4), got {T.shape}")
    # K⁻¹ for a general (skewed) pinhole without forming an inverse.
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    xy = np.stack([x, y], axis=1)
    if distortion is not None and has_distortion(distortion):
        xy = undistort_normalized(xy, distortion)
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    directions = np.einsum("nij,nj->ni", T[:, :3, :3], d_cam)
    origins = T[:, :3, 3].copy()
    if single:
        return origins[0], directions[0]
    return origins, directions
