"""Architecture: exact parameter counts, output shapes, FLOPs, the paper's blocks' formulas."""

from __future__ import annotations

import pytest
import torch

from labglass_is.errors import LabglassError
from labglass_is.models.attention import EdgeGate
from labglass_is.models.configs import CONFIGS
from labglass_is.models.flops import compute_report, count_params
from labglass_is.models.layers import SimAM
from labglass_is.models.model import build_model

torch.set_num_threads(1)

ALL = ["baseline", "simam", "p2", "p2-edge", "full", "full-lite", "full-fast"]


def _meta(name: str, nc: int = 21, size: str = "s"):
    with torch.device("meta"):
        return build_model(name, nc, size)


@pytest.mark.parametrize(
    ("name", "size", "nc", "expected"),
    [
        ("baseline", "s", 21, 7_462_154),
        ("simam", "s", 21, 7_462_154),
        ("p2", "s", 21, 7_604_874),
        ("p2-edge", "s", 21, 8_775_055),
        ("full", "s", 21, 8_775_055),
        # Known YOLOv5 totals and the authors' n-sized default cfg (docs/authors_code.md §1.7).
        ("baseline", "s", 80, 7_621_277),
        ("edge-v3", "n", 21, 2_788_238),
    ],
)
def test_parameter_counts_match_the_reference(name, size, nc, expected):
    assert count_params(_meta(name, nc, size)) == expected


def test_component_parameter_counts():
    m = _meta("full")
    assert count_params(m.edge) == 819_905
    assert sum(count_params(g) for g in m.gates.values()) == 262_945 + 66_081 + 16_801 + 4_449
    assert count_params(m.head) == 456_010


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("hw", [(640, 640), (480, 640)])
def test_output_shapes(name, hw):
    h, w = hw
    m = _meta(name)
    x = torch.empty(2, 3, h, w, device="meta")
    m.train()
    raw, proto, edge = m(x)
    assert [tuple(r.shape) for r in raw] == [
        (2, 3, h // s, w // s, 5 + 21 + 32) for s in (8, 16, 32)
    ]
    assert tuple(proto.shape) == (2, 32, h // 4, w // 4)
    if CONFIGS[name].edge is None:
        assert edge is None
    else:
        assert tuple(edge.shape) == (2, 1, h // 4, w // 4)
    m.eval()
    raw, proto, edge = m(x)
    assert edge is None  # the edge head is training-only
    n_anchors = 3 * sum((h // s) * (w // s) for s in (8, 16, 32))
    assert tuple(m.head.decode(raw).shape) == (2, n_anchors, 58)


def test_real_forward_is_finite_and_batch_independent():
    torch.manual_seed(0)
    m = build_model("full", 3, "n").eval()
    x = torch.rand(2, 3, 96, 128)
    with torch.no_grad():
        raw, proto, _ = m(x)
        raw1, proto1, _ = m(x[1:])
    assert all(torch.isfinite(r).all() for r in raw)
    torch.testing.assert_close(proto[1:], proto1, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(raw[0][1:], raw1[0], rtol=1e-4, atol=1e-4)


def test_flops_and_the_lite_edge_budget():
    full = compute_report("full", 21, "s", (640, 640))
    lite = compute_report("full-lite", 21, "s", (640, 640))
    base = compute_report("baseline", 21, "s", (640, 640))
    # The reference's ASPP at stride 4 is about half of the whole model
    # (docs/authors_code.md §1.2: ~66.5 GF, ~35).
    assert 60 < full.gflops < 72
    assert full.edge_gflops > 0.5 * full.gflops
    assert lite.edge_gflops <= 0.40 * full.edge_gflops
    assert base.gflops < lite.gflops < full.gflops
    r480 = compute_report("full", 21, "s", (480, 640))
    assert r480.gflops == pytest.approx(full.gflops * 0.75, rel=0.02)


def test_simam_is_the_same_with_and_without_autograd():
    torch.manual_seed(1)
    x = torch.randn(2, 4, 6, 5, requires_grad=True)
    with_grad = SimAM()(x)
    with torch.no_grad():
        no_grad = SimAM()(x)
    assert torch.equal(with_grad, no_grad)
    with_grad.sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_simam_matches_its_formula():
    torch.manual_seed(1)
    x = torch.randn(2, 3, 5, 7)
    n = 5 * 7 - 1
    mu = x.mean(dim=(2, 3), keepdim=True)
    d = (x - mu) ** 2
    y = d / (4 * (d.sum(dim=(2, 3), keepdim=True) / n + 1e-4)) + 0.5
    torch.testing.assert_close(SimAM()(x), x * torch.sigmoid(y))


def test_edge_gate_is_a_spatial_gate():
    torch.manual_seed(2)
    g = EdgeGate(8, 32)
    x = torch.randn(1, 8, 6, 6)
    att = {"p2": torch.randn(1, 32, 12, 12), "p3": torch.randn(1, 32, 6, 6)}
    expected = g.feat_proj(x) * (1 + torch.sigmoid(g.edge_conv(att["p3"])))
    torch.testing.assert_close(g(x, att), expected)
    assert count_params(g) == 8 * 8 + 8 + 289


def test_unknown_names_are_user_errors():
    with pytest.raises(LabglassError, match="unknown model 'ful'"):
        build_model("ful", 21)
    with pytest.raises(LabglassError, match="size"):
        build_model("full", 21, "xl")
