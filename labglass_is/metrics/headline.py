"""The benchmark's headline numbers, each under one name and in one unit.

Scores are in percent (100 x the fractions of the detailed report); counts are integers. A value
that is undefined is ``None``: slender BF when the GT has no slender instance, an mAP when there
is no GT to average over or mAP was not computed, Boundary AP unless asked for. The definitions
are those of docs/metrics.md; the names are listed in its section "Headline numbers and their
names". Evaluation records (``headline_percent``), training logs, benchmark records and the
leaderboard all carry these names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

#: Scores, in percent, in the order every record lists them.
SCORE_KEYS: tuple[str, ...] = (
    "BF",
    "BF_matched",
    "slender_BF",
    "slender_BF_matched",
    "mAP50",
    "mAP75",
    "mAP50_95",
    "box_mAP50",
    "box_mAP50_95",
    "boundary_AP",
    "mIoU",
    "mIoU_reference",
)
#: Counts: matches at the score threshold, then the sizes of the GT and of the results.
COUNT_KEYS: tuple[str, ...] = ("TP", "FP", "FN", "n_images", "n_gt", "n_pred")
HEADLINE_KEYS: tuple[str, ...] = SCORE_KEYS + COUNT_KEYS

#: How tables and logs print each number.
LABELS: dict[str, str] = {
    "BF": "BF",
    "BF_matched": "BF-matched",
    "slender_BF": "slender BF",
    "slender_BF_matched": "slender BF-matched",
    "mAP50": "mAP50",
    "mAP75": "mAP75",
    "mAP50_95": "mAP50:95",
    "box_mAP50": "box mAP50",
    "box_mAP50_95": "box mAP50:95",
    "boundary_AP": "boundary AP",
    "mIoU": "mIoU",
    "mIoU_reference": "mIoU (reference)",
    "TP": "TP",
    "FP": "FP",
    "FN": "FN",
    "n_images": "images",
    "n_gt": "GT",
    "n_pred": "predictions",
}


def percent(fraction: float | None) -> float | None:
    """A fraction in [0, 1] as percent; None stays None."""
    return None if fraction is None else 100.0 * float(fraction)


def percent_ap(stat: float | None) -> float | None:
    """A pycocotools summary stat as percent; its -1 (no GT to average over) is undefined."""
    return None if stat is None or stat < 0 else 100.0 * float(stat)


def headline_problem(values: Mapping[str, Any]) -> tuple[str, str] | None:
    """The first key of ``values`` that cannot be a headline number, and why; None if all can.

    Keys must be headline names; scores finite numbers or None; counts non-negative integers or
    None. Missing keys are allowed (a record written before a number existed).
    """
    for key, v in values.items():
        if key not in HEADLINE_KEYS:
            return key, f"{key!r} is not a headline name (names: {', '.join(HEADLINE_KEYS)})"
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return key, f"headline {key} must be a finite number or null, got {v!r}"
        if key in COUNT_KEYS and (v < 0 or float(v) != int(v)):
            return key, f"headline {key} must be a count (integer >= 0), got {v!r}"
    return None


@dataclass(frozen=True)
class Headline:
    """The headline numbers of one evaluation (scores in percent, counts as integers)."""

    BF: float | None = None
    BF_matched: float | None = None
    slender_BF: float | None = None
    slender_BF_matched: float | None = None
    mAP50: float | None = None
    mAP75: float | None = None
    mAP50_95: float | None = None
    box_mAP50: float | None = None
    box_mAP50_95: float | None = None
    boundary_AP: float | None = None
    mIoU: float | None = None
    mIoU_reference: float | None = None
    TP: int | None = None
    FP: int | None = None
    FN: int | None = None
    n_images: int | None = None
    n_gt: int | None = None
    n_pred: int | None = None

    def to_dict(self) -> dict[str, float | int | None]:
        """Every number under its name, in :data:`HEADLINE_KEYS` order (JSON-ready)."""
        return {k: getattr(self, k) for k in HEADLINE_KEYS}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Headline:
        """The inverse of :meth:`to_dict`; missing keys are None.

        Raises ValueError naming the key for an unknown name or a value that is not a number of
        the right kind (see :func:`headline_problem`).
        """
        problem = headline_problem(values)
        if problem is not None:
            raise ValueError(problem[1])
        kw: dict[str, Any] = {}
        for key in HEADLINE_KEYS:
            v = values.get(key)
            if v is not None:
                v = int(v) if key in COUNT_KEYS else float(v)
            kw[key] = v
        return cls(**kw)

    def score(self, key: str) -> float:
        """A score for arithmetic (training fitness): an undefined one counts as 0."""
        if key not in SCORE_KEYS:
            raise KeyError(f"{key!r} is not a headline score")
        v = getattr(self, key)
        return 0.0 if v is None else float(v)
