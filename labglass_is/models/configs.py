"""Named model configurations as plain data (the rows of the paper's Table II, plus ours).

A configuration says which of the paper's components are on; the size (n/s/m) says YOLOv5's
width and depth multiples. ``build_model(name, nc, size)`` in :mod:`.model` turns both into a
network. The names are the CLI's ``--model`` values.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from ..errors import LabglassError

EdgeKind = Literal["reference", "lite", "fast"]


@dataclass(frozen=True)
class ModelConfig:
    """Which components are on. ``edge`` implies the edge-guided gates (the authors' BAM)."""

    name: str
    simam: bool = False
    p2_neck: bool = False
    edge: EdgeKind | None = None
    description: str = ""
    reference_params_nc21_s: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SizeConfig:
    name: str
    depth: float
    width: float


SIZES: dict[str, SizeConfig] = {
    "n": SizeConfig("n", 0.33, 0.25),
    "s": SizeConfig("s", 0.33, 0.50),
    "m": SizeConfig("m", 0.67, 0.75),
}

CONFIGS: dict[str, ModelConfig] = {
    c.name: c
    for c in (
        ModelConfig(
            "baseline",
            description="YOLOv5-Seg (Table II 'Baseline')",
            reference_params_nc21_s=7_462_154,
        ),
        ModelConfig(
            "simam",
            simam=True,
            description="YOLOv5-Seg + SimAM after every C3 (Table II '+SimAM')",
            reference_params_nc21_s=7_462_154,
        ),
        ModelConfig(
            "p2",
            p2_neck=True,
            description="YOLOv5-Seg + P2 top-down/bottom-up neck levels (Table II '+P2')",
            reference_params_nc21_s=7_604_874,
        ),
        ModelConfig(
            "p2-edge",
            p2_neck=True,
            edge="reference",
            description="P2 neck + edge branch + edge-guided gates, no SimAM ('+P2+Edge')",
            reference_params_nc21_s=8_775_055,
        ),
        ModelConfig(
            "full",
            simam=True,
            p2_neck=True,
            edge="reference",
            description="the paper's model ('Ours'; the authors' yolov5s-seg_edge_p2.yaml)",
            reference_params_nc21_s=8_775_055,
        ),
        ModelConfig(
            "full-lite",
            simam=True,
            p2_neck=True,
            edge="lite",
            description="'full' with this project's cheaper edge branch (ASPP at stride 8)",
        ),
        ModelConfig(
            "full-fast",
            simam=True,
            edge="fast",
            description="SimAM + this project's CPU-cheap edge branch (stride 4/8, 32 ch, pooled "
            "context) gating P3-P5; no P2 neck level",
        ),
        ModelConfig(
            "edge-v3",
            simam=True,
            edge="reference",
            description="the authors' default training cfg (yolov5s_edge_v3.yaml: no P2 neck; "
            "their file is n-sized)",
        ),
    )
}


def get_config(name: str) -> ModelConfig:
    """The configuration called ``name``; a LabglassError lists the valid names otherwise."""
    try:
        return CONFIGS[name]
    except KeyError:
        raise LabglassError(
            f"unknown model {name!r}; choose one of {', '.join(CONFIGS)}", record="--model"
        ) from None


def get_size(name: str) -> SizeConfig:
    try:
        return SIZES[name]
    except KeyError:
        raise LabglassError(
            f"unknown model size {name!r}; choose one of {', '.join(SIZES)}", record="--size"
        ) from None
