"""Everything drawn on one frame: the image, GT masks/outlines/boxes/edge targets, predictions.

Coordinates follow Rerun's 2D image space, which is also the pycocotools convention the dataset
uses: pixel (column j, row i) covers ``[j, j+1) x [i, i+1)``, so polygon vertices go in as they
are and traced mask contours (through pixel centres) are shifted by half a pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..dataset import IGNORE_ALL_ID, Image, Instance
from ..label_map import IGNORE_LABEL
from ..predictions import InstancePredictions
from ..taxonomy import Taxonomy
from . import entities as E
from .annotation_context import FALSE_POSITIVE_COLOR, IGNORE_COLOR, MATCHED_COLOR, MISS_COLOR
from .frame_scores import FrameScore

# The formats the viewer decodes itself; anything else is transcoded to PNG (still logged encoded,
# losslessly) because Rerun refuses an encoded image whose media type it does not know.
_MEDIA_TYPES = {
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".png": "image/png",
}


def media_type(path: Path) -> str | None:
    """The MIME type Rerun decodes for this file, or None when it needs transcoding."""
    return _MEDIA_TYPES.get(path.suffix.lower())


def encoded_image_bytes(path: Path) -> tuple[bytes, str] | None:
    """(bytes, media type) to log for an image file; None if it is missing or undecodable.

    JPEG and PNG files go in as they are (their own bytes); other formats (BMP, TIFF, WebP...)
    are decoded once and re-encoded as PNG.
    """
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        return None
    from ..io.image_files import ImageFileError, decode_image_cv2, probe_image_bytes

    kind = media_type(path)
    try:
        if kind is not None:
            # the viewer decodes these bytes itself: no image, or a bomb, never reaches it
            probe_image_bytes(data, path=path, exif=False)
            return data, kind
        pixels = decode_image_cv2(data, cv2.IMREAD_UNCHANGED, path=path)
    except ImageFileError:
        return None
    if pixels is None:
        return None
    ok, buf = cv2.imencode(".png", pixels)
    return (buf.tobytes(), "image/png") if ok else None


def mask_outlines(mask: np.ndarray) -> list[np.ndarray]:
    """Closed outlines (outer boundaries and holes) of a binary mask, in image coordinates."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        pts = c.reshape(-1, 2).astype(np.float64) + 0.5
        out.append(np.vstack([pts, pts[:1]]))
    return out


def edge_target(masks: np.ndarray, kind: str = "contour", ratio: int = 4) -> np.ndarray:
    """The edge-branch training target of a frame, brought back to native size (nearest).

    The model package's own label builder makes the target at 1/``ratio`` of the input (the
    authors' ``reference`` recipe or the ``contour`` one), so the annotator sees exactly what
    the edge branch learns, fragments of thin rods included; ``ratio=1`` gives the full-size
    band.
    """
    from ..models.targets import edge_label

    h, w = masks.shape[1:] if masks.ndim == 3 else (0, 0)
    if len(masks) == 0:
        return np.zeros((h, w), dtype=bool)
    small = edge_label(list(masks.astype(np.uint8)), (h, w), kind=kind, ratio=ratio)
    if ratio == 1:
        return small > 0.5
    big = np.kron(small > 0.5, np.ones((ratio, ratio), dtype=bool))
    out = np.zeros((h, w), dtype=bool)
    out[: big.shape[0], : big.shape[1]] = big[:h, :w]
    return out


def edge_class_image(edges: np.ndarray, classes: np.ndarray, reach: int) -> np.ndarray:
    """Colour edge pixels by the class of the nearest instance (within ``reach`` px).

    Edge targets are a class-free union; a grey dilation of the class image gives each edge
    pixel the class of the silhouette it outlines, so edges show in their class colour.
    """
    k = 2 * max(int(reach), 1) + 1
    near = cv2.dilate(classes, np.ones((k, k), np.uint8))
    return np.where(edges, near, 0).astype(classes.dtype)


def class_image(
    masks: np.ndarray, class_ids: list[int], height: int, width: int, order: np.ndarray
) -> np.ndarray:
    """A class-id image; instances painted in ``order`` (later ones end up on top)."""
    dtype = np.uint8 if max(class_ids, default=0) < 256 else np.uint16
    img = np.zeros((height, width), dtype=dtype)
    for i in order:
        img[masks[i]] = class_ids[i]
    return img


def _closed(poly: np.ndarray) -> np.ndarray:
    p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    return np.vstack([p, p[:1]])


def _instance_outlines(inst: Instance, mask: np.ndarray) -> list[np.ndarray]:
    if inst.polygons:
        return [_closed(p) for p in inst.polygons]
    return mask_outlines(mask)


def _xywh_to_mins_sizes(boxes: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return arr[:, :2], arr[:, 2:]


@dataclass
class GroundTruth:
    """The decoded GT of one frame, computed once and shared by scoring and drawing."""

    masks: np.ndarray  # (N, H, W) bool, every instance (crowd/ignore included)
    scored: np.ndarray  # (N,) bool: not crowd, not ignore

    @classmethod
    def of(cls, image: Image) -> GroundTruth:
        h, w = image.height, image.width
        if not image.instances:
            return cls(np.zeros((0, h, w), dtype=bool), np.zeros(0, dtype=bool))
        # a box-only instance has no mask: drawn by its box alone
        masks = np.stack(
            [
                np.zeros((h, w), bool) if inst.box_only else inst.mask(h, w).astype(bool)
                for inst in image.instances
            ]
        )
        scored = np.array([not (i.iscrowd or i.ignore) for i in image.instances], dtype=bool)
        return cls(masks, scored)


def _label_gt(inst: Instance, name: str) -> str:
    return f"{name} #{inst.id}" if inst.id is not None else name


def log_image(rec, image_path: Path) -> bool:
    """Log the frame's image as encoded bytes; False when it is missing or unreadable."""
    import rerun as rr

    encoded = encoded_image_bytes(image_path)
    if encoded is None:
        return False
    data, kind = encoded
    rec.log(E.IMAGE, rr.EncodedImage(contents=data, media_type=kind))
    return True


def log_ground_truth(
    rec,
    image: Image,
    gt: GroundTruth,
    taxonomy: Taxonomy,
    *,
    edge_kind: str = "contour",
    edge_ratio: int = 4,
) -> None:
    """GT masks (segmentation image), outlines, labelled boxes, edge targets, ignore regions."""
    import rerun as rr

    h, w = image.height, image.width
    idx = np.nonzero(gt.scored)[0]
    ignore_idx = np.nonzero(~gt.scored)[0]
    cats = [inst.category_id for inst in image.instances]
    # a class-agnostic ignore region (category IGNORE_ALL_ID) has no taxonomy name
    names = [IGNORE_LABEL if c == IGNORE_ALL_ID else taxonomy.by_id(c).name for c in cats]
    areas = gt.masks.reshape(len(gt.masks), -1).sum(axis=1) if len(gt.masks) else np.zeros(0)
    # larger instances first, so a small vessel in front of a big one stays visible
    order = idx[np.argsort(-areas[idx], kind="stable")] if len(idx) else idx
    classes = class_image(gt.masks, cats, h, w, order)
    rec.log(E.GT_MASKS, rr.SegmentationImage(classes, opacity=0.45))

    strips, strip_ids, strip_labels = [], [], []
    for i in idx:
        inst = image.instances[i]
        for k, s in enumerate(_instance_outlines(inst, gt.masks[i])):
            strips.append(s)
            strip_ids.append(cats[i])
            strip_labels.append(_label_gt(inst, names[i]) if k == 0 else "")
    rec.log(
        E.GT_OUTLINES,
        rr.LineStrips2D(
            strips, class_ids=strip_ids, labels=strip_labels, radii=1.0, show_labels=False
        ),
    )
    if len(idx):
        mins, sizes = _xywh_to_mins_sizes([image.instances[i].bbox(h, w) for i in idx])
        rec.log(
            E.GT_BOXES,
            rr.Boxes2D(
                mins=mins,
                sizes=sizes,
                class_ids=[cats[i] for i in idx],
                labels=[_label_gt(image.instances[i], names[i]) for i in idx],
            ),
        )
    else:
        rec.log(E.GT_BOXES, rr.Clear(recursive=False))
    edges = edge_target(gt.masks[idx], edge_kind, edge_ratio)
    rec.log(
        E.GT_EDGES,
        rr.SegmentationImage(edge_class_image(edges, classes, edge_ratio), draw_order=2.0),
    )
    ig_strips, ig_labels = [], []
    for members in _ignore_groups(image, ignore_idx):
        inst = image.instances[members[0]]
        kind = "ignore" if inst.ignore else "crowd"
        if inst.attributes.get("ignore_scope") == "all":
            what = "all classes"
        else:
            what = ", ".join(dict.fromkeys(names[i] for i in members))
        for k, s in enumerate(_instance_outlines(inst, gt.masks[members[0]])):
            ig_strips.append(s)
            ig_labels.append(f"{kind}: {what}" if k == 0 else "")
    rec.log(
        E.GT_IGNORE, rr.LineStrips2D(ig_strips, colors=IGNORE_COLOR, labels=ig_labels, radii=1.0)
    )


def _ignore_groups(image: Image, indices: np.ndarray) -> list[list[int]]:
    """Crowd/ignore instances grouped by identical geometry.

    A class-free ignore region (LabelMe ``__ignore__``) is stored once per category so that the
    evaluator ignores it for every class; it is one region to the annotator, drawn once.
    """
    groups: dict[tuple, list[int]] = {}
    for i in indices:
        inst = image.instances[i]
        if inst.polygons:
            geom: tuple = ("poly", tuple(np.round(np.concatenate(inst.polygons), 3).ravel()))
        else:
            geom = ("rle", str(inst.rle["counts"]))  # type: ignore[index]
        groups.setdefault((bool(inst.ignore), geom), []).append(int(i))
    return list(groups.values())


def prediction_label(name: str, score: float, iou: float | None, f: float | None) -> str:
    """``beaker 0.91 | IoU 0.834 | BF 0.812``; unmatched predictions are ``FP beaker 0.40``."""
    if iou is None or f is None:
        return f"FP {name} {score:.2f}"
    return f"{name} {score:.2f} | IoU {iou:.3f} | BF {f:.3f}"


def log_predictions(
    rec,
    image: Image,
    pred: InstancePredictions,
    score: FrameScore,
    taxonomy: Taxonomy,
) -> list[str]:
    """Predictions at or above the score threshold, labelled with score, IoU and BF.

    Masks are shown in their class colour; outlines and boxes in their status colour (matched,
    false positive, inside an ignore region); GT instances no prediction matched get a red
    ``MISS`` box. Returns the labels, in prediction order.
    """
    import rerun as rr

    h, w = image.height, image.width
    shown = np.array(sorted(set(range(len(pred))) - set(score.below_threshold)), dtype=np.int64)
    matched = score.match_of_pred()
    ignored = set(score.ignored)
    cats = [int(c) for c in pred.category_ids]
    labels: list[str] = []
    colors: list[tuple[int, int, int, int] | None] = []
    for i in shown:
        name = taxonomy.by_id(cats[i]).name
        if i in matched:
            m = matched[i]
            labels.append(prediction_label(name, pred.scores[i], m.iou, m.f))
            colors.append(MATCHED_COLOR)
        elif i in ignored:
            labels.append(f"in ignore region: {name} {pred.scores[i]:.2f}")
            colors.append(IGNORE_COLOR)
        else:
            labels.append(prediction_label(name, pred.scores[i], None, None))
            colors.append(FALSE_POSITIVE_COLOR)
    # the highest score painted last, on top
    order = np.argsort(pred.scores[shown], kind="stable") if len(shown) else shown
    masks = pred.masks[shown] if len(shown) else np.zeros((0, h, w), bool)
    rec.log(
        E.PRED_MASKS,
        rr.SegmentationImage(
            class_image(masks, [cats[i] for i in shown], h, w, order), opacity=0.35, draw_order=1.0
        ),
    )
    strips, strip_ids, strip_colors = [], [], []
    for k, i in enumerate(shown):
        for s in mask_outlines(pred.masks[i]):
            strips.append(s)
            strip_ids.append(cats[i])
            strip_colors.append(colors[k])
    rec.log(E.PRED_OUTLINES, _strips_with_colors(rr, strips, strip_ids, strip_colors, taxonomy))
    if len(shown):
        b = pred.boxes[shown]
        rec.log(
            E.PRED_BOXES,
            rr.Boxes2D(
                mins=b[:, :2],
                sizes=b[:, 2:] - b[:, :2],
                class_ids=[cats[i] for i in shown],
                labels=labels,
                colors=_resolve_colors(colors, [cats[i] for i in shown], taxonomy),
            ),
        )
    else:
        rec.log(E.PRED_BOXES, rr.Clear(recursive=False))
    if score.misses:
        mins, sizes = _xywh_to_mins_sizes([image.instances[i].bbox(h, w) for i in score.misses])
        rec.log(
            E.PRED_MISSES,
            rr.Boxes2D(
                mins=mins,
                sizes=sizes,
                colors=MISS_COLOR,
                radii=2.0,
                labels=[
                    f"MISS {taxonomy.by_id(image.instances[i].category_id).name}"
                    for i in score.misses
                ],
            ),
        )
    else:
        rec.log(E.PRED_MISSES, rr.Clear(recursive=False))
    return labels


def _resolve_colors(colors, class_ids, taxonomy: Taxonomy) -> list[tuple[int, int, int, int]]:
    from .annotation_context import color_of

    return [c if c is not None else color_of(taxonomy, k) for c, k in zip(colors, class_ids)]


def _strips_with_colors(rr, strips, class_ids, colors, taxonomy: Taxonomy):
    return rr.LineStrips2D(
        strips,
        class_ids=class_ids,
        colors=_resolve_colors(colors, class_ids, taxonomy) if strips else None,
        radii=1.0,
    )


def clear_predictions(rec) -> None:
    """Remove the previous frame's predictions (a frame without predictions shows none)."""
    import rerun as rr

    rec.log(E.PRED, rr.Clear(recursive=True))
