"""Torque-level operational-space control (OSC) of the end effector, in torch.

Control law (Khatib's OSC, translation + orientation, world frame)::

    e      = [x* - x ; orientation_error(R, R*)]           (6,)   [m ; rad]
    xdot   = J dq                                            (6,)   [m/s ; rad/s]
    Lambda = (J M^-1 J^T)^-1                                 (6, 6) [kg, kg m^2]
    F      = Lambda (Kp e - Kd xdot)                         (6,)   [N ; N m]
    tau    = J^T F + N^T M (kn (q0 - q) - dn dq) + bias      (7,)   [N m]
    N^T    = I - J^T Jbar^T,  Jbar = M^-1 J^T Lambda          (dynamically consistent null space)

clipped to the Panda's torque limits. ``bias`` is gravity + Coriolis (MuJoCo's
``qfrc_bias``). Kd = 2 zeta sqrt(Kp) (zeta = ``damping_ratio``; the paper's Kp = 150, zeta = 1).

Action semantics (pinned project-wide): the MPPI action ``u`` (3,) [m] is the commanded
offset of the EE position target from the current *measured* EE position, clipped per axis
to +/- ``max_offset`` (0.05 m, the authors' semantics). The orientation target is fixed (the
home orientation, gripper pointing down). Within one 20 Hz control step the target is held
while the OSC runs at the physics rate.

Force budget: the paper's "about 7.5 N per axis" is ``kp * max_offset`` and ignores Lambda;
:attr:`OSCConfig.nominal_force_budget` reports it. The force that one action can really ask
for in quasi-static contact is ``K_c u`` with the task-space controller stiffness
``K_c = kp (J_p M^-1 J_p^T)^-1`` (:func:`task_stiffness`, 3x3, N/m). An optional hard clip
of the translational task force, :attr:`OSCConfig.force_limit`, is off by default: setting it
to 7.5 N would make the k = 800 button's 16 N target unreachable.

Static contact: with the EE at rest and an external force f on it (no moment),
``f = -K_c (x* - x)``: the end effector pushes on the environment with ``K_c (x* - x)``.

Two implementations of the same law are given: :func:`osc_torque` (torch, batched, the
reference used in tests, with J from :mod:`forte_torch.kinematics`) and
:func:`osc_torques_numpy` (NumPy, B states, the plant's 500 Hz inner loop for all its
environments; :func:`osc_torque_numpy` for one).
Tests check that they agree.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from forte_torch._tensor import check_trailing_shape
from forte_torch.control.config import PANDA_TORQUE_LIMITS, OSCConfig
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = [
    "PANDA_TORQUE_LIMITS",
    "OSCConfig",
    "OSCOutput",
    "clip_action",
    "orientation_error",
    "orientation_error_numpy",
    "osc_torque",
    "osc_torque_numpy",
    "osc_torques_numpy",
    "task_stiffness",
    "task_stiffness_numpy",
]

class OSCOutput(NamedTuple):
    """Result of one OSC evaluation.

    Attributes:
        tau: (..., 7) joint torques to apply [N m] (bias included, limits applied).
        task_force: (..., 6) commanded task wrench Lambda (Kp e - Kd xdot) [N ; N m]
            (after ``force_limit``).
        saturated: (...,) bool, True where any joint torque hit its limit.
    """

    tau: torch.Tensor
    task_force: torch.Tensor
    saturated: torch.Tensor


def clip_action(u: torch.Tensor, max_offset: float) -> torch.Tensor:
    """Clip an action (target offset, (..., 3) [m]) per axis to +/- ``max_offset``."""
    check_trailing_shape(u, (3,), "action")
    return u.clamp(-max_offset, max_offset)


def orientation_error(rot: torch.Tensor, rot_des: torch.Tensor) -> torch.Tensor:
    """Rotation-vector-like error (..., 3) [rad] taking ``rot`` towards ``rot_des`` (world).

    e = 1/2 sum_i r_i x r*_i over the columns; equals the rotation vector for small errors
    (|e| = sin(angle)).
    """
    check_trailing_shape(rot, (3, 3), "rot")
    check_trailing_shape(rot_des, (3, 3), "rot_des")
    return 0.5 * torch.linalg.cross(rot, rot_des, dim=-2).sum(dim=-1)


def orientation_error_numpy(rot: np.ndarray, rot_des: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`orientation_error` for one (3, 3) pair."""
    # sum_i a_i x b_i over the columns, read off the skew part of C = A B^T (one matmul;
    # np.cross is slow for a single 3x3)
    c = rot @ rot_des.T
    return 0.5 * np.array([c[1, 2] - c[2, 1], c[2, 0] - c[0, 2], c[0, 1] - c[1, 0]])


def _clip_norm(v: torch.Tensor, max_norm: float) -> torch.Tensor:
    n = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    return v * torch.clamp(max_norm / n.clamp_min(1e-12), max=1.0)


def osc_torque(
    *,
    jacobian: torch.Tensor,
    mass_matrix: torch.Tensor,
    bias: torch.Tensor,
    pos: torch.Tensor,
    rot: torch.Tensor,
    target_pos: torch.Tensor,
    target_rot: torch.Tensor,
    q: torch.Tensor,
    dq: torch.Tensor,
    q_posture: torch.Tensor,
    config: OSCConfig,
) -> OSCOutput:
    """OSC joint torques (pure; batched over leading dims; device/dtype from the inputs).

    Args:
        jacobian: (..., 6, 7) EE geometric Jacobian, world frame, [linear; angular].
        mass_matrix: (..., 7, 7) joint-space inertia M(q) [kg m^2].
        bias: (..., 7) gravity + Coriolis torques [N m].
        pos, rot: (..., 3) [m] and (..., 3, 3): current EE pose (world).
        target_pos, target_rot: (..., 3) [m] and (..., 3, 3): EE target pose (world).
        q, dq: (..., 7) joint positions [rad] and velocities [rad/s].
        q_posture: (..., 7) null-space posture target [rad] (the home pose).
        config: gains and limits.
    """
    check_trailing_shape(jacobian, (6, 7), "jacobian")
    check_trailing_shape(mass_matrix, (7, 7), "mass_matrix")
    for name, t in (("bias", bias), ("q", q), ("dq", dq), ("q_posture", q_posture)):
        check_trailing_shape(t, (7,), name)
    J, M = jacobian, mass_matrix
    e_pos = target_pos - pos  # (..., 3)
    e_rot = _clip_norm(orientation_error(rot, target_rot), config.max_rot_error)  # (..., 3)
    xdot = (J @ dq.unsqueeze(-1)).squeeze(-1)  # (..., 6)
    Minv = torch.linalg.inv(M)  # (..., 7, 7)
    MinvJt = Minv @ J.transpose(-1, -2)  # (..., 7, 6)
    Lam = torch.linalg.inv(J @ MinvJt)  # (..., 6, 6)
    acc = torch.cat([config.kp * e_pos - config.kd * xdot[..., :3],
                     config.rot_gain * e_rot - config.kd_rot * xdot[..., 3:]], dim=-1)  # (..., 6)
    F = (Lam @ acc.unsqueeze(-1)).squeeze(-1)  # (..., 6)
    if config.force_limit is not None:
        F = torch.cat([F[..., :3].clamp(-config.force_limit, config.force_limit), F[..., 3:]], dim=-1)
    tau_task = (J.transpose(-1, -2) @ F.unsqueeze(-1)).squeeze(-1)  # (..., 7)
    Jbar = MinvJt @ Lam  # (..., 7, 6)
    eye = torch.eye(7, dtype=M.dtype, device=M.device)
    NT = eye - J.transpose(-1, -2) @ Jbar.transpose(-1, -2)  # (..., 7, 7)
    posture = config.null_kp * (q_posture - q) - config.null_kd * dq  # (..., 7)
    tau_null = (NT @ (M @ posture.unsqueeze(-1))).squeeze(-1)
    tau = tau_task + tau_null + bias
    lim = torch.as_tensor(config.torque_limits, dtype=tau.dtype, device=tau.device)
    saturated = (tau.abs() > lim).any(dim=-1)
    return OSCOutput(tau=torch.maximum(torch.minimum(tau, lim), -lim), task_force=F,
                     saturated=saturated)


def osc_torque_numpy(
    *,
    jacobian: np.ndarray,
    minv_jt: np.ndarray,
    mass_posture: np.ndarray,
    bias: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    dq: np.ndarray,
    config: OSCConfig,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """NumPy twin of :func:`osc_torque` for one state, taking M through its products
    (the law of :func:`osc_torques_numpy` on unbatched arrays).

    Args:
        jacobian: (6, 7) EE Jacobian.
        minv_jt: (7, 6) M^-1 J^T.
        mass_posture: (7,) M (kn (q0 - q) - dn dq), the posture torque before projection.
        bias, dq: (7,). pos (3,), rot (3, 3), target_pos (3,), target_rot (3, 3).

    Returns:
        ``(tau (7,), task_force (6,), saturated)``.
    """
    tau, force, sat = _osc_law(jacobian, minv_jt, mass_posture, bias, pos, rot, target_pos,
                               target_rot, dq, config)
    return tau, force, bool(sat)


def osc_torques_numpy(
    *,
    jacobian: np.ndarray,
    minv_jt: np.ndarray,
    mass_posture: np.ndarray,
    bias: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray,
    dq: np.ndarray,
    config: OSCConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The OSC law of :func:`osc_torque` for B states at once, in NumPy, taking M through
    its products: the plant's 500 Hz inner loop for all its environments in one call.

    MuJoCo's sparse factorisation supplies the products, so no dense inverse of M is
    formed. Each row goes through the same operations as a row alone (stacked matrix
    products and inverses work matrix by matrix; ``tests/control/test_osc.py`` checks the
    bits), so a row's torques do not depend on which rows share its batch.

    Args:
        jacobian: (B, 6, 7) EE Jacobians.
        minv_jt: (B, 7, 6) M^-1 J^T.
        mass_posture: (B, 7) M (kn (q0 - q) - dn dq), the posture torques before projection.
        bias, dq: (B, 7). pos (B, 3), rot (B, 3, 3), target_pos (B, 3), target_rot (B, 3, 3).

    Returns:
        ``(tau (B, 7), task_force (B, 6), saturated (B,) bool)``.
    """
    if jacobian.shape[0] == 1:  # unbatched arrays: fewer, cheaper NumPy calls, the same bits
        tau, force, sat = _osc_law(jacobian[0], minv_jt[0], mass_posture[0], bias[0], pos[0], rot[0],
                                   target_pos[0], target_rot[0], dq[0], config)
        return tau[None], force[None], np.array([sat])
    return _osc_law(jacobian, minv_jt, mass_posture, bias, pos, rot, target_pos, target_rot, dq, config)


def _osc_law(jacobian: np.ndarray, minv_jt: np.ndarray, mass_posture: np.ndarray, bias: np.ndarray,
             pos: np.ndarray, rot: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray,
             dq: np.ndarray, config: OSCConfig) -> tuple[np.ndarray, np.ndarray, Any]:
    """The law on arrays with or without one leading batch dimension. (Method calls and
    ufunc reductions rather than NumPy's Python-level wrappers: this runs 500 times per
    simulated second per environment.)"""
    c = rot @ target_rot.swapaxes(-1, -2)
    if c.ndim == 2:  # one state: scalar reads are cheaper than fancy indexing
        e_rot = 0.5 * np.array([c[1, 2] - c[2, 1], c[2, 0] - c[0, 2], c[0, 1] - c[1, 0]])
        n = float(np.sqrt(e_rot @ e_rot))
        if n > config.max_rot_error:
            e_rot = e_rot * (config.max_rot_error / n)
    else:
        e_rot = 0.5 * (c[:, _SKEW_ROW, _SKEW_COL] - c[:, _SKEW_COL, _SKEW_ROW])
        # the norm clip, row by row where it may act (one dot per row, as for a row alone)
        near = np.add.reduce(e_rot * e_rot, axis=-1) > 0.81 * config.max_rot_error ** 2
        if np.logical_or.reduce(near, axis=None):
            for i in np.flatnonzero(near):
                n = float(np.sqrt(e_rot[i] @ e_rot[i]))
                if n > config.max_rot_error:
                    e_rot[i] = e_rot[i] * (config.max_rot_error / n)
    xdot = (jacobian @ dq[..., None])[..., 0]
    acc = np.empty((*jacobian.shape[:-2], 6))
    acc[..., :3] = config.kp * (target_pos - pos) - config.kd * xdot[..., :3]
    acc[..., 3:] = config.rot_gain * e_rot - config.kd_rot * xdot[..., 3:]
    lam = np.linalg.inv(jacobian @ minv_jt)
    force = (lam @ acc[..., None])[..., 0]
    if config.force_limit is not None:
        np.clip(force[..., :3], -config.force_limit, config.force_limit, out=force[..., :3])
    jbar_t = (minv_jt @ lam).swapaxes(-1, -2)  # (..., 6, 7)
    jt = jacobian.swapaxes(-1, -2)  # (..., 7, 6)
    tau = ((jt @ force[..., None])[..., 0] + mass_posture
           - (jt @ (jbar_t @ mass_posture[..., None]))[..., 0] + bias)
    lim = _limits_array(config.torque_limits)
    saturated = np.logical_or.reduce(np.abs(tau) > lim, axis=-1)
    return np.minimum(np.maximum(tau, -lim), lim), force, saturated


_SKEW_ROW = np.array([1, 2, 0])  # e_rot reads c[1, 2] - c[2, 1], c[2, 0] - c[0, 2], c[0, 1] - c[1, 0]
_SKEW_COL = np.array([2, 0, 1])
_LIMIT_ARRAYS: dict[tuple[float, ...], np.ndarray] = {}


def _limits_array(limits: tuple[float, ...]) -> np.ndarray:
    arr = _LIMIT_ARRAYS.get(limits)
    if arr is None:
        arr = _LIMIT_ARRAYS[limits] = np.asarray(limits, dtype=np.float64)
        arr.setflags(write=False)
    return arr


def task_stiffness(jacobian: torch.Tensor, mass_matrix: torch.Tensor, kp: float) -> torch.Tensor:
    """Task-space translational stiffness of the OSC, ``kp (J_p M^-1 J_p^T)^-1`` (..., 3, 3) [N/m].

    This is the static stiffness the environment feels at the EE (force per metre of
    position error, moments free), the one an MPPI rollout model of the closed loop needs.
    ``jacobian``: (..., 6, 7) or (..., 3, 7) (only the first three rows are used);
    ``mass_matrix``: (..., 7, 7). :func:`task_stiffness_numpy` is its NumPy twin, step for
    step, so the controller and the planning side's force capacity read one K_c.
    """
    check_trailing_shape(mass_matrix, (7, 7), "mass_matrix")
    _check_stiffness_jacobian(tuple(jacobian.shape))
    Jp = jacobian[..., :3, :]
    lam_inv = Jp @ torch.linalg.solve(mass_matrix, Jp.transpose(-1, -2))  # (..., 3, 3)
    K = kp * torch.linalg.inv(lam_inv)
    return 0.5 * (K + K.transpose(-1, -2))


def task_stiffness_numpy(jacobian: np.ndarray, mass_matrix: np.ndarray, kp: float) -> np.ndarray:
    """NumPy twin of :func:`task_stiffness` (the same shapes, the same steps), for callers
    that hold MuJoCo's arrays and no tensors: the force capacity that judges a plan before
    the episode (:func:`forte_torch.sim.reach.capacity_data`).
    """
    jacobian, mass_matrix = np.asarray(jacobian, dtype=np.float64), np.asarray(mass_matrix, dtype=np.float64)
    if mass_matrix.ndim < 2 or mass_matrix.shape[-2:] != (7, 7):
        raise ShapeError(f"mass_matrix must have shape (..., 7, 7), got {mass_matrix.shape}")
    _check_stiffness_jacobian(jacobian.shape)
    jp = jacobian[..., :3, :]
    lam_inv = jp @ np.linalg.solve(mass_matrix, jp.swapaxes(-1, -2))  # (..., 3, 3)
    k = kp * np.linalg.inv(lam_inv)
    return 0.5 * (k + k.swapaxes(-1, -2))


def _check_stiffness_jacobian(shape: tuple[int, ...]) -> None:
    """The Jacobian rule both twins share: (..., 6, 7) or its translational rows (..., 3, 7)."""
    if len(shape) < 2 or shape[-1] != 7 or shape[-2] not in (3, 6):
        raise ConfigError(f"jacobian must have shape (..., 6, 7) or (..., 3, 7), got {shape}")
