"""The headline type: one name and one unit per number, everywhere a number is written."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from labglass_is.metrics.headline import (
    COUNT_KEYS,
    HEADLINE_KEYS,
    LABELS,
    SCORE_KEYS,
    Headline,
    headline_problem,
    percent,
    percent_ap,
)

ROOT = Path(__file__).resolve().parent.parent
PINS = json.loads((ROOT / "tests" / "pinned" / "pins.json").read_text())


def test_fields_keys_and_labels_agree() -> None:
    assert tuple(f.name for f in dataclasses.fields(Headline)) == HEADLINE_KEYS
    assert set(SCORE_KEYS).isdisjoint(COUNT_KEYS)
    assert set(LABELS) == set(HEADLINE_KEYS)


def test_names_are_the_documented_ones() -> None:
    text = (ROOT / "docs" / "metrics.md").read_text(encoding="utf-8")
    section = text.split("## Headline numbers and their names")[1].split("\n## ")[0]
    named = re.findall(r"`([A-Za-z0-9_]+)`", section.split("carries the numbers above")[1])
    assert set(named) == set(HEADLINE_KEYS)


@pytest.mark.parametrize("results", sorted(PINS["eval"]))
def test_pinned_eval_record_round_trips(results: str) -> None:
    stored = PINS["eval"][results]["headline_percent"]
    h = Headline.from_dict(stored)
    assert h.to_dict() == stored
    assert list(h.to_dict()) == list(HEADLINE_KEYS)  # the record's key order
    assert Headline.from_dict(h.to_dict()) == h


def test_missing_keys_are_undefined_and_types_are_normalised() -> None:
    h = Headline.from_dict({"BF": 50, "TP": 3.0})
    assert h.BF == 50.0 and isinstance(h.BF, float)
    assert h.TP == 3 and isinstance(h.TP, int)
    assert h.mAP50 is None and h.n_images is None
    assert h.score("mAP50") == 0.0 and h.score("BF") == 50.0
    with pytest.raises(KeyError):
        h.score("TP")


@pytest.mark.parametrize(
    "values, key, words",
    [
        ({"bf": 50.0}, "bf", "not a headline name"),
        ({"mAP50": "high"}, "mAP50", "finite number or null"),
        ({"BF": float("nan")}, "BF", "finite number or null"),
        ({"BF": True}, "BF", "finite number or null"),
        ({"TP": 2.5}, "TP", "count"),
        ({"FN": -1}, "FN", "count"),
    ],
)
def test_bad_values_are_named(values: dict, key: str, words: str) -> None:
    problem = headline_problem(values)
    assert problem is not None and problem[0] == key and words in problem[1]
    with pytest.raises(ValueError, match=words):
        Headline.from_dict(values)


def test_percent_helpers() -> None:
    assert percent(0.25) == 25.0 and percent(None) is None
    assert percent_ap(-1.0) is None and percent_ap(0.5) == 50.0


def test_training_fitness_is_on_the_headline() -> None:
    from labglass_is.models.evaluate import fitness

    h = Headline(mAP50=80.0, mAP50_95=50.0, box_mAP50=None, box_mAP50_95=40.0)
    assert fitness(h) == pytest.approx(0.1 * 80.0 + 0.9 * (50.0 + 40.0))
