"""Progress reporting: timed lines without a terminal, a bar on one, nothing when disabled."""

from __future__ import annotations

import io
import re

from labglass_is.progress import Progress


def test_lines_without_a_terminal_carry_count_rate_and_eta():
    out = io.StringIO()  # not a terminal
    with Progress(4, "trials", unit="trial", stream=out, every_s=0.0) as bar:
        for _ in range(2):
            bar.update()
    lines = out.getvalue().splitlines()
    # one per update (every_s=0); the closing line would repeat the last, so it is not printed
    assert len(lines) == 2
    assert re.match(r"trials: 1/4 trial, [0-9.]+ trial/s, 25 %, ETA .*, elapsed .*", lines[0])
    assert lines[-1].startswith("trials: 2/4 trial")


def test_the_closing_line_is_printed_when_the_count_moved_since_the_last():
    out = io.StringIO()
    bar = Progress(10, "steps", stream=out, every_s=0.0)
    bar.update(3)
    bar.every_s = 3600.0  # no periodic line for the next updates
    bar.update(4)
    bar.close()
    bar.close()  # twice: still one closing line
    lines = out.getvalue().splitlines()
    assert [line.split(",")[0] for line in lines] == ["steps: 3/10 it", "steps: 7/10 it"]


def test_lines_are_spaced_in_time():
    out = io.StringIO()
    bar = Progress(1000, "items", stream=out, every_s=3600.0)
    for _ in bar.wrap(range(1000)):
        pass
    assert out.getvalue().count("\n") == 1  # only the closing line within the hour
    assert "items: 1000/1000 it" in out.getvalue()


def test_disabled_prints_nothing_and_a_terminal_gets_a_bar():
    out = io.StringIO()
    for _ in Progress(3, "x", enabled=False, stream=out, every_s=0.0).wrap(range(3)):
        pass
    assert out.getvalue() == ""
    tty = io.StringIO()
    for _ in Progress(3, "bar", stream=tty, terminal=True).wrap(range(3)):
        pass
    assert "3/3" in tty.getvalue() and "\r" in tty.getvalue()  # tqdm's redraws


def test_quiet_silences_every_progress_of_a_command(capsys):
    """``--quiet`` reaches progress reports deep in the library (readers, writers), which take
    no flag of their own; the CLI puts the previous state back afterwards."""
    from labglass_is.cli import main
    from labglass_is.progress import Progress, silence

    assert silence(True) is False
    bar = Progress(3, "job", terminal=False, every_s=0.0)
    bar.update(3)
    bar.close()
    assert capsys.readouterr().err == ""
    silence(False)
    code = main(["validate", "no-such-file.json", "--quiet"])  # an error: still restored
    assert code == 1 and silence(False) is False
    loud = Progress(1, "job", terminal=False)
    loud.update()
    loud.close()
    assert "job: 1/1" in capsys.readouterr().err


def test_a_resumed_job_counts_its_earlier_work_but_not_in_its_rate(monkeypatch):
    import labglass_is.progress as progress

    now = [100.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    out = io.StringIO()
    bar = Progress(10, "iterations", stream=out, every_s=1.0, initial=6)
    now[0] += 2.0
    bar.update(2)
    bar.close()
    (line,) = out.getvalue().splitlines()
    # 8 of 10 done; 2 in this run's 2 s: 1 a second, 2 left, so 2 s to go
    assert line.startswith("iterations: 8/10 it, 1.00 it/s, 80 %, ETA 2 s")
