"""Ultralytics and YOLO+FastSAM adapters on random-initialised checkpoints saved in the test."""

from __future__ import annotations

import hashlib
import os
import socket

import numpy as np
import pytest

pytest.importorskip("ultralytics")
os.environ["YOLO_OFFLINE"] = "1"

import torch  # noqa: E402

from labglass_is.adapters import load_adapter  # noqa: E402
from labglass_is.errors import LabglassError  # noqa: E402
from labglass_is.taxonomy import default_taxonomy  # noqa: E402

torch.set_num_threads(1)


def _save_seg_checkpoint(path, yaml_name: str, names: list[str], bias: float = 2.0) -> None:
    """A random-initialised Ultralytics seg model with ``names``, saved as a real checkpoint.

    Raising the class-logit biases makes untrained anchors fire, so the adapter has
    detections to convert (fresh Ultralytics heads are initialised to predict nothing).
    """
    from ultralytics import YOLO
    from ultralytics.nn.tasks import SegmentationModel

    torch.manual_seed(0)
    net = SegmentationModel(yaml_name, nc=len(names), verbose=False)
    net.task = "segment"
    net.names = dict(enumerate(names))
    for seq in net.model[-1].cv3:
        seq[-1].bias.data.fill_(bias)
    shell = YOLO(yaml_name)
    shell.model = net
    shell.save(str(path))


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    d = tmp_path_factory.mktemp("ultra")
    tax = default_taxonomy()
    seg = d / "y11n_seg_21.pt"
    _save_seg_checkpoint(seg, "yolo11n-seg.yaml", tax.names)
    shuffled = d / "y11n_seg_shuffled.pt"
    _save_seg_checkpoint(shuffled, "yolo11n-seg.yaml", list(reversed(tax.names)))
    fastsam = d / "fastsam_v8n.pt"
    # FastSAM-x is a YOLOv8x-seg; a v8n-seg stands in. (A random v8n-seg with nc=1 emits no
    # boxes at all on this Ultralytics version, so the class-agnostic stand-in gets two.)
    _save_seg_checkpoint(fastsam, "yolov8n-seg.yaml", ["object", "object2"], bias=2.0)
    return {"seg": seg, "shuffled": shuffled, "fastsam": fastsam}


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(1)
    return [(rng.random((480, 640, 3)) * 255).astype(np.uint8) for _ in range(2)]


def test_ultralytics_adapter_predicts_native_masks(ckpts, frames):
    ad = load_adapter("ultralytics", weights=ckpts["seg"], settings={"conf": 0.25})
    preds = ad.predict(frames)
    assert len(preds) == 2
    for p in preds:
        assert len(p) > 0
        assert p.masks.shape[1:] == (480, 640) and p.masks.dtype == bool
        assert set(p.category_ids.tolist()) <= set(range(1, 22))
        assert np.all((p.scores >= 0.25) & (p.scores <= 1))
        assert np.all(p.boxes[:, 2] >= p.boxes[:, 0])
    meta = ad.metadata()
    assert meta.framework == "ultralytics" and meta.framework_version
    assert meta.weights_sha256 == hashlib.sha256(ckpts["seg"].read_bytes()).hexdigest()
    assert meta.params == sum(p.numel() for p in ad.model.model.parameters())
    assert meta.settings["label_map"] == "by_name"
    run = ad.forward_only(frames[0])
    assert run is not None and run() is not None
    assert ad.metadata().input_size == [480, 640]  # 640x480 needs no padding to /32


def test_ultralytics_maps_classes_by_name(ckpts, frames):
    """A model with another class order is still scored against the right categories."""
    tax = default_taxonomy()
    a = load_adapter("ultralytics", weights=ckpts["shuffled"], settings={"conf": 0.25})
    (p,) = a.predict(frames[:1])
    (res,) = a.model.predict(frames[0], **a._predict_kwargs())
    names = [a.model.names[int(c)] for c in res.boxes.cls.tolist()]
    assert [tax.by_id(int(c)).name for c in p.category_ids] == names


def test_ultralytics_never_goes_online(ckpts, frames, monkeypatch, tmp_path):
    def refuse(*a, **k):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    ad = load_adapter("ultralytics", weights=ckpts["seg"])
    ad.predict(frames[:1])
    # a missing file is our error, never a download attempt of a same-named release asset
    monkeypatch.chdir(tmp_path)
    with pytest.raises(LabglassError, match="not found"):
        load_adapter("ultralytics", weights="yolo11n-seg.pt")
    assert not (tmp_path / "yolo11n-seg.pt").exists()


def test_ultralytics_refuses_detection_checkpoint(tmp_path):
    from ultralytics import YOLO

    p = tmp_path / "det.pt"
    YOLO("yolo11n.yaml").save(str(p))
    with pytest.raises(LabglassError, match="not a segmentation model"):
        load_adapter("ultralytics", weights=p)


def test_unknown_setting_is_refused(ckpts):
    with pytest.raises(LabglassError, match="unknown adapter setting 'confidence'"):
        load_adapter("ultralytics", weights=ckpts["seg"], settings={"confidence": 0.3})


def test_yolo_fastsam_one_mask_per_box_as_ultralytics_prompts_it(ckpts, frames):
    ad = load_adapter(
        "yolo-fastsam",
        weights=ckpts["seg"],
        # few boxes and masks keep the per-box reference below fast on two shared cores
        settings={
            "fastsam_weights": str(ckpts["fastsam"]),
            "yolo_max_det": 4,
            "fastsam_max_det": 25,
        },
    )
    s = ad.metadata().settings
    assert (s["yolo_conf"], s["fastsam_imgsz"], s["fastsam_conf"], s["fastsam_iou"]) == (
        0.3,
        640,
        0.4,
        0.9,
    )
    img = frames[0]
    (pred,) = ad.predict([img])
    (det,) = ad.detector.predict(img, **ad._yolo_kwargs())
    (every,) = ad.fastsam.predict(img, **ad._fastsam_kwargs())
    assert len(det.boxes) > 0 and len(every.masks.data) > 1
    assert len(pred) == len(det.boxes)
    # the reference: Ultralytics' own box prompt, one box at a time, first mask taken
    for k, box in enumerate(det.boxes.xyxy.numpy()):
        (picked,) = ad.fastsam.predictor.prompt([every], bboxes=[box.tolist()])
        assert np.array_equal(pred.masks[k], picked.masks.data[0].numpy().astype(bool))
    assert np.allclose(pred.scores, det.boxes.conf.numpy())
    assert ad.forward_only(img)() is not None
    meta = ad.metadata()
    assert meta.params == sum(p.numel() for p in ad.detector.model.parameters()) + sum(
        p.numel() for p in ad.fastsam.model.parameters()
    )


def test_yolo_fastsam_needs_fastsam_weights(ckpts):
    with pytest.raises(LabglassError, match="fastsam_weights"):
        load_adapter("yolo-fastsam", weights=ckpts["seg"])


def test_bench_run_cli_with_ultralytics_end_to_end(ckpts, tmp_path, run_cli):
    from labglass_is.bench.records import read_record
    from labglass_is.bench.tiny import make_tiny_split

    gt, images = make_tiny_split(tmp_path / "split", n_images=2, seed=1)
    out = tmp_path / "lb" / "results" / "y11.json"
    code, stdout, err = run_cli(
        "bench",
        "run",
        "--config",
        "baselines/yolo11n-seg.yaml",
        "--weights",
        ckpts["seg"],
        "--set",
        "imgsz=160",
        "--data",
        gt,
        "--images",
        images,
        "--out",
        out,
        "--warmup",
        "1",
        "--repeats",
        "2",
        "--timing-images",
        "1",
        "--threads",
        "1",
    )
    assert code == 0, err
    rec = read_record(out)
    assert rec["name"] == "yolo11n-seg" and rec["baseline_config"]["adapter"] == "ultralytics"
    assert rec["model"]["params"] > 2_000_000 and rec["model"]["flops_g"] > 0
    assert rec["model"]["settings"]["imgsz"] == 160
    assert rec["timing"]["end_to_end_ms"]["median"] > 0
    assert rec["timing"]["model_only_ms"]["median"] > 0
    assert rec["timing"]["conf"] == 0.25 and ad_conf_restored(out)
    assert rec["predictions"]["n"] > 0 and "--set imgsz=160" in rec["command"]
    assert rec["environment"]["libraries"]["ultralytics"]


def ad_conf_restored(record_path) -> bool:
    """The scoring confidence stays what the settings say after deployment-style timing."""
    from labglass_is.bench.records import read_record

    return read_record(record_path)["model"]["settings"]["conf"] == 0.001


def _other_thread_count() -> int:
    # a count Ultralytics' own (cores - 1, at most 8) is not, so that a reset would show
    from ultralytics.utils import NUM_THREADS

    return 2 if NUM_THREADS != 2 else 3


def test_predicting_keeps_the_torch_threads_the_run_set(ckpts, frames):
    wanted = _other_thread_count()
    torch.set_num_threads(wanted)
    try:
        adapter = load_adapter("ultralytics", weights=ckpts["seg"], settings={"imgsz": 64})
        adapter.predict(frames[:1])
        assert torch.get_num_threads() == wanted
    finally:
        torch.set_num_threads(1)


def test_training_runs_on_the_threads_it_was_given(tmp_path):
    from ultralytics.models.yolo.segment import SegmentationTrainer

    from labglass_is.bench.tiny import make_tiny_split
    from labglass_is.bench.ultralytics_train import train_ultralytics_seg

    gt, images = make_tiny_split(tmp_path / "split", n_images=2, seed=1)
    wanted = _other_thread_count()
    seen: list[int] = []
    original = SegmentationTrainer._do_train

    def spy(self, *a, **k):  # inside the training loop, after every select_device
        seen.append(torch.get_num_threads())
        return original(self, *a, **k)

    SegmentationTrainer._do_train = spy
    try:
        res = train_ultralytics_seg(
            gt, images, tmp_path / "run", epochs=1, imgsz=64, batch=2, threads=wanted
        )
    finally:
        SegmentationTrainer._do_train = original
        torch.set_num_threads(1)
    assert res.weights.is_file()
    assert seen == [wanted]
