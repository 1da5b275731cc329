"""The benchmark's metrics: boundary F, matching, BF / slender BF, mAP, mIoU, validation, timing.

Definitions: docs/metrics.md. Public entry points are re-exported here.
"""

from .boundary import BoundaryScore, boundary_f_score, boundary_f_scores, boundary_map
from .coco_map import CocoEvalResult, coco_map
from .evaluate import EvalReport, evaluate
from .headline import HEADLINE_KEYS, Headline
from .matching import ImageMatches, Match, match_image
from .results import ResultsFinding, ValidatedResults, load_results, validate_results
from .timing import TimingStats, environment_record, measure_latency

__all__ = [
    "BoundaryScore",
    "CocoEvalResult",
    "EvalReport",
    "HEADLINE_KEYS",
    "Headline",
    "ImageMatches",
    "Match",
    "ResultsFinding",
    "TimingStats",
    "ValidatedResults",
    "boundary_f_score",
    "boundary_f_scores",
    "boundary_map",
    "coco_map",
    "environment_record",
    "evaluate",
    "load_results",
    "match_image",
    "measure_latency",
    "validate_results",
]
