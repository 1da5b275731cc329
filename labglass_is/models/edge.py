"""The edge branch: multi-scale fusion, ASPP-lite, separable refinement, edge head, attention.

``EdgeBranch`` is the authors' module (docs/authors_code.md §1.3): inputs are the stride-2 convs
feeding each C3 (strides 4/8/16/32), reduced to 64 channels with ReLU (not SiLU), fused at stride 4,
ASPP with dilations 1/3/5 plus image pooling at stride 4, two separable convs, a 1x1 edge head with
sigmoid, and 32-channel attention features for p2..p5.

``EdgeBranchLite`` is this project's redesign (config ``full-lite``): the ASPP, which costs about
half of the whole full model, runs at stride 8 and is upsampled; the stride-4 reduced feature is
concatenated back in before the refinement so that the edge map keeps stride-4 detail. Its
attention features and output contract are identical, so it is a drop-in replacement.

``EdgeBranchFast`` (config ``full-fast``) is sized for CPU latency: stride-4/8 inputs only at 32
channels, pooled context instead of dilated convs, only 1x1 and element-wise work at stride 4, and
attention features for p3..p5 pooled from the edge-supervised feature.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .layers import bn


def conv_bn_relu(c1: int, c2: int, k: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c1, c2, k, padding=k // 2, bias=False), bn(c2), nn.ReLU(True))


class SepConv(nn.Module):
    """Depthwise 3x3 -> pointwise 1x1 -> BN -> ReLU, no biases."""

    def __init__(self, c1: int, c2: int) -> None:
        super().__init__()
        self.dw = nn.Conv2d(c1, c1, 3, padding=1, groups=c1, bias=False)
        self.pw = nn.Conv2d(c1, c2, 1, bias=False)
        self.bn = bn(c2)
        self.act = nn.ReLU(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.pw(self.dw(x))))


class ASPPLite(nn.Module):
    """Four branches (1x1, 3x3 d3, 3x3 d5, image pooling), concat, BN-ReLU, 1x1 projection.

    As in the reference the branches have neither bias nor their own BN; one BN over the concat.
    """

    def __init__(self, c1: int, c2: int, dilations: tuple[int, int] = (3, 5)) -> None:
        super().__init__()
        self.b0 = nn.Conv2d(c1, c2, 1, bias=False)
        self.b1 = nn.Conv2d(c1, c2, 3, padding=dilations[0], dilation=dilations[0], bias=False)
        self.b2 = nn.Conv2d(c1, c2, 3, padding=dilations[1], dilation=dilations[1], bias=False)
        self.pool_conv = nn.Conv2d(c1, c2, 1, bias=False)
        self.bn = bn(4 * c2)
        self.act = nn.ReLU(True)
        self.project = conv_bn_relu(4 * c2, c2, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pool_conv(F.adaptive_avg_pool2d(x, 1))
        pooled = F.interpolate(pooled, size=x.shape[2:], mode="bilinear", align_corners=False)
        y = torch.cat((self.b0(x), self.b1(x), self.b2(x), pooled), dim=1)
        return self.project(self.act(self.bn(y)))


def _resize(x: torch.Tensor, size: tuple[int, int] | torch.Size) -> torch.Tensor:
    if tuple(x.shape[2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _kaiming_init(module: nn.Module) -> None:
    """The reference's edge-branch init: kaiming (fan_out, ReLU) convs, unit BN, zero biases."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


class EdgeOutput:
    """What the edge branch hands on: the edge logits (None at inference) and attention maps."""

    __slots__ = ("edge_logits", "attention")

    def __init__(self, edge_logits: torch.Tensor | None, attention: dict[str, torch.Tensor]):
        self.edge_logits = edge_logits
        self.attention = attention


class _EdgeBase(nn.Module):
    def __init__(self, in_chs: list[int], mid_ch: int = 64) -> None:
        super().__init__()
        if len(in_chs) != 4:
            raise ValueError("the edge branch takes four inputs (strides 4, 8, 16, 32)")
        self.att_ch = max(16, mid_ch // 2)
        self.reduce = nn.ModuleList(conv_bn_relu(c, mid_ch, 1) for c in in_chs)
        self.dropout = nn.Dropout2d(p=0.05)
        self.head = nn.Conv2d(mid_ch, 1, 1, bias=True)
        self.att = nn.ModuleList(conv_bn_relu(mid_ch, self.att_ch, 1) for _ in range(4))

    def _init_weights(self) -> None:
        _kaiming_init(self)

    def _refined(self, r: list[torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, feats: list[torch.Tensor], with_edge: bool = True) -> EdgeOutput:
        """``feats``: the four stride-2 conv outputs; ``with_edge=False`` skips the edge head."""
        r = [red(f) for red, f in zip(self.reduce, feats)]
        fe = self._refined(r)
        # Attention for p2 comes from the refined edge feature, p3..p5 from the reduced raw
        # features (as in the reference; only the stride-4 gate sees edge-supervised features).
        attention = {
            "p2": self.att[0](fe),
            "p3": self.att[1](r[1]),
            "p4": self.att[2](r[2]),
            "p5": self.att[3](r[3]),
        }
        logits = self.head(fe) if with_edge else None
        return EdgeOutput(logits, attention)


class EdgeBranch(_EdgeBase):
    """The authors' edge branch (819,905 parameters for inputs [64,128,256,512])."""

    def __init__(self, in_chs: list[int], mid_ch: int = 64) -> None:
        super().__init__(in_chs, mid_ch)
        self.aspp = ASPPLite(4 * mid_ch, 2 * mid_ch)
        self.refine = nn.Sequential(SepConv(2 * mid_ch, 2 * mid_ch), SepConv(2 * mid_ch, mid_ch))
        self._init_weights()

    def _refined(self, r: list[torch.Tensor]) -> torch.Tensor:
        size = r[0].shape[2:]
        fused = torch.cat([r[0]] + [_resize(x, size) for x in r[1:]], dim=1)
        return self.refine(self.aspp(self.dropout(fused)))


class EdgeBranchLite(_EdgeBase):
    """ASPP at stride 8 (a quarter of the pixels), upsampled, then fused with the stride-4 input.

    The refinement's first separable conv takes 128 + 64 channels (ASPP output plus the reduced
    stride-4 feature), so fine boundary detail reaches F_e without the stride-4 ASPP.
    """

    def __init__(self, in_chs: list[int], mid_ch: int = 64) -> None:
        super().__init__(in_chs, mid_ch)
        self.aspp = ASPPLite(4 * mid_ch, 2 * mid_ch)
        self.refine = nn.Sequential(SepConv(3 * mid_ch, 2 * mid_ch), SepConv(2 * mid_ch, mid_ch))
        self._init_weights()

    def _refined(self, r: list[torch.Tensor]) -> torch.Tensor:
        size8 = r[1].shape[2:]
        # Average pooling (not striding) so the stride-4 feature is not aliased on the way down.
        r2_down = _resize(F.avg_pool2d(r[0], 2, ceil_mode=True), size8)
        fused = torch.cat([r2_down, r[1], _resize(r[2], size8), _resize(r[3], size8)], dim=1)
        ctx = _resize(self.aspp(self.dropout(fused)), r[0].shape[2:])
        return self.refine(torch.cat((ctx, r[0]), dim=1))


class EdgeBranchFast(nn.Module):
    """An edge branch sized for CPU latency (config ``full-fast``), with the same output contract.

    Only the stride-4 and stride-8 inputs are used, each reduced to ``mid_ch`` (32) channels by a
    1x1 conv. Context comes from pooling instead of dilated convs: a 3x3 conv on the stride-8
    feature average-pooled to stride 32, upsampled back, plus a 1x1 conv on its global mean (the
    ASPP's image pooling). Features are merged by addition, not concatenation. A separable conv
    refines the stride-8 sum; upsampled to stride 4 and added to the reduced stride-4 feature, it
    gives F_e = ReLU(BN(1x1(P2)) + up(F_8)), which feeds the 1x1 edge head. Stride 4 thus holds
    only 1x1 and element-wise work. The attention features for p3..p5 are F_e average-pooled to
    each stride and projected by a 1x1 conv-BN-ReLU, so every gate reads the edge-supervised
    feature.
    """

    def __init__(self, in_chs: list[int], mid_ch: int = 32) -> None:
        super().__init__()
        if len(in_chs) != 4:
            raise ValueError("the edge branch takes four inputs (strides 4, 8, 16, 32)")
        self.att_ch = max(16, mid_ch // 2)
        # The stride-4 reduction has no ReLU of its own: the one after the sum with the
        # upsampled context saves a full pass over the largest map.
        self.reduce4 = nn.Sequential(nn.Conv2d(in_chs[0], mid_ch, 1, bias=False), bn(mid_ch))
        self.reduce8 = conv_bn_relu(in_chs[1], mid_ch, 1)
        self.local_ctx = conv_bn_relu(mid_ch, mid_ch, 3)
        # No BN on a 1x1 map: batch-1 training would have one value per channel to normalise.
        self.global_ctx = nn.Conv2d(mid_ch, mid_ch, 1, bias=True)
        self.refine8 = SepConv(mid_ch, mid_ch)
        self.head = nn.Conv2d(mid_ch, 1, 1, bias=True)
        self.att = nn.ModuleList(conv_bn_relu(mid_ch, self.att_ch, 1) for _ in range(3))
        _kaiming_init(self)

    def forward(self, feats: list[torch.Tensor], with_edge: bool = True) -> EdgeOutput:
        """``feats``: the four stride-2 conv outputs (only the first two are read)."""
        r8 = self.reduce8(feats[1])
        # Input sizes are multiples of 32, so the stride-8 map divides by 4 exactly and fixed
        # scale factors (no size read from a tensor) keep the ONNX graph free of shape ops.
        local = self.local_ctx(F.avg_pool2d(r8, 4))
        ctx = r8 + F.interpolate(local, scale_factor=4.0, mode="bilinear", align_corners=False)
        ctx = ctx + self.global_ctx(r8.mean(dim=(2, 3), keepdim=True))
        f8 = self.refine8(ctx)
        up = F.interpolate(f8, scale_factor=2.0, mode="bilinear", align_corners=False)
        fe = F.relu(self.reduce4(feats[0]) + up, inplace=True)
        # Average, not max, pooling: on CPU, max_pool2d (which also computes indices) takes
        # about twice as long on this map, and averaging does not alias.
        m3 = F.avg_pool2d(fe, 2)
        m4 = F.avg_pool2d(m3, 2)
        m5 = F.avg_pool2d(m4, 2)
        attention = {"p3": self.att[0](m3), "p4": self.att[1](m4), "p5": self.att[2](m5)}
        logits = self.head(fe) if with_edge else None
        return EdgeOutput(logits, attention)
