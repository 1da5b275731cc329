"""Progress of long jobs: a tqdm bar on a terminal, plain timed lines everywhere else.

A job piped into a log file or run by CI has no terminal, and a tqdm bar there is either hidden
or a wall of carriage returns; :class:`Progress` then prints one line every ``every_s`` seconds
(and a last one when it closes) with the count, the rate and the time left.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

T = TypeVar("T")

#: seconds between two progress lines when stderr is not a terminal
LINE_EVERY_S = 10.0

#: set by the CLI for ``--quiet``: every Progress of the command shows nothing
_silenced = False


def silence(on: bool) -> bool:
    """Turn every progress report off (``--quiet``) or back on; returns the previous state."""
    global _silenced
    before, _silenced = _silenced, bool(on)
    return before


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    """Counts work done; shows it as a bar (terminal), timed lines (no terminal) or not at all.

    ``enabled=False`` shows nothing; ``terminal=None`` asks whether ``stream`` is one. Use as a
    context manager, or iterate with :meth:`wrap`. ``silent_if_quick``: off a terminal, print
    nothing for a job that ended before its first periodic line.
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        *,
        unit: str = "it",
        enabled: bool = True,
        terminal: bool | None = None,
        stream: IO[str] | None = None,
        every_s: float = LINE_EVERY_S,
        silent_if_quick: bool = False,
        initial: int = 0,
    ) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and not _silenced
        self.every_s = every_s
        # work done before this run (a resumed job): counted, but not in the rate
        self.initial = initial
        self.n = initial
        self.note = ""
        self._t0 = time.perf_counter()
        self._last_line = self._t0
        self._bar: Any = None
        self._closed = False
        # for steps that are usually instant (reading a folder of files): no line at all off a
        # terminal unless the job ran long enough to print a periodic one
        self.silent_if_quick = silent_if_quick
        self._n_shown: int | None = None  # the count the last line showed; None: no line yet
        is_tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if self.enabled and (is_tty if terminal is None else terminal):
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, file=self.stream, initial=initial)

    def set_note(self, note: str) -> None:
        """A short status (e.g. the running loss) shown beside the count."""
        self.note = note
        if self._bar is not None:
            self._bar.set_postfix_str(note, refresh=False)

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.enabled:
            now = time.perf_counter()
            if now - self._last_line >= self.every_s:
                self._last_line = now
                self._line(now)

    def _line(self, now: float) -> None:
        elapsed = now - self._t0
        rate = (self.n - self.initial) / elapsed if elapsed > 0 else 0.0
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        parts = [f"{self.desc}: {done} {self.unit}", f"{rate:.2f} {self.unit}/s"]
        if self.total and self.n:
            parts.append(f"{100 * self.n / self.total:.0f} %")
            if self.n < self.total and rate > 0:
                parts.append(f"ETA {_duration((self.total - self.n) / rate)}")
        parts.append(f"elapsed {_duration(elapsed)}")
        if self.note:
            parts.append(self.note)
        self._n_shown = self.n
        print(", ".join(parts), file=self.stream, flush=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.enabled and not (self.silent_if_quick and self._n_shown is None):
            if self._n_shown != self.n:  # a periodic line may already show the final count
                self._line(time.perf_counter())

    def wrap(self, items: Iterable[T]) -> Iterator[T]:
        """Yield ``items``, counting each one; closes when they are exhausted."""
        try:
            for item in items:
                yield item
                self.update()
        finally:
            self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
