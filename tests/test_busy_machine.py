"""The demo's training and prediction stages with two CPU-burner processes beside them.

On a busy machine the demo once spent its whole training budget inside one epoch (torch's
threads fighting the neighbours for the cores), scored the untrained model and exited 0. Here
two processes keep both cores of a 2-core machine busy while the demo trains under a time
budget and benchmarks: threads must be chosen for the busy machine, at least one epoch must
finish within the budget (validation included), progress must show on a non-terminal stderr,
and a stage that produced nothing usable must make the run exit non-zero.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

# A busy loop that ends by itself once the test process is gone (a killed pytest never reaches
# the fixture's teardown, and a burner left behind spoils every timing after it).
BURN = (
    "import os, sys\n"
    "parent, n = int(sys.argv[1]), 0\n"
    "while n % 1_000_000 or os.getppid() == parent:\n"
    "    n += 1\n"
)
#: the train stage's budget in this test, and the 5 % a budget may be overrun by
BUDGET_MIN = 0.75


@pytest.fixture(scope="module")
def burners() -> Iterator[None]:
    from labglass_is.threads import usable_cores

    # two on this project's 2-core machine: one per usable core, so every core is taken
    procs = [
        subprocess.Popen([sys.executable, "-c", BURN, str(os.getpid())])
        for _ in range(max(2, usable_cores()))
    ]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _demo(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("OMP_NUM_THREADS", None)  # the demo must choose its threads itself
    return subprocess.run(
        [sys.executable, "-m", "labglass_is", "demo", "--quick", "--scenes", "6", "--out", str(out)]
        + list(extra),
        capture_output=True,  # stderr is a pipe, not a terminal
        text=True,
        env=env,
        timeout=900,
    )


def test_busy_machine_trains_within_budget_and_reports_progress(burners, tmp_path):
    res = _demo(
        tmp_path / "demo",
        "--until",
        "bench",
        "--train-minutes",
        str(BUDGET_MIN),
        "--train-epochs",
        "100",  # more than the budget allows: the budget must stop the run
        "--train-steps",
        "0",
    )
    err = res.stderr
    assert "Traceback" not in err, err[-3000:]
    # threads chosen for the busy machine: both cores are taken by the burners
    assert re.search(r"== threads: 1 \(auto: \d+ usable cores, [\d.]+ busy\)", err), err[:500]
    summary = json.loads((tmp_path / "demo" / "demo_summary.json").read_text())
    train = next(s for s in summary["stages"] if s["name"] == "train")
    assert train["numbers"]["epochs completed"] >= 1, train
    assert not train["problems"], train
    run = json.loads((Path(train["outputs"]["run"]) / "summary.json").read_text())
    assert run["stop_reason"] == "budget", run
    assert run["session_s"] <= BUDGET_MIN * 60 * 1.05, run
    assert run["threads"] == 1
    # progress on a non-terminal: epoch lines from training, lines from scoring and timing
    assert re.search(r"^epoch 1/\d+: .*step/s", err, re.M), err[-2000:]
    assert re.search(r"^predict: .*img", err, re.M), err[-2000:]
    assert re.search(r"^timing .*call", err, re.M), err[-2000:]
    assert "\r" not in err  # lines, not a redrawn bar
    # the exit code says whether a stage produced nothing usable (a barely trained model may
    # still predict nothing at the deployment threshold), and the summary names it
    assert (res.returncode == 0) == (summary["degraded"] == []), (res.returncode, summary)
    assert "train" not in summary["degraded"]


def test_busy_machine_untrained_model_fails_the_demo(burners, tmp_path):
    # one optimiser step cannot finish an epoch of this split: nothing trained to score
    res = _demo(tmp_path / "demo", "--until", "bench", "--train-steps", "1")
    assert res.returncode == 1, res.stdout[-2000:]
    assert "DEGRADED" in res.stdout
    assert "degraded stages: train, benchmark + leaderboard" in res.stderr
    summary = json.loads((tmp_path / "demo" / "demo_summary.json").read_text())
    assert summary["degraded"] == ["train", "benchmark + leaderboard"]
