"""How many CPU threads a job uses, chosen on purpose (docs/conventions.md, "Threads").

Torch and OpenCV start one intra-op thread per core and spin them for every operator. On a
machine where other work already occupies the cores, every parallel region then waits for its
slowest thread to be scheduled: testers measured ``labglass predict`` on 3 images at load 10
on 2 cores taking 107 s with torch's default threads and 32 s with one (issue #16). So the
default here is the number of cores this process may use *that are not already busy*: the
cores in its CPU affinity mask less those other work keeps busy (sampled from the kernel's CPU
counters for 0.2 s), at least one. ``--threads N`` overrides it.

DataLoader workers are processes of their own; a job with ``workers`` of them gets that many
fewer intra-op threads, so the two never add up to more than the usable cores.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Any

from .errors import LabglassError

#: ``--threads`` values: a positive count, ``auto`` (the default above) or ``torch`` (leave
#: torch's and OpenCV's own defaults alone, for comparisons).
AUTO = "auto"
LIBRARY_DEFAULT = "torch"


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask; the whole machine where unknown)."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return max(os.cpu_count() or 1, 1)


def busy_cores(sample_s: float = 0.2) -> float:
    """How many of the usable cores other work keeps busy right now.

    Measured from the kernel's CPU counters over ``sample_s`` while this process sleeps (so it
    counts only the others); where those are unreadable, the one-minute load average, which
    lags a neighbour that started or stopped in the last minute.
    """
    before = _cpu_counters()
    if before is not None:
        time.sleep(sample_s)
        after = _cpu_counters()
        if after is not None and after[0] > before[0]:
            total, idle = after[0] - before[0], after[1] - before[1]
            machine = os.cpu_count() or 1
            busy_machine = machine * (total - idle) / total
            # the busy share of the machine that falls on the cores this process may use
            return busy_machine * usable_cores() / machine
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return 0.0


def _cpu_counters() -> tuple[int, int] | None:
    """(total, idle) jiffies of all CPUs from /proc/stat, or None where unreadable."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = fh.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    values = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
    return sum(values), values[3] + values[4]


def auto_threads(workers: int = 0, *, cores: int | None = None, load: float | None = None) -> int:
    """The default thread count: idle usable cores less the loader's worker processes."""
    cores = usable_cores() if cores is None else cores
    load = busy_cores() if load is None else load
    idle = round(cores - load)
    return max(min(idle, cores) - max(workers, 0), 1)


def parse_threads(value: str | int | None) -> int | str:
    """A ``--threads`` value: a positive int, ``auto`` or ``torch`` (None means ``auto``)."""
    if value is None:
        return AUTO
    if isinstance(value, int):
        text = str(value)
    else:
        text = value.strip().lower()
    if text in (AUTO, LIBRARY_DEFAULT):
        return text
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n <= 0:
        raise LabglassError(
            f"--threads must be a positive integer, 'auto' or 'torch', got {value!r}",
            record="--threads",
        )
    return n


@dataclass(frozen=True)
class ThreadPlan:
    """What a job was given: intra-op threads, loader workers, and why."""

    threads: int | None  # None: the libraries' own defaults were left alone
    workers: int
    cores: int
    busy: float  # cores other work kept busy when the plan was made
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "threads": self.threads,
            "workers": self.workers,
            "usable_cores": self.cores,
            "busy_cores": round(self.busy, 2),
            "reason": self.reason,
        }


def plan_threads(
    requested: str | int | None = None, workers: int = 0, *, sample_s: float = 0.2
) -> ThreadPlan:
    """Decide the thread count for a job (nothing is changed yet; see :func:`apply_threads`).
    ``sample_s``: how long ``auto`` samples the CPU counters (shorter for quick commands)."""
    choice = parse_threads(requested)
    cores = usable_cores()
    busy = busy_cores(sample_s) if choice == AUTO else 0.0
    if choice == LIBRARY_DEFAULT:
        return ThreadPlan(None, workers, cores, busy, "library defaults (--threads torch)")
    if choice == AUTO:
        n = auto_threads(workers, cores=cores, load=busy)
        why = f"auto: {cores} usable cores, {busy:.1f} busy"
        if workers:
            why += f", {workers} loader workers"
        return ThreadPlan(n, workers, cores, busy, why)
    assert isinstance(choice, int)
    if choice + workers > cores:
        print(
            f"labglass: warning: {choice} threads + {workers} loader workers exceed the "
            f"{cores} usable cores; expect contention",
            file=sys.stderr,
        )
    return ThreadPlan(choice, workers, cores, busy, f"--threads {choice}")


def apply_threads(plan: ThreadPlan, libraries: tuple[str, ...] = ("torch", "cv2")) -> ThreadPlan:
    """Set the intra-op threads of ``libraries`` (torch, OpenCV; those installed) to the plan;
    their defaults stay where the plan says so. A job that never runs torch names only cv2,
    so that it does not import torch for nothing."""
    if plan.threads is None:
        return plan
    os.environ.setdefault("OMP_NUM_THREADS", str(plan.threads))
    if "torch" in libraries:
        try:
            import torch
        except ImportError:
            pass
        else:
            torch.set_num_threads(plan.threads)
    if "cv2" in libraries:
        try:
            import cv2
        except ImportError:
            pass
        else:
            cv2.setNumThreads(plan.threads)
    return plan


def add_threads_flag(parser: Any) -> None:
    """The one ``--threads`` flag every command that computes uses."""
    parser.add_argument(
        "--threads",
        default=AUTO,
        metavar="N|auto|torch",
        help="CPU threads for torch/OpenCV: a count, 'auto' (default: idle usable cores, at "
        "least 1) or 'torch' (the libraries' own defaults)",
    )
