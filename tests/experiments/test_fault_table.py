"""The fault table in experiments/README.md tells the truth (issue 19, item 7).

The latency row (2-step force and pose latency, k in {50, 200, 800} x seeds 0-4) is rerun
here with the sweep's own configs and compared with the row as the README states it: the
number of successes and which runs end at ``budget``. The statuses are what this kind of
machine computes: they were identical under torch's AVX-512 and AVX2 kernels in all 120
fault runs, while Sigma_hat differed in the last digits, so only statuses are compared.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))


def _readme_row(label: str) -> str:
    text = (ROOT / "experiments" / "README.md").read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith(f"| {label} |")]
    assert len(rows) == 1, f"one fault-table row {label!r} in experiments/README.md"
    return rows[0]


@pytest.mark.slow
def test_the_latency_row_reproduces():
    from robustness_sweep import FAULT_KS, FAULTS, SEEDS

    from forte_torch.runner import run_episodes

    row = _readme_row("force and pose latency 2 steps")
    cells = [c.strip() for c in row.strip("|").split("|")]
    # a successes cell may carry the earlier count in brackets: "15 [12]"
    runs, crashes, statuses, successes = int(cells[1]), int(cells[2]), cells[3], int(cells[4].split()[0])
    configs = [{"scene": "spring_button", "scene_params": {"k": k}, "seed": seed, "threads": 1,
                "plots": False, "plant": {"faults": FAULTS["latency_2steps"]}}
               for k in FAULT_KS for seed in SEEDS]
    assert runs == len(configs) and crashes == 0
    summaries = run_episodes(configs)  # each row as it runs alone (tests/runner/test_batch_rows.py)
    got = {(c["scene_params"]["k"], c["seed"]): s.status for c, s in zip(configs, summaries, strict=True)}
    assert sum(st == "success" for st in got.values()) == successes, got
    budget = sorted(key for key, st in got.items() if st == "budget")
    # "budget 3 (k = 800, seeds 0–2)": the README names the runs that end at budget
    m = re.search(r"budget (\d+) \(k = (\d+), seeds (\d+)–(\d+)\)", statuses)
    if "budget" not in statuses:  # every run succeeds
        assert budget == [] and successes == len(configs), got
        return
    assert m, statuses
    n, k, s0, s1 = (int(g) for g in m.groups())
    assert budget == [(float(k), s) for s in range(s0, s1 + 1)] and n == len(budget), got
