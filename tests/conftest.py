"""Shared test helpers: where the real fixtures are, and a CLI runner."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = (ROOT.parent / "shared" / "fixtures").resolve()

# Tests share two cores with everything else; keep every library single-threaded.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# pymeshlab ships its own Qt 5 libraries; once labelme's PyQt5 has loaded the system's (the
# real-client tests open our LabelMe output with labelme), loading pymeshlab's libQt5Xml fails
# with an undefined private symbol. Loaded first, both work in one process.
try:
    import pymeshlab  # noqa: F401
except ImportError:  # an install without the synthetic-scene extras
    pass


def fixture_path(*parts: str) -> Path:
    """Path into ../shared/fixtures; skips the test with a clear reason if the folder is absent."""
    if not FIXTURES.is_dir():
        pytest.skip(f"real fixtures not found at {FIXTURES} (../shared/fixtures beside the repo)")
    p = FIXTURES.joinpath(*parts)
    if not p.exists():
        pytest.fail(f"fixture {p} is missing although {FIXTURES} exists")
    return p


@pytest.fixture
def fixtures_dir() -> Path:
    return fixture_path()


@pytest.fixture
def run_cli(capsys):
    """Run ``labglass ARGS`` in-process; returns (exit_code, stdout, stderr)."""
    from labglass_is.cli import main

    def _run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err

    return _run
