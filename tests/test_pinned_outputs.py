"""Refactors must not change outputs: conversions byte for byte, evaluation numbers exactly.

The fingerprints in ``tests/pinned/pins.json`` were made by ``tests/pinned/make_pins.py`` from the
code before the readers were consolidated; regenerate them only for an intended, reviewed output
change. The stored leaderboard's own re-scoring is pinned by
``test_leaderboard_build.py::test_committed_leaderboard_reproduces``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from conftest import fixture_path

PINNED = Path(__file__).resolve().parent / "pinned"


def _maker():
    spec = importlib.util.spec_from_file_location("make_pins", PINNED / "make_pins.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PINS = json.loads((PINNED / "pins.json").read_text())


@pytest.mark.parametrize("name", sorted(PINS["conversions"]))
def test_conversion_output_is_byte_identical(name, tmp_path):
    fixture_path()
    maker = _maker()
    argv = dict(maker.CONVERSIONS)[name]
    assert maker.run_conversion(argv, tmp_path) == PINS["conversions"][name]


@pytest.mark.parametrize("results", sorted(PINS["eval"]))
def test_eval_record_of_the_coco_fixture_is_unchanged(results, tmp_path):
    fixture_path()
    record = _maker().eval_record(results, tmp_path)
    assert record == PINS["eval"][results]
    if "segm" in results:  # the official printed figure, as a readable anchor
        assert record["coco"]["segm"]["stats"]["AP"] == 0.3195452758576433
