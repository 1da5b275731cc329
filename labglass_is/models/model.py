"""The edge-aware YOLOv5-Seg network, assembled from a :class:`ModelConfig` and a size.

Layer numbers in comments refer to the authors' yaml (docs/authors_code.md §1.2) so the two can be
read side by side. Without ``p2_neck`` the neck is stock YOLOv5-Seg (yolov5s-seg.yaml); with it, an
extra top-down level reaches stride 4 and an extra bottom-up step comes back; detection always stays
on strides 8/16/32 and the protos always come from the stride-8 head input.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .attention import EdgeGate
from .configs import ModelConfig, SizeConfig, get_config, get_size
from .edge import EdgeBranch, EdgeBranchFast, EdgeBranchLite
from .head import Segment
from .layers import C3, SPPF, Conv, scale_depth, scale_width

ModelOutput = tuple[list[torch.Tensor], torch.Tensor, torch.Tensor | None]


def _up(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2.0, mode="nearest")


class EdgeYOLO(nn.Module):
    """YOLOv5-Seg with the paper's optional SimAM, P2 neck, edge branch and edge-guided gates.

    ``forward(x)`` returns ``(raw, proto, edge_logits)``: raw level outputs (see
    :class:`Segment`), the (B, 32, H/4, W/4) prototypes, and the (B, 1, H/4, W/4) edge logits
    (None when the model has no edge branch or when not requested; by default they are computed
    only in training mode, since the edge head is training-only).
    """

    def __init__(self, config: ModelConfig, nc: int, size: SizeConfig) -> None:
        super().__init__()
        if nc < 1:
            raise ValueError("nc must be >= 1")
        self.config = config
        self.size = size
        self.nc = nc

        def c(ch: int) -> int:
            return scale_width(ch, size.width)

        def n(k: int) -> int:
            return scale_depth(k, size.depth)

        sim = config.simam
        # Backbone (layers 0-9). The stride-2 convs 1/3/5/7 are the edge branch's inputs.
        self.b0 = Conv(3, c(64), 6, 2, 2)
        self.b1 = Conv(c(64), c(128), 3, 2)
        self.b2 = C3(c(128), c(128), n(3), simam=sim)
        self.b3 = Conv(c(128), c(256), 3, 2)
        self.b4 = C3(c(256), c(256), n(6), simam=sim)
        self.b5 = Conv(c(256), c(512), 3, 2)
        self.b6 = C3(c(512), c(512), n(9), simam=sim)
        self.b7 = Conv(c(512), c(1024), 3, 2)
        self.b8 = C3(c(1024), c(1024), n(3), simam=sim)
        self.b9 = SPPF(c(1024), c(1024), 5)

        self.edge: nn.Module | None = None
        self.gates = nn.ModuleDict()
        if config.edge is not None:
            in_chs = [c(128), c(256), c(512), c(1024)]
            branch = {"reference": EdgeBranch, "lite": EdgeBranchLite, "fast": EdgeBranchFast}
            self.edge = branch[config.edge](in_chs)
            att = self.edge.att_ch
            self.gates["p5"] = EdgeGate(c(1024), att)  # layer 11, on the SPPF output
            self.gates["p4"] = EdgeGate(c(512), att)  # layer 14, on backbone layer 6
            self.gates["p3"] = EdgeGate(c(256), att)  # layer 19, on backbone layer 4
            if config.p2_neck:
                self.gates["p2"] = EdgeGate(c(128), att)  # layer 24, on backbone layer 2

        # Top-down path.
        self.lat5 = Conv(c(1024), c(512), 1)  # 12
        self.td4 = C3(c(1024), c(512), n(3), shortcut=False, simam=sim)  # 16
        self.lat4 = Conv(c(512), c(256), 1)  # 17
        self.td3 = C3(c(512), c(256), n(3), shortcut=False, simam=sim)  # 21
        if config.p2_neck:
            self.lat3 = Conv(c(256), c(128), 1)  # 22
            self.td2 = C3(c(256), c(128), n(3), shortcut=False, simam=sim)  # 26
            self.down2 = Conv(c(128), c(128), 3, 2)  # 27
            self.bu3 = C3(c(256), c(256), n(3), shortcut=False, simam=sim)  # 29
        # Bottom-up path to P4/P5.
        self.down3 = Conv(c(256), c(256), 3, 2)  # 30
        self.bu4 = C3(c(512), c(512), n(3), shortcut=False, simam=sim)  # 32
        self.down4 = Conv(c(512), c(512), 3, 2)  # 33
        self.bu5 = C3(c(1024), c(1024), n(3), shortcut=False, simam=sim)  # 35
        self.head = Segment(nc, (c(256), c(512), c(1024)), nm=32, npr=c(256))
        self.head.init_biases(640)

    @property
    def stride(self) -> int:
        """The largest stride; inputs must be a multiple of it."""
        return 32

    def _gate(self, key: str, x: torch.Tensor, attention: dict[str, torch.Tensor] | None):
        if attention is None or key not in self.gates:
            return x
        return self.gates[key](x, attention)

    def forward(self, x: torch.Tensor, return_edge: bool | None = None) -> ModelOutput:
        want_edge = self.training if return_edge is None else return_edge
        p2 = self.b1(self.b0(x))
        x2 = self.b2(p2)
        p3 = self.b3(x2)
        x4 = self.b4(p3)
        p4 = self.b5(x4)
        x6 = self.b6(p4)
        p5 = self.b7(x6)
        x9 = self.b9(self.b8(p5))

        attention = None
        edge_logits = None
        if self.edge is not None:
            eo = self.edge([p2, p3, p4, p5], with_edge=want_edge)
            attention, edge_logits = eo.attention, eo.edge_logits

        l5 = self.lat5(self._gate("p5", x9, attention))
        t4 = self.td4(torch.cat((self._gate("p4", x6, attention), _up(l5)), 1))
        l4 = self.lat4(t4)
        t3 = self.td3(torch.cat((self._gate("p3", x4, attention), _up(l4)), 1))
        if self.config.p2_neck:
            l3 = self.lat3(t3)
            t2 = self.td2(torch.cat((self._gate("p2", x2, attention), _up(l3)), 1))
            out3 = self.bu3(torch.cat((self.down2(t2), l3), 1))
        else:
            out3 = t3
        out4 = self.bu4(torch.cat((self.down3(out3), l4), 1))
        out5 = self.bu5(torch.cat((self.down4(out4), l5), 1))
        raw, proto = self.head([out3, out4, out5])
        return raw, proto, edge_logits

    def describe(self) -> dict[str, Any]:
        """What a checkpoint needs to rebuild this network."""
        return {"model": self.config.name, "nc": self.nc, "size": self.size.name}


def build_model(name: str, nc: int, size: str = "s") -> EdgeYOLO:
    """Build the named configuration (``baseline``, ``simam``, ``p2``, ``p2-edge``, ``full``,
    ``full-lite``, ``full-fast``, ``edge-v3``) for ``nc`` classes at size ``n``/``s``/``m``."""
    return EdgeYOLO(get_config(name), nc, get_size(size))
