"""labglass_is: dataset tooling and benchmark suite for transparent laboratory glassware.

The main path through the library, one call per stage (each name resolves on first use, so
``import labglass_is`` stays instant):

- :class:`Dataset`: the canonical in-memory dataset every reader produces::

      ds, notes = labglass_is.read_dataset("labelme", "annotations/")
      print(len(ds), ds.num_instances, ds.instances_per_category())

- :func:`read_dataset` / :func:`write_dataset`: one entry per format, typed options::

      ds, _ = labglass_is.read_dataset("coco", "train.json")
      labglass_is.write_dataset("yolo_seg", ds, "yolo/", YoloSegWriteOptions(image_root="img/"))

- :func:`convert`: read, map labels onto the target categories, write, with a lossy report::

      report = labglass_is.convert("labelme/", "dataset.json", None, "coco")
      print(report.summary())

- :func:`split_dataset`: train/val/test with no video (or scene, cluster) in two splits::

      result = labglass_is.split_dataset(ds, (0.7, 0.1, 0.2), group_by="video", seed=0)

- :func:`evaluate`: BF, slender BF, mAP and mIoU of a COCO results file (``docs/metrics.md``)::

      report = labglass_is.evaluate("test.json", "results.json")
      print(report.headline().BF, report.headline().mAP50)

- :func:`boundary_f_score`: the boundary F-score of one pair of masks at 2 px::

      f, precision, recall = labglass_is.boundary_f_score(pred_mask, gt_mask, tolerance=2.0)

- :func:`triangulate_rays`: the least-squares point of camera rays (``docs/geometry.md``)::

      tri = labglass_is.triangulate_rays(origins, directions)  # (R, 3) each
      print(tri.points, tri.min_eigenvalue)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lazy import lazy_exports

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    "Dataset": "labglass_is.dataset",
    "read_dataset": "labglass_is.io",
    "write_dataset": "labglass_is.io",
    "convert": "labglass_is.conversion",
    "split_dataset": "labglass_is.splits",
    "evaluate": "labglass_is.metrics",
    "boundary_f_score": "labglass_is.metrics",
    "triangulate_rays": "labglass_is.geometry",
}

__all__ = [
    "Dataset",
    "__version__",
    "boundary_f_score",
    "convert",
    "evaluate",
    "read_dataset",
    "split_dataset",
    "triangulate_rays",
    "write_dataset",
]

if TYPE_CHECKING:
    from .conversion import convert
    from .dataset import Dataset
    from .geometry import triangulate_rays
    from .io import read_dataset, write_dataset
    from .metrics import boundary_f_score, evaluate
    from .splits import split_dataset

# Lazy, so that `labglass --help` does not pay for numpy, OpenCV and pycocotools.
__getattr__ = lazy_exports(__name__, _EXPORTS, globals())
