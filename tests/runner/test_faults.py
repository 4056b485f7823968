"""Faults never crash a run and never lie: each defect found by fault injection has a test.

Numbers in the names refer to the items of the reliability issue: (1) NaN force readings,
(2) NaN joint state, (3) an unsupported k, (4) CLI errors, (5) sweep integrity, (6) the
over-force runaway, (7) estimator edge cases.
"""

from __future__ import annotations

import json

import pytest
import torch

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError, SceneError
from forte_torch.runner import read_step_records, run_episode
from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep, summaries_in, verify_run

FAST = {"mppi": {"num_samples": 32, "horizon": 12}, "plots": False, "threads": 1}


@pytest.mark.parametrize("prob", [0.05, 0.3])
def test_1_nan_readings_are_skipped_counted_and_never_reach_the_monitor(prob, tmp_path):
    out = tmp_path / "run"
    s = run_episode({**FAST, "scene_params": {"k": 200}, "seed": 2, "steps": 120, "stop_on_success": False,
                     "plant": {"faults": {"nan_force_prob": prob}}, "out_dir": str(out)})
    assert s.status in ("success", "budget") and (out / "summary.json").is_file()
    steps = read_step_records(out)
    nan_steps = [r for r in steps if not r["valid_reading"]]
    assert nan_steps, "the fault must have fired"
    assert s.events.get("nan_reading") == len(nan_steps)
    assert all(r["events"] == [] and r["revision"] is None for r in nan_steps)
    assert all(not r["est_updated"] for r in nan_steps)
    assert all(torch.isfinite(torch.tensor(r["sigma_hat"])).all() for r in steps)


def test_1_a_rule_edit_that_fails_is_recorded_not_raised(monkeypatch):
    from forte_torch.planning import monitor

    def broken(*args, **kwargs):
        raise ValueError("band outside the schema")

    monkeypatch.setattr(monitor, "rule_edit", broken)
    s = run_episode({**FAST, "scene_params": {"k": 200}, "steps": 60,
                     "planner": {"revision_mode": "rule_only"}, "monitor": {"revision_period": 5}})
    assert s.status in ("success", "budget")


@pytest.mark.parametrize(("kind", "why"), [("nan_qpos", "mjWARN_BADQPOS"), ("huge_qvel", "mjWARN_BADQACC")])
def test_2_a_corrupted_state_is_a_plant_error_with_the_real_time(kind, why):
    s = run_episode({**FAST, "scene_params": {"k": 200}, "steps": 40,
                     "plant": {"faults": {"corrupt_state_at_step": 20, "corrupt_kind": kind}}})
    assert s.status == "plant_error" and s.error is not None
    assert why in s.error and "control step 20" in s.error
    assert "t=1.00" in s.error, s.error  # 20 control steps at 20 Hz, not MuJoCo's reset time


def test_2_a_torque_spike_ends_in_a_status():
    s = run_episode({**FAST, "scene_params": {"k": 200}, "steps": 60,
                     "plant": {"faults": {"torque_spike_at_step": 25, "torque_spike_Nm": 40.0}}})
    assert s.status in ("success", "budget", "plant_error")


def test_3_a_k_the_scene_cannot_support_is_rejected_up_front(tmp_path):
    with pytest.raises(ConfigError, match=r"k <= 3846 N/m"):
        run_episode({"scene_params": {"k": 4000.0}, "out_dir": str(tmp_path / "r")})
    assert not (tmp_path / "r").exists()
    with pytest.raises(SceneError, match="schema's 100 N force bound"):
        from forte_torch.sim.scenes import scene_facts

        scene_facts("spring_button", k=4000.0)


def test_4_cli_errors_are_messages_before_anything_is_written(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", "--steps", "3", "--out", str(blocker / "run")]) == 1
    assert "cannot be used as a run folder" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["run", "--config", str(bad)]) == 1
    assert "not valid JSON" in capsys.readouterr().err
    bad.write_text("[1, 2]")
    assert main(["run", "--config", str(bad)]) == 1
    assert "JSON object" in capsys.readouterr().err
    assert main(["run", "--set", "plant.faults.nan_force_prob=2"]) == 1
    assert "nan_force_prob must lie in [0, 1]" in capsys.readouterr().err


def test_faults_reach_the_config_from_the_command_line(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--steps", "10", "--out", str(out), "--set", "plots=false",
                 "--set", "mppi.num_samples=16", "--set", "plant.faults.nan_force_prob=0.5"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["plant"]["faults"]["nan_force_prob"] == 0.5


def _tiny_sweep(tmp_path):
    return expand_sweep(SweepConfig(out_dir=str(tmp_path / "sweep"),
                                    base={**FAST, "steps": 5}, grid={"seed": [0, 1]}))


def test_5_a_run_counts_as_finished_only_when_summary_and_log_agree(tmp_path):
    cfgs = _tiny_sweep(tmp_path)
    run_sweep(cfgs, progress=False)
    a, b = (cfgs[0].out_dir, cfgs[1].out_dir)
    assert verify_run(a)[1] == "finished"
    log = tmp_path / "sweep" / cfgs[0].run_name / "steps.jsonl"
    log.write_text("".join(log.read_text().splitlines(keepends=True)[:-2]))  # truncated
    summary = tmp_path / "sweep" / cfgs[1].run_name / "summary.json"
    data = json.loads(summary.read_text())
    data["steps"] = 999  # edited; the log digest still matches, the count check catches the log
    data["log_lines"] = 3
    summary.write_text(json.dumps(data))
    assert verify_run(a)[1] == "log does not match" and verify_run(b)[1] == "log does not match"
    res = run_sweep(cfgs, progress=False)
    assert sorted(res.damaged) == sorted(c.run_name for c in cfgs)
    assert sorted(res.ran) == sorted(c.run_name for c in cfgs)
    assert all(verify_run(c.out_dir)[1] == "finished" for c in cfgs)


def test_5_report_skips_a_corrupt_summary_with_a_warning(tmp_path, capsys):
    cfgs = _tiny_sweep(tmp_path)
    run_sweep(cfgs, progress=False)
    (tmp_path / "sweep" / cfgs[0].run_name / "summary.json").write_text("{broken")
    skipped: list = []
    assert len(summaries_in([tmp_path / "sweep"], skipped=skipped)) == 1 and len(skipped) == 1
    assert main(["report", str(tmp_path / "sweep")]) == 0
    assert "warning: skipped" in capsys.readouterr().err


def test_5_a_run_that_raises_becomes_an_error_status_and_the_sweep_goes_on(tmp_path, monkeypatch):
    cfgs = _tiny_sweep(tmp_path)
    real = run_episode

    def flaky(cfg, **kw):
        if cfg.seed == 0:
            raise RuntimeError("boom")
        return real(cfg, **kw)

    monkeypatch.setattr("forte_torch.runner.sweep.run_episode", flaky)
    res = run_sweep(cfgs, progress=False)
    assert [s.status for s in res.summaries] == ["error", "budget"]
    assert res.errors[0].error == "RuntimeError: boom"
    monkeypatch.setattr("forte_torch.runner.sweep.run_episode", real)
    again = run_sweep(cfgs, progress=False)  # an error run is not finished: it runs again
    assert again.ran == [cfgs[0].run_name] and again.summaries[0].status == "budget"


@pytest.mark.slow
def test_6_the_safety_layer_arrests_the_over_force_runaway(tmp_path):
    # An over-force case of the loop before issue 21's force changes (pushes, the tangent
    # hold, the gain schedule, the face gate, the 0.2 mm contact gate and the band-sized
    # noise off): at k = 1600, seed 0, N = 256 the hand
    # slides onto the cap's rim and F_n passes 1.2 F_max in 16 steps without the safety
    # layer and 9 with it (9 back-offs). The old k = 800 runaway no longer over-forces,
    # even in that loop, since the cap's contact uses its own softness; with the force
    # changes on, neither case does.
    old = {"push_in_contact": False, "push_fit": "clip", "tangent_gain": 0.0, "face_gate": False,
           "contact_depth_m": 1e-3, "noise_band_share": 0.0}
    cfg = {"scene_params": {"k": 1600}, "seed": 0, "mppi": {"num_samples": 256}, "threads": 1,
           "plots": False, "estimator": {"gain_decay": 0.0},
           # and the rule edits as they were before issue 22's band rule
           "monitor": {"rule_band_min_share": 1e-6, "rule_restore_steps": 0}}
    counts = {}
    for safety in (False, True):
        out = tmp_path / f"safety={safety}"
        s = run_episode({**cfg, "control": {**old, "safety": safety}, "out_dir": str(out)})
        top = 1.2 * s.band[1]
        counts[safety] = sum(1 for r in read_step_records(out) if (r["f_n"] or 0.0) > top)
        if safety:
            assert s.events.get("safety_backoff", 0) >= 1
    assert counts[False] >= 10 and counts[True] < 0.75 * counts[False], counts


def test_7_euclidean_rejects_only_the_element_whose_step_overflows():
    from forte_torch.estimation import euclidean_clipped_update, prior_matrix

    s = prior_matrix(dtype=torch.float64).expand(3, 3, 3).clone()
    f = torch.ones(3, 3, dtype=torch.float64)
    d = torch.full((3, 3), 0.01, dtype=torch.float64)
    d[1] = 1e200
    res = euclidean_clipped_update(s, f, d, eta=250.0)
    assert res.updated.tolist() == [True, False, True] and res.nonfinite.tolist() == [False, True, False]
    torch.testing.assert_close(res.stiffness[1], s[1])


@pytest.mark.parametrize("case", ["no_penetration", "exact_prediction"])
def test_7_normalised_step_has_finite_gradients_where_sqrt_meets_zero(case):
    from forte_torch.estimation import normalized_eta, prior_matrix, riemannian_update

    s = prior_matrix(dtype=torch.float64).requires_grad_(True)
    d = torch.zeros(3, dtype=torch.float64) if case == "no_penetration" else torch.tensor([0, 0, 0.01], dtype=torch.float64)
    f = (s.detach() @ d).requires_grad_(True)
    out = riemannian_update(s, f, d, eta=normalized_eta(s, f, d, 0.5)).stiffness.sum()
    gs, gf = torch.autograd.grad(out, (s, f))
    assert torch.isfinite(gs).all() and torch.isfinite(gf).all()


@pytest.mark.parametrize("step", ["normalized", "paper"])
def test_7_a_masked_nan_reading_leaves_loss_and_gradient_finite(step):
    from forte_torch.estimation import EstimatorConfig, prequential_loss, prior_matrix, unroll

    g = torch.Generator().manual_seed(0)
    forces = torch.randn(5, 3, dtype=torch.float64, generator=g)
    deltas = 0.01 * torch.randn(5, 3, dtype=torch.float64, generator=g)
    forces[2] = float("nan")
    mask = torch.tensor([True, True, False, True, True])
    cfg = EstimatorConfig(step=step)
    eta = torch.tensor(cfg.rate, dtype=torch.float64, requires_grad=True)
    loss = prequential_loss(unroll(cfg, prior_matrix(dtype=torch.float64), forces, deltas, eta=eta, mask=mask),
                            forces, deltas, mask)
    (grad,) = torch.autograd.grad(loss, eta)
    assert torch.isfinite(loss) and torch.isfinite(grad)


def test_7_the_floor_returns_symmetric_matrices():
    from forte_torch.estimation import apply_floor
    from forte_torch.spd import check_spd

    g = torch.Generator().manual_seed(3)
    a = torch.randn(20000, 3, 3, dtype=torch.float64, generator=g)
    q, _ = torch.linalg.qr(a)
    w = torch.rand(20000, 3, dtype=torch.float64, generator=g) * 1e3
    w[:, 0] = -1.0  # every element needs the floor
    s = q @ torch.diag_embed(w) @ q.mT
    s = 0.5 * (s + s.mT)
    out, floored, _ = apply_floor(s, 0.1)
    assert bool(floored.all())
    torch.testing.assert_close(out, out.mT, rtol=0.0, atol=0.0)
    check_spd(out, name="floored")
