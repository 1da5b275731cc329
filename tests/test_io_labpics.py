"""The LabPics V2 reader on folders built here in LabPics' own layout (its data is CC BY-NC-ND,
so none of it is shipped): one folder per image with Image.jpg, Data.json, Vessels/<id>.png
(small integer values, colour or grey PNGs), MaterialsAndParts/, SemanticMaps/ and Ignore.png.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image as PILImage

from labglass_is.conversion import convert
from labglass_is.errors import LabglassError
from labglass_is.io.formats import detect_format, read_dataset
from labglass_is.io.labpics import vessel_label
from labglass_is.io.options import LabpicsReadOptions

ANN = Path(__file__).resolve().parent.parent / "annotations"
W, H = 64, 48


def _png(path: Path, mask: np.ndarray, value: int, colour: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = (mask > 0).astype(np.uint8) * value
    if colour:  # LabPics masks are often 3-channel PNGs with the value in every channel
        arr = np.stack([arr] * 3, axis=2)
    PILImage.fromarray(arr).save(path)


def _box(y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    m = np.zeros((H, W), dtype=np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def _vessel(k: int, types: list[str], transparent: bool = True, part: bool = False) -> dict:
    # the fields of a LabPics V2 vessel record, in its own spelling
    return {
        "MaskFilePath": f"/Vessels/{k}.png",
        "VesselType_ClassNames": types,
        "VesselType_ClassIDs": list(range(1, len(types) + 1)),
        "IsTransparent": transparent,
        "IsPart": part,
        "All_ClassNames": types,
        "Indx": k,
    }


def _sample(folder: Path, vessels: dict[str, tuple[dict, np.ndarray]], ignore=None) -> None:
    folder.mkdir(parents=True)
    PILImage.new("RGB", (W, H), (90, 120, 150)).save(folder / "Image.jpg")
    for k, (rec, mask) in vessels.items():
        _png(folder / rec["MaskFilePath"].lstrip("/"), mask, value=int(k) % 7 + 1, colour=k != "1")
    liquid = _box(30, 40, 10, 20)
    _png(folder / "MaterialsAndParts" / "1.png", liquid, 1, colour=True)
    _png(folder / "SemanticMaps" / "FullImage" / "Liquid.png", liquid, 1, colour=False)
    if ignore is not None:
        _png(folder / "Ignore.png", ignore, 1, colour=False)
    doc = {
        "Vessels": {k: rec for k, (rec, _) in vessels.items()},
        "MaterialsAndParts": {
            "1": {
                "MaskFilePath": "/MaterialsAndParts/1.png",
                "MaterialType_ClassNames": ["Liquid"],
                "IsPart": False,
                "IsOnSurface": False,
                "IsScattered": False,
            }
        },
    }
    (folder / "Data.json").write_text(json.dumps(doc, indent=4))


@pytest.fixture
def labpics(tmp_path: Path) -> Path:
    root = tmp_path / "LabPics Chemistry"
    _sample(
        root / "Train" / "flask_and_cylinder",
        {
            "1": (_vessel(1, ["Vessel", "RoundFlask", "Flask"]), _box(5, 25, 5, 25)),
            "2": (_vessel(2, ["Vessel", "Cylinder"]), _box(2, 46, 40, 50)),
            "3": (_vessel(3, ["Vessel", "Vial"], transparent=False), _box(30, 44, 55, 62)),
            "4": (_vessel(4, ["Vessel", "Cap"], part=True), _box(0, 2, 40, 50)),
        },
        ignore=_box(40, 48, 0, 8),
    )
    _sample(
        root / "Test" / "beaker",
        {"10": (_vessel(10, ["Beaker", "Vessel"]), _box(10, 30, 10, 40))},
    )
    return root


def test_reads_vessels_as_instances_and_ignore_png(labpics: Path) -> None:
    assert detect_format(labpics) == "labpics"
    ds, notes = read_dataset("labpics", labpics, LabpicsReadOptions())
    assert [im.file_name for im in ds.images] == [
        "Test/beaker/Image.jpg",
        "Train/flask_and_cylinder/Image.jpg",
    ]
    assert [im.attributes["subset"] for im in ds.images] == ["test", "train"]
    beaker, flask = ds.images
    assert (flask.width, flask.height) == (W, H)
    names = {c.id: c.name for c in ds.taxonomy}
    ordinary = [i for i in flask.instances if not i.ignore]
    assert [names[i.category_id] for i in ordinary] == ["RoundFlask", "Cylinder", "Vial"]
    # mask values 2..4 in colour PNGs and 2 in a grey one: all "> 0"
    assert [i.area(H, W) for i in ordinary] == [400, 440, 98]
    assert ordinary[0].attributes == {
        "labpics_id": "1",
        "labpics_types": "Vessel, RoundFlask, Flask",
        "transparent": True,
    }
    assert ordinary[2].attributes["transparent"] is False
    (ignore,) = [i for i in flask.instances if i.ignore]
    assert ignore.iscrowd and ignore.category_id == 0 and ignore.area(H, W) == 64
    assert names[beaker.instances[0].category_id] == "Beaker"
    assert notes == {"vessel_parts_skipped": 1, "materials_and_parts_skipped": 2}


def test_one_sample_folder_or_its_data_json(labpics: Path) -> None:
    sample = labpics / "Train" / "flask_and_cylinder"
    for src in (sample, sample / "Data.json"):
        ds, _ = read_dataset(None, src)
        assert [im.file_name for im in ds.images] == ["flask_and_cylinder/Image.jpg"]
        assert len(ds.images[0].instances) == 4


def test_most_specific_type_wins() -> None:
    assert vessel_label(["Vessel", "RoundFlask", "Flask"]) == "RoundFlask"
    assert vessel_label(["Flask", "Erlenmeyer", "Vessel"]) == "Erlenmeyer"
    assert vessel_label(["Vessel", "Funnel", "SeparatoryFunnel"]) == "SeparatoryFunnel"
    assert vessel_label(["Vessel", "Flask"]) == "Flask"
    assert vessel_label(["Vessel", "Retort"]) == "Retort"  # unknown: the mapping stage says so
    assert vessel_label(["Vessel"]) == "Vessel"
    assert vessel_label([]) == "Vessel"


def test_shipped_label_map_onto_the_taxonomy(labpics: Path, tmp_path: Path) -> None:
    rep = convert(
        labpics,
        tmp_path / "out.json",
        "labpics",
        "coco",
        label_map=ANN / "label_maps" / "labpics.yaml",
    )
    assert rep.per_category["round_bottom_flask"] == 1
    assert rep.per_category["graduated_cylinder"] == 1
    assert rep.per_category["beaker"] == 1
    assert rep.instances == 3
    # the vial has no category: the map makes it an ignore region, beside Ignore.png's
    assert rep.ignore_regions == 2
    assert rep.lossless
    doc = json.loads((tmp_path / "out.json").read_text())
    assert {im["file_name"] for im in doc["images"]} == {
        "Train/flask_and_cylinder/Image.jpg",
        "Test/beaker/Image.jpg",
    }


def test_unmapped_type_is_reported(labpics: Path, tmp_path: Path) -> None:
    data = labpics / "Test" / "beaker" / "Data.json"
    doc = json.loads(data.read_text())
    doc["Vessels"]["10"]["VesselType_ClassNames"] = ["Vessel", "Retort"]
    data.write_text(json.dumps(doc))
    lmap = ANN / "label_maps" / "labpics.yaml"
    with pytest.raises(LabglassError, match="Retort"):
        convert(labpics, tmp_path / "a.json", "labpics", "coco", label_map=lmap)
    rep = convert(
        labpics, tmp_path / "b.json", "labpics", "coco", label_map=lmap, drop_unknown=True
    )
    assert rep.remap["dropped_unknown"] == {"Retort": 1}
    assert "LOSSY: unknown label 'Retort' dropped x1" in rep.summary()


@pytest.mark.parametrize(
    "breakage, expect",
    [
        (lambda d: (d / "Vessels" / "2.png").unlink(), "mask file not found"),
        (
            lambda d: PILImage.new("L", (W + 1, H)).save(d / "Vessels" / "2.png"),
            "mask 2.png is 65x48, the image 64x48",
        ),
        (lambda d: (d / "Image.jpg").unlink(), "Image.jpg is missing or unreadable"),
        (lambda d: (d / "Data.json").write_text('{"Images": {}}'), "missing 'Vessels'"),
        (
            lambda d: (d / "Data.json").write_text(
                json.dumps(
                    {
                        "Vessels": {
                            "1": {"MaskFilePath": "/Vessels/1.png", "VesselType_ClassNames": "Tube"}
                        }
                    }
                )
            ),
            "VesselType_ClassNames must be a list",
        ),
    ],
)
def test_bad_samples_name_file_and_record(labpics: Path, breakage, expect) -> None:
    sample = labpics / "Train" / "flask_and_cylinder"
    breakage(sample)
    with pytest.raises(LabglassError) as exc:
        read_dataset("labpics", labpics)
    assert expect in str(exc.value)
    assert "flask_and_cylinder" in str(exc.value)
    if "mask" in expect:
        assert "Vessels['2']" in str(exc.value)
