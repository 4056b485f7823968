"""Every experiment script that takes --out has a default folder (results/<name>): run
without --out, a script used to fail after its runs with ``None / "runs"``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.mark.parametrize("script", sorted(p.name for p in EXPERIMENTS.glob("*.py")
                                          if "add_common_args(" in p.read_text(encoding="utf-8")
                                          and p.name != "_common.py"))
def test_a_script_with_common_args_resolves_its_default_out(script: str) -> None:
    tree = ast.parse((EXPERIMENTS / script).read_text(encoding="utf-8"))
    calls = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
             for n in ast.walk(tree) if isinstance(n, ast.Call)}
    assert "resolve_out" in calls, f"{script} parses --out but never calls resolve_out"
