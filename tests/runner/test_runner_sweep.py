"""Sweeps: grid expansion, resume after an interruption, the CLI, reports."""

from __future__ import annotations

import json

import pytest

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError
from forte_torch.runner import loop as episode
from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep, summaries_in

TINY = {"steps": 6, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}


def _sweep(tmp_path, **grid):
    return SweepConfig(out_dir=str(tmp_path / "sweep"), base=TINY,
                       grid=grid or {"scene_params.k": [50, 200], "seed": [0, 1]})


def test_expand_sweep_names_and_validates(tmp_path):
    cfgs = expand_sweep(_sweep(tmp_path))
    assert [c.run_name for c in cfgs] == ["k=50_seed=0", "k=50_seed=1", "k=200_seed=0",
                                          "k=200_seed=1"]
    assert all(c.out_dir.endswith(c.run_name) for c in cfgs)
    with pytest.raises(ValueError, match="steps"):
        expand_sweep(SweepConfig(out_dir="x", base={"steps": -1}))


def test_a_config_edited_past_validation_is_refused_before_any_run(tmp_path):
    """``model_copy`` skips validation: a run name with an apostrophe (the force-loop
    ablation's first variant name) used to fail inside a worker and take the whole sweep
    down mid-way. The sweep now checks every config first and runs nothing."""
    good, other = expand_sweep(_sweep(tmp_path, seed=[0, 1]))
    bad = other.model_copy(update={"name": "hold the goal's line"})
    with pytest.raises(ConfigError, match=r"sweep run \"hold the goal's line\" is not a valid episode config"):
        run_sweep([good, bad], workers=2, progress=False)
    assert not (tmp_path / "sweep" / good.run_name / "summary.json").exists()


def test_interrupted_sweep_resumes_without_rerunning(tmp_path, monkeypatch):
    cfgs = expand_sweep(_sweep(tmp_path))
    calls: list[str] = []
    real = episode.run_episode

    def counting(cfg, **kw):
        calls.append(cfg.run_name)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(cfg, **kw)

    monkeypatch.setattr("forte_torch.runner.sweep.run_episode", counting)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfgs, progress=False)
    assert calls == ["k=50_seed=0", "k=50_seed=1", "k=200_seed=0"]
    calls.clear()
    res = run_sweep(cfgs, progress=False)
    assert calls == ["k=200_seed=0", "k=200_seed=1"], "finished runs must not run again"
    assert res.skipped == ["k=50_seed=0", "k=50_seed=1"]
    assert [s.name for s in res.summaries] == [c.run_name for c in cfgs]
    calls.clear()
    assert run_sweep(cfgs, progress=False).ran == [] and calls == []


@pytest.mark.slow
def test_sweep_cli_with_workers_and_report(tmp_path, capsys):
    cfg = tmp_path / "sweep.json"
    cfg.write_text(json.dumps({"out_dir": str(tmp_path / "out"), "base": TINY,
                               "grid": {"scene_params.k": [50, 800]}}))
    assert main(["sweep", str(cfg), "--workers", "2", "--no-progress"]) == 0
    first = capsys.readouterr().out
    assert "2 run, 0 skipped" in first
    assert main(["sweep", str(cfg), "--no-progress"]) == 0
    assert "0 run, 2 skipped" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "k=50" in out and "k=800" in out and "success" in out
    assert len(summaries_in([tmp_path / "out"])) == 2


def test_run_cli_writes_a_run_folder(tmp_path, capsys):
    out = tmp_path / "one"
    rc = main(["run", "spring_button", "--k", "200", "--steps", "5", "--out", str(out),
               "--set", "mppi.num_samples=16", "--set", "plots=false"])
    assert rc == 0
    assert (out / "summary.json").is_file()
    assert "budget" in capsys.readouterr().out
    assert main(["run", "--set", "mppi.num_samples=1"]) == 1
    assert "num_samples" in capsys.readouterr().err


def test_report_rejects_missing_folders(tmp_path):
    with pytest.raises(ConfigError):
        summaries_in([tmp_path / "nope"])


def test_group_table_sorts_k_as_numbers():
    from forte_torch.runner.report import group_table
    from forte_torch.runner.summary import EpisodeSummary

    rows = []
    for k in (800.0, 50.0, 200.0):
        s = EpisodeSummary.failed(type("C", (), {
            "run_name": f"k={k}", "scene": "spring_button", "scene_params": {"k": k}, "seed": 0,
            "planner": type("P", (), {"name": "scripted"})(),
            "estimator": type("E", (), {"label": "riemannian"})(), "keep_matrix": True,
            "use_validator": True, "out_dir": None})(), "x")
        rows.append(EpisodeSummary.from_dict({**s.to_dict(), "k_true": k}))
    lines = [ln for ln in group_table(rows).splitlines() if ln.startswith("| spring_button")]
    assert [ln.split("|")[2].strip() for ln in lines] == ["50", "200", "800"]


def test_plotting_a_run_leaves_the_matplotlib_backend_alone(tmp_path, monkeypatch):
    import matplotlib
    import matplotlib.pyplot as plt

    def forbidden(*args, **kwargs):
        raise AssertionError("library code switched the global matplotlib backend")

    monkeypatch.setattr(matplotlib, "use", forbidden)
    monkeypatch.setattr(plt, "switch_backend", forbidden)
    from forte_torch.runner import run_episode

    run_episode({**TINY, "plots": True, "out_dir": str(tmp_path / "r")})
    assert (tmp_path / "r" / "sigma_force.png").stat().st_size > 0
