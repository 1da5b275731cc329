"""The framework baselines run the real frameworks: train one step, predict, score.

SOLOv2-light R18, YOLACT R50 and PointRend R50 through MMDetection 3.3 (on mmcv-lite with the
ops stand-in), Mask R-CNN R50-FPN through torchvision, all from random initialisation on a tiny
COCO split of 128 px images; each is then scored through ``bench``'s runner as ``labglass bench
run`` would. Skipped with the install command when the framework is not installed.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
from pathlib import Path

import cv2
import numpy as np
import pytest

from labglass_is.adapters import Adapter, load_adapter
from labglass_is.adapters.mmdet_models import INSTALL
from labglass_is.errors import LabglassError
from labglass_is.predictions import InstancePredictions
from labglass_is.taxonomy import default_taxonomy

SIZE = 128
TAX = default_taxonomy()


def _write_split(root: Path, name: str, n: int, seed: int) -> Path:
    """``n`` dark frames with two bright quadrilaterals each, of the first two categories."""
    rng = np.random.default_rng(seed)
    images, anns = [], []
    for i in range(n):
        img = np.full((SIZE, SIZE, 3), 30, np.uint8)
        for k in range(2):
            cx, cy = rng.uniform(0.3, 0.7, 2) * SIZE
            r = SIZE * rng.uniform(0.12, 0.2)
            pts = np.array([[cx - r, cy - r], [cx + r, cy - 0.8 * r], [cx, cy + r]])
            cv2.fillPoly(img, [pts.round().astype(np.int32)], (200, 80 + 90 * k, 40))
            x0, y0 = pts.min(0)
            x1, y1 = pts.max(0)
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": seed * 100 + i + 1,
                    "category_id": TAX.ids[k],
                    "segmentation": [pts.ravel().round(2).tolist()],
                    "area": float(cv2.contourArea(pts.astype(np.float32))),
                    "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                    "iscrowd": 0,
                }
            )
        file_name = f"{name}_{i}.png"
        cv2.imwrite(str(root / "images" / file_name), img)
        images.append(
            {"id": seed * 100 + i + 1, "file_name": file_name, "width": SIZE, "height": SIZE}
        )
    path = root / f"{name}.json"
    doc = {"images": images, "annotations": anns, "categories": TAX.to_coco()}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def split(tmp_path_factory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("frameworks")
    (root / "images").mkdir()
    return _write_split(root, "train", 4, seed=1), _write_split(root, "test", 2, seed=2), root


def _train(adapter: str, split, tmp_path, **train_kw):
    from labglass_is.bench.framework_train import train_framework

    train, _, root = split
    kw = {"image_size": SIZE, "max_iters": 1, "batch_size": 2, **train_kw}
    res = train_framework(adapter, train, root / "images", tmp_path / "train", **kw)
    assert res.weights.is_file() and res.iterations >= 1 and res.adapter == adapter
    return res


def _score(adapter: str, weights: Path, split, tmp_path, settings=None):
    from labglass_is.bench.runner import BenchRun, run_benchmark

    _, test, root = split
    ad = load_adapter(adapter, weights=weights, settings=settings)
    assert isinstance(ad, Adapter) and ad.name == adapter
    img = cv2.imread(str(root / "images" / "test_0.png"))
    (pred,) = ad.predict([img])
    assert isinstance(pred, InstancePredictions) and pred.image_size == (SIZE, SIZE)
    assert set(pred.category_ids.tolist()) <= set(TAX.ids)
    assert np.all((pred.scores >= 0) & (pred.scores <= 1))
    run = ad.forward_only(img)
    assert run is not None and run() is not None

    rec = run_benchmark(
        BenchRun(gt=test, images=root / "images", out=tmp_path / "r.json", timing=False),
        adapter=ad,
    )
    meta = rec["model"]
    assert rec["adapter"] == adapter and rec["data"]["n_images"] == 2
    assert meta["weights_sha256"] and meta["params"] > 1_000_000
    ap = rec["headline"]["mAP50_95"]
    assert ap is not None and 0.0 <= ap <= 100.0
    return ad, rec


def _train_and_score(adapter: str, split, tmp_path, settings=None, **train_kw):
    res = _train(adapter, split, tmp_path, **train_kw)
    return (res, *_score(adapter, res.weights, split, tmp_path, settings))


def _need_mmdet():
    pytest.importorskip("mmdet", reason=f"MMDetection not installed: {INSTALL}")
    pytest.importorskip("mmengine", reason=f"mmengine not installed: {INSTALL}")
    pytest.importorskip("mmcv", reason=f"mmcv-lite not installed: {INSTALL}")


def test_solov2_light_trains_predicts_and_scores(split, tmp_path):
    _need_mmdet()
    # a wall-clock budget of 0 s stops mmengine's loop after its first iteration
    res, ad, rec = _train_and_score(
        "solo",
        split,
        tmp_path,
        config="solov2/solov2-light_r18_fpn_ms-3x_coco.py",
        max_iters=5,
        time_budget_s=0.0,
    )
    assert res.iterations == 1 and "max 5, wall-clock cap 0 s" in res.budget
    (point,) = res.settings["loss_curve"]  # the learning curve: one iteration, its loss
    assert point["iteration"] == 1 and point["loss"] > 0 and point["time_s"] >= 0
    assert rec["model"]["framework"] == "mmdet" and rec["model"]["framework_version"] == "3.3.0"
    assert rec["model"]["model"] == "solov2/solov2-light_r18_fpn_ms-3x_coco.py"
    assert rec["model"]["input_size"] == [96, 128]  # a 4:3 frame is seen SIZE wide
    assert "stand-in" in rec["model"]["settings"]["mmcv_ops"]
    assert tuple(ad.model.dataset_meta["classes"]) == tuple(TAX.names)
    # the checkpoint records its config: the adapter needs no config file, and refuses another
    # family's
    with pytest.raises(LabglassError, match="not a PointRend"):
        load_adapter("pointrend", weights=res.weights)


def test_yolact_trains_predicts_and_scores(split, tmp_path):
    _need_mmdet()
    _, ad, rec = _train_and_score("yolact", split, tmp_path)
    assert type(ad).__name__ == "MMDetYolactAdapter"
    assert rec["predictions"]["n"] > 0  # YOLACT keeps its top-k even untrained


def test_pointrend_trains_predicts_and_scores(split, tmp_path):
    _need_mmdet()
    # nms and RoIAlign (forward and backward) run through the stand-in ops
    # an untrained model keeps 100 boxes, each refined point by point: cap them for speed
    res, ad, rec = _train_and_score("pointrend", split, tmp_path, settings={"max_per_img": 10})
    assert type(ad).__name__ == "MMDetPointRendAdapter"
    # its config freezes the stem and every norm for ImageNet weights; from random weights the
    # whole backbone trains, and the lr follows the batch (0.02 for 16 images, ours 2)
    assert "lr 0.0025 scaled linearly" in res.budget
    import torch

    state = torch.load(res.weights, map_location="cpu", weights_only=True)["state_dict"]
    assert state["backbone.bn1.running_mean"].abs().sum() > 0  # norms in train mode
    backbone = ad.model.backbone
    assert all(p.requires_grad for p in backbone.parameters())
    assert 0 < rec["predictions"]["n"] <= 2 * 10
    assert rec["model"]["model"].startswith("point_rend/")


def test_maskrcnn_trains_from_the_cli_predicts_and_scores(split, tmp_path, run_cli, monkeypatch):
    pytest.importorskip("torchvision", reason="torchvision not installed: pip install torchvision")
    from labglass_is.bench import framework_train

    monkeypatch.setattr(framework_train, "_PROGRESS_S", 0.0)  # a progress line every iteration
    train, _, root = split
    args = ["bench", "train", "--adapter", "maskrcnn", "--data", train, "--images", root / "images"]
    more = ["--imgsz", SIZE, "--iters", 3, "--time-budget-min", 0, "--batch", 2, "--json"]
    code, out, err = run_cli(*args, "--out", tmp_path / "train", *more)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["iterations"] == 1 and "wall-clock cap 0 s" in summary["budget"]
    assert any(
        line.startswith("maskrcnn: 1 iteration, ") and ", loss " in line
        for line in err.splitlines()
    )
    code, _, err = run_cli(*args[:-1], tmp_path / "missing", "--out", tmp_path / "o", *more)
    assert code == 1 and "image folder not found" in err and len(err.strip().splitlines()) == 1
    ad, rec = _score("maskrcnn", Path(summary["weights"]), split, tmp_path)
    assert rec["model"]["framework"] == "torchvision" and rec["model"]["input_size"] == [96, 128]
    assert rec["notes"] and "maskrcnn_resnet50_fpn" in rec["notes"][-1]


def test_checkpoints_not_of_our_training_are_named(tmp_path):
    _need_mmdet()
    import torch

    foreign = tmp_path / "foreign.pth"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(LabglassError, match="records no config"):
        load_adapter("solo", weights=foreign)
    with pytest.raises(LabglassError, match="not a labglass_is maskrcnn checkpoint"):
        load_adapter("maskrcnn", weights=foreign)
    with pytest.raises(LabglassError, match="MMDetection config not found"):
        load_adapter("solo", weights=foreign, model_config=tmp_path / "nope.py")


def test_bench_train_offers_exactly_the_trainable_adapters():
    from labglass_is.bench.framework_train import FRAMEWORK_ADAPTERS
    from labglass_is.cli import build_parser

    def sub(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return action.choices[name]

    train = sub(sub(build_parser(), "bench"), "train")
    choices = next(a.choices for a in train._actions if a.dest == "adapter")
    assert tuple(choices) == FRAMEWORK_ADAPTERS
    ns = train.parse_args(["--adapter", "yolact", "--data", "d", "--images", "i", "--out", "o"])
    assert (ns.iters, ns.imgsz, ns.batch, ns.time_budget_min) == (1000, 640, 2, None)


def _signal_on_call(n: int, fn):
    """``fn``, sending this process SIGINT (Ctrl-C) on its ``n``-th call, before running it."""
    calls = {"n": 0}

    def wrapped(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            os.kill(os.getpid(), signal.SIGINT)
        return fn(*args, **kwargs)

    return wrapped


def test_maskrcnn_stopped_by_ctrl_c_resumes_to_the_same_weights(split, tmp_path, monkeypatch):
    """Ctrl-C in iteration 3 of 4: the iteration finishes, the state is saved, the loop stops;
    the same command then trains iteration 4 and gives the weights of a run never stopped
    (which saved its state after every iteration, and removed it at the end)."""
    pytest.importorskip("torchvision", reason="torchvision not installed: pip install torchvision")
    import torch

    from labglass_is.bench import framework_train as ft

    saved_at: list[int] = []
    real_write = ft._ResumeState.write

    def counting_write(self, document):
        saved_at.append(document["labglass"]["iterations"])
        return real_write(self, document)

    monkeypatch.setattr(ft._ResumeState, "write", counting_write)
    monkeypatch.setattr(ft, "_STATE_EVERY_S", 0.0)
    straight = _train("maskrcnn", split, tmp_path / "a", max_iters=4)
    assert saved_at == [1, 2, 3] and not (tmp_path / "a/train/maskrcnn.resume.pt").exists()

    monkeypatch.setattr(ft, "_STATE_EVERY_S", 1e9)
    real_load = ft._load_sample
    monkeypatch.setattr(ft, "_load_sample", _signal_on_call(5, real_load))  # iteration 3
    with pytest.raises(KeyboardInterrupt):
        _train("maskrcnn", split, tmp_path / "b", max_iters=4)
    state = tmp_path / "b/train/maskrcnn.resume.pt"
    assert saved_at[3:] == [3] and state.is_file()
    assert not (tmp_path / "b/train/maskrcnn.pth").exists()  # no final checkpoint yet

    monkeypatch.setattr(ft, "_load_sample", real_load)
    resumed = _train("maskrcnn", split, tmp_path / "b", max_iters=4)
    assert resumed.iterations == 4 and not state.exists()
    assert [p["iteration"] for p in resumed.settings["loss_curve"]] == [1, 2, 3, 4]
    a = torch.load(straight.weights, map_location="cpu", weights_only=True)["state_dict"]
    b = torch.load(resumed.weights, map_location="cpu", weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_resume_state_of_other_settings_is_not_mixed_in(split, tmp_path, monkeypatch, capsys):
    pytest.importorskip("torchvision", reason="torchvision not installed: pip install torchvision")
    from labglass_is.bench import framework_train as ft

    monkeypatch.setattr(ft, "_load_sample", _signal_on_call(1, ft._load_sample))
    with pytest.raises(KeyboardInterrupt):
        _train("maskrcnn", split, tmp_path, max_iters=3)
    assert "resume state saved to" in capsys.readouterr().err
    monkeypatch.undo()
    res = _train("maskrcnn", split, tmp_path, max_iters=3, seed=1, time_budget_s=0.0)
    err = capsys.readouterr().err
    assert "resume state of other settings (seed, time_budget_s); training afresh" in err
    assert res.iterations == 1 and not (tmp_path / "train/maskrcnn.resume.pt").exists()


def test_an_mmdet_loop_stopped_by_ctrl_c_resumes_where_it_stopped(
    split, tmp_path, monkeypatch, capsys
):
    """mmengine's loop: Ctrl-C in iteration 2 of 3 saves the state (mmengine's checkpoint
    with the budget spent and the loss curve); the same command resumes after iteration 2."""
    _need_mmdet()
    import torch
    from mmengine.runner.loops import IterBasedTrainLoop

    monkeypatch.setattr(
        IterBasedTrainLoop, "run_iter", _signal_on_call(2, IterBasedTrainLoop.run_iter)
    )
    kw = {"config": "solov2/solov2-light_r18_fpn_ms-3x_coco.py", "max_iters": 3}
    with pytest.raises(KeyboardInterrupt):
        _train("solo", split, tmp_path, **kw)
    state = tmp_path / "train/solo.resume.pth"
    assert state.is_file() and not (tmp_path / "train/solo.pth").exists()
    saved = torch.load(state, map_location="cpu", weights_only=False)
    assert saved["meta"]["iter"] == 2 and "optimizer" in saved and "param_schedulers" in saved
    before = saved["meta"]["labglass"]
    monkeypatch.undo()
    capsys.readouterr()
    res = _train("solo", split, tmp_path, **kw)
    err = capsys.readouterr().err
    assert "solo: resuming" in err and "at iteration 2," in err
    assert res.iterations == 3 and not state.exists()
    curve = res.settings["loss_curve"]
    assert [p["iteration"] for p in curve] == [1, 2, 3]
    # the first two points are the stopped run's, not trained again; the clock went on
    assert [p["loss"] for p in curve[:2]] == [v for _, v in before["losses"]]
    assert curve[2]["time_s"] > before["elapsed_s"] >= curve[1]["time_s"] - 0.01


def test_a_missing_training_split_is_one_line(split, tmp_path, run_cli):
    _, _, root = split
    code, _, err = run_cli(
        "bench", "train", "--adapter", "maskrcnn", "--data", tmp_path / "nope.json",
        "--images", root / "images", "--out", tmp_path / "o", "--iters", 1,
    )  # fmt: skip
    assert code == 1 and "cannot read the training split" in err, err
    assert "nope.json" in err and len(err.strip().splitlines()) == 1
