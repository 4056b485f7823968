"""`forte plan` with the scripted planner (the smollm2 path runs in the llm test)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from forte_torch.cli import main

pytest.importorskip("forte_torch.sim.scenes")


def test_forte_plan_writes_plan_raw_text_and_repairs(tmp_path, capsys):
    rc = main(["plan", "--task", "spring_button", "--k", "50", "--planner", "scripted",
               "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "validator repairs:" in out and "phases.1.force_band" in out
    plans = list(tmp_path.glob("*.plan.json"))
    raws = list(tmp_path.glob("*.raw.txt"))
    assert len(plans) == 1 and len(raws) == 1
    plan = json.loads(plans[0].read_text())
    assert plan["phases"][1]["force_band"] == [0.7, 1.3]
    # Replay the cache just written.
    assert main(["plan", "--task", "spring_button", "--k", "50", "--planner", "cache",
                 "--out", str(tmp_path)]) == 0


def test_bad_names_list_the_valid_ones(tmp_path, capsys):
    assert main(["plan", "--task", "sprng_button", "--planner", "scripted",
                 "--out", str(tmp_path)]) == 1
    assert "spring_button" in capsys.readouterr().err
    assert main(["plan", "--task", "spring_button", "--planner", "gpt4",
                 "--out", str(tmp_path)]) == 1
    assert "scripted, smollm2" in capsys.readouterr().err


def test_python_m_forte_torch_help():
    res = subprocess.run([sys.executable, "-m", "forte_torch", "plan", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "--planner" in res.stdout
