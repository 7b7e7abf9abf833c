"""The names a package publishes lazily (PEP 562): :func:`lazy_names`.

A package ``__init__`` keeps its table ``_LAZY`` (published name -> ``"module"``, the same name
there, or ``"module:name"``) and its ``__all__``, and sets
``__getattr__, __dir__ = lazy_names(__name__, _LAZY, __all__)``: a published name is imported
on its first use and kept in the package's namespace, so ``import package`` stays light (the
CLI's fast start).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = ["lazy_names"]


def lazy_names(package: str, table: Mapping[str, str],
               public: Sequence[str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of *package* (its ``__name__``) for the lazy
    *table*; *public*: its ``__all__``."""
    namespace = sys.modules[package].__dict__

    def load(name: str) -> Any:
        target = table.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, _, attr = target.partition(":")
        value = getattr(importlib.import_module(module), attr or name)
        namespace[name] = value
        return value

    def names() -> list[str]:
        return sorted(set(namespace) | set(public))

    return load, names
