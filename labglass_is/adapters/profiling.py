"""Parameter and FLOP counting for torch modules (docs/metrics.md, Speed): ``sum(p.numel())``
and torch's flop counter at a stated input size."""

from __future__ import annotations

from typing import Any


def count_params(module: Any) -> int:
    """Total parameter count, ``sum(p.numel())`` — not a file size."""
    return int(sum(p.numel() for p in module.parameters()))


def count_flops_g(module: Any, height: int, width: int, *, channels: int = 3) -> float | None:
    """GFLOPs of one forward pass at batch 1 and ``(height, width)``, by torch's FlopCounterMode.

    torch counts a multiply-add as 2 FLOPs (the convention of the paper's GFLOPs columns).
    Returns None when the module cannot be traced that way, rather than a wrong number.
    """
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    try:
        p = next(module.parameters())
        x = torch.zeros(1, channels, height, width, dtype=p.dtype, device=p.device)
    except StopIteration:
        x = torch.zeros(1, channels, height, width)
    was_training = module.training
    module.eval()
    try:
        with torch.inference_mode(), FlopCounterMode(display=False) as counter:
            module(x)
        return counter.get_total_flops() / 1e9
    except Exception:  # noqa: BLE001 — an unsupported op gives "unknown", never a crash
        return None
    finally:
        module.train(was_training)
