"""Smoke test of experiments/benchmarks/bench_abandoned_calls.py (--quick)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_abandoned_calls.py"


@pytest.mark.slow
def test_bench_abandoned_calls_quick_runs():
    res = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "clean episode (anchor)" in res.stdout and "overrun median" in res.stdout
    assert "0 call threads still alive" in res.stdout  # the abandoned threads were stopped
