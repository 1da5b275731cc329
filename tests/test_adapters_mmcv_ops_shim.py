"""The stand-in for mmcv's compiled ops: nms and RoIAlign equal torchvision's, the rest refuse."""

from __future__ import annotations

import pytest

from labglass_is.adapters.mmdet_models import INSTALL

pytest.importorskip("mmcv", reason=f"mmcv-lite not installed: {INSTALL}")
torch = pytest.importorskip("torch")
tv_ops = pytest.importorskip("torchvision.ops", reason=f"torchvision not installed: {INSTALL}")

from labglass_is.adapters import mmcv_ops_shim  # noqa: E402

if not mmcv_ops_shim.install() and not mmcv_ops_shim.real_ext_available():
    pytest.skip("mmcv.ops was imported before the stand-in could go in", allow_module_level=True)

import mmcv.ops  # noqa: E402

pytestmark = pytest.mark.skipif(
    not mmcv_ops_shim.installed(), reason="a compiled mmcv is installed: nothing stands in"
)


def _boxes(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(n, 2, generator=g) * 60
    wh = torch.rand(n, 2, generator=g) * 30 + 1
    return torch.cat([xy, xy + wh], 1), torch.rand(n, generator=g)


@pytest.mark.parametrize("iou", [0.3, 0.5, 0.7])
def test_nms_keeps_what_torchvision_keeps(iou):
    boxes, scores = _boxes(200, seed=int(iou * 10))
    dets, inds = mmcv.ops.nms(boxes, scores, iou)
    expected = tv_ops.nms(boxes, scores, iou)
    assert 0 < len(expected) < len(boxes)  # the case suppresses some boxes, not all or none
    assert torch.equal(inds, expected)
    assert torch.allclose(dets[:, :4], boxes[expected]) and torch.allclose(
        dets[:, 4], scores[expected]
    )
    # and through mmdet's class-aware wrapper, which offsets boxes per class
    labels = torch.randint(0, 3, (len(boxes),), generator=torch.Generator().manual_seed(1))
    _, keep = mmcv.ops.batched_nms(boxes, scores, labels, {"type": "nms", "iou_threshold": iou})
    assert torch.equal(keep.sort().values, tv_ops.batched_nms(boxes, scores, labels, iou).sort()[0])


@pytest.mark.parametrize("aligned", [True, False])
@pytest.mark.parametrize("sampling_ratio", [0, 2])
def test_roi_align_forward_and_backward_equal_torchvision(aligned, sampling_ratio):
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 4, 24, 32, generator=g, dtype=torch.float64)
    boxes, _ = _boxes(9, seed=3)
    rois = torch.cat([torch.randint(0, 2, (9, 1), generator=g).double(), boxes.double()], 1)
    mine = feats.clone().requires_grad_()
    theirs = feats.clone().requires_grad_()
    out = mmcv.ops.roi_align(mine, rois, (7, 7), 0.5, sampling_ratio, "avg", aligned)
    ref = tv_ops.roi_align(theirs, rois, (7, 7), 0.5, sampling_ratio, aligned)
    assert out.shape == (9, 4, 7, 7) and torch.allclose(out, ref, atol=1e-12)
    weight = torch.randn(out.shape, generator=g, dtype=torch.float64)
    (out * weight).sum().backward()
    (ref * weight).sum().backward()
    assert mine.grad.abs().sum() > 0
    assert torch.allclose(mine.grad, theirs.grad, atol=1e-12)
    # the module form mmdet's RoI extractors build
    layer = mmcv.ops.RoIAlign((7, 7), 0.5, sampling_ratio, aligned=aligned)
    assert torch.allclose(layer(feats, rois), ref)


def test_every_other_op_is_a_named_error():
    ext = __import__("mmcv._ext", fromlist=["x"])
    assert getattr(ext, "LABGLASS_STAND_IN", False)
    with pytest.raises(mmcv_ops_shim.UnsupportedOpError, match="'deform_conv_forward'"):
        ext.deform_conv_forward(None)
    boxes, _ = _boxes(4, seed=0)
    rotated = torch.cat([boxes[:, :2], boxes[:, 2:] - boxes[:, :2], torch.zeros(4, 1)], 1)
    with pytest.raises(mmcv_ops_shim.UnsupportedOpError, match="'box_iou_rotated'"):
        mmcv.ops.box_iou_rotated(rotated, rotated)
    feats = torch.randn(1, 2, 8, 8)
    rois = torch.tensor([[0.0, 1, 1, 6, 6]])
    with pytest.raises(mmcv_ops_shim.UnsupportedOpError, match="pool_mode='max'"):
        mmcv.ops.roi_align(feats, rois, (2, 2), 1.0, 0, "max", True)
    with pytest.raises(mmcv_ops_shim.UnsupportedOpError, match="offset=1"):
        mmcv.ops.nms(boxes, torch.rand(4), 0.5, offset=1)


def test_install_is_idempotent_and_reports_no_compiled_ops():
    assert mmcv_ops_shim.install() and mmcv_ops_shim.installed()
    assert not mmcv_ops_shim.real_ext_available()
    from mmengine.utils.dl_utils import mmcv_full_available

    assert not mmcv_full_available()  # so mmengine keeps to its plain-torch code paths
