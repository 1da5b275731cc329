"""Training end to end on toy shapes: overfit, exact resume, budgets, checkpoints, CLI."""

from __future__ import annotations

import csv
import json
import math
import re
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from labglass_is.errors import LabglassError
from labglass_is.models.checkpoint import export_weights, load_model
from labglass_is.models.data import AugmentConfig
from labglass_is.models.loss import LossWeights
from labglass_is.models.model import build_model
from labglass_is.models.predict import Predictor
from labglass_is.models.toy import TOY_TAXONOMY, make_toy_dataset
from labglass_is.models.train import TrainConfig, train

torch.set_num_threads(1)
NO_AUG = AugmentConfig(fliplr=0.0, brightness=0.0, contrast=0.0)


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    return make_toy_dataset(tmp_path_factory.mktemp("toy"), n_images=4, size=(96, 96), seed=0)


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_small_model_overfits_a_handful_of_images(toy, tmp_path):
    """The loss goes down and mask mAP50 on the training images exceeds 0.8 (~20 s on 1 CPU)."""
    cfg = TrainConfig(
        data=str(toy),
        val=str(toy),
        images=str(toy.parent),
        model="baseline",
        size="n",
        epochs=140,
        batch=4,
        imgsz=96,
        lr=1e-2,
        lrf=1.0,
        warmup_epochs=0,
        warmup_min_iters=5,
        augment=NO_AUG,
        loss=LossWeights(scale_obj_by_imgsz=False),
        val_every=1000,  # validate only at the end
        save_period=1000,
        edge_label="contour",
        out=str(tmp_path / "run"),
    )
    run = train(cfg)
    rows = _rows(run)
    assert len(rows) == 140
    first = np.mean([float(r["train_total"]) for r in rows[:5]])
    last = np.mean([float(r["train_total"]) for r in rows[-5:]])
    assert last < 0.5 * first
    assert float(rows[-1]["mAP50"]) > 80, rows[-1]  # percent, as every headline number
    assert (run / "best.pt").is_file() and (run / "last.pt").is_file()
    assert (run / "results.png").stat().st_size > 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stop_reason"] == "completed" and summary["epochs_completed"] == 140


def _tiny_cfg(toy: Path, out: Path, **kw) -> TrainConfig:
    base = dict(
        data=str(toy),
        images=str(toy.parent),
        model="full",
        size="n",
        epochs=2,
        batch=2,
        imgsz=64,
        augment=AugmentConfig(),  # flip + brightness/contrast on: resume must replay them
        out=str(out),
        warmup_min_iters=2,
    )
    base.update(kw)
    return TrainConfig(**base)


def test_resume_mid_epoch_is_exact(toy, tmp_path):
    straight = train(_tiny_cfg(toy, tmp_path / "a"))
    cut = train(_tiny_cfg(toy, tmp_path / "b", max_steps=3))  # stops inside epoch 2
    part = torch.load(cut / "last.pt", weights_only=True)
    assert (part["epoch"], part["next_batch"]) == (1, 1)
    assert json.loads((cut / "summary.json").read_text())["stop_reason"] == "budget"
    resumed = train(TrainConfig(resume=str(cut)))
    a = torch.load(straight / "last.pt", weights_only=True)
    b = torch.load(resumed / "last.pt", weights_only=True)
    for key in ("model", "ema"):
        for name, t in a[key].items():
            assert torch.equal(t, b[key][name]), f"{key}.{name} differs after resume"
    assert [r["train_total"] for r in _rows(straight)] == [r["train_total"] for r in _rows(resumed)]


def test_time_budget_stops_and_saves(toy, tmp_path):
    run = train(
        _tiny_cfg(toy, tmp_path / "t", epochs=50, max_minutes=1e-4, val=str(toy), max_det=5)
    )
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stop_reason"] == "budget"
    assert (run / "last.pt").is_file() and (run / "best.pt").is_file()
    model, tax, ckpt = load_model(run / "best.pt")
    assert tax.names == TOY_TAXONOMY.names and ckpt["data_hashes"]["train"]
    assert ckpt["train_config"]["model"] == "full"


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path):
    torch.manual_seed(3)
    m = build_model("full-lite", 3, "n").eval()
    path = export_weights(tmp_path / "w.pt", m, TOY_TAXONOMY)
    m2, tax, _ = load_model(path)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        a, b = m(x), m2(x)
    for ra, rb in zip(a[0], b[0]):
        assert torch.equal(ra, rb)
    assert torch.equal(a[1], b[1])
    assert tax.by_name("rod").slender


def test_resume_refuses_changed_annotations(toy, tmp_path):
    data = tmp_path / "ann.json"
    data.write_text(toy.read_text())
    run = train(_tiny_cfg(toy, tmp_path / "r", data=str(data), max_steps=1, epochs=1))
    doc = json.loads(data.read_text())
    doc["info"] = {"changed": True}
    data.write_text(json.dumps(doc))
    with pytest.raises(LabglassError, match="changed"):
        train(TrainConfig(resume=str(run)))


def test_bad_inputs_are_one_line_errors(toy, tmp_path, run_cli):
    code, _, err = run_cli("train", "--data", tmp_path / "nope.json", "--images", toy.parent)
    assert code == 1 and "annotation file not found" in err and err.count("\n") == 1
    code, _, err = run_cli("train", "--model", "big", "--data", toy, "--images", toy.parent)
    assert code == 1 and "unknown model 'big'" in err
    code, _, err = run_cli(
        "predict",
        "--weights",
        tmp_path / "x.pt",
        "--images",
        toy.parent,
        "--out",
        tmp_path / "r.json",
    )
    assert code == 1 and "checkpoint not found" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    code, _, err = run_cli("export", "--weights", bad, "--out", tmp_path / "m.onnx")
    assert code == 1 and "not a readable checkpoint" in err
    assert not (tmp_path / "m.onnx").exists()


def test_cli_train_predict_round_trip(toy, tmp_path, run_cli):
    out = tmp_path / "cli_run"
    code, stdout, err = run_cli(
        "train",
        "--model",
        "baseline",
        "--size",
        "n",
        "--data",
        toy,
        "--val",
        toy,
        "--images",
        toy.parent,
        "--epochs",
        "1",
        "--batch",
        "4",
        "--imgsz",
        "64",
        "--out",
        out,
        "--json",
    )
    assert code == 0, err
    assert json.loads(stdout)["epochs_completed"] == 1
    res = tmp_path / "results.json"
    code, stdout, err = run_cli(
        "predict",
        "--weights",
        out / "best.pt",
        "--images",
        toy.parent,
        "--data",
        toy,
        "--out",
        res,
        "--conf",
        "0.0",
        "--imgsz",
        "64",
    )
    assert code == 0, err
    results = json.loads(res.read_text())
    assert results and {r["image_id"] for r in results} <= {1, 2, 3, 4}
    assert all(r["segmentation"]["size"] == [96, 96] for r in results)
    assert {r["category_id"] for r in results} <= {1, 2, 3}


def test_predictor_native_resolution_and_batch_equals_single(tmp_path):
    torch.manual_seed(4)
    m = build_model("baseline", 3, "n").eval()
    pred = Predictor(m, imgsz=128, conf=0.0, max_det=20, taxonomy=TOY_TAXONOMY, drop_empty=False)
    rng = np.random.default_rng(0)
    imgs = [
        rng.integers(0, 255, (120, 160, 3), np.uint8),
        rng.integers(0, 255, (90, 70, 3), np.uint8),
    ]
    singles = [pred.predict_one(im) for im in imgs]
    batch = pred.predict(imgs, batch_size=2)
    for s, b, im in zip(singles, batch, imgs):
        assert s.image_size == im.shape[:2] == b.image_size
        assert len(s) == 20
        assert np.all(s.boxes[:, [0, 2]] <= im.shape[1]) and np.all(
            s.boxes[:, [1, 3]] <= im.shape[0]
        )
    # Same-size images share the single-image canvas, so batch and single paths must agree.
    same = [imgs[0], imgs[0][::-1].copy()]
    for one, many in zip([pred.predict_one(im) for im in same], pred.predict(same, batch_size=2)):
        np.testing.assert_allclose(one.scores, many.scores, rtol=1e-5)
        np.testing.assert_array_equal(one.masks, many.masks)
    assert set(np.unique(singles[0].category_ids)) <= {1, 2, 3}


def test_mask_assembly_maps_letterbox_back_to_native():
    """A detection whose prototype is a known rectangle comes back at the right native place."""
    m = build_model("baseline", 3, "n").eval()
    pred = Predictor(m, imgsz=64, conf=0.0, taxonomy=TOY_TAXONOMY)
    # Native 100x50 (h x w) -> ratio 0.64 -> 64x32 input, no padding; protos at 16x8.
    proto = torch.full((32, 16, 8), -10.0)
    proto[0, 4:8, 2:6] = 10.0  # input pixels y 16..32, x 8..24 -> native y 25..50, x 12.5..37.5
    det = torch.zeros(1, 6 + 32)
    det[0, :4] = torch.tensor([0.0, 0.0, 32.0, 64.0])
    det[0, 4], det[0, 5], det[0, 6] = 0.9, 2, 1.0
    out = pred.assemble(det, proto, (0.64, 0, 0, 100, 50), (64, 32))
    assert out.masks.shape == (1, 100, 50)
    ys, xs = np.nonzero(out.masks[0])
    assert abs(ys.min() - 25) <= 2 and abs(ys.max() - 49) <= 2
    assert abs(xs.min() - 12.5) <= 2 and abs(xs.max() - 37) <= 2
    assert out.category_ids.tolist() == [3]
    np.testing.assert_allclose(out.boxes[0], [0, 0, 50, 100])


def test_dataset_reader_rejects_missing_images(toy, tmp_path):
    from labglass_is.io.coco import read_coco
    from labglass_is.models.data import SegDataset

    ds = SegDataset(read_coco(toy), tmp_path, 64)
    with pytest.raises(LabglassError, match="missing or unreadable"):
        ds[0]
    img = cv2.imread(str(toy.parent / "toy_0000.png"))
    cv2.imwrite(str(tmp_path / "toy_0000.png"), img[:50])
    with pytest.raises(LabglassError, match="annotation says 96x96"):
        ds[0]


def test_training_reports_progress_without_a_terminal(toy, tmp_path, capsys):
    train(_tiny_cfg(toy, tmp_path / "p", epochs=1, progress=True))
    err = capsys.readouterr().err  # captured: not a terminal
    line = next(x for x in err.splitlines() if x.startswith("epoch 1/1: "))
    assert re.match(r"epoch 1/1: \d+/\d+ step, [0-9.]+ step/s, 100 %, elapsed .*, loss ", line)
    train(_tiny_cfg(toy, tmp_path / "q", epochs=1, progress=False))
    assert "epoch 1/1" not in capsys.readouterr().err


def test_budget_clock_reserves_validation_and_saving():
    from labglass_is.models.train import _BudgetClock

    clock = _BudgetClock(batch=4, n_val_images=40)
    clock.stepped(20.0)  # a first step that paid one-time costs
    assert not clock.would_overrun(time.monotonic() + 1.0)  # it alone stops nothing in time
    assert clock.would_overrun(time.monotonic() - 0.1)
    clock.stepped(1.0)  # the second replaces it
    assert clock.step_s == pytest.approx(1.0)
    assert clock.would_overrun(time.monotonic() + 1.0)
    # before any validation: estimated from the step time (40 images, a third of a step each)
    assert clock.reserve() == pytest.approx(2.0 + 40 * 0.6 * 1.0 / 4 + 1.5)
    clock.validated(30.0)
    clock.saved(2.0)
    assert clock.reserve() == pytest.approx(33.0 + 3.0)
    clock.stepped(3.0)  # smoothed, not replaced
    assert clock.step_s == pytest.approx(0.7 + 0.9)
    assert _BudgetClock(batch=4, n_val_images=0).reserve() == pytest.approx(1.5)


def test_time_budget_includes_a_slow_validation(toy, tmp_path, monkeypatch):
    """A run stops within its budget + 5 % although each validation takes 2 s: the budget
    covers validating and saving after the last step, not only the steps."""
    import importlib
    import time as _time

    train_mod = importlib.import_module("labglass_is.models.train")

    real = train_mod.validate

    def slow_validate(*a, **kw):
        _time.sleep(2.0)
        return real(*a, **kw)

    monkeypatch.setattr(train_mod, "validate", slow_validate)
    # 8 steps an epoch and validation only when the budget stops the run: the stop lands
    # mid-epoch, and the first validation's time must be estimated, not measured
    data = make_toy_dataset(tmp_path / "toy16", n_images=16, size=(64, 64), seed=1)
    budget_s = 12.0
    cfg = _tiny_cfg(data, tmp_path / "v", epochs=1000, max_minutes=budget_s / 60, max_det=5)
    run = train(replace(cfg, val=str(data), images=str(data.parent), val_every=1000))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stop_reason"] == "budget"
    assert summary["last_row"] is not None
    assert summary["session_s"] <= budget_s * 1.05, summary
    assert summary["budget_s"] == pytest.approx(budget_s)


@pytest.mark.parametrize("optimizer", ["adam", "sgd"])
def test_multi_tensor_optimiser_and_ema_are_bit_identical_to_per_tensor(optimizer):
    """The trainer's foreach optimiser, clipping and EMA give the per-tensor loop's values."""
    from labglass_is.models.train import ModelEMA, make_optimizer

    torch.manual_seed(0)
    fast = build_model("baseline", 3, "n").train()
    slow = build_model("baseline", 3, "n").train()
    slow.load_state_dict(fast.state_dict())
    cfg = TrainConfig(optimizer=optimizer, lr=1e-2)
    opt_fast = make_optimizer(fast, cfg)
    opt_slow = make_optimizer(slow, cfg)
    for g in opt_slow.param_groups:
        g["foreach"] = False
    ema_fast = ModelEMA(fast, 0.9, 2.0)
    ema_slow = ModelEMA(slow, 0.9, 2.0)
    x = torch.rand(2, 3, 64, 64)
    for _ in range(4):
        for model, opt, foreach in ((fast, opt_fast, True), (slow, opt_slow, False)):
            opt.zero_grad()
            raw, proto, _ = model(x)
            (sum(r.square().mean() for r in raw) + proto.mean()).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1, foreach=foreach)
            opt.step()
        ema_fast.update(fast)
        with torch.no_grad():  # the per-tensor EMA update, as written before
            ema_slow.updates += 1
            d = ema_slow.decay * (1 - math.exp(-ema_slow.updates / ema_slow.tau))
            msd = slow.state_dict()
            for k, v in ema_slow.ema.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
                else:
                    v.copy_(msd[k])
    for a, b in ((fast, slow), (ema_fast.ema, ema_slow.ema)):
        for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values()):
            assert torch.equal(va, vb), k
    assert not torch.equal(
        fast.state_dict()["b0.conv.weight"], ema_fast.ema.state_dict()["b0.conv.weight"]
    )


def test_a_budget_that_leaves_validation_out_buys_the_same_training(toy, tmp_path, monkeypatch):
    """budget_counts_val=False (the campaign): each validation takes 1.5 s, yet the run trains
    for its whole budget; the session lasts budget + validation time, and says how long
    validation took."""
    import importlib
    import time as _time

    train_mod = importlib.import_module("labglass_is.models.train")
    real = train_mod.validate

    def slow_validate(*a, **kw):
        _time.sleep(1.5)
        return real(*a, **kw)

    monkeypatch.setattr(train_mod, "validate", slow_validate)
    data = make_toy_dataset(tmp_path / "toy8", n_images=8, size=(64, 64), seed=2)
    budget_s = 6.0
    cfg = _tiny_cfg(data, tmp_path / "v", epochs=1000, max_minutes=budget_s / 60, max_det=5)
    run = train(replace(cfg, val=str(data), images=str(data.parent), budget_counts_val=False))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stop_reason"] == "budget" and summary["budget_counts_val"] is False
    assert summary["val_s"] >= 1.5 * summary["epochs_completed"]
    training_s = summary["session_s"] - summary["val_s"]
    # all of the budget went to training (less one step and the saves), none to validation
    assert budget_s * 0.8 <= training_s <= budget_s * 1.05, summary
    assert summary["session_s"] > budget_s + 1.5, summary


class _TickClock:
    """A stand-in for the trainer's ``time``: every reading advances by one fixed tick.

    The trainer reads its clock the same number of times in every epoch of a toy run, so the
    pace it measures is exactly steady and the test does not depend on how busy the machine is.
    """

    def __init__(self, tick_s: float) -> None:
        self.tick_s = tick_s
        self.now = 1000.0

    def monotonic(self) -> float:
        self.now += self.tick_s
        return self.now


def test_fitted_epochs_end_the_schedule_with_the_budget(tmp_path, monkeypatch):
    """fit_epochs (the campaign's edge rows): a first plan of 1,000 epochs, far beyond the
    budget, is re-planned from the measured pace, so the run ends its linear LR schedule inside
    the budget instead of being cut early in it. At a steady pace the plan is met exactly."""
    import importlib

    train_mod = importlib.import_module("labglass_is.models.train")
    monkeypatch.setattr(train_mod, "time", _TickClock(0.05))
    data = make_toy_dataset(tmp_path / "toy8", n_images=8, size=(64, 64), seed=3)
    budget_s = 8.0  # on the tick clock: about 10 epochs of 2 steps
    cfg = _tiny_cfg(data, tmp_path / "f", epochs=1000, max_minutes=budget_s / 60, batch=4)
    run = train(replace(cfg, fit_epochs=True, augment=NO_AUG))
    summary = json.loads((run / "summary.json").read_text())
    plans = summary["epoch_plans"]
    assert plans[0] == 1000 and summary["epochs_planned"] == plans[-1] < 1000, summary
    assert summary["epochs_planned"] >= 5, summary
    assert summary["stop_reason"] == "completed", summary
    assert summary["epochs_completed"] == summary["epochs_planned"], summary
    assert summary["session_s"] <= budget_s, summary
    # the last epoch's LR is the end of the schedule, not where a 1,000-epoch schedule cut
    # after a few epochs would be (0.99 of its start)
    last_lr = float(_rows(run)[-1]["lr"])
    assert last_lr <= 0.2e-3, (last_lr, summary["epochs_planned"])


def test_fit_epochs_needs_a_budget(toy, run_cli):
    code, _, err = run_cli("train", "--data", toy, "--images", toy.parent, "--fit-epochs")
    assert code == 1 and "fit_epochs needs a time budget" in err and err.count("\n") == 1
