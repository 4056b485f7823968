"""Structure the toolkit promises: family names live in forte_torch/tasks only, the runner
stays a thin orchestrator, and light imports stay light."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "forte_torch"
BUILTIN_FAMILY = re.compile(r'"(spring|force_hold|wall_lift)"')


def test_no_family_name_is_switched_on_outside_tasks():
    hits = [f"{p.relative_to(PKG)}:{i}" for p in PKG.rglob("*.py") if "tasks" not in p.parts
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if BUILTIN_FAMILY.search(line)]
    assert hits == []


def test_no_runner_function_exceeds_80_lines():
    long = []
    for p in (PKG / "runner").glob("*.py"):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if n > 80:
                    long.append(f"{p.name}:{node.name} ({n} lines)")
    assert long == []


def _modules_after(code: str) -> dict:
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'mujoco', 'matplotlib', 'transformers', 'pytorch_kinematics'))))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    mods = json.loads(out.stdout.strip().splitlines()[-1])
    return {root: any(m == root or m.startswith(root + ".") for m in mods)
            for root in ("torch", "mujoco", "matplotlib", "transformers", "pytorch_kinematics")}


@pytest.mark.parametrize("code", [
    "import forte_torch.estimation\nfrom forte_torch.estimation import StiffnessEstimator, riemannian_update",
    "from forte_torch.control import EnergyAwareMPPI, cost_terms",
])
def test_estimator_and_control_imports_load_no_simulator_or_plotting(code):
    loaded = _modules_after(code)
    assert loaded["torch"]
    assert not loaded["mujoco"] and not loaded["matplotlib"] and not loaded["transformers"]
    assert not loaded["pytorch_kinematics"]


def test_top_level_import_and_config_errors_load_no_torch():
    loaded = _modules_after(
        "import forte_torch\n"
        "from forte_torch.cli import main\n"
        "rc = main(['run', '--set', 'mppi.num_sample=3'])\n"
        "assert rc == 1, rc")
    assert not any(loaded.values()), loaded
