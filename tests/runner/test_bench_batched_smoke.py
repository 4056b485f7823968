"""Smoke test of experiments/benchmarks/bench_batched.py (--tiny): it prints its table and
the batched summaries equal the sequential ones (the script exits non-zero otherwise)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_batched.py"


def test_bench_batched_tiny_prints_its_table():
    res = subprocess.run([sys.executable, str(SCRIPT), "--tiny"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [ln.split() for ln in res.stdout.splitlines() if ln.strip()[:1].isdigit()]
    assert [r[0] for r in rows] == ["1", "2"], res.stdout
    assert all(r[-1] == "equal" for r in rows), res.stdout
    assert "batched ep/core-s" in res.stdout
