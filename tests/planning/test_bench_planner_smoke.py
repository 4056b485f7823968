"""Smoke test of experiments/benchmarks/bench_planner.py on a tiny random local model."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "benchmarks" / "bench_planner.py"

pytest.importorskip("transformers")
pytest.importorskip("xgrammar")


@pytest.mark.slow
def test_bench_planner_runs_both_styles_cold_and_warm(tiny_llama_dir, tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--replays", "1", "--cold", "--model", str(tiny_llama_dir),
         "--arms", "full", "compact", "--seeds", "0", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report["cache"]["plans"] > 0 and report["cache"]["cached_replay_s"]["n"] > 0
    arms = {r["arm"]: r for r in report["model"]["arms"]}
    assert set(arms) == {"full", "compact"}
    for r in arms.values():
        assert len(r["plans"]) == 2 and r["warm_plan_s"] is not None
        assert r["cold_s"] == r["load_s"] + r["plans"][0]["wall_s"]
        assert r["tokens_per_plan"] > 0 and r["tokens_per_s"] > 0
    assert arms["compact"]["plans"][0]["forward_passes"] is not None
    assert arms["compact"]["plans"][0]["prompt_tokens"] > 0
    # the side-by-side table
    assert "arm | threads | load_s | cold_s | warm_s | tok/plan | tok/s" in res.stdout
    assert "\nfull | 1 |" in res.stdout and "\ncompact | 1 |" in res.stdout
