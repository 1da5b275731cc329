"""The taxonomy file, the atomic writer and the CLI shell."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from labglass_is import atomic
from labglass_is.errors import LabglassError
from labglass_is.masks import mask_box_xyxy
from labglass_is.predictions import InstancePredictions
from labglass_is.taxonomy import default_taxonomy, load_taxonomy

EXPECTED_ORDER = (
    "alcohol_lamp conical_flask glass_dropper_bottle round_bottom_flask separatory_funnel "
    "three_neck_flask beaker condenser distillation_flask dropper evaporating_dish funnel "
    "glass_rod graduated_cylinder jar medicine_spoon plastic_wash_bottle rubber_tube test_tube "
    "tube_brush volumetric_flask"
).split()


def test_taxonomy_matches_the_authors_order_and_ids():
    tax = default_taxonomy()
    assert tax.names == EXPECTED_ORDER
    assert tax.ids == list(range(1, 22))
    assert {tax.by_id(i).name for i in tax.slender_ids()} == {"glass_rod", "dropper"}
    # YOLO class index = id - 1 in the authors' config: glass_rod 12, dropper 9
    assert tax.by_name("glass_rod").id - 1 == 12 and tax.by_name("dropper").id - 1 == 9


def test_every_category_has_a_size_and_a_safety_box_that_encloses_it():
    for cat in default_taxonomy():
        assert cat.size is not None and cat.safety_box is not None
        assert all(b > s for b, s in zip(cat.safety_box, cat.size)), cat.name


@pytest.mark.parametrize(
    "text, needle",
    [
        ("categories: []", "non-empty"),
        ("categories: [{id: 1}]", "'id' and 'name'"),
        ("categories: [{id: x, name: a}]", "integer"),
        ("categories: [{id: 1, name: a}, {id: 1, name: b}]", "duplicate category ids"),
        ("categories: [{id: 0, name: a}]", ">= 1"),
        ("categories: [{id: 1, name: a, safety_box: [1, 2]}]", "3 numbers"),
        ("categories: [", "not valid YAML"),
    ],
)
def test_bad_category_files_name_the_problem(tmp_path: Path, text: str, needle: str):
    p = tmp_path / "cats.yaml"
    p.write_text(text)
    with pytest.raises(LabglassError) as err:
        load_taxonomy(p)
    assert needle in str(err.value)
    assert "\n" not in err.value.one_line()


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path: Path):
    target = tmp_path / "out.json"
    atomic.write_json(target, {"a": 1})
    with pytest.raises(ValueError):
        atomic.write_json(target, {"a": float("nan")})  # NaN is not JSON
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_predictions_to_coco_results_round_trip():
    from labglass_is.masks import rle_to_mask

    m = np.zeros((2, 20, 30), bool)
    m[0, 2:5, 3:9] = True
    m[1, 10:20, 0:30] = True
    p = InstancePredictions.from_masks(m, np.array([0.9, 0.3]), np.array([1, 7]))
    assert p.boxes.tolist() == [[3, 2, 9, 5], [0, 10, 30, 20]]
    res = p.to_coco_results(image_id=5)
    assert [r["category_id"] for r in res] == [1, 7]
    assert res[0]["bbox"] == [3.0, 2.0, 6.0, 3.0]
    assert np.array_equal(rle_to_mask(res[1]["segmentation"]).astype(bool), m[1])
    assert mask_box_xyxy(np.zeros((3, 3), bool)).tolist() == [0, 0, 0, 0]
    with pytest.raises(ValueError):
        InstancePredictions(m, np.array([0.5]), np.array([1]), np.zeros((1, 4)))


def test_cli_without_command_prints_help(run_cli):
    code, out, _ = run_cli()
    assert code == 2 and "labglass" in out


def test_the_packaged_file_reads_the_same_through_libyaml_and_the_user_file_path():
    from labglass_is import taxonomy as t

    fast = t.load_taxonomy()  # packaged: libyaml where available
    checked = t.load_taxonomy(t._PACKAGED)  # as a user's file: PyYAML's safe loader
    assert fast == checked and len(fast.names) == 21


def test_the_packaged_names_read_without_yaml_are_the_taxonomys() -> None:
    from labglass_is import taxonomy as tax

    assert tax._packaged_names() == {c.name for c in tax.default_taxonomy()}


def test_default_slender_among_parses_only_when_a_name_is_the_taxonomys(monkeypatch) -> None:
    from labglass_is import taxonomy as tax

    assert tax.default_slender_among(["glass_rod", "beaker", "person"]) == {"glass_rod"}
    assert tax.default_slender_among(["dropper"]) == {"dropper"}

    def no_parse():
        raise AssertionError("the packaged file was parsed")

    monkeypatch.setattr(tax, "default_taxonomy", no_parse)
    # COCO's names: "bottle" and "spoon" are inside taxonomy names, but no category is named so
    assert tax.default_slender_among(["person", "bottle", "spoon", "cup"]) == set()
