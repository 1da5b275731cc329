"""CVAT 1.1 XML and VIA JSON readers on hand-written files in the tools' own layouts."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from labglass_is.conversion import convert
from labglass_is.errors import LabglassError
from labglass_is.io.cvat import cvat_rle_encode, load_cvat, write_cvat
from labglass_is.io.via import load_via

CVAT_XML = """<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta><task><labels>
    <label><name>beaker</name></label><label><name>glass_rod</name></label>
    <label><name>unused</name></label>
  </labels></task></meta>
  <image id="5" name="f/a.jpg" width="100" height="80">
    <polygon label="beaker" occluded="1" source="manual" points="10,10;40,10;40,40;10,40"
             z_order="2" group_id="3"><attribute name="filled">half</attribute></polygon>
    <polygon label="beaker" occluded="0" points="50,50;60,50;60,60" z_order="0" group_id="3"/>
    <box label="glass_rod" occluded="0" xtl="0" ytl="0" xbr="10" ybr="4" z_order="0"
         rotation="90"/>
    <mask label="beaker" occluded="0" rle="{rle}" left="70" top="5" width="4" height="3"
          z_order="1"><attribute name="iscrowd">true</attribute></mask>
    <ellipse label="glass_rod" cx="50" cy="20" rx="10" ry="5" occluded="0" z_order="0"/>
    <polyline label="beaker" points="1,1;2,2" occluded="0" z_order="0"/>
    <polygon label="__ignore__" points="0,70;20,70;20,80" occluded="0" z_order="0"/>
  </image>
  <image id="6" name="b.jpg" width="100" height="80"/>
</annotations>
"""


def test_cvat_features(tmp_path) -> None:
    crop = np.array([[0, 1, 1, 0], [1, 1, 1, 1], [0, 0, 1, 0]], dtype=np.uint8)
    xml = CVAT_XML.replace("{rle}", ", ".join(map(str, cvat_rle_encode(crop))))
    (tmp_path / "annotations.xml").write_text(xml)
    ds, notes = load_cvat(tmp_path)
    assert ds.taxonomy.names == ["beaker", "glass_rod", "unused"]
    assert [im.id for im in ds.images] == [5, 6]
    img = ds.images[0]
    grouped, box, mask, ellipse, ignore = img.instances
    assert len(grouped.polygons) == 2
    assert grouped.attributes == {"filled": "half", "occluded": True, "z_order": 2, "group_id": 3}
    # a 10x4 box rotated 90 degrees about its centre becomes 4x10
    xs, ys = box.polygons[0][:, 0], box.polygons[0][:, 1]
    assert np.isclose(xs.max() - xs.min(), 4) and np.isclose(ys.max() - ys.min(), 10)
    assert mask.iscrowd and mask.rle is not None
    full = np.zeros((80, 100), dtype=np.uint8)
    full[5:8, 70:74] = crop
    assert np.array_equal(mask.mask(80, 100), full)
    assert abs(ellipse.area(80, 100) - np.pi * 50) / (np.pi * 50) < 0.03
    assert ignore.ignore and ignore.category_id == 0  # class-agnostic until remapped
    assert notes["non_area_shapes_skipped:polyline"] == 1


@pytest.mark.parametrize(
    "bad, expect",
    [
        ("<annotations><image", "not well-formed XML"),
        (
            '<annotations><image id="1" name="a" width="-3" height="4"/></annotations>',
            "non-positive image size",
        ),
        (
            '<annotations><image id="1" name="a" width="x" height="4"/></annotations>',
            "'width' is not a number",
        ),
        (
            '<annotations><image id="1" name="a" width="9" height="9"><polygon label="a" '
            'points="1,1;2,q;3,3"/></image></annotations>',
            "not a number",
        ),
        (
            '<annotations><image id="1" name="a" width="9" height="9"><mask label="a" rle="1, 5" '
            'left="0" top="0" width="2" height="2"/></image></annotations>',
            "bad mask 'rle' (runs sum to 6, box has 4 pixels)",
        ),
        ("<foo/>", "expected <annotations>"),
    ],
)
def test_cvat_malformed(tmp_path, bad, expect) -> None:
    p = tmp_path / "a.xml"
    p.write_text(bad)
    with pytest.raises(LabglassError) as exc:
        load_cvat(p)
    assert expect in str(exc.value) and str(p) in str(exc.value)


def _via_regions():
    return [
        {
            "shape_attributes": {
                "name": "polygon",
                "all_points_x": [1, 30, 30, 1],
                "all_points_y": [1, 1, 20, 20],
            },
            "region_attributes": {"label": "beaker"},
        },
        {
            "shape_attributes": {"name": "rect", "x": 40, "y": 5, "width": 10, "height": 20},
            "region_attributes": {"label": "jar"},
        },
        {
            "shape_attributes": {"name": "circle", "cx": 70, "cy": 30, "r": 8},
            "region_attributes": {"label": "jar"},
        },
        {
            "shape_attributes": {"name": "point", "cx": 3, "cy": 3},
            "region_attributes": {"label": "jar"},
        },
    ]


def test_via_1x_and_2x(tmp_path) -> None:
    from PIL import Image as PILImage

    PILImage.new("RGB", (100, 50)).save(tmp_path / "a.jpg")
    regions = _via_regions()
    v1 = {
        "a.jpg12345": {
            "filename": "a.jpg",
            "size": 12345,
            "file_attributes": {},
            "regions": {str(k): r for k, r in enumerate(regions)},
        }
    }
    v2 = {
        "_via_settings": {},
        "_via_img_metadata": {
            "a.jpg12345": {
                "filename": "a.jpg",
                "size": 12345,
                "file_attributes": {},
                "regions": regions,
            }
        },
    }
    for name, doc in (("v1.json", v1), ("v2.json", v2)):
        (tmp_path / name).write_text(json.dumps(doc))
        ds, notes = load_via(tmp_path / name)
        img = ds.images[0]
        assert (img.width, img.height) == (100, 50)
        assert ds.taxonomy.names == ["beaker", "jar"]
        assert [i.area(50, 100) for i in img.instances[:2]] == [29 * 19, 200]
        assert notes["non_area_shapes_skipped"] == 1


def test_via_missing_size_is_an_error(tmp_path) -> None:
    doc = {"x.jpg1": {"filename": "x.jpg", "size": 1, "regions": _via_regions()[:1]}}
    (tmp_path / "v.json").write_text(json.dumps(doc))
    with pytest.raises(LabglassError, match="image size unknown"):
        load_via(tmp_path / "v.json")
    doc["x.jpg1"]["file_attributes"] = {"width": 64, "height": 48}
    (tmp_path / "v.json").write_text(json.dumps(doc))
    ds, _ = load_via(tmp_path / "v.json")
    assert (ds.images[0].width, ds.images[0].height) == (64, 48)


# --------------------------------------------------------------------------- CVAT output layout


def _written(tmp_path, ds) -> ET.Element:
    write_cvat(ds, tmp_path / "out")
    return ET.parse(tmp_path / "out" / "annotations.xml").getroot()


def _source(tmp_path):
    crop = np.array([[0, 1, 1, 0], [1, 1, 1, 1], [0, 0, 1, 0]], dtype=np.uint8)
    (tmp_path / "src.xml").write_text(
        CVAT_XML.replace("{rle}", ", ".join(map(str, cvat_rle_encode(crop))))
    )
    return load_cvat(tmp_path / "src.xml")[0]


def test_cvat_output_is_a_task_export_as_cvat_writes_it(tmp_path) -> None:
    ds = _source(tmp_path)
    for img in ds.images:  # what Datumaro read 0 items from: subset="default" under <task>
        img.attributes["subset"] = "default"
    root = _written(tmp_path, ds)
    assert [c.tag for c in root][:2] == ["version", "meta"] and root.findtext("version") == "1.1"
    task = root.find("meta/task")
    assert [c.tag for c in task] == [
        "id", "name", "size", "mode", "overlap", "bugtracker", "subset", "start_frame",
        "stop_frame", "frame_filter", "segments", "labels",
    ]  # fmt: skip
    assert task.findtext("subset") == "default" and task.findtext("size") == "2"
    assert root.find("meta/project") is None
    images = root.findall("image")
    assert [list(im.attrib) for im in images] == [["id", "name", "width", "height"]] * 2
    polygon = images[0].find("polygon")
    assert list(polygon.attrib) == [
        "label", "source", "occluded", "points", "z_order", "group_id"
    ]  # fmt: skip
    mask = images[0].find("mask")
    assert list(mask.attrib)[:9] == [
        "label", "source", "occluded", "rle", "left", "top", "width", "height", "z_order"
    ]  # fmt: skip
    # labels declare the attributes their shapes carry, as CVAT's label specs do
    specs = {
        lab.findtext("name"): {
            a.findtext("name"): a.findtext("input_type") for a in lab.iter("attribute")
        }
        for lab in task.iter("label")
    }
    assert specs["beaker"] == {"filled": "text", "iscrowd": "checkbox"}
    assert "__ignore__" in specs
    text = (tmp_path / "out" / "annotations.xml").read_text()
    assert "<bugtracker></bugtracker>" in text and "/>" not in text
    back, _ = load_cvat(tmp_path / "out")
    assert [len(i.instances) for i in back.images] == [len(i.instances) for i in ds.images]
    assert all("subset" not in im.attributes for im in back.images)


def test_cvat_output_for_several_subsets_is_a_project_export(tmp_path) -> None:
    ds = _source(tmp_path)
    ds.images[0].attributes["subset"] = "train"
    ds.images[1].attributes["subset"] = "val"
    root = _written(tmp_path, ds)
    project = root.find("meta/project")
    assert root.find("meta/task") is None and project is not None
    tasks = project.findall("tasks/task")
    assert [(t.findtext("id"), t.findtext("subset"), t.findtext("size")) for t in tasks] == [
        ("1", "train", "1"),
        ("2", "val", "1"),
    ]
    assert project.findtext("subsets") == "train\nval"
    assert [(im.get("subset"), im.get("task_id")) for im in root.findall("image")] == [
        ("train", "1"),
        ("val", "2"),
    ]
    assert list(root.find("image").attrib) == ["id", "name", "subset", "task_id", "width", "height"]
    back, _ = load_cvat(tmp_path / "out")
    assert [im.attributes["subset"] for im in back.images] == ["train", "val"]


def test_cvat_one_named_subset_is_the_tasks_and_comes_back(tmp_path) -> None:
    ds = _source(tmp_path)
    for img in ds.images:
        img.attributes["subset"] = "train"
    root = _written(tmp_path, ds)
    assert root.findtext("meta/task/subset") == "train"
    assert all(im.get("subset") is None for im in root.findall("image"))
    back, _ = load_cvat(tmp_path / "out")
    assert [im.attributes["subset"] for im in back.images] == ["train", "train"]


def test_cvat_output_is_deterministic(tmp_path) -> None:
    ds = _source(tmp_path)
    write_cvat(ds, tmp_path / "a.xml")
    write_cvat(ds, tmp_path / "b.xml")
    assert (tmp_path / "a.xml").read_bytes() == (tmp_path / "b.xml").read_bytes()


# --------------------------------------------------------------------------- short CVAT masks

# A task export in the layout CVAT 2.x writes (meta, owner, dumped, label colours, attribute
# order); its masks stop before the box ends, as real CVAT exports do (the trailing background
# run left out).
CVAT_EXPORT = """<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta>
    <task>
      <id>7</id>
      <name>glassware</name>
      <size>1</size>
      <mode>annotation</mode>
      <overlap>0</overlap>
      <bugtracker></bugtracker>
      <created>2024-03-01 10:00:00.000000+00:00</created>
      <updated>2024-03-02 10:00:00.000000+00:00</updated>
      <subset>default</subset>
      <start_frame>0</start_frame>
      <stop_frame>0</stop_frame>
      <frame_filter></frame_filter>
      <segments>
        <segment>
          <id>9</id>
          <start>0</start>
          <stop>0</stop>
          <url>http://localhost:8080/api/jobs/9</url>
        </segment>
      </segments>
      <owner>
        <username>lab</username>
        <email></email>
      </owner>
      <assignee></assignee>
      <labels>
        <label>
          <name>beaker</name>
          <color>#fa3253</color>
          <type>mask</type>
          <attributes>
          </attributes>
        </label>
      </labels>
    </task>
    <dumped>2024-03-02 10:05:00.000000+00:00</dumped>
  </meta>
  <image id="0" name="a.jpg" width="20" height="10">
    <mask label="beaker" source="manual" occluded="0" rle="{rle}" left="3" top="2" width="5" height="4" z_order="0">
    </mask>
  </image>
</annotations>
"""  # noqa: E501 (CVAT writes each shape on one line)


def test_cvat_short_rle_is_padded_and_counted_as_lossy(tmp_path) -> None:
    crop = np.zeros((4, 5), dtype=np.uint8)
    crop[0, 1:4] = 1
    crop[1, :] = 1
    crop[2, 2] = 1  # then 7 background pixels to the end of the box
    runs = cvat_rle_encode(crop)
    assert runs[-1] == 7
    xml = CVAT_EXPORT.replace("{rle}", ", ".join(map(str, runs[:-1])))
    (tmp_path / "annotations.xml").write_text(xml)
    ds, notes = load_cvat(tmp_path)
    assert notes["short_masks_padded"] == 1
    full = np.zeros((10, 20), dtype=np.uint8)
    full[2:6, 3:8] = crop
    assert np.array_equal(ds.images[0].instances[0].mask(10, 20), full)

    rep = convert(tmp_path, tmp_path / "out.json", "cvat", "coco")
    assert rep.lossy == {"short_masks_padded": 1} and not rep.lossless
    assert "short_masks_padded" not in rep.read_notes
    assert "LOSSY: 1 masks whose RLE stops short of their box" in rep.summary()


# --------------------------------------------------------------------------- VIA without labels


def _balloon(tmp_path, regions_as_dict: bool) -> None:
    """``via_region_data.json`` in the Matterport balloon layout: VIA 2.x image records whose
    regions hold only shape_attributes polygons, with empty region_attributes."""
    from PIL import Image as PILImage

    doc = {}
    for k, name in enumerate(["34020010494_e5cb88e1c4_k.jpg", "25899693952_7c8b8b9edc_k.jpg"]):
        PILImage.new("RGB", (120, 90)).save(tmp_path / name)
        regions = [
            {
                "shape_attributes": {
                    "name": "polygon",
                    "all_points_x": [10 + k, 60, 60, 10 + k],
                    "all_points_y": [10, 10, 70, 70],
                },
                "region_attributes": {},
            },
            {
                "shape_attributes": {
                    "name": "polygon",
                    "all_points_x": [70, 110, 90],
                    "all_points_y": [20, 20, 80],
                },
                "region_attributes": {},
            },
        ]
        doc[f"{name}{1115004 + k}"] = {
            "fileref": "",
            "size": 1115004 + k,
            "filename": name,
            "base64_img_data": "",
            "file_attributes": {},
            "regions": {str(j): r for j, r in enumerate(regions)} if regions_as_dict else regions,
        }
    (tmp_path / "via_region_data.json").write_text(json.dumps(doc))


@pytest.mark.parametrize("regions_as_dict", [True, False])
def test_via_regions_without_attributes_take_the_default_label(tmp_path, regions_as_dict) -> None:
    _balloon(tmp_path, regions_as_dict)
    src = tmp_path / "via_region_data.json"
    for kw in ({}, {"label_attribute": "label"}):
        with pytest.raises(LabglassError) as exc:
            load_via(src, **kw)
        assert "--default-label" in str(exc.value) and "regions[0]" in str(exc.value)
    ds, notes = load_via(src, default_label="balloon")
    assert ds.taxonomy.names == ["balloon"]
    assert [len(im.instances) for im in ds.images] == [2, 2]
    assert notes["regions_given_the_default_label"] == 4
    ds, _ = load_via(src, label_attribute="label", default_label="balloon")
    assert ds.num_instances == 4


def test_via_default_label_only_fills_regions_without_one(tmp_path) -> None:
    _balloon(tmp_path, regions_as_dict=False)
    src = tmp_path / "via_region_data.json"
    doc = json.loads(src.read_text())
    first = next(iter(doc.values()))
    first["regions"][1]["region_attributes"] = {"label": "jar"}
    src.write_text(json.dumps(doc))
    ds, notes = load_via(src, default_label="beaker")
    assert ds.taxonomy.names == ["beaker", "jar"]
    assert notes["regions_given_the_default_label"] == 3


def test_convert_default_label_flag(tmp_path, run_cli) -> None:
    _balloon(tmp_path, regions_as_dict=True)
    src = tmp_path / "via_region_data.json"
    code, _, err = run_cli("convert", src, tmp_path / "a.json", "--to", "coco")
    assert code == 1 and "--default-label" in err
    code, out, err = run_cli(
        "convert", src, tmp_path / "a.json", "--to", "coco", "--default-label", "beaker", "--json"
    )
    assert code == 0, err
    rep = json.loads(out)
    assert rep["instances_per_category"]["beaker"] == 4
    assert rep["read_notes"]["regions_given_the_default_label"] == 4
