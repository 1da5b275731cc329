"""Re-planning a run's epochs to its budget (models.train.fit_epochs_to_budget)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from labglass_is.models.train import fit_epochs_to_budget


@given(
    done=st.integers(1, 500),
    mean=st.floats(0.01, 1e4),
    left=st.floats(-100.0, 1e6),
    margin=st.floats(0.0, 0.5),
)
def test_the_plan_fits_what_is_left_and_wastes_less_than_an_epoch(done, mean, left, margin):
    planned = fit_epochs_to_budget(done, done * mean, left, margin)
    assert planned >= done
    more = planned - done
    usable = (1 - margin) * max(left, 0.0)
    assert more * mean <= usable * (1 + 1e-9) + 1e-9
    assert (more + 1) * mean > usable * (1 - 1e-9)


def test_no_pace_yet_keeps_the_epochs_done():
    assert fit_epochs_to_budget(0, 0.0, 100.0) == 1
    assert fit_epochs_to_budget(3, 0.0, 100.0) == 3
    assert fit_epochs_to_budget(4, 40.0, 100.0) == 4 + 9  # 10 s an epoch, 98 s usable
