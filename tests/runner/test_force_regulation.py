"""Issue 21: the defects of its Why, each as the run that showed it (each fails on 08342c5).

Outcomes compared are statuses and bounds with margin (never a float's last bits): the
numbers quoted in the comments were measured on the development machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from forte_torch.runner import run_episode


def _run(k: float, **cfg) -> object:
    return run_episode({"scene": "spring_button", "scene_params": {"k": k}, "threads": 1, "plots": False, **cfg})


@pytest.mark.slow
def test_a_stiff_spring_succeeds_within_the_force_bound() -> None:
    """``forte run spring_button --k 1600``: was budget after 200 steps, 5 + 33 revisions,
    Sigma_hat -85.9 %; now success at step 41, Sigma_hat +5.1 % at success, max F_n
    0.84 F_max."""
    s = _run(1600.0)
    assert s.status == "success", s.status
    assert s.max_force_n <= 1.5 * s.band[1]
    assert abs(s.sigma_press_rel_error_at_success) <= 0.10, s.sigma_press_rel_error_at_success


@pytest.mark.slow
def test_the_runaway_case_succeeds() -> None:
    """k = 800, seed 1, N = 256: the hand slid 10.6 cm off the cap and ended at budget; now
    success at step 40, Sigma_hat -0.1 % at success, max F_n 0.90 F_max."""
    s = _run(800.0, seed=1, mppi={"num_samples": 256})
    assert s.status == "success", s.status
    assert s.max_force_n <= 1.5 * s.band[1]
    assert abs(s.sigma_press_rel_error_at_success) <= 0.10


@pytest.mark.slow
def test_the_hand_holds_the_band_after_success() -> None:
    """k = 800 held 100 steps past success: was 44 % of the steps in band with Sigma_hat
    drifting to -88 %; now 100 % (seed 0). ``--set stop_on_success=false`` (the issue's
    command): 159 steps after success, all in band, Sigma_hat +1.5 % at the end."""
    s = _run(800.0, steps=300, hold_after_success=100)
    assert s.status == "success" and s.hold_steps == 100
    assert s.hold_in_band_ratio >= 0.9, s.hold_in_band_ratio
    assert abs(s.sigma_press_rel_error) <= 0.10, s.sigma_press_rel_error


def test_k_3000_is_refused_before_the_run() -> None:
    """``forte run spring_button --k 3000`` reported success with Sigma_hat -87.2 % and F_n up
    to 72.7 N against a [42, 78] N band. No plan can hold that band: the arm pushes at most
    about 35 N along the press axis at the pressing pose (the OSC's action box binds first,
    through K_c's coupling; the loop's straight push topped out at 39 N). The scene now
    refuses the k before anything runs, naming both forces and the stiffest k it serves."""
    from forte_torch.exceptions import ConfigError, SceneRefusal
    from forte_torch.runner import EpisodeConfig

    with pytest.raises(SceneRefusal, match=r"band's floor at 42 N .* beyond the 3\d\.\d+ N the arm can push") as e:
        EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 3000.0}})
    assert isinstance(e.value, ConfigError) and "use k <= 2" in str(e.value)


@pytest.mark.slow
def test_a_wider_action_box_serves_k_3000_without_a_false_success() -> None:
    """With ``plant.osc.max_offset = 0.1`` the scene accepts k = 3000 (the push doubles); the
    run must not report success on a wrong estimate, nor overshoot the bound."""
    s = _run(3000.0, plant={"osc": {"max_offset": 0.1}})
    assert s.max_force_n <= 1.5 * s.band[1]
    if s.success:
        assert abs(s.sigma_press_rel_error_at_success) <= 0.10, s.sigma_press_rel_error_at_success


def test_the_cap_meets_the_hand_with_its_own_contact_softness() -> None:
    """The stiffness the hand reads at rest on a k = 1600 cap is k, not k in series with a
    soft contact: mixed with the fingers' solref 0.02 the hand-cap contact gave about
    19 kN/m, so the hand read 1412 N/m (-12 %) and the estimate at k = 1600 ended 13 % low."""
    from forte_torch.sim.plant import Plant
    from forte_torch.sim.scenes import make_scene

    k = 1600.0
    plant = Plant(make_scene("spring_button", k=k))
    top = 0.12  # the cap's top at rest [m]
    for _ in range(15):
        plant.control_step_to(np.array([0.55, 0.0, 0.14]))
    for _ in range(60):
        obs = plant.control_step_to(np.array([0.55, 0.0, 0.09]))
    f_z = -float(plant.ground_truth().contact_forces["hand->button"][2])
    depth = top - float(obs.ee_pos[2])
    assert f_z > 10.0
    torch.testing.assert_close(f_z / depth, k, rtol=0.05, atol=0.0)


@pytest.mark.slow
def test_the_estimate_at_success_is_within_ten_percent_at_k_25() -> None:
    """k = 25, N = 64, seed 2: the constant gain ended -17.1 % at success (the worst of
    that row of the sweep); now +0.7 %. Two changes each bring it within 10 %: the gain
    schedule (``estimator.gain_decay``) and the band-sized exploration noise
    (``control.noise_band_share``; the noise is sized to the 200 N/m prior until Sigma_hat
    learns the 25 N/m spring). With the constant gain alone off it ends -4.1 %; with both
    off, -11.5 %."""
    s = _run(25.0, seed=2, mppi={"num_samples": 64})
    assert s.status == "success"
    assert abs(s.sigma_press_rel_error_at_success) <= 0.10, s.sigma_press_rel_error_at_success
    off = _run(25.0, seed=2, mppi={"num_samples": 64}, estimator={"gain_decay": 0},
               control={"noise_band_share": 0.0})
    assert abs(off.sigma_press_rel_error_at_success) > 0.10, "the ablation: a constant gain, fixed noise"


def test_only_the_upright_cap_takes_its_own_contact_softness() -> None:
    """The tilted cap keeps the mixed contact: a finger's corner meets it, and with the cap's
    own softness the corner slips (Table III's tilted set arm, k = 200 at 30 degrees, went
    from 10/10 to 6/10 successes)."""
    import mujoco

    from forte_torch.sim.scenes import make_scene

    def cap_priority(scene: str) -> int:
        model = mujoco.MjModel.from_xml_string(make_scene(scene).xml)
        return int(model.geom_priority[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "button_cap")])

    assert cap_priority("spring_button") == 1
    assert cap_priority("tilted_spring") == 0


def _as_version3(entry: Path, k: float, out: Path) -> Path:
    """The plan that validator version 3 made of a cached raw plan: version 4's, with the
    model's lateral tracking weights floored at 50 (not 400) and the approach's gamma kept,
    written as a plan JSON to replay without the validator."""
    import json

    from forte_torch.planning import process_raw_text
    from forte_torch.sim import scene_facts

    raw = json.loads(entry.read_text(encoding="utf-8"))["raw_text"]
    res = process_raw_text(raw, scene_facts("spring_button", k=k))
    plan, model = res.plan.model_dump(mode="json"), res.schema_plan
    for i, ph in enumerate(plan["phases"]):
        ph["Q"][:2] = [max(q, 50.0) for q in model.phases[i].Q[:2]]
    plan["phases"][0]["gamma"] = model.phases[0].gamma
    out.write_text(json.dumps(plan), encoding="utf-8")
    return out


@pytest.mark.slow
def test_a_hand_that_lands_off_the_axis_is_not_pulled_off_the_cap(tmp_path) -> None:
    """SmolLM2 plans that land off the cap's axis at k = 800: s25 (Table II) 2.4 cm off, s20
    (the latency sweep, seed 1) 3.3 cm off, as validator version 3 left them (the model's
    lateral tracking weights, floored at 50) and as version 4 does (floored at 400).

    Under MuJoCo 4.1 a hold that pulled toward the axis at once slipped s25's fingers 6 cm
    sideways off the rim (budget), and s20 was dragged off the rim at step 38 with a 10-step
    ramp; holding where the push began and moving that target to the axis over 40 steps
    (``control.tangent_target="landing"``, the default) succeeded for both. Under MuJoCo
    4.2.0 (installed from 2026-12-24) neither failure reproduces, with either validator
    version's plan: measured, every combination succeeds. What is asserted is what holds
    under both: the default hold keeps both plans on the cap, and s20's held steps stay in
    band."""
    plans = Path(__file__).resolve().parents[2] / "experiments" / "plans"
    for name, seed in (("s25", 25), ("s20", 1)):
        entry = plans / f"spring-button-405d8c59-huggingfacetb-smollm2-135m-instruct-q4-1-d3ddc307-{name}.json"
        v3 = _as_version3(entry, 800.0, tmp_path / f"{name}.json")
        for planner, validate in ((str(v3), False), (str(entry), True)):
            run = _run(800.0, planner={"name": "file", "plan_file": planner}, seed=seed,
                       use_validator=validate, stop_on_success=name != "s20")
            assert run.status == "success", (name, validate, run.status)
            assert run.events.get("off_face", 0) == 0
            if name == "s20":
                assert run.hold_in_band_ratio >= 0.9, run.hold_in_band_ratio


@pytest.mark.slow
def test_the_force_hold_estimate_along_the_wall_normal() -> None:
    """Table III's force-hold row (foam k_eff = 200 N/m, contact-set arm, scripted, seeds
    0-9): Sigma_hat along the wall normal was within +-15 % of k_eff in 4 of 9 successes
    (from -22.4 % to +29.0 %; median |error| 19.1 %). Now 10 of 10 seeds succeed and all
    10 are within +-15 % (worst +13.0 %, median |error| 7.5 %). The floor's friction
    (about 2.8 N against a [3, 8] N band) still biases single runs; the assertion is on
    the row, with a margin of one run."""
    errors = []
    for seed in range(10):
        s = run_episode({"scene": "foam_wall", "seed": seed, "control": {"contact_set": True},
                         "threads": 1, "plots": False})
        if s.success:
            errors.append(abs(s.sigma_press_rel_error_at_success))
    assert len(errors) >= 7, errors
    within = sum(e <= 0.15 for e in errors)
    assert within >= len(errors) - 1, errors
    assert float(np.median(errors)) <= 0.10, errors


@pytest.mark.slow
def test_the_press_succeeds_under_half_a_newton_of_sensor_noise() -> None:
    """The fault table's force-noise row at k = 50 (band [0.7, 1.3] N, N = 128, seeds 0-4):
    0 of 5 succeeded on 08342c5 (a reading with sigma = 0.5 N lands in the band with
    probability 0.45), now 5 of 5 with the force filter (``control.force_filter``). Over
    the five success windows the ground-truth force is in band on 87 of 100 steps."""
    ok = 0
    for seed in range(5):
        s = _run(50.0, seed=seed, mppi={"num_samples": 128}, plant={"faults": {"force_noise_std": 0.5}})
        ok += s.success
    assert ok >= 4, ok


@pytest.mark.slow
def test_the_force_hold_on_a_rigid_wall() -> None:
    """Rigid contact: the box pushed against a wall of k_eff = 1e5 N/m, stiffer than any foam
    (the hand feels its pad, about 9000 N/m in series; Sigma_hat rises to about 1e4). On
    08342c5 none of seeds 0-3 succeeded: the force chattered between about 2 and 30 N and
    tripped 20-23 back-offs a run. Three changes carry the fix (ablated in the note): the
    contact gate at 0.2 mm (the pad deflects under 1 mm at these forces, so the 1 mm gate
    never opened), the rollout's face that holds the hand along its plane
    (``control.face_stick``), and the exploration noise sized to the band on stiff contact
    (``control.noise_band_share``). Now 4 of 4, with 1-2 back-offs a run."""
    backoffs = []
    ok = 0
    for seed in range(4):
        s = run_episode({"scene": "foam_wall", "seed": seed, "scene_params": {"k_eff": 1e5},
                         "control": {"contact_set": True}, "threads": 1, "plots": False})
        ok += s.success
        backoffs.append(s.events.get("safety_backoff", 0))
    assert ok >= 3, ok
    assert max(backoffs) <= 5, backoffs


@pytest.mark.slow
def test_the_tilted_cap_is_pressed_into_the_band() -> None:
    """``forte run tilted_spring --k 400 --set scene_params.tilt_deg=30``: on 08342c5 the run
    ended at budget with F_n never above 3.4 N against a [5.6, 10.4] N band; the push-cone
    term, judged on every step's push, was about 40 000 on every press step (set by the
    exploration noise), twice the band's. With the cone judged on the push held over the
    horizon (``control.push_cone="mean"``) seeds 0-2 succeed (5 of 5 over seeds 0-4)."""
    for seed in range(3):
        s = run_episode({"scene": "tilted_spring", "seed": seed, "scene_params": {"k": 400.0, "tilt_deg": 30.0},
                         "threads": 1, "plots": False})
        assert s.status == "success", (seed, s.status, s.max_force_n)
        assert s.max_force_n_true <= 1.5 * s.band[1]
