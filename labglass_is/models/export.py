"""ONNX export and an onnxruntime parity check (the optional ``onnx`` extra).

The exported graph takes a (B, 3, H, W) float RGB tensor in [0, 1] and returns ``detections``
(B, N, 5 + nc + 32: ``cx, cy, w, h``, objectness, class probabilities, mask coefficients, as
:meth:`Segment.decode`) and ``protos`` (B, 32, H/4, W/4). Batch, height and width are dynamic
axes by default (H and W multiples of 32, as for the torch model, and not 32x32); N follows from
H and W. NMS and mask assembly stay outside the graph (:mod:`.nms`, :class:`.predict.Predictor`),
so the same post-processing serves both.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import LabglassError, MissingDependencyError
from .model import EdgeYOLO

INSTALL = 'pip install "labglass_is[onnx]"'


class ExportWrapper(nn.Module):
    """Eval-mode forward with decoded detections, no edge head (it is training-only)."""

    def __init__(self, model: EdgeYOLO) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw, proto, _ = self.model(x, return_edge=False)
        return self.model.head.decode(raw), proto


def _require(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise MissingDependencyError(module, INSTALL) from None


def export_onnx(
    model: EdgeYOLO,
    path: str | Path,
    imgsz: tuple[int, int] = (640, 640),
    *,
    opset: int = 17,
    dynamic_batch: bool = True,
    dynamic_hw: bool = True,
) -> Path:
    """Write ``model`` as ONNX, traced at (H, W) = ``imgsz``; returns the path.

    With ``dynamic_hw`` the graph accepts any H, W that are multiples of 32 other than 32x32;
    without it, only ``imgsz``.
    """
    if dynamic_hw and imgsz[0] * imgsz[1] <= 32 * 32:
        # At 32x32 the stride-32 maps are 1x1 and SimAM's max(h*w - 1, 1) is traced as the
        # constant 1, which would be wrong at every other size.
        raise LabglassError("a dynamic-size export must be traced above 32x32", record="--imgsz")
    _require("onnx")
    from ..atomic import atomic_open

    model = model.eval().float()
    wrapper = ExportWrapper(model).eval()
    dummy = torch.zeros(1, 3, *imgsz)
    path = Path(path)
    dynamic: dict[str, dict[int, str]] = {"images": {}, "detections": {}, "protos": {}}
    if dynamic_batch:
        for axes in dynamic.values():
            axes[0] = "batch"
    if dynamic_hw:
        dynamic["images"].update({2: "height", 3: "width"})
        dynamic["detections"][1] = "anchors"
        dynamic["protos"].update({2: "proto_height", 3: "proto_width"})
    with atomic_open(path, "wb") as fh, torch.no_grad(), warnings.catch_warnings():
        # The tracer warns at each Python branch on a shape (which attention map matches a
        # level, whether a map needs resizing). Those choices depend only on the strides, never
        # on H x W, so the traced branch is right at every size; the parity tests check it.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            wrapper,
            (dummy,),
            fh,
            input_names=["images"],
            output_names=["detections", "protos"],
            opset_version=opset,
            dynamic_axes={k: v for k, v in dynamic.items() if v} or None,
            dynamo=False,
        )
    import onnx

    onnx.checker.check_model(str(path))
    return path


@dataclass(frozen=True)
class ParityReport:
    max_abs_detections: float
    max_abs_protos: float
    max_rel_boxes: float
    ok: bool


def check_parity(
    model: EdgeYOLO,
    onnx_path: str | Path,
    images: torch.Tensor,
    *,
    atol: float = 1e-3,
    rtol: float = 1e-3,
) -> ParityReport:
    """Run torch and onnxruntime on ``images`` and compare both outputs."""
    ort = _require("onnxruntime")
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    with torch.no_grad():
        det_t, proto_t = ExportWrapper(model.eval()).eval()(images)
    det_o, proto_o = sess.run(None, {"images": images.numpy().astype(np.float32)})
    det_t, proto_t = det_t.numpy(), proto_t.numpy()
    d_det = float(np.abs(det_t - det_o).max())
    d_proto = float(np.abs(proto_t - proto_o).max())
    rel = float((np.abs(det_t[..., :4] - det_o[..., :4]) / (np.abs(det_t[..., :4]) + 1.0)).max())
    ok = bool(
        np.allclose(det_t, det_o, atol=atol, rtol=rtol)
        and np.allclose(proto_t, proto_o, atol=atol, rtol=rtol)
    )
    return ParityReport(d_det, d_proto, rel, ok)
