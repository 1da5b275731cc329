"""Algorithm 1 tracker, centroids and safety volumes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from labglass_is.errors import LabglassError
from labglass_is.geometry.camera import Intrinsics, look_at, project
from labglass_is.geometry.centroids import (
    box_centre,
    mask_box,
    mask_box_centre,
    mask_centroid,
    mask_centroids,
)
from labglass_is.geometry.safety import (
    AUTHORS_BOX_SIZE,
    box_enclosure,
    planning_scene,
    read_planning_scene,
    safety_box,
    write_boxes_mesh,
    write_planning_scene,
)
from labglass_is.geometry.tracking import Tracker, TrackerConfig
from labglass_is.predictions import InstancePredictions

INTR = Intrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)


def test_centroids():
    m = np.zeros((10, 12), bool)
    m[2:5, 3:9] = True  # rows 2..4, cols 3..8
    np.testing.assert_allclose(mask_centroid(m), [5.5, 3.0])
    np.testing.assert_allclose(mask_box(m), [3, 2, 8, 4])
    np.testing.assert_allclose(mask_box_centre(m), [5.5, 3.0])
    m[9, 11] = True  # an outlier pixel moves the box centre far more than the centroid
    assert abs(mask_box_centre(m)[0] - 7.0) < 1e-12
    assert abs(mask_centroid(m)[0] - (5.5 * 18 + 11) / 19) < 1e-12
    both = mask_centroids(np.stack([m, np.zeros_like(m)]))
    np.testing.assert_allclose(both[0], mask_centroid(m))
    assert np.isnan(both[1]).all()
    np.testing.assert_allclose(box_centre(np.array([[0, 0, 4, 2]])), [[2, 1]])
    with pytest.raises(LabglassError, match="empty"):
        mask_centroid(np.zeros((4, 4), bool))


def _disc(centre_uv, r, shape=(240, 320)):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return (xx - centre_uv[0]) ** 2 + (yy - centre_uv[1]) ** 2 <= r * r


def _frame(points, T, cats, scores=None, radius=9, drop=()):
    uv = project(np.asarray(points), INTR, T)[0]
    masks = [_disc(c, radius) for i, c in enumerate(uv) if i not in drop]
    keep = [i for i in range(len(points)) if i not in drop]
    if not masks:
        return InstancePredictions.empty(240, 320)
    return InstancePredictions.from_masks(
        np.stack(masks),
        np.asarray(scores if scores is not None else [0.9] * len(points))[keep],
        np.asarray(cats)[keep],
    )


def _poses(n):
    return [
        look_at([0.05 * np.cos(a), -0.5, 0.4 + 0.05 * np.sin(a)], [0, 0, 0.05])
        for a in np.linspace(0, 2 * np.pi, n, endpoint=False)
    ]


def test_tracker_follows_objects_and_triangulates():
    pts = [[-0.08, 0.0, 0.05], [0.07, 0.02, 0.06]]
    trk = Tracker(INTR, TrackerConfig(centroid_sigma_px=0.5))
    for k, T in enumerate(_poses(12)):
        up = trk.update(_frame(pts, T, [7, 2]), T)
        if k < 2:
            assert not up.updated_estimates  # N_min = 3 rays
    est = trk.estimates()
    assert len(est) == 2
    for t in est:
        truth = pts[0] if t.category_id == 7 else pts[1]
        assert np.linalg.norm(t.point - truth) < 0.004  # discs approximate the centre
        assert t.first_estimate_frame == 2
        assert len(t.origins) == 12
        assert t.estimate.covariance is not None


def test_tracker_drops_after_max_missed_and_caps_rays():
    pts = [[0.0, 0.0, 0.05]]
    trk = Tracker(INTR, TrackerConfig(max_missed=5, max_rays=4))
    poses = _poses(40)
    for T in poses[:6]:
        trk.update(_frame(pts, T, [7]), T)
    (t0,) = trk.tracks.values()
    assert len(t0.origins) == 4  # deque keeps the last max_rays
    for k, T in enumerate(poses[6:12]):
        up = trk.update(_frame(pts, T, [7], drop=(0,)), T)
        assert (t0.id in up.dropped_tracks) == (k == 5)  # survives 5 misses, dropped at the 6th
    trk.update(_frame(pts, poses[12], [7]), poses[12])
    assert len(trk.tracks) == 1 and next(iter(trk.tracks)) != t0.id  # a new track
    assert [t.id for t in trk.all_tracks()] == [0, 1]


def test_tracker_greedy_by_confidence_and_class_consistency():
    T = _poses(1)[0]
    near = [[0.0, 0.0, 0.05], [0.002, 0.0, 0.05]]  # two overlapping discs
    trk = Tracker(INTR, TrackerConfig())
    trk.update(_frame(near[:1], T, [7]), T)
    up = trk.update(_frame(near, T, [7, 7], scores=[0.4, 0.95]), T)
    assert up.assignments[1] == 0  # the confident detection takes the track
    assert up.new_tracks == [1]
    strict = Tracker(INTR, TrackerConfig(class_consistent=True))
    strict.update(_frame(near[:1], T, [7]), T)
    up = strict.update(_frame(near[:1], T, [2]), T)
    assert up.new_tracks == [1]  # a beaker track does not take a conical-flask detection
    loose = Tracker(INTR, TrackerConfig(class_consistent=False))
    loose.update(_frame(near[:1], T, [7]), T)
    assert loose.update(_frame(near[:1], T, [2]), T).new_tracks == []


def test_tracker_has_no_track_cap_and_checks_sizes():
    T = _poses(1)[0]
    xs = np.linspace(-0.25, 0.25, 12)
    pts = [[x, 0.0, 0.05] for x in xs]
    trk = Tracker(INTR)
    trk.update(_frame(pts, T, [7] * 12, radius=4), T)
    assert len(trk.tracks) == 12  # the authors stop at 10
    with pytest.raises(LabglassError, match="intrinsics"):
        Tracker(Intrinsics(1, 1, 0, 0, 64, 48)).update(_frame(pts, T, [7] * 12), T)
    with pytest.raises(LabglassError, match="min_rays"):
        TrackerConfig(min_rays=1)


def test_tracker_robust_mode_rejects_wrong_association():
    pts = [[0.0, 0.0, 0.05]]
    trk = Tracker(INTR, TrackerConfig(robust="ransac", robust_threshold_m=0.005))
    poses = _poses(15)
    for k, T in enumerate(poses):
        pred = _frame(pts, T, [7])
        if k in (4, 9):  # a wrong detection that overlaps the track's mask but is shifted
            pred = _frame([[0.012, 0.0, 0.05]], T, [7])
        trk.update(pred, T)
    (t,) = trk.estimates()
    assert not t.inliers[[4, 9]].any()
    assert np.linalg.norm(t.point - pts[0]) < 0.003


def _cube_vertices(centre, size):
    c = np.asarray(centre)
    s = np.asarray(size) / 2
    return np.array(
        [
            [c[0] + a * s[0], c[1] + b * s[1], c[2] + d * s[2]]
            for a in (-1, 1)
            for b in (-1, 1)
            for d in (-1, 1)
        ]
    )


def test_safety_box_sizes_margin_and_enclosure():
    b = safety_box([0.5, 0.0, 0.05], 7, object_id="o1", yaw_known=True)  # 0.11 x 0.12 x 0.14
    np.testing.assert_allclose(b.size, [0.11, 0.12, 0.14])
    beaker = _cube_vertices([0.5, 0.0, 0.05], [0.07, 0.075, 0.095])
    assert box_enclosure(b, beaker).encloses
    shifted = safety_box([0.5 + 0.03, 0.0, 0.05], 7, object_id="o1", yaw_known=True)
    e = box_enclosure(shifted, beaker)
    assert not e.encloses and e.worst_outside_m == pytest.approx(0.03 - 0.02, abs=1e-12)
    cov = np.diag([1e-4, 4e-4, 1e-6])
    grown = safety_box(
        [0.5 + 0.03, 0.0, 0.05], 7, object_id="o1", covariance=cov, k_sigma=3, yaw_known=True
    )
    np.testing.assert_allclose(grown.margin, [0.03, 0.06, 0.003])
    assert box_enclosure(grown, beaker).encloses
    authors = safety_box([0.5, 0.0, 0.05], 5, object_id="o2", fixed_size=AUTHORS_BOX_SIZE)
    funnel = _cube_vertices([0.5, 0.0, 0.05], [0.08, 0.08, 0.28])  # a separatory funnel
    assert not box_enclosure(authors, funnel).encloses  # the fixed 20 cm box is too short
    assert box_enclosure(safety_box([0.5, 0.0, 0.05], 5, object_id="o3"), funnel).encloses
    # a distillation flask (0.14 x 0.085 footprint) turned by 45 degrees: the canonical box
    # misses its corners, the yaw-agnostic default does not
    flask = _cube_vertices([0.0, 0.0, 0.1], [0.14, 0.085, 0.2])
    c, s_ = np.cos(np.pi / 4), np.sin(np.pi / 4)
    flask = flask @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]).T
    canonical = safety_box([0.0, 0.0, 0.1], 9, object_id="f", yaw_known=True)
    assert not box_enclosure(canonical, flask).encloses
    agnostic = safety_box([0.0, 0.0, 0.1], 9, object_id="f")
    assert box_enclosure(agnostic, flask).encloses
    assert agnostic.size[0] == agnostic.size[1] == pytest.approx(np.hypot(0.14, 0.085) + 0.045)
    # an offset moves the box, e.g. from a flask's low volume centroid up to its mid-height
    up = safety_box([0.0, 0.0, 0.05], 9, object_id="f", centre_offset=[0, 0, 0.05])
    assert up.centre == pytest.approx((0.0, 0.0, 0.1))


def test_moveit_export_round_trip_and_mesh(tmp_path):
    boxes = [
        safety_box([0.5, 0.1, 0.05], 7, object_id="track_0_beaker"),
        safety_box([0.4, -0.1, 0.1], 14, object_id="track_1_graduated_cylinder"),
    ]
    doc = planning_scene(boxes)
    obj = doc["world"]["collision_objects"][0]
    assert obj["primitives"][0]["type"] == 1 and obj["header"]["frame_id"] == "base_link"
    assert obj["pose"]["position"] == {"x": 0.5, "y": 0.1, "z": 0.05}
    assert doc["is_diff"] is True
    for suffix in (".json", ".yaml"):
        p = write_planning_scene(boxes, tmp_path / f"scene{suffix}")
        loaded = json.loads(p.read_text()) if suffix == ".json" else yaml.safe_load(p.read_text())
        assert len(loaded["world"]["collision_objects"]) == 2
        back = read_planning_scene(p)
        assert [b.id for b in back] == [b.id for b in boxes]
        np.testing.assert_allclose(back[1].centre, boxes[1].centre)
        np.testing.assert_allclose(back[1].size, boxes[1].size)
    with pytest.raises(LabglassError, match="duplicate"):
        planning_scene([boxes[0], boxes[0]])
    mesh = write_boxes_mesh(boxes, tmp_path / "boxes.ply")
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(mesh))
    m = ms.current_mesh()
    assert (m.vertex_number(), m.face_number()) == (16, 24)
    vol = ms.get_geometric_measures()["mesh_volume"]
    assert vol == pytest.approx(sum(b.volume for b in boxes), rel=1e-6)
