"""The MuJoCo plant: force sensing from joint torques, noise/latency, determinism, blow-ups."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from forte_torch.exceptions import ConfigError, PlantError, ShapeError
from forte_torch.sim.config import FaultConfig
from forte_torch.sim.plant import Plant, PlantConfig, estimator_inputs
from forte_torch.sim.scenes import make_scene
from forte_torch.tasks.spring import CAP_TOP_HEIGHT


def _press(plant: Plant, k: float, d_target: float) -> tuple:
    """Settle above the cap, then servo the target until the cap sits at d_target."""
    for _ in range(20):
        plant.control_step_to(np.array([0.55, 0.0, CAP_TOP_HEIGHT + 0.02]))
    tz = CAP_TOP_HEIGHT - d_target
    for _ in range(8):
        for _ in range(10):
            plant.control_step_to(np.array([0.55, 0.0, tz]))
        depth = -plant.ground_truth().joint_qpos["button_slide"]
        tz -= 0.8 * (d_target - depth) * (1 + k / 800)
    for _ in range(20):
        obs = plant.control_step_to(np.array([0.55, 0.0, tz]))
    return obs, plant.ground_truth()


@pytest.mark.parametrize("k", [50.0, 200.0, 800.0])
def test_static_press_force_from_joint_torques_is_k_times_depth(k: float) -> None:
    plant = Plant(make_scene("spring_button", k=k))
    obs, gt = _press(plant, k, 0.02)
    depth = -gt.joint_qpos["button_slide"]
    assert abs(depth - 0.02) < 1e-3
    # sensed force the EE exerts on the button: -z, magnitude k * depth within 10 %
    fz = float(obs.force[2])
    assert fz < 0
    assert abs(-fz - k * depth) <= 0.10 * k * depth, (fz, k * depth)
    # against MuJoCo's own contact force on the hand: 10 % or 0.2 N, whichever is larger
    truth = torch.from_numpy(gt.contact_forces["hand->button"])
    tol = max(0.10 * float(truth.norm()), 0.2)
    torch.testing.assert_close(obs.force, truth, atol=tol, rtol=0)
    # sign convention: force on the EE is the opposite
    torch.testing.assert_close(obs.f_ext, -obs.force)
    # estimator inputs: F ~= K delta with K = k e_z e_z^T (delta_z ~= -depth)
    F, delta = estimator_inputs(obs, torch.tensor(plant.scene.facts.contact_point, dtype=torch.float64))
    assert float(delta[2]) == pytest.approx(-depth, abs=1.5e-3)
    assert float(F[2]) == pytest.approx(k * float(delta[2]), rel=0.12)


def test_rest_sag_is_negligible_at_k50() -> None:
    plant = Plant(make_scene("spring_button", k=50.0))
    for _ in range(20):
        plant.control_step(np.zeros(3))
    assert abs(plant.ground_truth().joint_qpos["button_slide"]) < 1e-4


def test_free_motion_reads_no_external_force() -> None:
    plant = Plant(make_scene("spring_button"))
    for _ in range(10):
        obs = plant.control_step(torch.tensor([0.02, 0.01, 0.0]))
    assert float(obs.wrench_ext[:3].norm()) < 0.2  # inertial transients only


def test_determinism_under_seed_with_noise() -> None:
    cfg = PlantConfig(faults=FaultConfig(force_noise_std=0.3, pose_noise_m=0.002), seed=11)

    def run(seed: int | None):
        plant = Plant(make_scene("spring_button", k=200), cfg)
        plant.reset(seed=seed)
        out = []
        for i in range(6):
            obs = plant.control_step(torch.tensor([0.02, 0.0, -0.03 * (i % 2)]))
            out.append(torch.cat([obs.q, obs.force, obs.object_pos["button"]]))
        return torch.stack(out)

    a, b, c = run(None), run(None), run(12)
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert not torch.equal(a, c)  # a different seed draws different noise


def test_one_step_latency_delays_force_and_pose() -> None:
    fresh = Plant(make_scene("spring_button", k=800))
    late = Plant(make_scene("spring_button", k=800), PlantConfig(faults=FaultConfig(force_latency_steps=1, pose_latency_steps=1)))
    seen_fresh, seen_late = [], []
    for _ in range(30):
        u = torch.tensor([0.0, 0.0, -0.05])
        seen_fresh.append(fresh.control_step(u).force)
        seen_late.append(late.control_step(u).force)
    # late's reading at step t is fresh's at t-1 (both plants follow the same trajectory)
    torch.testing.assert_close(torch.stack(seen_late[1:]), torch.stack(seen_fresh[:-1]))


def test_model_quantities() -> None:
    plant = Plant(make_scene("spring_button"))
    M = plant.mass_matrix()
    torch.testing.assert_close(M, M.T)
    assert bool((torch.linalg.eigvalsh(M) > 0).all())
    torch.testing.assert_close(plant.bias(), plant.gravity())  # at rest: no Coriolis
    obs = plant.observe()
    assert obs.q.shape == (7,) and obs.ee_rot.shape == (3, 3) and obs.q.dtype == torch.float64
    gt = plant.ground_truth()
    torch.testing.assert_close(obs.ee_pos, torch.from_numpy(gt.ee_pos))


def test_blow_up_raises_plant_error_with_step_and_state(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    plant = Plant(make_scene("spring_button"))
    plant.control_step(np.zeros(3))
    plant.data.qvel[0] = 1e9
    with pytest.raises(PlantError) as info:
        plant.control_step(np.zeros(3))
    err = info.value
    assert err.step is not None and err.step >= 25
    assert "q" in err.state and "dq" in err.state
    assert float(np.abs(err.state["dq_before"]).max()) > 1e6  # the state that blew up


def test_nan_torque_is_refused() -> None:
    plant = Plant(make_scene("spring_button"))
    with pytest.raises(PlantError, match="non-finite"):
        plant.step(np.full(7, np.nan))
    with pytest.raises(ShapeError, match=r"\(3,\)"):
        plant.control_step(np.zeros(2))


def test_bad_plant_config() -> None:
    with pytest.raises(ConfigError, match="integer"):
        PlantConfig(timestep=0.003)
    with pytest.raises(ConfigError, match="backend"):
        PlantConfig(backend="jax")
    with pytest.raises(ConfigError, match="force_latency_steps"):
        FaultConfig(force_latency_steps=-1)
    assert PlantConfig().substeps == 25


def test_foam_wall_k_eff_through_the_box() -> None:
    """Push the box into the foam wall with known forces; k_eff = dF_wall / d(foam travel)
    (the box's own centre also moves with its contact penetration and a small tilt)."""
    k_eff = 200.0
    plant = Plant(make_scene("foam_wall", k_eff=k_eff))
    box = plant.model.body("box").id
    forces, ys = [], []
    for f in (3.0, 4.5, 6.0, 7.5):  # within the foam's 5 cm travel (10 N at k = 200)
        plant.data.xfrc_applied[box, :3] = [f, 0.0, 0.0]
        for _ in range(40):
            plant.control_step(np.zeros(3))
        gt = plant.ground_truth()
        forces.append(gt.contact_forces["box->wall"][0])
        ys.append(gt.joint_qpos["wall_slide"])
    slope = np.polyfit(np.array(ys), np.array(forces), 1)[0]
    assert abs(slope - k_eff) <= 0.05 * k_eff, slope


def test_wall_lift_pair_friction_is_explicit() -> None:
    plant = Plant(make_scene("wall_lift", mu=0.5))
    m = plant.model
    names = [m.pair(i).name for i in range(m.npair)]
    wall = names.index("box_wall")
    np.testing.assert_allclose(m.pair_friction[wall, :2], [0.5, 0.5])
    np.testing.assert_allclose(m.pair_friction[names.index("box_floor"), :2], [0.1, 0.1])
    hand = [i for i, n in enumerate(names) if n not in ("box_wall", "box_floor")]
    assert len(hand) == 4
    np.testing.assert_allclose(m.pair_friction[hand, :2], 1.0)


def test_wall_lift_box_wall_contacts_use_the_pair_friction() -> None:
    plant = Plant(make_scene("wall_lift", mu=0.5))
    m, d = plant.model, plant.data
    box = m.body("box").id
    d.xfrc_applied[box, :3] = [6.0, 0.0, 0.0]
    for _ in range(30):
        plant.control_step(np.zeros(3))
    plant.ground_truth()  # runs mj_forward: contacts of the current state
    wall_geom, box_geom = m.geom("wall_geom").id, m.geom("box_geom").id
    frictions = [d.contact[i].friction[:2].copy() for i in range(d.ncon)
                 if {int(d.contact[i].geom1), int(d.contact[i].geom2)} == {wall_geom, box_geom}]
    assert frictions, "the box never touched the wall"
    np.testing.assert_allclose(np.array(frictions), 0.5)


def test_reading_ground_truth_does_not_perturb_the_physics() -> None:
    finals = []
    for read in (False, True):
        plant = Plant(make_scene("spring_button", k=800))
        for _ in range(30):
            obs = plant.control_step(np.array([0.01, 0.0, -0.03]))
            if read:
                plant.ground_truth()
                plant.controller_stiffness()
                plant.gravity()
        finals.append(torch.cat([obs.q, obs.dq, obs.force]))
    torch.testing.assert_close(finals[0], finals[1], atol=0, rtol=0)
