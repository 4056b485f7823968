"""New-user defaults: forte run writes a run folder by default, --planner cache finds the
shipped plans, a sweep reruns a folder that a different config finished, and the
experiment scripts' default output folders name the planner and the tiny budget."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pytest

from forte_torch._paths import shipped_plans_path
from forte_torch.cli import main
from forte_torch.cli.run import add_arguments, build_config
from forte_torch.exceptions import ConfigError
from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

REPO = Path(__file__).resolve().parents[2]
TINY = {"steps": 4, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


def test_forte_run_writes_runs_name_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "spring_button", "--k", "200", "--steps", "3", "--set", "plots=false"]) == 0
    folder = tmp_path / "runs" / "spring_button_k=200_scripted_riemannian_seed=0"
    assert (folder / "summary.json").is_file() and (folder / "steps.jsonl").is_file()
    assert "run folder runs/spring_button_k=200_scripted_riemannian_seed=0" in capsys.readouterr().out
    assert main(["run", "--steps", "2", "--no-out", "--seed", "5", "--set", "plots=false"]) == 0
    assert not any("seed=5" in p.name for p in (tmp_path / "runs").iterdir())
    with pytest.raises(ConfigError, match="contradict"):
        build_config(_args("--out", "x", "--no-out"))


def test_planner_cache_finds_the_shipped_plans():
    shipped = shipped_plans_path()
    assert shipped is not None and shipped == REPO / "experiments" / "plans"
    cfg = build_config(_args("--planner", "cache", "--no-out"))
    assert Path(cfg.planner.cache_dir) == shipped
    cfg = build_config(_args("--planner", "cache", "--plans", "elsewhere", "--no-out"))
    assert cfg.planner.cache_dir == "elsewhere"


def test_sweep_reruns_a_folder_that_another_config_finished(tmp_path):
    out = str(tmp_path / "s")
    grid = {"scene_params.k": [50, 200]}
    first = run_sweep(expand_sweep(SweepConfig(out_dir=out, base=TINY, grid=grid)), progress=False)
    assert len(first.ran) == 2
    same = run_sweep(expand_sweep(SweepConfig(out_dir=out, base=TINY, grid=grid)), progress=False)
    assert same.ran == [] and len(same.skipped) == 2
    other = {**TINY, "mppi": {"num_samples": 8, "horizon": 4}}
    changed = run_sweep(expand_sweep(SweepConfig(out_dir=out, base=other, grid=grid)), progress=False)
    assert len(changed.ran) == 2 and changed.damaged == changed.ran
    cfg = json.loads((tmp_path / "s" / "k=50" / "config.json").read_text())
    assert cfg["mppi"]["num_samples"] == 8


def test_experiment_default_out_names_planner_and_tiny(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "experiments"))
    sys.modules.pop("_common", None)
    import _common as C

    def resolved(**kw):
        ns = argparse.Namespace(out=None, tiny=False, **kw)
        return C.resolve_out(ns, "table1_spring_sweep")

    assert resolved(planner="scripted") == Path("results/table1_spring_sweep")
    assert resolved(planner="cache") == Path("results/table1_spring_sweep_cache")
    assert C.resolve_out(argparse.Namespace(out=None, tiny=True, planner="scripted"), "x") == Path("results/x_tiny")
    assert C.resolve_out(argparse.Namespace(out=Path("mine"), tiny=True), "x") == Path("mine")
