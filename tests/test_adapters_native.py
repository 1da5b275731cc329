"""Conversions from native framework outputs, built as the upstream code builds them, and the
dry-runs / missing-framework messages of the adapters that cannot be installed here."""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from labglass_is.adapters import LabelMap, dry_run, load_adapter
from labglass_is.adapters.native import from_detectron2, from_mmdet, from_yolact
from labglass_is.errors import LabglassError, MissingDependencyError
from labglass_is.taxonomy import default_taxonomy

H, W = 48, 64
TAX = default_taxonomy()
LABELS = LabelMap(TAX)  # 0-based label + 1


def _two_masks() -> torch.Tensor:
    m = torch.zeros(2, H, W, dtype=torch.bool)
    m[0, 5:15, 10:30] = True
    m[1, 20:40, 40:50] = True
    return m


class _InstanceData:
    """mmengine.structures.InstanceData as SOLO's heads use it: attributes set one by one."""


def test_mmdet3_solo_sample_with_zero_boxes():
    # mmdet 3.3.0 SOLOv2Head._predict_by_feat_single: masks = mask_preds > mask_thr (bool, at
    # ori_shape), labels, scores, and bboxes = scores.new_zeros(len(scores), 4)
    res = _InstanceData()
    res.masks = _two_masks()
    res.labels = torch.tensor([12, 3])
    res.scores = torch.tensor([0.9, 0.4])
    res.bboxes = res.scores.new_zeros(2, 4)
    sample = SimpleNamespace(pred_instances=res)
    p = from_mmdet(sample, (H, W), LABELS)
    assert p.category_ids.tolist() == [13, 4]
    assert np.allclose(p.boxes, [[10, 5, 30, 15], [40, 20, 50, 40]])  # rebuilt from masks
    assert p.masks.shape == (2, H, W) and p.masks[0].sum() == 200


def test_mmdet2_bbox_segm_lists():
    masks = _two_masks().numpy()
    bbox_results = [np.zeros((0, 5), np.float32) for _ in range(21)]
    segm_results = [[] for _ in range(21)]
    bbox_results[9] = np.array([[10, 5, 30, 15, 0.8], [40, 20, 50, 40, 0.3]], np.float32)
    segm_results[9] = [masks[0], masks[1]]
    p = from_mmdet((bbox_results, segm_results), (H, W), LABELS)
    assert p.category_ids.tolist() == [10, 10]
    assert np.allclose(p.scores, [0.8, 0.3])
    empty = from_mmdet(([np.zeros((0, 5))] * 21, [[]] * 21), (H, W), LABELS)
    assert len(empty) == 0 and empty.image_size == (H, W)


def test_yolact_postprocess_output():
    # dbolya/yolact layers/output_utils.py postprocess: classes/boxes long, masks float after
    # gt_(0.5); eval.py slices [:top_k]
    masks = _two_masks().float()
    t = [
        torch.tensor([0, 20]),
        torch.tensor([0.7, 0.2]),
        torch.tensor([[10, 5, 30, 15], [40, 20, 50, 40]], dtype=torch.long),
        masks,
    ]
    p = from_yolact(t, (H, W), LABELS)
    assert p.category_ids.tolist() == [1, 21] and p.masks.dtype == bool
    assert np.array_equal(p.masks, masks.numpy() > 0.5)
    assert len(from_yolact(t, (H, W), LABELS, top_k=1)) == 1


class _Boxes:
    def __init__(self, t: torch.Tensor):
        self.tensor = t


class _Instances:
    """detectron2.structures.Instances: image_size plus fields, ``has(name)``."""

    def __init__(self, image_size, **fields):
        self.image_size = image_size
        self._fields = fields

    def has(self, name):
        return name in self._fields

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._fields[name]
        except KeyError:
            raise AttributeError(name) from None


def test_detectron2_pointrend_instances():
    inst = _Instances(
        (H, W),
        pred_boxes=_Boxes(torch.tensor([[10.0, 5.0, 30.0, 15.0], [40.0, 20.0, 50.0, 40.0]])),
        scores=torch.tensor([0.95, 0.5]),
        pred_classes=torch.tensor([5, 6]),
        pred_masks=_two_masks(),
    )
    p = from_detectron2({"instances": inst}, LABELS)
    assert p.category_ids.tolist() == [6, 7] and p.image_size == (H, W)
    box_only = _Instances((H, W), scores=torch.tensor([0.5]), pred_classes=torch.tensor([1]))
    with pytest.raises(LabglassError, match="no pred_masks"):
        from_detectron2({"instances": box_only}, LABELS)


def test_masks_not_at_native_size_are_refused():
    inst = _Instances(
        (H, W),
        scores=torch.tensor([0.9]),
        pred_classes=torch.tensor([0]),
        pred_masks=torch.zeros(1, 28, 28, dtype=torch.bool),  # ROI masks, not pasted back
    )
    with pytest.raises(LabglassError, match="native resolution"):
        from_detectron2({"instances": inst}, LABELS)


def test_label_map_by_name_and_unknown_labels():
    lm = LabelMap(TAX, model_names={0: "glass_rod", 1: "beaker"})
    assert lm(np.array([1, 0])).tolist() == [TAX.by_name("beaker").id, TAX.by_name("glass_rod").id]
    with pytest.raises(LabglassError, match="no category"):
        LabelMap(TAX)(np.array([21]))  # index 21 -> id 22: not a category
    with pytest.raises(LabglassError, match="unknown category id"):
        LabelMap(TAX, explicit={0: 99})


def _fake_yolact_checkout(root, *, dcn: bool):
    for f in ("yolact.py", "layers/output_utils.py", "utils/augmentations.py"):
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        (root / f).write_text("# stand-in\n")
    (root / "data").mkdir(exist_ok=True)
    (root / "data/config.py").write_text(
        "yolact_base_config = None\nyolact_plus_base_config = None\n"
    )
    if dcn:
        (root / "external/DCNv2").mkdir(parents=True)
        (root / "external/DCNv2/_ext.cpython-311-x86_64-linux-gnu.so").write_bytes(b"")


def test_yolact_dry_run_checks_checkout_config_and_dcn(tmp_path):
    _fake_yolact_checkout(tmp_path, dcn=False)
    w = tmp_path / "w.pth"
    w.write_bytes(b"x")
    ok = dry_run("yolact", weights=w, settings={"checkout": str(tmp_path)})
    assert all(c.ok for c in ok), [c.line() for c in ok]
    pp = dry_run(
        "yolact++",
        weights=w,
        settings={"checkout": str(tmp_path), "config": "yolact_plus_base_config"},
    )
    assert [c.what for c in pp if not c.ok] == ["DCNv2 extension built"]
    bad = dry_run(
        "yolact",
        weights=tmp_path / "nope.pth",
        settings={"checkout": str(tmp_path), "config": "yolact_im999_config"},
    )
    failed = {c.what for c in bad if not c.ok}
    assert failed == {"config yolact_im999_config defined in data/config.py", "weights"}
    with pytest.raises(LabglassError, match="not a yolact checkout"):
        load_adapter("yolact", weights=w, settings={"checkout": str(tmp_path / "missing")})


@pytest.mark.skipif(importlib.util.find_spec("mmdet") is not None, reason="mmdet installed")
def test_solo_missing_framework_is_one_line_with_install_command(tmp_path, run_cli):
    with pytest.raises(MissingDependencyError, match=r"labglass_is\[baselines\]"):
        load_adapter("solo", weights=tmp_path / "w.pth")
    code, out, err = run_cli(
        "bench",
        "run",
        "--config",
        "baselines/solo.yaml",
        "--data",
        tmp_path / "gt.json",
        "--images",
        tmp_path,
        "--out",
        tmp_path / "r.json",
    )
    assert code == 1 and len(err.strip().splitlines()) == 1 and "[baselines]" in err
    code, out, _ = run_cli("bench", "run", "--config", "baselines/solo.yaml", "--dry-run")
    assert code == 1
    assert "[FAIL] python module mmdet" in out and "[FAIL] MMDetection model config" in out


@pytest.mark.skipif(importlib.util.find_spec("detectron2") is not None, reason="installed")
def test_pointrend_dry_run_and_missing_framework(tmp_path):
    cfg = tmp_path / "pointrend.yaml"
    cfg.write_text('_BASE_: "Base-PointRend-RCNN-FPN.yaml"\n')
    checks = dry_run("pointrend", weights=tmp_path / "w.pkl", model_config=cfg)
    state = {c.what: c.ok for c in checks}
    assert state["PointRend config"] and state["config uses the PointRend ROI heads"]
    assert not state["python module detectron2"] and not state["weights"]
    with pytest.raises(MissingDependencyError, match="detectron2"):
        load_adapter("pointrend", weights=tmp_path / "w.pkl", model_config=cfg)
