"""Edge labels: the authors' recipe is fragmented on thin objects, the contour label is not."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from labglass_is.models.targets import (
    downsample_mask,
    edge_label,
    edge_label_contour,
    edge_label_reference,
)

S = (640, 640)


def _components(label: np.ndarray) -> int:
    return cv2.connectedComponents(label.astype(np.uint8), connectivity=8)[0] - 1


def _rod(x0: int, width: int) -> np.ndarray:
    m = np.zeros(S, np.uint8)
    m[200:440, x0 : x0 + width] = 1
    return m


def _rod_coverage(label: np.ndarray, x0: int, width: int) -> float:
    """Fraction of the rod's rows (target grid) with a label pixel at the rod (+-1 cell)."""
    c0, c1 = max((x0 - 1) // 4 - 1, 0), (x0 + width) // 4 + 2
    return float(np.mean([label[y, c0:c1].any() for y in range(55, 105)]))


def test_reference_recipe_on_a_circle_is_sparse_and_fragmented():
    m = np.zeros(S, np.uint8)
    cv2.circle(m, (320, 320), 100, 1, -1)
    ref, con = edge_label_reference([m], S), edge_label_contour([m], S)
    assert ref.shape == con.shape == (160, 160)
    # docs/authors_code.md §3 measured ~113 px in ~20 fragments for the reference recipe
    assert 90 <= ref.sum() <= 130
    assert _components(ref) >= 15
    assert _components(con) == 1
    assert con.sum() > 1.5 * ref.sum()


@pytest.mark.parametrize("width", [4, 8])
def test_thin_rods_vanish_from_the_reference_label_at_some_phases(width):
    ref_cov = [
        _rod_coverage(edge_label_reference([_rod(x, width)], S), x, width) for x in range(300, 304)
    ]
    con_cov = [
        _rod_coverage(edge_label_contour([_rod(x, width)], S), x, width) for x in range(300, 304)
    ]
    assert min(con_cov) == 1.0
    assert min(ref_cov) == 0.0  # the whole rod is missing from the label at one phase
    assert np.mean(ref_cov) < np.mean(con_cov)


def test_contour_label_is_the_boundary_not_the_interior():
    m = np.zeros(S, np.uint8)
    m[100:300, 100:300] = 1
    con = edge_label_contour([m], S)
    assert con[50, 50] == 0  # interior cell of the 200x200 square (cells 25..74)
    assert con[25, 50] == 1 and con[74, 50] == 1 and con[50, 25] == 1 and con[50, 74] == 1
    assert con[10, 10] == 0


def test_union_over_instances_and_dispatch():
    a, b = _rod(100, 8), _rod(400, 8)
    both = edge_label([a, b], S, "contour")
    np.testing.assert_array_equal(
        both, np.maximum(edge_label([a], S, "contour"), edge_label([b], S, "contour"))
    )
    assert edge_label([], S, "reference").sum() == 0
    with pytest.raises(ValueError, match="unknown edge label"):
        edge_label([a], S, "canny")


def test_downsample_mask_keeps_area():
    m = np.zeros(S, np.uint8)
    cv2.circle(m, (320, 320), 100, 1, -1)
    small = downsample_mask(m)
    assert small.shape == (160, 160)
    assert int(small.sum()) * 16 == pytest.approx(int(m.sum()), rel=0.03)
