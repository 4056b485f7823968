"""Lazy re-exports for package ``__init__`` modules (PEP 562).

A package lists ``name -> module`` and gets a module ``__getattr__`` that imports the module
the first time the name is read. So ``import forte_torch.estimation`` costs nothing until a
name is used, and ``from forte_torch import StiffnessEstimator`` loads torch but never
MuJoCo or matplotlib.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` resolving each exported name lazily.

    Args:
        package: the package's ``__name__``.
        exports: exported name -> module path that defines it.
    """
    table = dict(exports)

    def __getattr__(name: str) -> Any:
        try:
            module_path = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module_path), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value  # later reads skip this hook
        return value

    def __dir__() -> list[str]:
        return sorted(set(table) | set(importlib.import_module(package).__dict__))

    return __getattr__, __dir__
