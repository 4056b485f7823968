"""Operational-space control: holding, tracking, the torch/NumPy twins, and the stiffness."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from forte_torch.control.osc import (
    OSCConfig,
    clip_action,
    orientation_error,
    orientation_error_numpy,
    osc_torque,
    task_stiffness,
)
from forte_torch.exceptions import ConfigError, ShapeError
from forte_torch.kinematics import PandaKinematics
from forte_torch.sim.plant import Plant, PlantConfig
from forte_torch.sim.scenes import make_scene


def _rotz(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def test_hold_home_against_gravity_within_2mm() -> None:
    plant = Plant(make_scene("spring_button"))
    x0 = plant.observe().ee_pos.clone()
    worst = 0.0
    for _ in range(60):  # 3 s
        obs = plant.control_step(torch.zeros(3))
        worst = max(worst, float((obs.ee_pos - x0).norm()))
    assert worst < 2e-3, f"home drifted {worst * 1e3:.3f} mm"


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_track_10cm_move(backend: str) -> None:
    plant = Plant(make_scene("spring_button"), PlantConfig(backend=backend))
    x0 = plant.observe().ee_pos.clone()
    target = x0 + torch.tensor([0.10, 0.0, 0.0], dtype=torch.float64)
    steps = 40 if backend == "numpy" else 12
    for _ in range(steps):
        obs = plant.control_step(target - plant.observe().ee_pos)  # clipped to 5 cm per step
    err = float((obs.ee_pos - target).norm())
    bound = 2e-3 if backend == "numpy" else 1e-2
    assert err < bound, f"tracking error {err * 1e3:.3f} mm after {steps} steps ({backend})"


def test_torch_reference_and_numpy_inner_loop_agree() -> None:
    plant = Plant(make_scene("spring_button"))
    rng = np.random.default_rng(7)
    for _ in range(5):
        plant.data.qpos[:7] = np.asarray(plant.scene.home_qpos) + rng.normal(0, 0.2, 7)
        plant.data.qvel[:7] = rng.normal(0, 0.3, 7)
        target = plant.observe().ee_pos.numpy() + rng.uniform(-0.05, 0.05, 3)
        ref = plant.osc_torque_torch(target)
        fast = plant.osc_torque_fast(target)
        torch.testing.assert_close(torch.from_numpy(fast), ref, atol=1e-8, rtol=1e-8)


def test_closed_loops_agree_between_backends() -> None:
    runs = []
    for backend in ("numpy", "torch"):
        plant = Plant(make_scene("spring_button"), PlantConfig(backend=backend))
        for _ in range(4):
            obs = plant.control_step(torch.tensor([0.03, -0.02, -0.04]))
        runs.append(obs.q)
    torch.testing.assert_close(runs[0], runs[1], atol=1e-7, rtol=0)


def test_static_force_equals_controller_stiffness_times_error() -> None:
    """At rest on the k=800 button: force on the button = K_c (x* - x)."""
    plant = Plant(make_scene("spring_button", k=800))
    target = np.array([0.55, 0.0, 0.08])
    for _ in range(15):
        plant.control_step_to(np.array([0.55, 0.0, 0.14]))
    for _ in range(40):
        obs = plant.control_step_to(target)
    K = plant.controller_stiffness()
    predicted = K @ (torch.from_numpy(target) - obs.ee_pos)
    measured = torch.from_numpy(plant.ground_truth().contact_forces["hand->button"])
    # 6 % of |F|: the hand still creeps along the cap at step 40 (F_z falls 16.7 -> 15.9 N
    # over the next 60 steps), and the x component differs by 0.84 N under the cap's own
    # contact softness (solref 0.004, priority 1)
    torch.testing.assert_close(predicted, measured, atol=0.06 * float(measured.norm()), rtol=0)
    # the 16 N target is reachable within one clipped action along z
    assert float(K[2, 2]) * plant.config.osc.max_offset > 16.0


def test_task_stiffness_is_spd_and_scales_with_kp() -> None:
    kin = PandaKinematics()
    q = torch.tensor([0.0, -0.161, 0.0, -2.4446, 0.0, 2.2268, math.pi / 4], dtype=torch.float64)
    m = kin.model
    d = mujoco.MjData(m)
    d.qpos[:] = q.numpy()
    mujoco.mj_forward(m, d)
    M = np.zeros((7, 7))
    mujoco.mj_fullM(m, d, M)
    J = kin.jacobian(q)
    K = task_stiffness(J, torch.from_numpy(M), 150.0)
    torch.testing.assert_close(K, K.T)
    assert bool((torch.linalg.eigvalsh(K) > 0).all())
    torch.testing.assert_close(task_stiffness(J, torch.from_numpy(M), 300.0), 2 * K)
    with pytest.raises(ConfigError, match=r"\(\.\.\., 6, 7\)"):
        task_stiffness(J[:2], torch.from_numpy(M), 150.0)


def test_orientation_error_is_rotation_vector_for_small_angles() -> None:
    R = _rotz(0.3)
    e = orientation_error(R, _rotz(0.3 + 1e-3) @ torch.eye(3, dtype=torch.float64))
    torch.testing.assert_close(e, torch.tensor([0.0, 0.0, 1e-3], dtype=torch.float64),
                               atol=1e-9, rtol=0)
    torch.testing.assert_close(torch.from_numpy(orientation_error_numpy(R.numpy(), _rotz(0.5).numpy())),
                               orientation_error(R, _rotz(0.5)))


@pytest.mark.parametrize("lead", [(), (1,), (3, 4, 5)])
def test_osc_torque_batches(lead) -> None:
    g = torch.Generator().manual_seed(0)
    n = math.prod(lead) if lead else 1
    A = torch.randn(n, 7, 7, generator=g, dtype=torch.float64)
    M = A @ A.transpose(-1, -2) + 7 * torch.eye(7, dtype=torch.float64)
    J = torch.randn(n, 6, 7, generator=g, dtype=torch.float64)
    args = dict(jacobian=J, mass_matrix=M, bias=torch.randn(n, 7, generator=g, dtype=torch.float64),
                pos=torch.zeros(n, 3, dtype=torch.float64),
                rot=torch.eye(3, dtype=torch.float64).expand(n, 3, 3),
                target_pos=0.01 * torch.randn(n, 3, generator=g, dtype=torch.float64),
                target_rot=torch.eye(3, dtype=torch.float64).expand(n, 3, 3),
                q=torch.zeros(n, 7, dtype=torch.float64),
                dq=torch.randn(n, 7, generator=g, dtype=torch.float64),
                q_posture=torch.zeros(n, 7, dtype=torch.float64))
    flat = osc_torque(**args, config=OSCConfig())
    shaped = osc_torque(**{k: v.reshape(*lead, *v.shape[1:]) for k, v in args.items()},
                        config=OSCConfig())
    assert shaped.tau.shape == (*lead, 7) and shaped.task_force.shape == (*lead, 6)
    torch.testing.assert_close(shaped.tau.reshape(n, 7), flat.tau)
    single = osc_torque(**{k: v[0] for k, v in args.items()}, config=OSCConfig())
    torch.testing.assert_close(single.tau, flat.tau[0])


def test_force_limit_clips_task_force() -> None:
    cfg = OSCConfig(force_limit=7.5)
    assert OSCConfig().nominal_force_budget == pytest.approx(7.5)
    out = osc_torque(jacobian=torch.eye(6, 7, dtype=torch.float64), mass_matrix=torch.eye(7, dtype=torch.float64),
                     bias=torch.zeros(7, dtype=torch.float64), pos=torch.zeros(3, dtype=torch.float64),
                     rot=torch.eye(3, dtype=torch.float64),
                     target_pos=torch.tensor([1.0, -1.0, 0.01], dtype=torch.float64),
                     target_rot=torch.eye(3, dtype=torch.float64), q=torch.zeros(7, dtype=torch.float64),
                     dq=torch.zeros(7, dtype=torch.float64), q_posture=torch.zeros(7, dtype=torch.float64),
                     config=cfg)
    torch.testing.assert_close(out.task_force[:3], torch.tensor([7.5, -7.5, 1.5], dtype=torch.float64))


def test_bad_config_and_shapes_raise() -> None:
    with pytest.raises(ConfigError, match="kp"):
        OSCConfig(kp=0)
    with pytest.raises(ConfigError, match="force_limit"):
        OSCConfig(force_limit=-1.0)
    with pytest.raises(ShapeError, match="action"):
        clip_action(torch.zeros(2), 0.05)
    torch.testing.assert_close(clip_action(torch.tensor([0.2, -0.2, 0.01]), 0.05),
                               torch.tensor([0.05, -0.05, 0.01]))
