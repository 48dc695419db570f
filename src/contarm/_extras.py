"""Optional dependencies: import one, or say in one line which extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtra(ImportError):
    """An optional dependency is missing; the message is one line for a person."""


def require(module: str, extra: str, what: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtra` naming the extra that provides it.

    >>> require("numpy", "core", "the maths").__name__
    'numpy'
    """
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise MissingExtra(f"{what} needs {module}: pip install 'contarm[{extra}]'") from e
