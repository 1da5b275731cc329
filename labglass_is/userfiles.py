"""Reading the user's files: JSON and YAML with every failure one line naming the file.

Annotation files, label maps, category sets, camera and scene files, manifests: each may be
missing, a directory, in Latin-1, truncated, or nested 100,000 levels deep (which makes the
standard parsers raise RecursionError). Every reader of a user file goes through here, so each
of those is one :class:`~labglass_is.errors.LabglassError` naming the file (and where in it),
never a traceback. :mod:`labglass_is.io._common` re-exports these for the format readers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from . import limits
from .errors import LabglassError

_BOM = b"\xef\xbb\xbf"
#: every byte but JSON's brackets and quotes (dropped by :func:`json_depth`); in UTF-8 no byte
#: of a multi-byte character is one of those
_NOT_BRACKETS = bytes(c for c in range(256) if chr(c) not in '[]{}"')
_TOO_DEEP = object()


def read_json_text(path: Path) -> str:
    """A user file's text as UTF-8 (a leading BOM dropped); every failure one line naming it.

    For readers that parse the text themselves (streaming); :func:`read_json` is this plus
    :func:`parse_json`.
    """
    return decode_utf8(read_user_bytes(Path(path)), path)


def read_user_bytes(path: Path) -> bytes:
    """A user file's bytes; not found, a directory or unreadable is one line naming it."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise LabglassError("file not found", path=path) from None
    except IsADirectoryError:
        raise LabglassError("is a directory, expected a file", path=path) from None
    except PermissionError:
        raise LabglassError("permission denied", path=path) from None
    except OSError as exc:
        raise LabglassError(f"cannot be read ({exc.strerror or exc})", path=path) from None


def decode_utf8(data: bytes, path: Path | str) -> str:
    """UTF-8 bytes to text (a BOM allowed); a bad byte is named by its offset in the file."""
    bom = len(_BOM) if data.startswith(_BOM) else 0
    try:
        return data[bom:].decode("utf-8")
    except UnicodeDecodeError as exc:
        offset = exc.start + bom
        raise LabglassError(
            f"not UTF-8 text (byte 0x{data[offset]:02x} at offset {offset}); "
            "save the file as UTF-8",
            path=path,
        ) from None


def json_depth(text: str | bytes) -> int:
    """Deepest nesting of ``[`` / ``{`` in JSON text, brackets inside strings not counted.

    Done with C-speed string operations (no per-character Python loop), so it costs a fraction
    of the parse even on a 100 MB file: escaped backslashes and quotes are removed, everything
    but brackets and quotes is dropped, and brackets between quotes are not counted.
    """
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    if b"\\" in data:  # escapes are rare in annotation files: skip two passes without them
        data = data.replace(b"\\\\", b"").replace(b'\\"', b"")
    reduced = data.translate(None, _NOT_BRACKETS)
    if not reduced:
        return 0
    a = np.frombuffer(reduced, dtype=np.uint8)
    # a bracket after an odd number of (unescaped) quotes is inside a string
    in_string = np.bitwise_xor.accumulate((a == 0x22).view(np.uint8)).view(bool)
    delta = ((a == 0x5B) | (a == 0x7B)).view(np.int8) - ((a == 0x5D) | (a == 0x7D)).view(np.int8)
    delta[in_string] = 0
    return int(np.cumsum(delta, dtype=np.int32).max(initial=0))


def parse_json(
    text: str,
    path: Path | str,
    *,
    expect: type | None = None,
    raw: bytes | None = None,
    record: str | None = None,
) -> Any:
    """Parse JSON text from a user file: invalid JSON with line and column, nesting deeper than
    :data:`~labglass_is.limits.MAX_JSON_DEPTH` (never a RecursionError), and a top level other
    than ``expect`` (``dict`` or ``list``) are each one :class:`LabglassError` naming the file.
    ``raw``, the bytes ``text`` was decoded from, makes the depth check cheaper; ``record``
    names the part of the file ``text`` is (a line of a JSON-lines file)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LabglassError(
            f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})",
            path=path,
            record=record,
        ) from None
    except RecursionError:
        doc = _TOO_DEEP
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise LabglassError(f"not valid JSON ({exc})", path=path, record=record) from None
    if doc is _TOO_DEEP or json_depth(text if raw is None else raw) > limits.MAX_JSON_DEPTH:
        raise LabglassError(
            f"JSON nested deeper than {limits.MAX_JSON_DEPTH} levels; no annotation file "
            "needs that",
            path=path,
            record=record,
        )
    if expect is not None and not isinstance(doc, expect):
        want = "a JSON object" if expect is dict else "a JSON array"
        raise LabglassError(
            f"top level must be {want}, got {json_type(doc)}", path=path, record=record
        )
    return doc


def read_json(path: Path | str, *, expect: type | None = None) -> Any:
    """Read and parse a user's JSON file; every failure is one :class:`LabglassError` naming
    the file: not found, a directory, not UTF-8 (with the byte offset; a UTF-8 BOM is fine),
    invalid JSON (line and column), nested too deep, or a top level other than ``expect``."""
    raw = read_user_bytes(Path(path))
    return parse_json(decode_utf8(raw, path), path, expect=expect, raw=raw)


def read_yaml(path: Path | str) -> Any:
    """A user's YAML file with :func:`read_json`'s guarantees: missing, not UTF-8, invalid
    (with line and column) or nested too deep is one line naming the file."""
    return parse_yaml(read_json_text(Path(path)), path)


def parse_yaml(text: str, path: Path | str) -> Any:
    """YAML text from a user file; invalid (line and column) or too deep is one line."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise LabglassError(
            f"not valid YAML{where} ({exc.__class__.__name__})", path=path
        ) from None
    except RecursionError:
        raise LabglassError("YAML nested too deep to read", path=path) from None


def json_type(v: Any) -> str:
    """How a JSON value is named in a message ('an object', 'a number', ...)."""
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, str):
        return "a string"
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    return "a number"
