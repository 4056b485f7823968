"""Smoke test of experiments/benchmarks/bench_loop.py (--quick)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_loop.py"


@pytest.mark.slow
def test_bench_loop_quick_runs():
    res = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "real-time factor" in res.stdout and "ratio" in res.stdout
