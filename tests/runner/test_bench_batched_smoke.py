"""Smoke test of experiments/benchmarks/bench_batched.py (--tiny): it prints its tables
(speed, and the split by stage) and the batched summaries equal the sequential ones (the
script exits non-zero otherwise)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_batched.py"


def test_bench_batched_tiny_prints_its_table():
    res = subprocess.run([sys.executable, str(SCRIPT), "--tiny"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    speed, _, stages = res.stdout.partition("by stage")
    rows = [ln.split() for ln in speed.splitlines() if ln.strip()[:1].isdigit()]
    assert [r[0] for r in rows] == ["1", "2"], res.stdout
    assert all(r[-1] == "equal" for r in rows), res.stdout
    assert "batched ep/core-s" in res.stdout
    split = [ln.split() for ln in stages.splitlines() if ln.strip()[:1].isdigit()]
    assert [(r[0], r[1]) for r in split] == [("1", "sequential"), ("1", "batched"),
                                             ("2", "sequential"), ("2", "batched")], res.stdout
    for r in split:  # plant, mppi, estimator, planner, rest, total [ms per episode-step]
        parts = [float(v) for v in r[2:]]
        assert parts[0] > 0 and parts[1] > 0 and abs(sum(parts[:5]) - parts[5]) < 0.02, r
