"""The edge-yolo adapter on a random-initialised checkpoint of the project's model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from labglass_is.adapters import dry_run, load_adapter
from labglass_is.errors import LabglassError
from labglass_is.taxonomy import default_taxonomy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    from labglass_is.models.checkpoint import export_weights
    from labglass_is.models.model import build_model

    torch.manual_seed(0)
    model = build_model("full", 21, "n")
    p = tmp_path_factory.mktemp("edge") / "full-n.pt"
    export_weights(p, model, default_taxonomy())
    return p


def test_edge_yolo_predicts_at_native_size_and_describes_itself(ckpt):
    ad = load_adapter("edge-yolo", weights=ckpt, settings={"imgsz": 320, "conf": 0.0})
    frame = (np.random.default_rng(0).random((240, 320, 3)) * 255).astype(np.uint8)
    (p,) = ad.predict([frame])
    assert p.image_size == (240, 320)
    assert len(p) > 0 and set(p.category_ids.tolist()) <= set(range(1, 22))
    assert ad.forward_only(frame)() is not None
    meta = ad.metadata()
    assert meta.input_size == [256, 320]  # 240 padded up to a multiple of 32
    assert meta.params == sum(x.numel() for x in ad.predictor.model.parameters())
    assert meta.flops_g and meta.flops_g > 0 and meta.model == "full-n"


def test_edge_yolo_dry_run_and_bad_inputs(ckpt, tmp_path):
    assert all(c.ok for c in dry_run("edge-yolo", weights=ckpt))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert not all(c.ok for c in dry_run("edge-yolo", weights=junk))
    with pytest.raises(LabglassError):
        load_adapter("edge-yolo", weights=junk)
    with pytest.raises(LabglassError, match="needs --weights"):
        load_adapter("edge-yolo")


def test_edge_yolo_runs_at_the_size_the_checkpoint_was_trained_at(tmp_path):
    from labglass_is.models.checkpoint import export_weights
    from labglass_is.models.model import build_model

    model = build_model("baseline", 21, "n")
    trained = export_weights(
        tmp_path / "t.pt", model, default_taxonomy(), train_config={"imgsz": 128}
    )
    plain = export_weights(tmp_path / "p.pt", model, default_taxonomy())
    assert load_adapter("edge-yolo", weights=trained).settings["imgsz"] == 128
    assert load_adapter("edge-yolo", weights=plain).settings["imgsz"] == 640
    forced = load_adapter("edge-yolo", weights=trained, settings={"imgsz": 320})
    assert forced.settings["imgsz"] == 320
