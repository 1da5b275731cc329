"""Cameras, conventions, distortion and intrinsics files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is.errors import LabglassError
from labglass_is.geometry.camera import (
    CONVENTIONS,
    D435I_640x480,
    Intrinsics,
    convert_pose,
    distort_normalized,
    is_rigid,
    load_intrinsics,
    look_at,
    matrix_to_quaternion,
    opencv_to_opengl,
    opengl_to_opencv,
    pose_from_translation_quaternion,
    project,
    project_points,
    quaternion_to_matrix,
    ros_body_to_optical,
    ros_optical_to_body,
    undistort_pixels,
    world_to_camera,
)
from labglass_is.geometry.rays import pixel_rays
from tests.conftest import fixture_path

unit = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1)
trans = st.tuples(*(st.floats(-2.0, 2.0, allow_nan=False),) * 3)


def _pose(q, t) -> np.ndarray:
    return pose_from_translation_quaternion(t, q)


@settings(max_examples=50, deadline=None)
@given(quats, trans, st.sampled_from(CONVENTIONS), st.sampled_from(CONVENTIONS))
def test_convert_pose_round_trip_and_keeps_centre(q, t, src, dst):
    T = _pose(q, t)
    T2 = convert_pose(T, src, dst)
    assert is_rigid(T2)
    np.testing.assert_allclose(T2[:3, 3], T[:3, 3])
    np.testing.assert_allclose(convert_pose(T2, dst, src), T, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    quats,
    trans,
    st.sampled_from(CONVENTIONS),
    st.sampled_from(CONVENTIONS),
    st.sampled_from(CONVENTIONS),
)
def test_convert_pose_composes(q, t, a, b, c):
    T = _pose(q, t)
    np.testing.assert_allclose(
        convert_pose(convert_pose(T, a, b), b, c), convert_pose(T, a, c), atol=1e-12
    )


@settings(max_examples=50, deadline=None)
@given(quats, trans, st.tuples(*(st.floats(-1, 1),) * 2), st.floats(0.2, 3.0))
def test_conventions_agree_on_what_the_camera_sees(q, t, xy, depth):
    """A point in front of the OpenCV camera is at -z in OpenGL and +x in the ROS body frame."""
    T_cv = _pose(q, t)
    p_cv = np.array([xy[0], xy[1], depth])
    world = T_cv[:3, :3] @ p_cv + T_cv[:3, 3]
    p_gl = world_to_camera(world[None], opencv_to_opengl(T_cv))[0]
    np.testing.assert_allclose(p_gl, [p_cv[0], -p_cv[1], -p_cv[2]], atol=1e-9)
    p_body = world_to_camera(world[None], ros_optical_to_body(T_cv))[0]
    np.testing.assert_allclose(p_body, [p_cv[2], -p_cv[0], -p_cv[1]], atol=1e-9)
    np.testing.assert_allclose(ros_body_to_optical(ros_optical_to_body(T_cv)), T_cv, atol=1e-12)
    np.testing.assert_allclose(opengl_to_opencv(opencv_to_opengl(T_cv)), T_cv, atol=1e-12)


def test_ros_body_to_optical_matches_realsense_tf():
    """realsense-ros publishes camera_color_optical_frame in camera_color_frame with the
    quaternion (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5)."""
    T = ros_body_to_optical(np.eye(4))
    np.testing.assert_allclose(T[:3, :3], quaternion_to_matrix([-0.5, 0.5, -0.5, 0.5]), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(quats)
def test_quaternion_round_trip(q):
    R = quaternion_to_matrix(q)
    q2 = matrix_to_quaternion(R)
    np.testing.assert_allclose(quaternion_to_matrix(q2), R, atol=1e-10)
    qn = np.asarray(q) / np.linalg.norm(q)
    assert min(np.abs(q2 - qn).max(), np.abs(q2 + qn).max()) < 1e-9


def test_unknown_convention_and_zero_quaternion_raise():
    with pytest.raises(LabglassError, match="unknown camera convention"):
        convert_pose(np.eye(4), "opencv", "unity")
    with pytest.raises(LabglassError, match="zero or non-finite"):
        quaternion_to_matrix([0, 0, 0, 0])


DIST = (-0.28, 0.09, 0.0012, -0.0007, -0.015)


def test_distortion_inverse_and_matches_opencv():
    intr = Intrinsics(600.0, 601.0, 320.0, 240.0, 640, 480, DIST)
    rng = np.random.default_rng(1)
    pts_cam = np.column_stack(
        [rng.uniform(-0.4, 0.4, 300), rng.uniform(-0.3, 0.3, 300), np.ones(300)]
    )
    uv, _ = project_points(pts_cam, intr, np.eye(4))
    uv_cv, _ = cv2.projectPoints(pts_cam, np.zeros(3), np.zeros(3), intr.K, np.array(DIST))
    np.testing.assert_allclose(uv, uv_cv[:, 0], atol=1e-9)
    ideal = undistort_pixels(uv, intr.K, DIST)
    np.testing.assert_allclose(ideal, project(pts_cam, intr, np.eye(4))[0], atol=1e-7)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    und_cv = cv2.undistortPoints(uv[:, None], intr.K, np.array(DIST), None, None, intr.K, crit)
    np.testing.assert_allclose(ideal, und_cv[:, 0], atol=1e-6)
    # the rays through the distorted pixels pass through the points
    o, d = pixel_rays(intr.K, np.eye(4), uv, DIST)
    np.testing.assert_allclose(
        d, pts_cam / np.linalg.norm(pts_cam, axis=1, keepdims=True), atol=1e-9
    )
    with pytest.raises(LabglassError, match="4, 5 or 8"):
        distort_normalized(np.zeros((1, 2)), (0.1, 0.2, 0.3))


def test_pixel_rays_hit_projected_points():
    T = look_at([0.4, -0.3, 0.5], [0.0, 0.1, 0.05])
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.2, 0.1], (50, 3))
    uv, z = project(pts, D435I_640x480, T)
    o, d = pixel_rays(D435I_640x480.K, T, uv)
    np.testing.assert_allclose(o + d * np.linalg.norm(pts - o, axis=1)[:, None], pts, atol=1e-9)
    o1, d1 = pixel_rays(D435I_640x480.K, T, uv[0])
    assert o1.shape == (3,) and d1.shape == (3,)
    with pytest.raises(LabglassError, match="T_base_cam"):
        pixel_rays(D435I_640x480.K, np.eye(3), uv)


def test_cleargrasp_yaml_intrinsics():
    intr = load_intrinsics(fixture_path("cleargrasp_real_d435", "camera_intrinsics.yaml"))
    assert (intr.width, intr.height) == (1280, 720)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == (921.0, 921.0, 642.0, 359.0)
    assert intr.distortion == ()


def test_realsense_json_intrinsics(tmp_path):
    doc = {
        "color": {
            "width": 640,
            "height": 480,
            "ppx": 321.5,
            "ppy": 242.1,
            "fx": 615.2,
            "fy": 615.4,
            "model": "Brown Conrady",
            "coeffs": [0.01, -0.02, 0.0, 0.0, 0.0],
        },
        "depth": {
            "width": 848,
            "height": 480,
            "ppx": 424.0,
            "ppy": 240.0,
            "fx": 420.0,
            "fy": 420.0,
            "model": "Brown Conrady",
            "coeffs": [0, 0, 0, 0, 0],
        },
    }
    p = tmp_path / "rs.json"
    p.write_text(json.dumps(doc))
    intr = load_intrinsics(p)
    assert (intr.width, intr.cx, intr.fy) == (640, 321.5, 615.4)
    assert intr.distortion[:2] == (0.01, -0.02)
    assert load_intrinsics(p, stream="depth").width == 848
    with pytest.raises(LabglassError, match="streams present"):
        load_intrinsics(p, stream="infrared")
    ros = tmp_path / "camera_info.yaml"
    ros.write_text(
        "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [600, 0, 320, 0, 601, 240, 0, 0, 1]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, 0, 0, 0, 0]\n"
    )
    r = load_intrinsics(ros)
    assert (r.fx, r.fy, r.cx, r.cy, r.distortion[0]) == (600, 601, 320, 240, 0.1)


@pytest.mark.parametrize(
    "text, message",
    [
        ("xres: 640\nyres: 480\nfx: 600\nfy: 600\ncx: 320\n", "missing intrinsics field"),
        ("xres: 640\nyres: 480\nfx: abc\nfy: 600\ncx: 320\ncy: 2\n", "fx must be a number"),
        ("xres: 640\nyres: 480\nfx: -6\nfy: 600\ncx: 320\ncy: 2\n", "must be positive"),
        ("[1, 2", "cannot parse"),
        (
            "fx: 1\nfy: 1\ncx: 1\ncy: 1\nwidth: 2\nheight: 2\nmodel: kannala_brandt4\n"
            "coeffs: [0.1, 0, 0, 0]\n",
            "unsupported distortion model",
        ),
    ],
)
def test_bad_intrinsics_files_name_file_and_problem(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(LabglassError, match=message) as exc:
        load_intrinsics(p)
    assert str(p) in str(exc.value)


finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
positive = st.floats(1.0, 5e3, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    positive,
    positive,
    finite,
    finite,
    st.integers(1, 8000),
    st.integers(1, 8000),
    st.sampled_from([0, 4, 5, 8]).flatmap(
        lambda n: st.lists(st.floats(-1, 1), min_size=n, max_size=n)
    ),
    st.sampled_from(["realsense_json", "cleargrasp_yaml", "ros_yaml", "own_json"]),
)
def test_intrinsics_files_round_trip(tmp_path_factory, fx, fy, cx, cy, w, h, dist, layout):
    import yaml

    d = tmp_path_factory.mktemp("intr")
    if layout == "realsense_json":
        p = d / "rs.json"
        p.write_text(
            json.dumps(
                {
                    "color": {
                        "width": w,
                        "height": h,
                        "fx": fx,
                        "fy": fy,
                        "ppx": cx,
                        "ppy": cy,
                        "model": "Brown Conrady",
                        "coeffs": dist,
                    }
                }
            )
        )
    elif layout == "cleargrasp_yaml":
        p = d / "c.yaml"
        doc = {"xres": w, "yres": h, "fx": fx, "fy": fy, "cx": cx, "cy": cy}
        if dist:
            doc["distortion"] = dist
        p.write_text(yaml.safe_dump(doc))
    elif layout == "ros_yaml":
        p = d / "ci.yaml"
        p.write_text(
            yaml.safe_dump(
                {
                    "image_width": w,
                    "image_height": h,
                    "distortion_model": "plumb_bob",
                    "camera_matrix": {
                        "rows": 3,
                        "cols": 3,
                        "data": [fx, 0, cx, 0, fy, cy, 0, 0, 1],
                    },
                    "distortion_coefficients": {"rows": 1, "cols": len(dist), "data": dist},
                }
            )
        )
    else:
        p = d / "own.json"
        p.write_text(json.dumps(Intrinsics(fx, fy, cx, cy, w, h, tuple(dist)).to_dict()))
    intr = load_intrinsics(p)
    assert (intr.width, intr.height) == (w, h)
    np.testing.assert_allclose([intr.fx, intr.fy, intr.cx, intr.cy], [fx, fy, cx, cy])
    assert intr.distortion == tuple(dist)
