"""The GPU track's plumbing, checked where no GPU is: the CPU track's rows keep matching, the
device reaches every trainer and scorer, and CUDA-only settings are refused on the CPU."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from labglass_is.adapters.base import half_precision
from labglass_is.bench.campaign import CampaignBudget
from labglass_is.errors import LabglassError

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "leaderboard" / "track_v1"
NO_CUDA = pytest.mark.skipif(
    importlib.util.find_spec("torch") is not None and __import__("torch").cuda.is_available(),
    reason="checks the refusal on a machine without CUDA",
)


def _stored_training() -> dict:
    rec = json.loads((BOARD / "results" / "edge-yolo-full-lite-n.json").read_text("utf-8"))
    return rec["training"]


def test_the_cpu_budget_still_matches_the_rows_already_trained():
    # a changed key or line would retrain (an hour a row) or rescore every stored row
    stored = _stored_training()
    assert CampaignBudget().key() == stored["campaign"]
    assert CampaignBudget().line() == stored["budget"]
    assert CampaignBudget().score_settings() == {}


def test_the_gpu_budget_says_where_it_ran_and_what_it_scores_with():
    b = dataclasses.replace(CampaignBudget(), device="cuda", half=True, imgsz=640)
    key = b.key()
    assert key["device"] == "cuda" and key["half"] is True
    assert key != CampaignBudget().key()
    assert "on cuda" in b.line() and b.line().endswith("; fp16 inference")
    assert b.score_settings() == {"device": "cuda", "half": True}
    fp32 = dataclasses.replace(b, half=False)
    assert fp32.score_settings() == {"device": "cuda"} and "half" not in fp32.key()


@pytest.mark.parametrize(
    "kw, words",
    [({"half": True}, "needs a CUDA device"), ({"device": "tpu"}, "cpu or cuda")],
)
def test_budgets_that_cannot_run_are_refused(kw, words):
    with pytest.raises(LabglassError, match=words):
        CampaignBudget(**kw)


def test_half_precision_is_refused_on_the_cpu_and_free_when_off():
    with pytest.raises(LabglassError, match="half=true needs a CUDA device.*'cpu'"):
        half_precision({"half": True, "device": "cpu"}, source="cfg.yaml")
    with half_precision({"half": False, "device": "cpu"}, source="cfg.yaml"):
        pass


def test_the_framework_adapters_refuse_half_on_the_cpu_before_reading_weights(tmp_path):
    pytest.importorskip("torchvision")
    from labglass_is.adapters.maskrcnn import TorchvisionMaskRCNNAdapter
    from labglass_is.adapters.mmdet_adapter import MMDetAdapter

    missing = tmp_path / "not_there.pth"
    for cls in (TorchvisionMaskRCNNAdapter, MMDetAdapter):
        with pytest.raises(LabglassError, match="half=true needs a CUDA device"):
            cls(missing, settings={"half": True})


@NO_CUDA
def test_framework_training_on_cuda_without_one_is_refused(tmp_path):
    from labglass_is.bench.framework_train import train_framework

    (tmp_path / "images").mkdir()
    with pytest.raises(LabglassError, match="no CUDA device"):
        train_framework(
            "maskrcnn", tmp_path / "train.json", tmp_path / "images", tmp_path, device="cuda"
        )


@NO_CUDA
def test_the_campaign_on_cuda_without_one_exits_with_one_line_and_writes_nothing(tmp_path):
    board, work = tmp_path / "board", tmp_path / "work"
    cmd = [sys.executable, str(ROOT / "leaderboard" / "campaign.py"), "--device", "cuda",
           "--half", "--track", "mini", "--board", str(board), "--work", str(work)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "campaign: error: device 'cuda' asked for, but torch sees no CUDA device"
    ]
    assert not board.exists() and not work.exists()


@NO_CUDA
def test_the_gpu_script_stops_at_once_without_a_gpu(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        ["bash", str(ROOT / "leaderboard" / "gpu" / "run.sh")],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "OUT": str(out)},
    )
    assert proc.returncode == 1
    assert "torch sees no CUDA device" in proc.stderr
    assert list(out.iterdir()) == []  # no log, no board: nothing that looks like a result


def test_ultralytics_results_read_without_polars_as_polars_reads_them(tmp_path):
    pl = pytest.importorskip("polars")
    from labglass_is.bench.ultralytics_train import _results_without_polars

    csv_path = tmp_path / "results.csv"
    csv_path.write_text(
        "epoch,time,train/box_loss,lr/pg0\n1,12.5,2.25,0.001\n2,25.0,1.75,0.0009\n",
        encoding="utf-8",
    )
    trainer = SimpleNamespace(csv=csv_path)
    _results_without_polars(trainer)
    ours = trainer.read_results_csv()
    theirs = pl.read_csv(csv_path.read_bytes(), infer_schema_length=None).to_dict(as_series=False)
    assert ours == theirs
    csv_path.unlink()
    assert trainer.read_results_csv() == {}  # as Ultralytics' own: a missing file is no error


def test_every_row_adapter_takes_the_gpu_track_settings():
    from labglass_is.adapters import (
        edge_yolo,
        maskrcnn,
        mmdet_adapter,
        ultralytics_seg,
        yolo_fastsam,
    )
    from labglass_is.bench.campaign import ROWS

    defaults = {
        "edge-yolo": edge_yolo.DEFAULTS,
        "ultralytics": ultralytics_seg.DEFAULTS,
        "yolo-fastsam": yolo_fastsam.DEFAULTS,
        "solo": mmdet_adapter.DEFAULTS,  # the MMDetection adapters share these
        "yolact": mmdet_adapter.DEFAULTS,
        "pointrend": mmdet_adapter.DEFAULTS,
        "maskrcnn": maskrcnn.DEFAULTS,
    }
    assert {r.adapter for r in ROWS} <= set(defaults)
    wanted = dataclasses.replace(CampaignBudget(), device="cuda", half=True).score_settings()
    for name, d in defaults.items():
        assert set(wanted) <= set(d), name
