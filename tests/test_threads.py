"""Thread counts are chosen on purpose: idle usable cores, never more than the machine has."""

from __future__ import annotations

import pytest

from labglass_is.errors import LabglassError
from labglass_is.threads import (
    LIBRARY_DEFAULT,
    auto_threads,
    busy_cores,
    parse_threads,
    plan_threads,
    usable_cores,
)


@pytest.mark.parametrize(
    ("cores", "load", "workers", "expected"),
    [
        (2, 0.0, 0, 2),  # a quiet machine: every core
        (2, 0.6, 0, 1),  # a neighbour on most of a core
        (2, 2.0, 0, 1),  # two busy neighbours: one thread, never zero
        (2, 10.6, 0, 1),  # the load of 10 on 2 cores
        (16, 3.2, 0, 13),
        (16, 0.0, 4, 12),  # loader workers are processes of their own
        (4, 0.0, 8, 1),
    ],
)
def test_auto_threads_uses_the_idle_cores(cores, load, workers, expected):
    assert auto_threads(workers, cores=cores, load=load) == expected


def test_parse_threads_values():
    assert parse_threads(None) == "auto"
    assert parse_threads("AUTO") == "auto"
    assert parse_threads("torch") == LIBRARY_DEFAULT
    assert parse_threads("3") == 3 and parse_threads(2) == 2
    for bad in ("0", "-1", "many", "1.5"):
        with pytest.raises(LabglassError, match="--threads"):
            parse_threads(bad)


def test_plans():
    assert plan_threads("torch").threads is None
    plan = plan_threads(1)
    assert plan.threads == 1 and plan.to_dict()["reason"] == "--threads 1"
    auto = plan_threads("auto")
    assert 1 <= auto.threads <= usable_cores()
    assert 0.0 <= busy_cores(0.05) <= usable_cores() + 1e-9


def test_an_explicit_oversubscription_is_warned_about(capsys):
    plan_threads(usable_cores() + 1, workers=1)
    assert "exceed" in capsys.readouterr().err
