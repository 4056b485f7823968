"""Smoke test of experiments/benchmarks/bench_sweep_engines.py (--tiny): both engines run
and the table, the scaling and the Ray overhead are printed."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_sweep_engines.py"


@pytest.mark.slow
def test_bench_sweep_engines_tiny():
    res = subprocess.run([sys.executable, str(SCRIPT), "--tiny"], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    engines = [ln.split()[0] for ln in res.stdout.splitlines() if ln.strip().startswith(("local", "ray"))]
    assert engines[0] == "local"
    if importlib.util.find_spec("ray") is not None:
        assert "ray" in engines and "ray overhead per run" in res.stdout, res.stdout
