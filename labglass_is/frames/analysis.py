"""Per-frame measurements the filters use besides the hash (:mod:`labglass_is.imagehash`):
mpdecimate-style block differences, variance-of-Laplacian sharpness and SSIM.

Every measure is taken on the downscaled grey analysis image
(:func:`labglass_is.imagehash.analysis_image`) rather than the full frame, for the reasons given
there.
"""

from __future__ import annotations

import cv2
import numpy as np


def block_differences(a: np.ndarray, b: np.ndarray, block: int = 8) -> np.ndarray:
    """Mean absolute difference per ``block`` x ``block`` tile (mpdecimate's SAD / block area).

    Edge pixels that do not fill a whole tile are ignored, as ffmpeg does.
    """
    h = (a.shape[0] // block) * block
    w = (a.shape[1] // block) * block
    if h == 0 or w == 0:
        return np.abs(a.astype(np.int16) - b.astype(np.int16)).astype(np.float32).reshape(1, -1)
    diff = cv2.absdiff(a[:h, :w], b[:h, :w]).astype(np.float32)
    # INTER_AREA with an integer factor is exactly the per-tile mean.
    return cv2.resize(diff, (w // block, h // block), interpolation=cv2.INTER_AREA)


def mpdecimate_similar(diffs: np.ndarray, hi: float, lo: float, frac: float) -> bool:
    """ffmpeg mpdecimate's rule: similar when no tile differs by more than ``hi`` and fewer than
    ``frac`` of the tiles differ by more than ``lo`` (thresholds per pixel, i.e. SAD / 64)."""
    if diffs.size == 0:
        return True
    if float(diffs.max()) > hi:
        return False
    return float((diffs > lo).mean()) < frac


def grey_analysis_image(frame_bgr: np.ndarray, width: int) -> np.ndarray:
    """The analysis image of a frame, converted to grey *before* it is area-averaged down to
    ``width`` (frames narrower stay as they are).

    :func:`labglass_is.imagehash.analysis_image` averages the three colour planes first; at a
    non-integer factor (768 -> 320 px) OpenCV's area resampling of a colour frame costs about
    three times the grey one, and the pair of conversions was the largest cost of the per-video
    stage. Both orders are a weighted mean of the same pixels; they differ by rounding only
    (at most one grey level).
    """
    if frame_bgr.ndim == 3:
        frame_bgr = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    h, w = frame_bgr.shape[:2]
    if w > width:
        new_h = max(1, round(h * width / w))
        return cv2.resize(frame_bgr, (width, new_h), interpolation=cv2.INTER_AREA)
    return frame_bgr


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian (3x3 aperture); low for defocus and motion blur."""
    _, std = cv2.meanStdDev(cv2.Laplacian(gray, cv2.CV_32F))
    return float(std[0, 0]) ** 2


def thumbnail(gray: np.ndarray, width: int) -> np.ndarray:
    """The small grey image the SSIM confirmation compares (aspect kept)."""
    h, w = gray.shape[:2]
    new_h = max(7, round(h * width / w))
    return cv2.resize(gray, (width, new_h), interpolation=cv2.INTER_AREA)


# scikit-image's structural_similarity defaults: 7x7 uniform window, sample covariance,
# K1 = 0.01, K2 = 0.03, the mean over the windows that lie wholly inside the image
_WIN = 7
_COV_NORM = _WIN * _WIN / (_WIN * _WIN - 1.0)
_C1 = (0.01 * 255) ** 2
_C2 = (0.03 * 255) ** 2


def _window_sums(x: np.ndarray) -> np.ndarray:
    """Sums over every 7x7 window wholly inside a float64 image (OpenCV's running box sum: on
    the integer-valued inputs here every sum is exact)."""
    h = _WIN // 2
    return cv2.boxFilter(x, -1, (_WIN, _WIN), normalize=False, borderType=cv2.BORDER_CONSTANT)[
        h:-h, h:-h
    ]


class SsimStats:
    """What SSIM needs of one grey thumbnail, computed once however many pairs it is in: the
    float32 terms of the screen at once, the float64 ones of the exact value when first asked
    for (most frames of a still camera are only ever screened)."""

    __slots__ = ("_thumb", "_exact", "image32", "mean32", "lum32", "con32")

    def __init__(self, thumb: np.ndarray):
        n = float(_WIN * _WIN)
        self._thumb = thumb
        self._exact: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        x32 = np.asarray(thumb, dtype=np.float32)
        self.image32 = x32
        self.mean32 = _window_sums(x32) * np.float32(1 / n)
        var32 = np.float32(_COV_NORM) * (
            _window_sums(x32 * x32) * np.float32(1 / n) - self.mean32 * self.mean32
        )
        # each frame's half of the estimate's denominator terms, so a pair only adds them
        self.lum32 = self.mean32 * self.mean32 + np.float32(_C1 / 2)
        self.con32 = var32 + np.float32(_C2 / 2)

    def _exact_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._exact is None:
            x = np.asarray(self._thumb, dtype=np.float64)
            n = float(_WIN * _WIN)
            mean = _window_sums(x) / n
            var = _COV_NORM * (_window_sums(x * x) / n - mean * mean)
            self._exact = (x, mean, var)
        return self._exact

    @property
    def image(self) -> np.ndarray:
        return self._exact_terms()[0]

    @property
    def mean(self) -> np.ndarray:
        return self._exact_terms()[1]

    @property
    def var(self) -> np.ndarray:
        return self._exact_terms()[2]


# How far below a threshold a float32 estimate must lie for the pair to be decided without the
# float64 value. Window sums of these 8-bit images are exact in float32 too (< 2**24); what is
# left is float32 rounding of the means and the formula, below 1e-3 per window even where the
# covariance term nearly cancels (the denominator holds C2 = 58.5), and measured at 1e-8 on the
# mean. Ten times the worst case keeps every decision and every stored value exact.
SCREEN_MARGIN = 0.01


def ssim_estimate(a: SsimStats, b: SsimStats) -> float:
    """:func:`ssim_of` in float32, several times faster: only to rule pairs out (see
    ``SCREEN_MARGIN``). In OpenCV's array operations, because the screen is most of the
    near-duplicate pass on a still camera and numpy's temporaries cost half as much again."""
    uxy_sum = cv2.boxFilter(
        cv2.multiply(a.image32, b.image32), -1, (_WIN, _WIN), normalize=False,
        borderType=cv2.BORDER_CONSTANT,
    )[_WIN // 2 : -(_WIN // 2), _WIN // 2 : -(_WIN // 2)]  # fmt: skip
    t = cv2.multiply(a.mean32, b.mean32)
    n = _WIN * _WIN
    # 2 * vxy + C2, with vxy = COV_NORM * (sum / n - t)
    cs = cv2.addWeighted(uxy_sum, 2 * _COV_NORM / n, t, -2 * _COV_NORM, _C2)
    lum = cv2.addWeighted(t, 2.0, t, 0.0, _C1)
    den = cv2.multiply(cv2.add(a.lum32, b.lum32), cv2.add(a.con32, b.con32))
    return float(cv2.mean(cv2.divide(cv2.multiply(lum, cs), den))[0])


def ssim_of(a: SsimStats, b: SsimStats) -> float:
    """SSIM of two thumbnails of one shape from their statistics.

    The formula and its order of operations are scikit-image's ``structural_similarity``
    (``data_range=255``); the window means come from exact integer sums rather than scipy's
    running filter, so values agree to about 1e-15, at a sixth of the cost, and a frame's own
    means and variances are computed once for all its pairs.
    """
    n = float(_WIN * _WIN)
    ux, uy = a.mean, b.mean
    uxy = _window_sums(a.image * b.image) / n
    vxy = _COV_NORM * (uxy - ux * uy)
    a1 = 2 * ux * uy + _C1
    a2 = 2 * vxy + _C2
    b1 = ux**2 + uy**2 + _C1
    b2 = a.var + b.var + _C2
    return float(((a1 * a2) / (b1 * b2)).mean(dtype=np.float64))


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Structural similarity of two grey ``uint8`` images (scikit-image's definition, 7x7
    window; see :func:`ssim_of`)."""
    if a.shape != b.shape:
        b = cv2.resize(b, (a.shape[1], a.shape[0]), interpolation=cv2.INTER_AREA)
    if min(a.shape) < _WIN:
        from skimage.metrics import structural_similarity

        return float(structural_similarity(a, b, data_range=255))  # raises as it always did
    return ssim_of(SsimStats(a), SsimStats(b))
