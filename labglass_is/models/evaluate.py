"""Validation during training: predict the validation images, score them with the benchmark.

Scoring is :func:`labglass_is.metrics.evaluate` itself (BF at 2 px on predictions with score >=
0.25, slender BF, mIoU, mask and box mAP from pycocotools), so a training log and a benchmark
record of the same predictions hold the same numbers under the same names
(:class:`~labglass_is.metrics.headline.Headline`, percent).
"""

from __future__ import annotations

from pathlib import Path

from ..dataset import Dataset
from ..metrics.evaluate import evaluate
from ..metrics.headline import Headline
from ..metrics.results import drop_exact_duplicates
from ..predictions import InstancePredictions
from .data import read_image
from .model import EdgeYOLO
from .predict import Predictor


def predict_dataset(
    predictor: Predictor, dataset: Dataset, image_dir: str | Path, batch_size: int = 4
) -> dict[int, InstancePredictions]:
    """Predictions for every image of ``dataset``, by image id."""
    out: dict[int, InstancePredictions] = {}
    recs = dataset.images
    for s in range(0, len(recs), batch_size):
        chunk = recs[s : s + batch_size]
        images = [read_image(Path(image_dir), r) for r in chunk]
        for r, p in zip(chunk, predictor.predict(images, batch_size=batch_size)):
            out[r.id] = p
    return out


def fitness(h: Headline) -> float:
    """The training checkpoint's selection score, as in YOLOv5: 0.1 mAP50 + 0.9 mAP50:95 summed
    over mask and box, in percent (an undefined mAP counts 0)."""
    return 0.1 * (h.score("mAP50") + h.score("box_mAP50")) + 0.9 * (
        h.score("mAP50_95") + h.score("box_mAP50_95")
    )


def validate(
    model: EdgeYOLO,
    dataset: Dataset,
    image_dir: str | Path,
    *,
    imgsz: int = 640,
    conf: float = 0.001,
    iou: float = 0.6,
    max_det: int = 100,
    device: str = "cpu",
) -> Headline:
    """The headline numbers of ``model`` on ``dataset`` (percent; see :func:`fitness`)."""
    was_training = model.training
    predictor = Predictor(
        model,
        imgsz=imgsz,
        conf=conf,
        iou=iou,
        max_det=max_det,
        device=device,
        taxonomy=dataset.taxonomy,
    )
    try:
        preds = predict_dataset(predictor, dataset, image_dir)
    finally:
        model.train(was_training)
    results = [r for iid, p in preds.items() for r in p.to_coco_results(iid)]
    # the results validator refuses exact duplicates, which two anchors on one object can yield
    results, _ = drop_exact_duplicates(results)
    return evaluate(dataset, results, score_sweep=None, progress=False).headline()
