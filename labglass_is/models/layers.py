"""YOLOv5 building blocks: Conv (conv + BN + SiLU), Bottleneck, C3 (optionally + SimAM), SPPF.

Channel and repeat rules follow YOLOv5 (docs/authors_code.md §1.1); every BN uses
YOLOv5's eps=1e-3 / momentum=0.03 so that trained statistics behave like the reference.
"""

from __future__ import annotations

import math

import torch
from torch import nn

BN_EPS = 1e-3
BN_MOMENTUM = 0.03


def autopad(k: int, p: int | None = None, d: int = 1) -> int:
    """'Same' padding for an odd kernel ``k`` with dilation ``d``."""
    if p is not None:
        return p
    return (d * (k - 1) + 1) // 2


def make_divisible(x: float, divisor: int = 8) -> int:
    """Round channels up to a multiple of ``divisor`` (YOLOv5's width rule)."""
    return int(math.ceil(x / divisor) * divisor)


def scale_width(c: int, width: float) -> int:
    return make_divisible(c * width, 8)


def scale_depth(n: int, depth: float) -> int:
    return max(round(n * depth), 1) if n > 1 else n


def bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c, eps=BN_EPS, momentum=BN_MOMENTUM)


class Conv(nn.Module):
    """Conv2d (no bias) -> BatchNorm -> SiLU."""

    def __init__(self, c1: int, c2: int, k: int = 1, s: int = 1, p: int | None = None) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c1, c2, k, s, autopad(k, p), bias=False)
        self.bn = bn(c2)
        self.act = nn.SiLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class Bottleneck(nn.Module):
    """1x1 -> 3x3 with an optional residual (only when shapes match)."""

    def __init__(self, c1: int, c2: int, shortcut: bool = True, e: float = 1.0) -> None:
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c_, c2, 3)
        self.add = shortcut and c1 == c2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class SimAM(nn.Module):
    """Parameter-free energy attention (Yang et al. 2021), lambda 1e-4 as in the authors' code."""

    def __init__(self, lam: float = 1e-4) -> None:
        super().__init__()
        self.lam = lam

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[2] * x.shape[3] - 1
        d = (x - x.mean(dim=(2, 3), keepdim=True)).pow(2)
        # max(n, 1) keeps a 1x1 map (tiny inputs) finite instead of dividing by zero.
        denom = 4 * (d.sum(dim=(2, 3), keepdim=True) / max(n, 1) + self.lam)
        if torch.is_grad_enabled() and x.requires_grad:
            return x * torch.sigmoid(d / denom + 0.5)
        # Without autograd the same operations run in place on d: on CPU, allocating a fresh
        # full-size tensor for each step costs more than the arithmetic (about 1.7x overall).
        return d.div_(denom).add_(0.5).sigmoid_().mul_(x)


class C3(nn.Module):
    """CSP bottleneck with three convs; ``simam=True`` appends SimAM as the authors' C3 does."""

    def __init__(
        self, c1: int, c2: int, n: int = 1, shortcut: bool = True, simam: bool = False
    ) -> None:
        super().__init__()
        c_ = c2 // 2
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c1, c_, 1)
        self.cv3 = Conv(2 * c_, c2, 1)
        self.m = nn.Sequential(*(Bottleneck(c_, c_, shortcut, e=1.0) for _ in range(n)))
        self.attn: nn.Module = SimAM() if simam else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), dim=1))
        return self.attn(y)


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained max-pools of size k."""

    def __init__(self, c1: int, c2: int, k: int = 5) -> None:
        super().__init__()
        c_ = c1 // 2
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c_ * 4, c2, 1)
        self.pool = nn.MaxPool2d(kernel_size=k, stride=1, padding=k // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        y1 = self.pool(x)
        y2 = self.pool(y1)
        return self.cv2(torch.cat((x, y1, y2, self.pool(y2)), dim=1))
