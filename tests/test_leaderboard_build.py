"""Leaderboard rendering, record validation, and `leaderboard verify` on the stored CI record."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from labglass_is.bench.leaderboard import build_leaderboard, load_reported, pareto_front
from labglass_is.bench.records import read_record, validate_record
from labglass_is.errors import LabglassError

ROOT = Path(__file__).resolve().parent.parent
CI = ROOT / "leaderboard" / "ci"


def test_stored_ci_record_verifies(run_cli):
    code, out, err = run_cli("leaderboard", "verify", CI)
    assert code == 0, out + err
    assert "all 1 records reproduce" in out


@pytest.fixture
def board(tmp_path):
    """A copy of the CI board plus two more rows with other BF / latency."""
    dst = tmp_path / "lb"
    shutil.copytree(CI, dst, ignore=shutil.ignore_patterns("*.py", "README.md"))
    base = json.loads((dst / "results" / "ci-tiny.json").read_text())
    for name, bf, ms in (("fast-weak", 20.0, 5.0), ("slow-strong", 90.0, 80.0)):
        d = json.loads(json.dumps(base))
        d["name"], d["headline"]["BF"] = name, bf
        d["timing"]["end_to_end_ms"] = {"median": ms, "iqr": 1.0}
        d["model"]["params"] = 2_500_000
        (dst / "results" / f"{name}.json").write_text(json.dumps(d))
    shutil.copyfile(ROOT / "leaderboard" / "reported_in_paper.yaml", dst / "reported_in_paper.yaml")
    return dst


def test_readme_tables_sorted_reported_apart_commands_and_plot(board):
    res = build_leaderboard(board)
    text = res.readme.read_text()
    measured, reported = text.split("## Reported in the paper (not measured here)")
    order = [measured.index(n) for n in ("slow-strong", "ci-tiny", "fast-weak")]
    assert order == sorted(order)  # sorted by BF, descending
    assert "reported in the paper" not in measured.split("### How")[0]
    assert "PointRend *(reported in the paper)*" in reported and "603.69" in reported
    assert "| 2.50 |" in measured  # params in millions
    assert "python leaderboard/ci/make_ci_record.py" in measured  # the reproducing command
    assert res.plot is not None and res.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (res.n_measured, res.n_reported) == (3, 6)
    again = build_leaderboard(board).readme.read_text()
    assert again == text  # deterministic


def test_readme_names_the_board_it_was_built_from(board, monkeypatch):
    """The commands at the top of a board's README name that board's folder: relative to the
    working directory, never a machine's absolute path."""
    monkeypatch.chdir(board.parent)
    text = build_leaderboard(board).readme.read_text()  # absolute, inside the working dir
    assert "`labglass leaderboard build lb/` from `lb/results/*.json`" in text
    assert "`labglass leaderboard verify lb/`" in text
    assert str(board.parent) not in text
    assert "build lb/" in build_leaderboard(Path("lb")).readme.read_text()
    monkeypatch.chdir(ROOT)  # the board lies outside it: only its name
    text = build_leaderboard(board).readme.read_text()
    assert "`labglass leaderboard build lb/`" in text and str(board.parent) not in text


def test_verify_fails_on_changed_metric_and_changed_predictions(board, run_cli):
    rec_path = board / "results" / "ci-tiny.json"
    for extra in ("fast-weak", "slow-strong"):
        (board / "results" / f"{extra}.json").unlink()
    doc = json.loads(rec_path.read_text())
    doc["metrics"]["headline_percent"]["mAP75"] += 0.01
    rec_path.write_text(json.dumps(doc))
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 1 and "metrics.headline_percent.mAP75" in out
    code, out, _ = run_cli("leaderboard", "verify", board, "--rescore")
    assert code == 0 and "rewritten (1 numbers changed)" in out
    assert run_cli("leaderboard", "verify", board)[0] == 0
    pred = board / "results" / "ci-tiny.predictions.json"
    entries = json.loads(pred.read_text())
    entries[0]["score"] = 0.5
    pred.write_text(json.dumps(entries))
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 1 and "predictions file ci-tiny.predictions.json changed" in out


def test_records_are_validated_with_the_key_named(tmp_path, board):
    good = read_record(board / "results" / "ci-tiny.json")
    bad = dict(good)
    del bad["timing"]
    with pytest.raises(LabglassError, match="x.json: timing: missing key 'timing'"):
        validate_record(bad, "x.json")
    bad = json.loads(json.dumps(good))
    bad["headline"]["BF"] = "high"
    with pytest.raises(LabglassError, match="headline.BF"):
        validate_record(bad, "x.json")
    bad = json.loads(json.dumps(good))
    bad["headline"]["bf"] = 50.0  # a name the headline does not have
    with pytest.raises(LabglassError, match="headline.bf: 'bf' is not a headline name"):
        validate_record(bad, "x.json")
    (board / "results" / "broken.json").write_text("{")
    with pytest.raises(LabglassError, match="broken.json: not valid JSON"):
        build_leaderboard(board)


def test_reported_rows_must_be_numbers(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_text("table_I:\n  rows:\n    - {model: SOLO, BF: 'about 70'}\n")
    with pytest.raises(LabglassError, match=r"table_I.rows\[0\].BF"):
        load_reported(p)
    p.write_text("table_I:\n  rows:\n    - {model: SOLO, bf: 70.1}\n")
    with pytest.raises(LabglassError, match=r"table_I.rows\[0\].bf: unknown column"):
        load_reported(p)
    assert load_reported(ROOT / "leaderboard" / "reported_in_paper.yaml")["table_I"]["rows"]


def test_pareto_front():
    pts = [(10.0, 50.0), (5.0, 40.0), (20.0, 45.0), (30.0, 60.0), (5.0, 30.0)]
    assert pareto_front(pts) == [1, 0, 3]


def test_committed_measured_records_validate():
    results = ROOT / "leaderboard" / "results"
    paths = [p for p in results.glob("*.json") if not p.name.endswith(".predictions.json")]
    for p in paths:
        rec = read_record(p)
        assert rec["kind"] == "measured" and rec["command"]
        assert (p.parent / rec["predictions"]["path"]).is_file()
        assert (p.parent / rec["data"]["gt"]).is_file()


def test_committed_leaderboard_reproduces(run_cli):
    results = ROOT / "leaderboard" / "results"
    if not any(p for p in results.glob("*.json") if not p.name.endswith(".predictions.json")):
        pytest.skip("no measured records committed yet")
    code, out, err = run_cli("leaderboard", "verify", ROOT / "leaderboard")
    assert code == 0, out + err


def test_untimed_row_has_no_hardware_and_a_missing_plot_is_explained(tmp_path):
    dst = tmp_path / "lb"
    shutil.copytree(CI, dst, ignore=shutil.ignore_patterns("*.py", "README.md", "*.png"))
    rec = dst / "results" / "ci-tiny.json"
    d = json.loads(rec.read_text())
    d["timing"]["end_to_end_ms"] = None
    rec.write_text(json.dumps(d))
    res = build_leaderboard(dst)
    text = res.readme.read_text()
    assert res.plot is None and not (dst / "pareto.png").exists()
    assert "No Pareto plot: no row has both a latency and a BF (not timed: ci-tiny" in text
    row = next(line for line in text.splitlines() if line.startswith("| 1 | ci-tiny"))
    assert row.endswith("| not timed |") and "load" not in row


def _markdown_table(text: str, title: str) -> list[list[str]]:
    """The rows (cells as text) of the first pipe table after the heading that starts with title."""
    section = text.split(f"## {title}", 1)[1]
    rows = []
    for line in section.splitlines()[1:]:
        if line.startswith("## "):
            break
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows[1:]  # without the header


def test_reported_tables_match_the_papers_tables_as_transcribed():
    """Every cell of leaderboard/reported_in_paper.yaml equals ../shared/spec/paper_tables.md."""
    spec = ROOT.parent / "shared" / "spec" / "paper_tables.md"
    if not spec.is_file():
        pytest.skip(f"{spec} not found (../shared beside the repo)")
    text = spec.read_text(encoding="utf-8")
    doc = load_reported(ROOT / "leaderboard" / "reported_in_paper.yaml")
    t1 = {r["model"]: r for r in doc["table_I"]["rows"]}
    keys1 = ("BF", "slender_BF", "mAP50", "mAP75", "mAP50_95", "fps", "ms", "params_as_printed")
    printed1 = _markdown_table(text, "Table I")
    assert len(printed1) == len(t1) == 6
    for cells in printed1:
        row = t1[cells[0]]
        assert [row[k] for k in keys1] == [float(c) for c in cells[1:]], cells[0]
    t2 = {r["model"]: r for r in doc["table_II"]["rows"]}
    keys2 = ("BF", "mAP50", "mAP50_95", "mIoU_reference")
    printed2 = _markdown_table(text, "Table II")
    assert len(printed2) == len(t2) == 5
    for cells in printed2:
        assert [t2[cells[0]][k] for k in keys2] == [float(c) for c in cells[1:]], cells[0]


def test_board_renders_the_papers_ablation_apart(board):
    build_leaderboard(board)
    text = (board / "README.md").read_text()
    reported = text.split("## Reported in the paper (not measured here)")[1]
    assert "### The paper's ablation (Table II, as printed)" in reported
    assert "| +P2+edge *(reported in the paper)* | 97.71 | 98.00 | 81.80 | 89.20 |" in reported


def test_verify_counts_records_and_names_the_intervals_apart(tmp_path, run_cli):
    board = tmp_path / "lb"
    shutil.copytree(CI, board, ignore=shutil.ignore_patterns("*.py", "README.md"))
    build_leaderboard(board)
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 0 and "all 1 records reproduce; intervals.json reproduces" in out
    doc = json.loads((board / "intervals.json").read_text())
    (group,) = doc["groups"]
    next(iter(group["rows"].values()))["BF"][0] -= 1.0
    (board / "intervals.json").write_text(json.dumps(doc))
    code, out, _ = run_cli("leaderboard", "verify", board)
    assert code == 1 and "0 of 1 records do not reproduce; intervals.json does NOT reproduce" in out
