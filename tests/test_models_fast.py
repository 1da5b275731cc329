"""``full-fast``: the CPU-cheap edge-aware configuration builds, trains and supervises its edges."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from labglass_is.io.coco import read_coco
from labglass_is.models.configs import CONFIGS
from labglass_is.models.data import SegDataset, collate
from labglass_is.models.edge import EdgeBranchFast
from labglass_is.models.flops import compute_report, count_params
from labglass_is.models.loss import LossWeights, SegLoss, dice_loss
from labglass_is.models.model import build_model
from labglass_is.models.toy import make_toy_dataset
from labglass_is.models.train import TrainConfig, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    return make_toy_dataset(tmp_path_factory.mktemp("toy"), n_images=4, size=(96, 96), seed=0)


def _toy_batch(toy: Path) -> dict:
    ds = SegDataset(read_coco(toy), toy.parent, 64, None, "contour", 0)
    return collate([ds[i] for i in range(len(ds))])


def _grad_norm(module: torch.nn.Module) -> float:
    return float(sum(p.grad.abs().sum() for p in module.parameters() if p.grad is not None))


def test_full_fast_is_full_without_the_p2_level_and_with_the_fast_branch():
    cfg = CONFIGS["full-fast"]
    assert cfg.simam and not cfg.p2_neck and cfg.edge == "fast"
    with torch.device("meta"):
        m = build_model("full-fast", 21, "s")
    assert isinstance(m.edge, EdgeBranchFast)
    assert set(m.gates) == {"p3", "p4", "p5"}
    # This project's figures (docs/model.md), not reference counts.
    assert count_params(m) == 7_827_198
    assert count_params(m.edge) == 19_649


def test_flops_stay_within_135_percent_of_the_baseline():
    base = compute_report("baseline", 21, "s", (480, 640))
    fast = compute_report("full-fast", 21, "s", (480, 640))
    full = compute_report("full", 21, "s", (480, 640))
    assert fast.gflops <= 1.35 * base.gflops
    assert fast.gflops / base.gflops == pytest.approx(1.032, abs=0.005)
    assert fast.edge_gflops < 0.01 * full.edge_gflops


def test_edge_loss_reaches_the_edge_branch_and_the_gates_couple_it_to_detection(toy):
    torch.manual_seed(0)
    model = build_model("full-fast", 3, "n").train()
    b = _toy_batch(toy)
    assert b["edges"].sum() > 0
    out = model(b["images"])
    assert out[2] is not None and out[2].shape[2:] == b["edges"].shape[1:]

    # The Dice term alone trains every part of the branch that the edge map depends on.
    dice_loss(out[2], b["edges"]).backward(retain_graph=True)
    e = model.edge
    for part in (e.head, e.reduce4, e.reduce8, e.local_ctx, e.global_ctx, e.refine8):
        assert _grad_norm(part) > 0, part
    assert _grad_norm(model.head) == 0

    # Without the edge term, the detection loss still reaches the branch through the gates.
    model.zero_grad()
    det_only, items = SegLoss(model, LossWeights(edge=0.0))(
        out, b["targets"], b["masks"], b["edges"]
    )
    det_only.backward(retain_graph=True)
    assert items["edge"] == 0.0
    assert _grad_norm(e.att) > 0 and _grad_norm(e.reduce4) > 0
    assert _grad_norm(e.head) == 0

    _, items = SegLoss(model, LossWeights(edge=2.0))(out, b["targets"], b["masks"], b["edges"])
    assert items["edge"] > 0


def test_full_fast_trains_a_step_with_its_edge_term(toy, tmp_path):
    run = train(
        TrainConfig(
            data=str(toy),
            images=str(toy.parent),
            model="full-fast",
            size="n",
            epochs=1,
            batch=4,
            imgsz=64,
            edge_label="contour",
            warmup_min_iters=1,
            out=str(tmp_path / "run"),
        )
    )
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stop_reason"] == "completed" and summary["epochs_completed"] == 1
    with open(run / "results.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert int(row["steps"]) == 1
    assert 0 < float(row["train_edge"]) < float(row["train_total"])
    ckpt = torch.load(run / "last.pt", weights_only=True)
    assert ckpt["train_config"]["model"] == "full-fast"
    assert any(k.startswith("edge.reduce4") for k in ckpt["model"])
