"""What the robot can reach and push: inverse kinematics on the MuJoCo model, the hand's
support along a direction, and the force the controller can exert at a pose.

All of it reads only the robot model (kinematics, inertia, actuator limits) and the OSC
gains, never an object's state, so the planning side may use it to judge a plan before
the episode runs (the force-budget feasibility of the box families). The force capacity
comes in two steps: :func:`capacity_data` records a pose's numbers (JSON-ready, carried
by scene facts) and :func:`force_capacity` reads them for any direction, the one
implementation of the rule below.

Force capacity at a configuration q along a unit direction d
------------------------------------------------------------
The OSC commands ``F = K_c u`` at rest for a target offset ``u`` (``K_c = Lambda Kp``, the
task-space controller stiffness), with every component of ``u`` clipped to
``max_offset``. So the largest force along ``d`` the offset allows is::

    s_osc = max_offset / max_i |(K_c^-1 d)_i|

and the joint torques ``tau = J_p^T s d + g(q)`` must stay within the motors' limits::

    s_tau = min_i (tau_max_i - sign_i g_i) / |(J_p^T d)_i|     (sign_i = sign((J_p^T d)_i))

The capacity is ``min(s_osc, s_tau)`` [N]. The paper's 7.5 N (= Kp * max_offset) is
``s_osc`` with ``Lambda = I``: it leaves out the arm's task-space inertia.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from forte_torch.control.osc import task_stiffness_numpy
from forte_torch.exceptions import ConfigError

__all__ = ["ForceCapacity", "capacity_data", "force_capacity", "hand_support", "site_rotation", "solve_ik"]

#: Bodies whose geoms make up the hand (fingers included).
HAND_BODY_NAMES = ("hand", "left_finger", "right_finger")


def _site_id(model: mujoco.MjModel, site: str) -> int:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ConfigError(f"no site {site!r} in the model")
    return sid


def site_rotation(model: mujoco.MjModel, q, site: str) -> np.ndarray:
    """(3, 3) world rotation of ``site`` with the first 7 joints at ``q`` (a scene's start
    orientation, from its home configuration), by forward kinematics alone."""
    d = mujoco.MjData(model)
    d.qpos[:7] = np.asarray(q, dtype=np.float64)[:7]
    mujoco.mj_kinematics(model, d)
    return d.site_xmat[_site_id(model, site)].reshape(3, 3).copy()


def solve_ik(model: mujoco.MjModel, site: str, target_pos, target_rot, q0, *,
             iters: int = 400, damping: float = 1e-4, tol: float = 1e-6) -> tuple[np.ndarray, float]:
    """Damped least-squares IK of the first 7 joints for a site pose.

    Args:
        model: the compiled model (only its kinematics are used).
        site: the site to place.
        target_pos: (3,) world position [m].
        target_rot: (3, 3) world rotation of the site.
        q0: (7,) start configuration [rad].

    Returns:
        ``(q (7,), residual)``: q within the joint ranges and the final pose error (position
        [m] plus rotation [rad], 2-norm of the stacked 6-vector).
    """
    sid = _site_id(model, site)
    data = mujoco.MjData(model)
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    q = np.clip(np.asarray(q0, dtype=np.float64).copy(), lo, hi)
    tp = np.asarray(target_pos, dtype=np.float64)
    tr = np.asarray(target_rot, dtype=np.float64)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    err = np.inf
    for _ in range(iters):
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        rot = data.site_xmat[sid].reshape(3, 3)
        re = tr @ rot.T
        e = np.concatenate([tp - data.site_xpos[sid],
                            0.5 * np.array([re[2, 1] - re[1, 2], re[0, 2] - re[2, 0], re[1, 0] - re[0, 1]])])
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        mujoco.mj_jacSite(model, data, jp, jr, sid)
        j = np.vstack([jp[:, :7], jr[:, :7]])
        dq = j.T @ np.linalg.solve(j @ j.T + damping * np.eye(6), e)
        q = np.clip(q + 0.5 * dq, lo, hi)
    return q, err


def hand_support(model: mujoco.MjModel, data: mujoco.MjData, site: str, direction) -> float:
    """How far the hand's collision geometry reaches past the site along ``direction`` [m].

    The largest ``d . (p - x_site)`` over the corners of the hand's box geoms (cylinders
    as their bounding boxes) at the current pose: the point of the hand that meets a face
    pushed along ``d`` first.
    """
    sid = _site_id(model, site)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    x0 = data.site_xpos[sid]
    best = -np.inf
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    for g in range(model.ngeom):
        body = model.body(int(model.geom_bodyid[g])).name
        if body not in HAND_BODY_NAMES:
            continue
        s = model.geom_size[g]
        half = s if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_BOX) else np.array([s[0], s[0], s[1]])
        rot = data.geom_xmat[g].reshape(3, 3)
        corners = data.geom_xpos[g] + (signs * half) @ rot.T
        best = max(best, float(((corners - x0) @ d).max()))
    if not np.isfinite(best):
        raise ConfigError("the model has no hand geoms (bodies hand, left_finger, right_finger)")
    return best


def capacity_data(model: mujoco.MjModel, q, site: str, *, kp: float) -> dict[str, list]:
    """What :func:`force_capacity` needs at configuration ``q``, as lists (JSON-ready, so
    that scene facts can carry them and a plan can be judged without the model).

    Returns ``k_c`` (3, 3), the controller stiffness K_c = Lambda Kp
    (:func:`~forte_torch.control.osc.task_stiffness_numpy`, the controller's own formula),
    ``jt`` (7, 3) J_p^T, ``g`` (7,) the gravity torques at rest and ``tau_max`` (7,) the
    motor limits.
    """
    sid = _site_id(model, site)
    data = mujoco.MjData(model)
    data.qpos[:7] = np.asarray(q, dtype=np.float64)
    mujoco.mj_forward(model, data)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jp, jr, sid)
    mfull = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mfull)
    j = jp[:, :7]
    return {"k_c": task_stiffness_numpy(j, mfull[:7, :7], kp).tolist(), "jt": j.T.tolist(),
            "g": data.qfrc_bias[:7].tolist(), "tau_max": np.abs(model.actuator_ctrlrange[:7, 1]).tolist()}


@dataclass(frozen=True)
class ForceCapacity:
    """The force the controller can exert along one direction at one pose [N].

    Attributes:
        available_n: ``min(osc_n, torque_n)``.
        osc_n: the offset-limited force ``s_osc`` (Lambda Kp at the maximum target offset).
        torque_n: the torque-limited force ``s_tau`` (motor limits through J^T, gravity
            compensation included).
    """

    available_n: float
    osc_n: float
    torque_n: float


def force_capacity(pose: Mapping[str, Any], direction, *, max_offset: float) -> ForceCapacity:
    """Force capacity along ``direction`` at one pose (see the module docstring), from the
    pose's :func:`capacity_data`."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    k_c = np.asarray(pose["k_c"])
    s_osc = max_offset / float(np.abs(np.linalg.solve(k_c, d)).max())
    jt_d = np.asarray(pose["jt"]) @ d
    g, tau = np.asarray(pose["g"]), np.asarray(pose["tau_max"])
    s_tau = min((max(tau[i] - np.sign(jt_d[i]) * g[i], 0.0) / abs(jt_d[i])
                 for i in range(len(jt_d)) if abs(jt_d[i]) > 1e-12), default=np.inf)
    return ForceCapacity(available_n=float(min(s_osc, s_tau)), osc_n=float(s_osc), torque_n=float(s_tau))
