"""Parameter and FLOP counts, measured (not estimated from a table).

Parameters are ``sum(p.numel())`` over the module (docs/metrics.md, Speed). FLOPs come from
``torch.utils.flop_counter.FlopCounterMode`` on one batch-1 eval forward at the stated size;
the counter reports 2 FLOPs per multiply-add for convolutions and matmuls and does not count
element-wise ops, pooling or interpolation. Counting runs on the ``meta`` device, so it costs no
compute and needs no weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from .model import EdgeYOLO, build_model


def count_params(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


@dataclass(frozen=True)
class ComputeReport:
    """Measured size of one configuration at one input size (height, width)."""

    model: str
    size: str
    nc: int
    input_hw: tuple[int, int]
    params: int
    edge_params: int
    gflops: float
    edge_gflops: float
    gate_gflops: float

    def as_row(self) -> dict[str, object]:
        return {
            "model": self.model,
            "size": self.size,
            "nc": self.nc,
            "input": f"{self.input_hw[1]}x{self.input_hw[0]}",
            "params": self.params,
            "edge_params": self.edge_params,
            "gflops": round(self.gflops, 2),
            "edge_gflops": round(self.edge_gflops, 2),
            "gate_gflops": round(self.gate_gflops, 2),
        }


def _module_flops(counts: dict[str, dict], prefix: str) -> int:
    # FlopCounterMode keys nested modules as "Global", "EdgeYOLO.edge", "EdgeYOLO.edge.aspp"...
    # A container that is never called itself (the gates' ModuleDict) has no key of its own, so
    # its direct children are summed instead.
    if prefix in counts:
        return int(sum(counts[prefix].values()))
    depth = prefix.count(".") + 1
    return int(
        sum(
            sum(v.values())
            for k, v in counts.items()
            if k.startswith(prefix + ".") and k.count(".") == depth
        )
    )


def measure_flops(model: EdgeYOLO, input_hw: tuple[int, int]) -> tuple[int, dict[str, int]]:
    """Total FLOPs of one eval forward at (H, W), and FLOPs per top-level child module."""
    h, w = input_hw
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    counter = FlopCounterMode(display=False, depth=3)
    try:
        with counter, torch.no_grad():
            model(torch.zeros(1, 3, h, w, device=device))
    finally:
        model.train(was_training)
    counts = counter.get_flop_counts()
    root = type(model).__name__
    per_child = {
        name: _module_flops(counts, f"{root}.{name}") for name, _ in model.named_children()
    }
    return int(counter.get_total_flops()), per_child


def compute_report(
    name: str, nc: int = 21, size: str = "s", input_hw: tuple[int, int] = (640, 640)
) -> ComputeReport:
    """Build ``name`` on the meta device and measure its parameters and FLOPs at ``input_hw``."""
    with torch.device("meta"):
        model = build_model(name, nc, size)
    total, per_child = measure_flops(model, input_hw)
    return ComputeReport(
        model=name,
        size=size,
        nc=nc,
        input_hw=input_hw,
        params=count_params(model),
        edge_params=count_params(model.edge) if model.edge is not None else 0,
        gflops=total / 1e9,
        edge_gflops=per_child.get("edge", 0) / 1e9,
        gate_gflops=per_child.get("gates", 0) / 1e9,
    )
