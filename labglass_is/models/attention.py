"""The authors' "BAM": an edge-guided spatial gate, out = proj(X) * (1 + sigmoid(conv3x3(A))).

Not Park et al.'s Bottleneck Attention Module: there is no channel attention (docs/authors_code.md
§1.4). The attention map A is the edge branch's 32-channel feature at X's resolution (p2..p5,
searched in that order). Parameters: C*C + C (projection) + 9*32 + 1 (gate) = C^2 + C + 289.
"""

from __future__ import annotations

import torch
from torch import nn


class EdgeGate(nn.Module):
    """Spatial gate driven by the edge branch's attention features."""

    def __init__(self, channels: int, edge_channels: int = 32) -> None:
        super().__init__()
        self.edge_conv = nn.Conv2d(edge_channels, 1, 3, padding=1, bias=True)
        self.feat_proj = nn.Conv2d(channels, channels, 1, bias=True)

    @staticmethod
    def pick(x: torch.Tensor, attention: dict[str, torch.Tensor]) -> torch.Tensor:
        """The attention map whose spatial size equals ``x``'s (p2, p3, p4, p5 in that order)."""
        for key in ("p2", "p3", "p4", "p5"):
            a = attention.get(key)
            if a is not None and a.shape[2:] == x.shape[2:]:
                return a
        raise ValueError(f"no attention map matches feature size {tuple(x.shape[2:])}")

    def forward(self, x: torch.Tensor, attention: dict[str, torch.Tensor]) -> torch.Tensor:
        gate = torch.sigmoid(self.edge_conv(self.pick(x, attention)))
        return self.feat_proj(x) * (1.0 + gate)


# The authors' name, for readers coming from their code.
BAM = EdgeGate
