"""`bench ablation` plumbing: equal budget per config, one record per config, the table."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from labglass_is.bench.ablation import AblationConfig, run_ablation
from labglass_is.bench.records import read_record
from labglass_is.bench.tiny import make_tiny_split
from labglass_is.errors import LabglassError
from labglass_is.taxonomy import default_taxonomy

torch.set_num_threads(1)


@pytest.fixture
def data(tmp_path):
    gt, _ = make_tiny_split(tmp_path, n_images=2, seed=5)
    shutil.copyfile(gt, tmp_path / "train.json")
    shutil.copyfile(gt, tmp_path / "test.json")
    return tmp_path


def test_ablation_table_from_injected_training(data, tmp_path):
    from labglass_is.models.checkpoint import export_weights
    from labglass_is.models.model import build_model

    seen = []

    def fake_train(cfg, model, seed):  # stands in for labglass train: same call, no steps
        seen.append((model, seed, cfg.epochs, cfg.imgsz, cfg.batch))
        torch.manual_seed(seed)
        p = tmp_path / f"{model}-{seed}.pt"
        export_weights(p, build_model(model, 21, cfg.size), default_taxonomy())
        return p

    cfg = AblationConfig(
        data=data,
        out=tmp_path / "lb",
        configs=["baseline", "full"],
        epochs=2,
        imgsz=128,
        batch=2,
        seeds=[0, 1],
        repeats=2,
        warmup=0,
        runs_dir=tmp_path / "runs",
    )
    table = run_ablation(cfg, train_fn=fake_train)
    assert seen == [
        ("baseline", 0, 2, 128, 2),
        ("baseline", 1, 2, 128, 2),
        ("full", 0, 2, 128, 2),
        ("full", 1, 2, 128, 2),
    ]
    rows = {r["config"]: r for r in table.rows}
    assert rows["full"]["params"] > rows["baseline"]["params"]
    assert rows["full"]["gflops"] > rows["baseline"]["gflops"]
    assert rows["full"]["n_seeds"] == 2
    md = table.path.read_text()
    assert "size n, 2 epochs, imgsz 128, batch 2" in md and "| baseline |" in md
    assert "not the paper's" in md and "after 2 epoch(s) on the CPU" in md
    assert "same wall clock" not in md  # equal epochs here: only the campaign's rows had a clock
    rec = read_record(tmp_path / "lb" / "results" / "edge-yolo-full-n-seed1.json")
    assert rec["training"]["seed"] == 1 and "2 epochs" in rec["training"]["budget"]
    assert (tmp_path / "lb" / "data" / "synthetic_test.json").is_file()


def test_ablation_refuses_unknown_configs(data):
    with pytest.raises(LabglassError, match="unknown configuration"):
        run_ablation(AblationConfig(data=data, configs=["full", "mask-rcnn"]))


def test_demo_benchmark_renders_both_tables(data, tmp_path):
    from labglass_is.bench.measured import run_demo_benchmark
    from labglass_is.models.checkpoint import export_weights
    from labglass_is.models.model import build_model

    w = tmp_path / "w.pt"
    export_weights(w, build_model("full-lite", 21, "n"), default_taxonomy())
    build = run_demo_benchmark(
        data / "test.json", data / "images", w, tmp_path / "board", imgsz=128, repeats=2, warmup=0
    )
    text = build.readme.read_text()
    assert build.n_measured == 1 and build.n_reported >= 1
    (rec,) = [p for p in (tmp_path / "board" / "results").glob("*.json")
              if not p.name.endswith(".predictions.json")]  # fmt: skip
    # untrained weights: a row with nothing at the score threshold is marked as measuring nothing
    nothing = json.loads(rec.read_text())["predictions"]["n_at_threshold"] == 0
    assert ("| demo ⁰ |" if nothing else "| demo |") in text and "reported in the paper" in text
