"""The force capacity of :mod:`forte_torch.sim.reach` and the one K_c behind it.

The controller (torch, :func:`~forte_torch.control.osc.task_stiffness`) and the planning
side's capacity (NumPy, :func:`~forte_torch.control.osc.task_stiffness_numpy`) must read the
same K_c, else a plan is judged against a stiffness the episode does not have. The capacity
itself is checked against its definition: at ``s_osc`` the largest offset component is
exactly ``max_offset``, at ``s_tau`` one joint sits exactly on its torque limit.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from forte_torch.control.config import OSCConfig
from forte_torch.control.osc import task_stiffness, task_stiffness_numpy
from forte_torch.exceptions import ConfigError, ShapeError
from forte_torch.sim.reach import capacity_data, force_capacity, solve_ik
from forte_torch.sim.scenes import scene_facts
from forte_torch.tasks import family_of_scene
from forte_torch.tasks._box import BOX_HOME_QPOS, _robot_model, capacity_along


def _arrays(q) -> tuple[np.ndarray, np.ndarray]:
    m = _robot_model()
    d = mujoco.MjData(m)
    d.qpos[:7] = q
    mujoco.mj_forward(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee_site")
    mujoco.mj_jacSite(m, d, jp, jr, sid)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return np.vstack([jp, jr])[:, :7], full[:7, :7]


def test_numpy_twin_matches_the_controllers_stiffness() -> None:
    j, mass = _arrays(BOX_HOME_QPOS)
    k_np = task_stiffness_numpy(j, mass, 150.0)
    k_t = task_stiffness(torch.from_numpy(j), torch.from_numpy(mass), 150.0)
    np.testing.assert_allclose(k_np, k_t.numpy(), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(k_np, k_np.T)
    # the translational rows alone give the same K_c; a batch gives each row's own
    np.testing.assert_array_equal(task_stiffness_numpy(j[:3], mass, 150.0), k_np)
    batch = task_stiffness_numpy(np.stack([j, j]), np.stack([mass, mass]), 150.0)
    np.testing.assert_allclose(batch, np.stack([k_np, k_np]), rtol=1e-14, atol=0)
    with pytest.raises(ConfigError, match=r"\(\.\.\., 6, 7\)"):
        task_stiffness_numpy(j[:2], mass, 150.0)
    with pytest.raises(ShapeError, match="mass_matrix"):
        task_stiffness_numpy(j, mass[:6, :6], 150.0)


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.6, 0.0, 0.8), (0.0, -2.0, 0.5)])
def test_force_capacity_meets_its_limits_exactly(direction) -> None:
    osc = OSCConfig()
    pose = capacity_data(_robot_model(), BOX_HOME_QPOS, "ee_site", kp=osc.kp)
    cap = force_capacity(pose, direction, max_offset=osc.max_offset)
    d = np.asarray(direction) / np.linalg.norm(direction)
    assert cap.available_n == min(cap.osc_n, cap.torque_n) > 0
    # the offset that asks for s_osc along d reaches max_offset in one component
    u = np.linalg.solve(np.asarray(pose["k_c"]), cap.osc_n * d)
    assert np.abs(u).max() == pytest.approx(osc.max_offset, rel=1e-12)
    # the torques at s_tau: every joint within its limit, one on it
    tau = np.asarray(pose["jt"]) @ (cap.torque_n * d) + np.asarray(pose["g"])
    room = np.asarray(pose["tau_max"]) - np.abs(tau)
    assert room.min() == pytest.approx(0.0, abs=1e-9)
    assert (room > -1e-9).all()


def test_box_capacity_is_the_least_over_its_poses() -> None:
    family = family_of_scene("wall_lift")
    facts = family.robot_facts(scene_facts("wall_lift"), OSCConfig())
    robot = facts.extra["robot"]
    assert len(robot["poses"]) == 2
    for direction in ((1.0, 0.0, 0.0), (0.3, 0.0, 1.0)):
        caps = [force_capacity(p, direction, max_offset=robot["max_offset"]) for p in robot["poses"]]
        assert capacity_along(robot, direction) == min(caps, key=lambda c: c.available_n)
    assert facts.force_budget == round(capacity_along(robot, facts.press_axis).available_n, 3)
    # each pose's data is the one capacity_data records at that pose's IK solution
    m = _robot_model()
    d = mujoco.MjData(m)
    d.qpos[:7] = BOX_HOME_QPOS
    mujoco.mj_kinematics(m, d)
    rot = d.site_xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee_site")].reshape(3, 3).copy()
    q, _ = solve_ik(m, "ee_site", robot["poses"][0]["ee_target"], rot, BOX_HOME_QPOS)
    assert capacity_data(m, q, "ee_site", kp=robot["kp"])["k_c"] == robot["poses"][0]["k_c"]
