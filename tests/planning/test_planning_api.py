"""forte_torch.planning exports what __all__ lists, without importing the optional llm deps."""

from __future__ import annotations

import subprocess
import sys

import forte_torch.planning as planning


def test_all_names_import():
    for name in planning.__all__:
        assert getattr(planning, name) is not None, name


def test_import_is_light():
    code = ("import sys, forte_torch.planning, forte_torch.cli; "
            "print(any(m in sys.modules for m in ('transformers', 'xgrammar')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"
