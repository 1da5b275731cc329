"""The output flags every command shares: ``--json``, ``--report PATH`` and ``--quiet``.

``--json`` prints the command's report as JSON on stdout instead of the human summary;
``--report PATH`` also saves that JSON to a file; ``--quiet`` turns progress reporting off
(warnings and errors are still printed on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import LabglassError


def add_output_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    what: str = "report",
    progress: bool = False,
) -> None:
    """Add ``--json`` and ``--report`` (and ``--quiet`` when the command reports progress)."""
    parser.add_argument("--json", action="store_true", help=f"print the {what} as JSON on stdout")
    parser.add_argument(
        "--report", type=Path, metavar="PATH", help=f"also save the {what} as JSON here"
    )
    if progress:
        parser.add_argument("--quiet", action="store_true", help="no progress reporting")


def show_progress(args: argparse.Namespace) -> bool:
    """Whether a command reports progress: on unless ``--quiet``."""
    return not getattr(args, "quiet", False)


def refuse_overwriting_inputs(
    args: argparse.Namespace, inputs: Iterable[Path | None], outputs: Iterable[str] = ("report",)
) -> None:
    """Stop before any work when an output flag (``--report``, or the ``outputs`` named) names
    one of the command's input files."""
    sources = {Path(p).resolve() for p in inputs if p is not None}
    for flag in outputs:
        target = getattr(args, flag, None)
        if target is not None and Path(target).resolve() in sources:
            raise LabglassError(f"--{flag} would overwrite an input file", path=target)


def emit(args: argparse.Namespace, record: dict[str, Any], text: str | None) -> None:
    """Save ``record`` to ``--report`` if given; print it as JSON with ``--json``, else ``text``."""
    save_report(args, record)
    if getattr(args, "json", False):
        json.dump(record, sys.stdout, indent=2, default=str)
        print()
    elif text:
        print(text)


def save_report(args: argparse.Namespace, record: Any) -> None:
    """Write ``record`` to ``--report`` when it was given (the printing stays with the caller)."""
    from ..atomic import write_json

    if getattr(args, "report", None) is not None:
        write_json(args.report, record)
