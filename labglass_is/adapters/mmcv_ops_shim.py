"""A stand-in for ``mmcv._ext`` (mmcv's compiled ops) so that MMDetection runs on ``mmcv-lite``.

``mmcv-lite`` is mmcv without its compiled extension, and PyPI has no full ``mmcv`` wheel for
this project's torch. Importing ``mmdet.models`` imports ``mmcv.ops``, whose every module calls
``ext_loader.load_ext('_ext', [names])`` at import time, so the import fails although SOLO,
SOLOv2 and YOLACT call no compiled op when they run. PointRend (a Mask R-CNN) calls two: ``nms``
and RoIAlign. torchvision implements both (forward and backward), so this module answers those
two through torchvision, with mmcv's calling convention (outputs written into the tensors mmcv
allocates), and answers every other op with an error naming it: a config that needs one
(deformable convolutions, CARAFE, ...) fails at the first call, not with a wrong result.

:func:`install` must run before ``mmcv.ops`` is first imported; it does nothing when a real
``mmcv._ext`` is importable (a full mmcv build wins).
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import types
from typing import Any

#: the module name ``mmcv.utils.ext_loader.load_ext('_ext', ...)`` imports
EXT_NAME = "mmcv._ext"


class UnsupportedOpError(RuntimeError):
    """An mmcv compiled op that the stand-in does not provide."""


def _torchvision_ops() -> Any:
    import torchvision  # noqa: F401  (registers torch.ops.torchvision.*)
    import torchvision.ops

    return torchvision.ops


def nms(boxes: Any, scores: Any, iou_threshold: float = 0.5, offset: int = 0) -> Any:
    """mmcv's ``ext_module.nms``: indices kept, highest score first (torchvision's order)."""
    if int(offset) != 0:
        # offset=1 is mmcv's legacy (x2 - x1 + 1) box area; torchvision has only offset 0
        raise UnsupportedOpError(
            "mmcv op nms with offset=1 is not provided by labglass_is's mmcv._ext stand-in"
        )
    ops = _torchvision_ops()
    return ops.nms(boxes.float(), scores.float(), float(iou_threshold))


def _rois_check(rois: Any, pool_mode: int) -> None:
    if int(pool_mode) != 1:
        raise UnsupportedOpError(
            "mmcv op roi_align with pool_mode='max' is not provided by labglass_is's "
            "mmcv._ext stand-in (only 'avg', as torchvision implements)"
        )
    if rois.dim() != 2 or rois.size(1) != 5:
        raise ValueError("RoIs must be (N, 5): (batch index, x1, y1, x2, y2)")


def roi_align_forward(
    input: Any,
    rois: Any,
    output: Any,
    argmax_y: Any,
    argmax_x: Any,
    *,
    aligned_height: int,
    aligned_width: int,
    spatial_scale: float,
    sampling_ratio: int,
    pool_mode: int,
    aligned: bool,
) -> None:
    """mmcv's ``roi_align_forward``: writes the pooled features into ``output``."""
    _rois_check(rois, pool_mode)
    ops = _torchvision_ops()
    pooled = ops.roi_align(
        input,
        rois.to(input.dtype),
        (int(aligned_height), int(aligned_width)),
        spatial_scale=float(spatial_scale),
        sampling_ratio=int(sampling_ratio),
        aligned=bool(aligned),
    )
    output.copy_(pooled)


def roi_align_backward(
    grad_output: Any,
    rois: Any,
    argmax_y: Any,
    argmax_x: Any,
    grad_input: Any,
    *,
    aligned_height: int,
    aligned_width: int,
    spatial_scale: float,
    sampling_ratio: int,
    pool_mode: int,
    aligned: bool,
) -> None:
    """mmcv's ``roi_align_backward``: writes d(loss)/d(input) into ``grad_input``."""
    import torch

    _rois_check(rois, pool_mode)
    _torchvision_ops()
    n, c, h, w = (int(v) for v in grad_input.shape)
    grad = torch.ops.torchvision._roi_align_backward(
        grad_output.contiguous(),
        rois.to(grad_output.dtype),
        float(spatial_scale),
        int(aligned_height),
        int(aligned_width),
        n,
        c,
        h,
        w,
        int(sampling_ratio),
        bool(aligned),
    )
    grad_input.copy_(grad)


_PROVIDED = {
    "nms": nms,
    "roi_align_forward": roi_align_forward,
    "roi_align_backward": roi_align_backward,
}


def _missing_op(name: str) -> Any:
    def call(*args: Any, **kwargs: Any) -> Any:
        raise UnsupportedOpError(
            f"mmcv op {name!r} needs mmcv's compiled extension, which mmcv-lite does not ship; "
            "labglass_is's stand-in provides only nms and roi_align (through torchvision). "
            "Use a config without it (no deformable convs, CARAFE, ...) or a full mmcv build."
        )

    call.__name__ = name
    return call


class _ExtModule(types.ModuleType):
    """``mmcv._ext``: the provided ops, and a named error for any other attribute."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return _missing_op(name)


def make_module() -> types.ModuleType:
    module = _ExtModule(EXT_NAME, "labglass_is stand-in for mmcv's compiled ops")
    module.__dict__.update(_PROVIDED)
    module.__dict__["LABGLASS_STAND_IN"] = True
    # a spec without a loader: pkgutil.find_loader (mmengine's mmcv_full_available) then says
    # "no compiled mmcv", so mmengine takes its plain-torch paths
    module.__spec__ = importlib.machinery.ModuleSpec(EXT_NAME, None)
    return module


def real_ext_available() -> bool:
    """Is a compiled ``mmcv._ext`` installed (full mmcv)? Never true for mmcv-lite."""
    if isinstance(sys.modules.get(EXT_NAME), _ExtModule):
        return False
    try:
        return importlib.util.find_spec(EXT_NAME) is not None
    except (ImportError, ValueError):
        return False


def install() -> bool:
    """Put the stand-in in ``sys.modules`` (unless a real extension exists); True if in place."""
    if isinstance(sys.modules.get(EXT_NAME), _ExtModule):
        return True
    if importlib.util.find_spec("mmcv") is None or real_ext_available():
        return False
    if "mmcv.ops" in sys.modules:
        # mmcv.ops failed (or succeeded with a real _ext) before: the stand-in would not be used
        return False
    sys.modules[EXT_NAME] = make_module()
    return True


def installed() -> bool:
    return isinstance(sys.modules.get(EXT_NAME), _ExtModule)
