"""Inference: letterbox, forward, NMS, masks assembled at each image's native resolution.

``Predictor(...).predict(images)`` takes BGR uint8 images (as OpenCV reads them) of any sizes
and returns one :class:`~labglass_is.predictions.InstancePredictions` per image. A single image
is letterboxed to the smallest multiple of 32 that holds it at ``imgsz`` (640x480 stays
640x480); a batch is padded to one common shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..predictions import InstancePredictions
from ..taxonomy import Taxonomy
from .checkpoint import load_model
from .data import PAD_VALUE
from .model import EdgeYOLO
from .nms import non_max_suppression


def _ceil32(v: float) -> int:
    return int(math.ceil(v / 32) * 32)


def inference_shape(h: int, w: int, imgsz: int) -> tuple[int, int, float]:
    """(H_in, W_in, ratio): the long side scaled to ``imgsz``, each side padded up to /32."""
    r = imgsz / max(h, w)
    return _ceil32(round(h * r)), _ceil32(round(w * r)), r


class Predictor:
    """Instance segmentation with an :class:`EdgeYOLO` (a checkpoint path or a model)."""

    def __init__(
        self,
        model: EdgeYOLO | str | Path,
        *,
        imgsz: int = 640,
        conf: float = 0.25,
        iou: float = 0.45,
        max_det: int = 100,
        device: str = "cpu",
        taxonomy: Taxonomy | None = None,
        multi_label: bool = False,
        half: bool = False,
        drop_empty: bool = True,
    ) -> None:
        if isinstance(model, (str, Path)):
            model, tax, _ = load_model(model)
            taxonomy = taxonomy or tax
        self.device = torch.device(device)
        self.half = half and self.device.type == "cuda"
        self.model = model.to(self.device).eval()
        if self.half:
            self.model.half()
        self.nc = model.nc
        self.class_ids = (
            np.array(taxonomy.ids, dtype=np.int64)
            if taxonomy is not None
            else np.arange(1, self.nc + 1, dtype=np.int64)
        )
        if len(self.class_ids) != self.nc:
            raise ValueError(f"taxonomy has {len(self.class_ids)} classes, model {self.nc}")
        self.imgsz, self.conf, self.iou, self.max_det = imgsz, conf, iou, max_det
        self.multi_label = multi_label
        # Like the authors' server: a detection whose mask is empty at native size is dropped.
        self.drop_empty = drop_empty

    def preprocess(self, images: Sequence[np.ndarray]) -> tuple[torch.Tensor, list[tuple]]:
        """Letterbox a batch into one (B, 3, H, W) float tensor; per image (r, top, left, h, w)."""
        shapes = [inference_shape(im.shape[0], im.shape[1], self.imgsz) for im in images]
        hb = max(s[0] for s in shapes)
        wb = max(s[1] for s in shapes)
        batch = np.full((len(images), hb, wb, 3), PAD_VALUE, np.uint8)
        metas = []
        import cv2

        for k, (im, (_, _, r)) in enumerate(zip(images, shapes)):
            h, w = im.shape[:2]
            nh, nw = round(h * r), round(w * r)
            top, left = (hb - nh) // 2, (wb - nw) // 2
            resized = (
                im
                if (nh, nw) == (h, w)
                else cv2.resize(
                    im, (nw, nh), interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR
                )
            )
            batch[k, top : top + nh, left : left + nw] = resized
            metas.append((r, top, left, h, w))
        x = torch.from_numpy(np.ascontiguousarray(batch[..., ::-1].transpose(0, 3, 1, 2)))
        x = x.to(self.device)
        x = x.half() if self.half else x.float()
        return x / 255.0, metas

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Model forward + NMS: per image (k, 6 + nm) detections, and the prototypes."""
        raw, proto, _ = self.model(x, return_edge=False)
        decoded = self.model.head.decode(raw).float()
        dets = non_max_suppression(
            decoded,
            self.nc,
            conf=self.conf,
            iou=self.iou,
            max_det=self.max_det,
            multi_label=self.multi_label,
        )
        return dets, proto.float()

    def assemble(
        self, det: torch.Tensor, proto: torch.Tensor, meta: tuple, input_hw: tuple[int, int]
    ) -> InstancePredictions:
        """Masks and boxes of one image back at its native resolution."""
        r, top, left, h, w = meta
        if det.shape[0] == 0:
            return InstancePredictions.empty(h, w)
        nm = proto.shape[0]
        boxes = det[:, :4].clone()
        boxes[:, [0, 2]] = ((boxes[:, [0, 2]] - left) / r).clamp(0, w)
        boxes[:, [1, 3]] = ((boxes[:, [1, 3]] - top) / r).clamp(0, h)
        nh, nw = round(h * r), round(w * r)
        masks = np.zeros((det.shape[0], h, w), dtype=bool)
        cols = torch.arange(w, device=det.device, dtype=torch.float32)[None, None, :]
        rows = torch.arange(h, device=det.device, dtype=torch.float32)[None, :, None]
        for s in range(0, det.shape[0], 32):  # chunks bound the memory of full-size maps
            coef = det[s : s + 32, 6 : 6 + nm]
            logits = (coef @ proto.view(nm, -1)).view(-1, 1, *proto.shape[1:]).transpose(0, 1)
            up = F.interpolate(logits, size=input_hw, mode="bilinear", align_corners=False)
            up = up[:, :, top : top + nh, left : left + nw]
            native = F.interpolate(up, size=(h, w), mode="bilinear", align_corners=False)[0]
            b = boxes[s : s + 32]
            inside = (
                (cols >= b[:, 0, None, None].floor())
                & (cols < b[:, 2, None, None].ceil())
                & (rows >= b[:, 1, None, None].floor())
                & (rows < b[:, 3, None, None].ceil())
            )
            masks[s : s + 32] = ((native > 0) & inside).cpu().numpy()
        cls_idx = det[:, 5].long().cpu().numpy()
        out = InstancePredictions(
            masks=masks,
            scores=det[:, 4].cpu().numpy(),
            category_ids=self.class_ids[cls_idx],
            boxes=boxes.cpu().numpy(),
        )
        if self.drop_empty:
            out = out.select(masks.reshape(len(masks), -1).any(1))
        return out

    def predict(
        self, images: Sequence[np.ndarray], batch_size: int = 8
    ) -> list[InstancePredictions]:
        """Detections for each BGR uint8 image, masks at the image's own size."""
        out: list[InstancePredictions] = []
        for s in range(0, len(images), batch_size):
            chunk = list(images[s : s + batch_size])
            x, metas = self.preprocess(chunk)
            dets, proto = self.forward(x)
            for det, p, meta in zip(dets, proto, metas):
                out.append(self.assemble(det, p, meta, tuple(x.shape[2:])))
        return out

    def predict_one(self, image: np.ndarray) -> InstancePredictions:
        return self.predict([image], batch_size=1)[0]


def predict_folder(
    weights: str | Path,
    folder: str | Path,
    *,
    data: str | Path | None = None,
    imgsz: int = 640,
    conf: float = 0.25,
    iou: float = 0.45,
    max_det: int = 100,
    batch: int = 1,
    device: str = "cpu",
    progress: bool = True,
) -> tuple[list[dict], int]:
    """COCO results for the images of ``folder`` (those named by ``data`` with their ids, or
    every image file in sorted order with ids 1..N); returns (results, number of images).
    ``progress``: a bar on a terminal, timed lines on stderr otherwise."""
    from ..errors import LabglassError
    from ..io.coco import read_coco
    from .data import read_image

    folder = Path(folder)
    predictor = Predictor(weights, imgsz=imgsz, conf=conf, iou=iou, max_det=max_det, device=device)
    if data is not None:
        ds = read_coco(data)
        items = [(r.id, lambda r=r: read_image(folder, r)) for r in ds.images]
    else:
        import cv2

        files = sorted(
            p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png", ".bmp")
        )
        if not files:
            raise LabglassError("no images (.jpg/.jpeg/.png/.bmp) in folder", path=folder)

        from ..io.image_files import read_image_cv2

        def _read(p: Path):
            im = read_image_cv2(p, cv2.IMREAD_COLOR)
            if im is None:
                raise LabglassError("unreadable image", path=p)
            return im

        items = [(i + 1, lambda p=p: _read(p)) for i, p in enumerate(files)]
    from ..progress import Progress

    results: list[dict] = []
    bar = Progress(len(items), "predict", unit="img", enabled=progress)
    for s in range(0, len(items), batch):
        chunk = items[s : s + batch]
        preds = predictor.predict([load() for _, load in chunk], batch_size=batch)
        for (iid, _), p in zip(chunk, preds):
            results.extend(p.to_coco_results(iid))
        bar.update(len(chunk))
    bar.close()
    return results, len(items)
