"""Package attributes that import their module on first use.

Keeps ``import labglass_is`` (and the command line built on it) from loading numpy, OpenCV and
pycocotools before a name that needs them is touched.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, str], namespace: dict[str, Any]
) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package``: ``exports`` maps a public name to the module
    that defines it (absolute, or relative with a leading dot); the first lookup imports it and
    stores the value in ``namespace`` (the package's ``globals()``), so later lookups are plain."""

    def __getattr__(name: str) -> Any:
        target = exports.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(target, package), name)
        namespace[name] = value
        return value

    return __getattr__
