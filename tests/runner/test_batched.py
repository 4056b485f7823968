"""Batched lockstep episodes: each summary equals running the episode alone.

Tolerance: status, success, step counts, in-band counts and revisions exactly; float
metrics (max F_n, in-band ratio, Sigma_hat) to rtol 1e-6. The batched kernels reduce rows
of (B, N) tensors where a lone episode reduces a 1-D tensor, so the last bits may differ.
"""

from __future__ import annotations

import pytest
import torch

from forte_torch.control import mppi as mppi_mod
from forte_torch.exceptions import ConfigError
from forte_torch.runner import run_episode
from forte_torch.runner.loop import run_episodes

CONFIGS = [
    {"scene_params": {"k": 50}, "seed": 0},
    {"scene_params": {"k": 200}, "seed": 1},
    {"scene_params": {"k": 800}, "seed": 2},
    {"scene_params": {"k": 200}, "seed": 3, "steps": 12},  # leaves the batch early (budget)
]
EXACT = ("status", "success", "steps", "success_step", "steps_in_band",
         "max_consecutive_in_band", "first_contact_step", "press_step", "revisions_model",
         "revisions_rule", "planner_calls", "estimator_updates", "events")
CLOSE = ("in_band_ratio", "max_force_n", "max_force_n_true", "sigma_press", "sigma_eig",
         "sigma_hat")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("batched")
    cfgs = [{**c, "plots": False, "threads": 1} for c in CONFIGS]
    alone = [run_episode({**c, "out_dir": str(base / f"alone{i}")}) for i, c in enumerate(cfgs)]
    calls = []
    real = mppi_mod.mppi_step

    def counting(plan, *a, **kw):
        calls.append(plan.shape[0])
        return real(plan, *a, **kw)

    mppi_mod.mppi_step = counting
    try:
        together = run_episodes([{**c, "out_dir": str(base / f"batch{i}")} for i, c in enumerate(cfgs)])
    finally:
        mppi_mod.mppi_step = real
    return alone, together, calls


def _assert_same_summaries(alone, together) -> None:
    """Each batched summary equals its episode run alone: EXACT keys equal, CLOSE keys to
    rtol 1e-6."""
    for a, b in zip(alone, together, strict=True):
        da, db = a.deterministic(), b.deterministic()
        for key in EXACT:
            assert da[key] == db[key], (a.name, key, da[key], db[key])
        for key in CLOSE:
            torch.testing.assert_close(torch.tensor(db[key], dtype=torch.float64),
                                       torch.tensor(da[key], dtype=torch.float64),
                                       rtol=1e-6, atol=1e-9, msg=f"{a.name}: {key}")


def test_batched_summaries_equal_running_alone(runs):
    alone, together, _ = runs
    assert [s.name for s in together] == [s.name for s in alone]
    _assert_same_summaries(alone, together)
    assert [s.status for s in alone[:3]] == ["success"] * 3 and alone[3].status == "budget"


def test_one_batched_mppi_call_per_control_step_with_a_done_mask(runs):
    alone, _, calls = runs
    # one call per step over all the episodes still running (the last one alone: a batch of one)
    assert len(calls) <= max(s.steps for s in alone) + 1 < sum(s.steps for s in alone)
    assert calls[0] == 4 and 2 in calls and calls[-1] == 1, calls
    assert sorted(calls, reverse=True) == calls, "episodes leave the batch, never rejoin"


def test_run_episodes_checks_its_input(tmp_path):
    with pytest.raises(ConfigError, match="one task family"):
        run_episodes([{"scene": "spring_button"}, {"scene": "foam_wall"}])
    with pytest.raises(ConfigError, match="its own out_dir"):
        run_episodes([{"out_dir": str(tmp_path / "a")}, {"out_dir": str(tmp_path / "a")}])
    assert run_episodes([]) == []


def test_sweep_with_batch_matches_one_at_a_time(tmp_path, capsys):
    import json

    from forte_torch.cli import main
    from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

    tiny = {"steps": 8, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}
    grid = {"scene_params.k": [50, 200], "seed": [0, 1]}
    one = run_sweep(expand_sweep(SweepConfig(out_dir=str(tmp_path / "one"), base=tiny, grid=grid)),
                    progress=False)
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({"out_dir": str(tmp_path / "b3"), "base": tiny, "grid": grid}))
    assert main(["sweep", str(spec), "--batch", "3", "--no-progress"]) == 0
    assert "4 run, 0 skipped" in capsys.readouterr().out
    assert main(["sweep", str(spec), "--batch", "3", "--no-progress"]) == 0
    assert "0 run, 4 skipped" in capsys.readouterr().out  # resumes like any sweep
    from forte_torch.runner.sweep import summaries_in

    got = {s.name: s for s in summaries_in([tmp_path / "b3"])}
    for s in one.summaries:
        for key in EXACT:
            assert getattr(got[s.name], key) == getattr(s, key), (s.name, key)
        torch.testing.assert_close(torch.tensor(got[s.name].sigma_hat), torch.tensor(s.sigma_hat),
                                   rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_batched_box_episodes_with_pushes_equal_running_alone():
    """foam_wall reaches the wall at about step 82 and then plans in pushes on its contact
    set (the MPPI's action map): the batched runner must follow the same path."""
    cfgs = [{"scene": "foam_wall", "steps": 100, "plots": False, "seed": s, "threads": 1} for s in (0, 1)]
    alone = [run_episode(c) for c in cfgs]
    together = run_episodes(cfgs)
    assert any(s.first_contact_step is not None for s in alone)
    _assert_same_summaries(alone, together)
