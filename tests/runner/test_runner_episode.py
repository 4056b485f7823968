"""End-to-end episodes: success at k = 200, determinism, run folder, bad-input handling."""

from __future__ import annotations

import json

import pytest
import torch

from forte_torch.exceptions import PlantError
from forte_torch.planning import ScriptedPlanner
from forte_torch.runner import EpisodeSummary, read_step_records, run_episode


@pytest.fixture(scope="module")
def k200_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "k200"
    summary = run_episode({"scene_params": {"k": 200.0}, "seed": 0, "out_dir": str(out)})
    return summary, out


def test_scripted_k200_episode_succeeds(k200_run):
    s, _ = k200_run
    assert s.status == "success" and s.success
    assert s.success_step == s.steps and 20 <= s.steps < 200
    assert s.steps_in_band >= 20 and s.max_consecutive_in_band >= 20
    assert s.first_contact_step is not None and s.first_contact_step < s.steps
    lo, hi = s.band
    assert (lo, hi) == (2.8, 5.2)
    assert s.max_force_n < 1.2 * hi
    # the estimate closed the loop: Sigma_hat along the press axis within 10 % of k
    assert s.sigma_press_rel_error_at_success is not None
    assert abs(s.sigma_press_rel_error_at_success) < 0.10
    sig = torch.tensor(s.sigma_hat, dtype=torch.float64)
    torch.testing.assert_close(sig, sig.T)
    assert bool((torch.linalg.eigvalsh(sig) > 0).all())


def test_run_folder_layout(k200_run):
    s, out = k200_run
    assert {p.name for p in out.iterdir()} >= {"config.json", "steps.jsonl", "summary.json"}
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["scene_params"] == {"k": 200.0} and cfg["mppi"]["num_samples"] == 128
    on_disk = EpisodeSummary.from_dict(json.loads((out / "summary.json").read_text()))
    assert on_disk.deterministic() == s.deterministic()
    steps = read_step_records(out)
    assert len(steps) == s.steps + 1 and [r["step"] for r in steps] == list(range(s.steps + 1))
    last = steps[-1]
    for key in ("phase", "events", "f_n", "delta", "sigma_hat", "sigma_eig", "ee_pos", "gt",
                "in_band", "repairs"):
        assert key in last, key
    assert set(steps[-2]["cost_terms"]) == {"tracking", "energy", "force_upper", "contact", "push_cone"}
    assert "hand->button" in last["gt"]["contact_forces"]
    assert sum(r["in_band"] for r in steps) == s.steps_in_band


@pytest.mark.slow
def test_same_seed_same_summary(k200_run):
    s, _ = k200_run
    again = run_episode({"scene_params": {"k": 200.0}, "seed": 0})
    assert again.deterministic() == s.deterministic()


class _FailingPlanner(ScriptedPlanner):
    """Plans once, then raises on every revision."""

    def __init__(self) -> None:
        self.calls = 0

    def generate(self, context):
        self.calls += 1
        if self.calls > 1:
            raise RuntimeError("model server went away")
        return super().generate(context)


def test_planner_exception_mid_episode_keeps_the_plan(tmp_path):
    planner = _FailingPlanner()
    s = run_episode({"scene_params": {"k": 200.0}, "steps": 45, "stop_on_success": False,
                     "planner": {"isolation": "thread"},  # the test reads planner.calls
                     "out_dir": str(tmp_path / "r")}, planner=planner)
    assert planner.calls >= 2
    assert s.status in ("success", "budget") and s.steps == 45
    assert s.planner_failures >= 1 and s.events["planner_failure"] == s.planner_failures
    assert s.revisions_model == 0
    failed = [r for r in read_step_records(tmp_path / "r") if (r["revision"] or {}).get("outcome") == "failed"]
    assert failed and "RuntimeError: model server went away" in failed[0]["revision"]["failure"]
    assert s.success, "the first plan carries on after the failed revision"


def test_plant_error_ends_the_episode_and_keeps_the_log(tmp_path, monkeypatch):
    from forte_torch.sim import batch

    real = batch.control_steps

    def flaky(plants, targets):  # the loop's plant step: this plant fails at its 8th step
        outs = real(plants, targets)
        return [PlantError("physics blew up (injected)", step=p.physics_steps)
                if p._control_step == 8 else o for p, o in zip(plants, outs, strict=True)]

    monkeypatch.setattr(batch, "control_steps", flaky)
    out = tmp_path / "boom"
    s = run_episode({"scene_params": {"k": 200.0}, "out_dir": str(out)})
    assert s.status == "plant_error" and not s.success
    assert "injected" in (s.error or "")
    assert s.steps == 8
    disk = json.loads((out / "summary.json").read_text())
    assert disk["status"] == "plant_error" and "injected" in disk["error"]
    assert [r["step"] for r in read_step_records(out)] == list(range(8))


def test_unparseable_first_plan_is_a_plan_error(tmp_path):
    bad = tmp_path / "bad.plan.json"
    bad.write_text("this is not a plan")
    s = run_episode({"planner": {"name": "file", "plan_file": str(bad)},
                     "out_dir": str(tmp_path / "r")})
    assert s.status == "plan_error" and s.steps == 0 and "parse" in (s.error or "")
    assert (tmp_path / "r" / "summary.json").is_file()
