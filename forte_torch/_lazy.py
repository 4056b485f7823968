"""Lazy re-exports for package ``__init__`` modules (PEP 562).

A package states its public names once, as the imports of its ``if TYPE_CHECKING:`` block
(what type checkers and IDEs read), and :func:`lazy_exports` reads that block from the
package's own file: a module ``__getattr__`` imports the defining module the first time a
name is read, and ``__all__`` is the block's names. So ``import forte_torch.estimation`` costs nothing until a
name is used, and ``from forte_torch import StiffnessEstimator`` loads torch but never
MuJoCo or matplotlib.
"""

from __future__ import annotations

import ast
import importlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["lazy_exports", "type_checking_exports"]


def type_checking_exports(init_file: str | Path) -> dict[str, str]:
    """``name -> module`` of the ``from M import a, b`` statements in the top-level
    ``if TYPE_CHECKING:`` block of ``init_file``."""
    tree = ast.parse(Path(init_file).read_text(encoding="utf-8"))
    table: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for stmt in node.body:
                if not (isinstance(stmt, ast.ImportFrom) and stmt.module and stmt.level == 0):
                    raise ImportError(f"{init_file}: the TYPE_CHECKING block may hold only absolute "
                                      f"'from module import name' statements (line {stmt.lineno})")
                for alias in stmt.names:
                    table[alias.asname or alias.name] = stmt.module
    return table


def lazy_exports(package: str, exports: Mapping[str, str] | str | Path,
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package``, resolving each exported name
    lazily.

    Args:
        package: the package's ``__name__``.
        exports: the package's ``__file__`` (its ``TYPE_CHECKING`` block names the exports:
            :func:`type_checking_exports`), or an explicit ``name -> module`` mapping.
    """
    table = dict(exports) if isinstance(exports, Mapping) else type_checking_exports(exports)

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

    return __getattr__, __dir__, sorted(table)
