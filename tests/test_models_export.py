"""ONNX export: onnxruntime matches torch at sizes other than the traced one; the CLI checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from labglass_is.errors import LabglassError
from labglass_is.models.checkpoint import export_weights
from labglass_is.models.export import check_parity, export_onnx
from labglass_is.models.model import build_model
from labglass_is.models.toy import TOY_TAXONOMY

torch.set_num_threads(1)
pytest.importorskip("onnxruntime")


def _with_bn_stats(model):
    # Non-trivial BN statistics so the comparison is not between near-zero outputs.
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    return model


@pytest.mark.parametrize("name", ["baseline", "full", "full-lite", "full-fast"])
def test_onnx_matches_torch_at_two_sizes(tmp_path, name):
    torch.manual_seed(0)
    model = _with_bn_stats(build_model(name, 3, "n").eval())
    path = export_onnx(model, tmp_path / "m.onnx", (96, 128))

    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    # The traced size, then another one with a different aspect (and batch 2 through the
    # dynamic batch axis).
    for h, w in ((96, 128), (160, 64)):
        x = torch.rand(2, 3, h, w)
        rep = check_parity(model, path, x)
        assert rep.ok, (h, w, rep)
        assert rep.max_abs_detections < 1e-2 and rep.max_abs_protos < 1e-3
        det, proto = sess.run(None, {"images": x.numpy()})
        n_anchors = 3 * sum((h // s) * (w // s) for s in (8, 16, 32))
        assert det.shape == (2, n_anchors, 5 + 3 + 32)
        assert proto.shape == (2, 32, h // 4, w // 4)
        assert np.isfinite(det).all()


def test_a_static_export_keeps_its_size_and_32x32_cannot_be_traced(tmp_path):
    torch.manual_seed(0)
    model = build_model("full-fast", 3, "n").eval()
    path = export_onnx(model, tmp_path / "s.onnx", (64, 96), dynamic_hw=False)
    assert check_parity(model, path, torch.rand(1, 3, 64, 96)).ok

    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    with pytest.raises(Exception, match="(?i)dimension|shape"):
        sess.run(None, {"images": torch.rand(1, 3, 96, 64).numpy()})
    with pytest.raises(LabglassError, match="32x32"):
        export_onnx(model, tmp_path / "t.onnx", (32, 32))


def test_cli_export(tmp_path, run_cli):
    torch.manual_seed(1)
    w = export_weights(tmp_path / "w.pt", build_model("baseline", 3, "n"), TOY_TAXONOMY)
    code, out, err = run_cli("export", "--weights", w, "--out", tmp_path / "m.onnx",
                             "--imgsz", "64", "96")  # fmt: skip
    assert code == 0, err
    assert "parity at 64x96" in out and "parity at 128x128" in out
    assert "MISMATCH" not in out
    assert (tmp_path / "m.onnx").stat().st_size > 1e5
