"""The box-and-wall scenes measured: the declared frictions are the frictions in effect, a box
held by friction does not creep, the foam's k_eff is the declared one, and the start pose
is the one documented.

The arm is held at its start configuration (kinematically) and forces are applied to the box
or the wall plate with ``xfrc_applied``, so each test measures the scene alone.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from forte_torch.sim import make_scene
from forte_torch.sim.scenes import GRAVITY
from forte_torch.tasks._box import BOX_HALF, BOX_HOME_QPOS, wall_x

pytestmark = pytest.mark.slow


def _model(name: str, **params):
    scene = make_scene(name, **params)
    m = mujoco.MjModel.from_xml_string(scene.xml)
    d = mujoco.MjData(m)
    d.qpos[:7] = scene.home_qpos
    mujoco.mj_forward(m, d)
    return scene, m, d


def _box_qpos(m) -> int:
    return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "box_free")])


def _run(m, d, seconds: float, *, body: str, force) -> None:
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    home = d.qpos[:7].copy()
    for _ in range(round(seconds / m.opt.timestep)):
        d.qpos[:7], d.qvel[:7] = home, 0.0
        d.xfrc_applied[bid, :3] = force
        mujoco.mj_step(m, d)


def _against_wall(name: str, **params):
    """The box 2 cm off the floor, its far face touching the wall."""
    scene, m, d = _model(name, **params)
    a = _box_qpos(m)
    d.qpos[a:a + 3] = (wall_x(scene.params) - BOX_HALF + 1e-4, 0.0, BOX_HALF + 0.02)
    d.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(m, d)
    return scene, m, d, a


def _wall_drop(name: str, normal_n: float, seconds: float, **params) -> float:
    """How far [m] the box slides down the wall in ``seconds`` under ``normal_n`` into it."""
    _scene, m, d, a = _against_wall(name, **params)
    z0 = float(d.qpos[a + 2])
    _run(m, d, seconds, body="box", force=(normal_n, 0.0, 0.0))
    return z0 - float(d.qpos[a + 2])


@pytest.mark.parametrize("mass,mu", [(0.09, 0.5), (0.573, 0.5), (0.3, 1.0)])
def test_box_wall_slip_threshold_is_the_declared_mu(mass, mu):
    """Bisection on the normal force that holds the box on the wall: N* = m g / mu (5 %)."""
    lo, hi = 0.3 * mass * GRAVITY / mu, 3.0 * mass * GRAVITY / mu
    for _ in range(7):
        mid = 0.5 * (lo + hi)
        if _wall_drop("wall_lift", mid, 0.6, box_mass=mass, mu=mu) > 2e-3:
            lo = mid
        else:
            hi = mid
    measured = 0.5 * (lo + hi)
    declared = mass * GRAVITY / mu
    assert abs(measured - declared) / declared < 0.05, (measured, declared)


def test_static_hold_drifts_under_1mm_in_10s():
    """573 g held on the wall by friction at 1.05 x the required normal force: < 1 mm in 10 s."""
    need = 0.573 * GRAVITY / 0.5
    drop = _wall_drop("wall_lift", 1.05 * need, 10.0, box_mass=0.573, mu=0.5)
    assert abs(drop) < 1e-3, drop


def test_below_threshold_the_box_slides():
    drop = _wall_drop("wall_lift", 0.8 * 0.09 * GRAVITY / 0.5, 1.0, box_mass=0.09, mu=0.5)
    assert drop > 0.02, drop


@pytest.mark.parametrize("mu_floor", [0.1, 0.4])
def test_box_floor_slip_threshold_is_the_declared_mu(mu_floor):
    """A horizontal push on the box on the floor moves it only above mu_floor m g (5 %)."""
    mass = 0.573

    def slides(force: float) -> bool:
        _scene, m, d = _model("foam_wall", box_mass=mass, mu_floor=mu_floor)
        a = _box_qpos(m)
        x0 = float(d.qpos[a])
        _run(m, d, 0.5, body="box", force=(force, 0.0, 0.0))
        return float(d.qpos[a]) - x0 > 2e-3

    need = mu_floor * mass * GRAVITY
    assert not slides(0.95 * need)
    assert slides(1.05 * need)


@pytest.mark.parametrize("k_eff", [100.0, 200.0, 800.0])
def test_foam_k_eff_is_the_declared_stiffness(k_eff):
    """Push the foam plate to 1 cm and 2 cm: the slope of force against travel is k_eff (1 %)."""
    travel = []
    forces = (0.01 * k_eff, 0.02 * k_eff)
    for f in forces:
        # a band this foam reaches within its 5 cm travel (the scene refuses one it cannot)
        _, m, d = _model("foam_wall", k_eff=k_eff, force_band=(1.0, 4.0))
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wall_slide")
        _run(m, d, 3.0, body="wall", force=(f, 0.0, 0.0))
        travel.append(float(d.qpos[m.jnt_qposadr[j]]))
    k_measured = (forces[1] - forces[0]) / (travel[1] - travel[0])
    assert abs(k_measured - k_eff) / k_eff < 0.01, (k_measured, k_eff)
    assert abs(forces[1] / travel[1] - k_eff) / k_eff < 0.01


def test_box_start_pose_fingers_lead():
    """The documented start pose: fingertips at (0.42, 0, 0.20) m, and along +x the fingers
    reach further than the palm (the palm would otherwise meet the face first)."""
    from forte_torch.sim.reach import hand_support

    _, m, d = _model("wall_lift")
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee_site")
    np.testing.assert_allclose(d.site_xpos[sid], (0.42, 0.0, 0.20), atol=1e-5)
    assert tuple(d.qpos[:7]) == pytest.approx(BOX_HOME_QPOS)
    finger_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                  for g in ("left_finger_geom", "right_finger_geom")]
    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hand_geom")

    def front(g: int) -> float:
        rot = d.geom_xmat[g].reshape(3, 3)
        return float(d.geom_xpos[g][0] + (np.abs(rot) @ m.geom_size[g])[0])

    assert max(front(g) for g in finger_ids) > front(palm) + 0.003
    assert hand_support(m, d, "ee_site", (1.0, 0.0, 0.0)) == pytest.approx(
        max(front(g) for g in finger_ids) - d.site_xpos[sid][0], abs=1e-6)
    # the gripper axis: 30 degrees towards +x from the default home (which leans 3.25 degrees
    # towards -x)
    axis = d.site_xmat[sid].reshape(3, 3)[:, 2]
    assert math.degrees(math.atan2(axis[0], -axis[2])) == pytest.approx(30.0 - 3.25, abs=0.5)


def test_sensed_box_pose_noise_knobs():
    """pose_noise_m and pose_noise_deg perturb what the controller senses of the box (seeded),
    never the simulator's truth."""
    from forte_torch.sim import Plant
    from forte_torch.sim.config import FaultConfig, PlantConfig

    def angles(seed: int) -> list[float]:
        plant = Plant(make_scene("wall_lift"), PlantConfig(
            seed=seed, faults=FaultConfig(pose_noise_deg=5.0, pose_noise_m=0.002)))
        out = []
        for _ in range(40):
            obs = plant.control_step(np.zeros(3))
            gt = plant.ground_truth()
            q_s, q_t = obs.object_quat["box"].numpy(), gt.object_quat["box"]
            out.append(math.degrees(2 * math.acos(min(1.0, abs(float(np.dot(q_s, q_t)))))))
            assert np.linalg.norm(obs.object_pos["box"].numpy() - gt.object_pos["box"]) < 0.02
        return out

    a, b = angles(3), angles(3)
    assert a == b, "seeded"
    assert 2.0 < float(np.median(a)) < 10.0, np.median(a)
    assert angles(4) != a
