"""The leaderboard campaign on the mini track: one budget for every row, resumable, curves kept."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from labglass_is.bench.campaign import (
    ROWS,
    CampaignBudget,
    read_curve,
    run_campaign,
    throughput_table,
)
from labglass_is.bench.runner import run_benchmark
from labglass_is.errors import LabglassError

TINY = CampaignBudget(track="mini", minutes=0.08, imgsz=64, batch=4, threads=1, val_scenes=2)


def _score_untimed(run):
    return run_benchmark(dataclasses.replace(run, timing=False, progress=False))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    board, work = root / "board", root / "work"
    rows = ["edge-yolo-baseline-n"]
    first = run_campaign(
        board, work, budget=TINY, rows=rows, score=_score_untimed, log=lambda s: None
    )
    return board, work, rows, first


def test_a_row_is_trained_under_the_budget_and_scored_with_its_curve(campaign):
    board, work, _, (res,) = campaign
    assert res.retrained and res.rescored
    rec = json.loads(res.record.read_text())
    t = rec["training"]
    assert t["campaign"] == TINY.key()  # the CPU track's key: no GPU fields
    assert "0.08 min wall-clock of training per model on 1 CPU thread" in t["budget"]
    assert "validation not counted" in t["budget"] and t["val_s"] is not None
    assert t["stop_reason"] in ("budget", "completed") and t["epochs_planned"] >= 1
    assert t["calibration"]["s_per_step"] > 0
    # the learning curve is scored on the campaign's validation scenes, never the test split
    assert t["curve"] and all("epoch" in r for r in t["curve"])
    assert "mAP50" in t["curve"][-1] or "BF" in t["curve"][-1]
    val = json.loads((work / "split_mini_val2" / "val.json").read_text())
    test = json.loads((work / "track_mini" / "test.json").read_text())
    assert not {i["file_name"] for i in val["images"]} & {i["file_name"] for i in test["images"]}
    assert rec["data"]["n_images"] == len(test["images"])
    assert "reported_in_paper.yaml` absent" not in (board / "README.md").read_text()
    assert (board / "README.md").is_file() and "edge-yolo-baseline-n" in (
        board / "README.md"
    ).read_text()
    assert t["core_s"] > 0 and t["steps"] >= 1
    assert t["load_1min"]["samples"] >= 1 and t["load_1min"]["max"] >= 0
    assert t["n_train"] == len(
        json.loads((work / "split_mini_val2" / "train.json").read_text())["images"]
    )
    row = throughput_table([rec]).splitlines()[2].split("|")
    assert row[1].strip() == "edge-yolo-baseline-n" and float(row[2]) > 0 and float(row[3]) > 0
    # a row with no prediction at the threshold is marked as measuring nothing, and only then
    nothing = rec["predictions"]["n_at_threshold"] == 0
    text = (board / "README.md").read_text()
    assert ("| edge-yolo-baseline-n ⁰ |" in text) is nothing
    assert ("This row measures nothing" in text) is nothing


def test_a_row_with_no_prediction_at_the_threshold_says_it_measures_nothing():
    from labglass_is.bench.leaderboard import _nothing_line

    rec = {"predictions": {"n": 497, "n_at_threshold": 0}, "evaluation": {"score_threshold": 0.25}}
    assert "none of its 497 predictions reaches the score threshold 0.25" in _nothing_line(rec)
    rec["predictions"]["n_at_threshold"] = 1
    assert _nothing_line(rec) == ""
    assert _nothing_line({"predictions": {}}) == ""  # older records: nothing claimed


def test_three_seeds_feed_table_ii_and_only_the_first_is_a_board_row(campaign):
    board, work, _, (res,) = campaign
    assert [p.name for p in res.seed_records] == [
        "edge-yolo-baseline-n-seed1.json",
        "edge-yolo-baseline-n-seed2.json",
    ]
    seeds = [json.loads(p.read_text())["training"]["campaign"]["seed"] for p in res.seed_records]
    assert seeds == [1, 2]
    assert sorted(p.name for p in (board / "results").glob("*.json")) == [
        "edge-yolo-baseline-n.json",
        "edge-yolo-baseline-n.predictions.json",
    ]
    table = json.loads((board / "ablation.json").read_text())
    (row,) = table["rows"]
    assert row["config"] == "baseline" and row["n_seeds"] == 3
    assert row["records"][1] == "seeds/edge-yolo-baseline-n-seed1.json"
    assert table["intervals"]["configs"]["baseline"]["n_seeds"] == 3
    md = (board / "ablation.md").read_text()
    assert "0.08 min wall-clock of training per model" in md and "| baseline |" in md
    # the budget names the seeds the table pools, and says the rows had equal time, not epochs
    (budget,) = [line for line in md.splitlines() if line.startswith("Budget")]
    assert "batch 4, seeds 0, 1, 2, from random initialisation" in budget
    assert "same wall clock, not the same number of epochs" in md and "tiny" not in md


def test_max_seeds_runs_only_the_first_seeds_and_keeps_the_others(campaign, tmp_path):
    board, work, rows, (first,) = campaign
    (board / "ablation.json").unlink()
    said: list[str] = []
    (one,) = run_campaign(
        board, work, budget=TINY, rows=rows, score=_score_untimed, log=said.append,
        max_seeds=1,
    )  # fmt: skip
    assert not one.retrained and one.seed_records == []
    assert all(p.is_file() for p in first.seed_records)  # seeds 1 and 2 stay on the board
    # Table II is written from every seed on the board under this budget, not only this run's
    assert any("Table II over seeds" in line for line in said)
    (row,) = json.loads((board / "ablation.json").read_text())["rows"]
    assert row["n_seeds"] == 3 and row["records"][2] == "seeds/edge-yolo-baseline-n-seed2.json"
    assert "| 3 |" in (board / "ablation.md").read_text()
    with pytest.raises(LabglassError, match="max_seeds"):
        run_campaign(tmp_path / "b", tmp_path / "w", budget=TINY, rows=rows, max_seeds=0)


def test_a_rerun_reuses_and_a_new_budget_retrains(campaign):
    board, work, rows, _ = campaign
    (again,) = run_campaign(
        board, work, budget=TINY, rows=rows, score=_score_untimed, log=lambda s: None
    )
    assert not again.retrained and not again.rescored
    other = dataclasses.replace(TINY, minutes=0.05)
    (new,) = run_campaign(
        board, work, budget=other, rows=rows, score=_score_untimed, log=lambda s: None
    )
    assert new.retrained and new.rescored
    assert json.loads(new.record.read_text())["training"]["campaign"]["minutes"] == 0.05


def test_rows_are_named_and_unknown_ones_refused(tmp_path):
    names = [r.name for r in ROWS]
    assert len(set(names)) == len(names)
    expected = {
        "edge-yolo",
        "ultralytics",
        "solo",
        "yolact",
        "pointrend",
        "maskrcnn",
        "yolo-fastsam",
    }
    assert {r.adapter for r in ROWS} == expected
    with pytest.raises(LabglassError, match="unknown campaign row"):
        run_campaign(tmp_path / "b", tmp_path / "w", budget=TINY, rows=["nope"])


def test_read_curve_strips_ultralytics_padding(tmp_path):
    p = tmp_path / "results.csv"
    p.write_text("                  epoch,         train/seg_loss,  note\n1,0.5,x\n2,0.25,y\n")
    assert read_curve(p) == [
        {"epoch": 1.0, "train/seg_loss": 0.5, "note": "x"},
        {"epoch": 2.0, "train/seg_loss": 0.25, "note": "y"},
    ]
    assert read_curve(tmp_path / "absent.csv") == []


def test_loss_curve_keeps_window_means_of_a_long_run():
    from labglass_is.bench.framework_train import loss_curve

    assert loss_curve([]) == []
    short = [(0.1 * i, float(i)) for i in range(1, 4)]
    assert [p["loss"] for p in loss_curve(short)] == [1.0, 2.0, 3.0]
    long = [(float(i), float(i % 10)) for i in range(1000)]
    curve = loss_curve(long, points=100)
    assert len(curve) == 100 and curve[-1]["iteration"] == 1000
    assert all(p["loss"] == 4.5 for p in curve)  # each window of 10 holds 0..9


def test_verify_checks_the_seed_records_too(campaign, run_cli):
    board = campaign[0]
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 0 and "all 3 records reproduce" in out, out
    seed2 = board / "seeds" / "edge-yolo-baseline-n-seed2.json"
    doc = json.loads(seed2.read_text())
    doc["headline"]["mAP50"] = 99.0
    seed2.write_text(json.dumps(doc))
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 1 and "FAIL  edge-yolo-baseline-n-seed2.json" in out


def test_a_row_that_predicts_nothing_is_named_as_measuring_nothing(campaign):
    _, _, _, (res,) = campaign
    paths = [res.record, *res.seed_records]
    expected = [p for p in paths if json.loads(p.read_text())["predictions"]["n_at_threshold"] == 0]
    assert res.empty_records() == expected
    doc = json.loads(res.record.read_text())
    doc["predictions"]["n_at_threshold"] = 0
    fake = res.record.with_name("fake.json")
    fake.write_text(json.dumps(doc))
    assert dataclasses.replace(res, record=fake, seed_records=[]).empty_records() == [fake]
    fake.unlink()


def test_the_board_says_how_each_training_ended(campaign):
    board, *_ = campaign
    text = (board / "README.md").read_text()
    assert re.search(r"Training: stopped: (budget|completed); \d+/\d+ epochs; \d+ s training", text)


def test_training_line_reads_every_kind_of_trainer():
    from labglass_is.bench.leaderboard import training_line

    edge = {"stop_reason": "completed", "epochs_completed": 38, "epochs_planned": 38,
            "elapsed_s": 3835.5, "val_s": 307.1, "core_s": 7299.7,
            "load_1min": {"mean": 2.31, "max": 4.18, "samples": 129}}  # fmt: skip
    assert training_line(edge) == (
        "stopped: completed; 38/38 epochs; 3528 s training + 307 s validation; 7299.7 core-s; "
        "load 2.31 mean, 4.18 max"
    )
    mm = {"stop_reason": "budget", "iterations": 120, "elapsed_s": 3600.0}
    assert training_line(mm) == "stopped: budget; 120 iterations; 3600 s training"
    assert training_line(None) == "" and training_line({"epochs_completed": 3}) == ""


def test_a_trainer_that_leaves_the_cores_idle_is_named(tmp_path, monkeypatch):
    import time
    from types import SimpleNamespace

    from labglass_is.bench import campaign as camp

    weights = tmp_path / "w.pt"
    weights.write_bytes(b"x")

    def idle_trainer(*_a, **_k):  # a second of wall clock and next to no CPU
        time.sleep(1.0)
        return {"weights": str(weights)}

    monkeypatch.setattr(camp, "_train_row", idle_trainer)
    data = SimpleNamespace(n_train=1, test=tmp_path / "t.json", images=tmp_path)
    logged: list[str] = []
    two = dataclasses.replace(TINY, threads=2)
    camp._run_one(ROWS[0], two, data, tmp_path / "run", tmp_path / "rec.json", "r", {},
                  leaderboard=tmp_path, data_name="d", score=lambda run: None, progress=False,
                  log=logged.append)  # fmt: skip
    warnings = [line for line in logged if "warning" in line]
    assert len(warnings) == 1 and "of the 2 its budget declares" in warnings[0]
    trained = json.loads((tmp_path / "run" / "trained.json").read_text())
    assert trained["core_s"] < 0.5 * trained["wall_s"]
    row = throughput_table([{"name": "r", "training": trained}]).splitlines()[2].split("|")
    assert float(row[5]) < 0.5  # the cores-busy column shows it
