"""The MuJoCo plant: a Panda robot interface that tells the controller only what a real Franka would.

What the controller side may read (:class:`Observation`, from :meth:`Plant.observe` or
:meth:`Plant.control_step`): joint positions ``q``, velocities ``dq``, measured joint torques
``tau_measured`` (the torques the motors applied), the end-effector pose computed from ``q``
by forward kinematics, the external end-effector force estimated from joint torques, and the
sensed object poses (simulator pose + optional noise and latency: the slot a pose tracker
such as FoundationPose fills on a real robot). Model quantities ``M(q)``, gravity and bias
torques are available through :meth:`Plant.mass_matrix`, :meth:`Plant.gravity` and
:meth:`Plant.bias` (a real Franka's libfranka model gives them too).

What it may not read: :meth:`Plant.ground_truth` (simulator EE pose, per-pair contact forces,
object joint states). That is for validation and logs only.

Rates: physics ``timestep`` = 0.002 s; one :meth:`Plant.control_step` at ``control_hz`` = 20
Hz runs ``substeps`` = 25 physics steps, each with a fresh OSC torque (the inner loop).

Force sensing: at each physics step the external joint torque is estimated from measurable
signals, ``tau_ext = M(q) (dq+ - dq) / dt + bias(q, dq) - tau_measured``, and averaged over the
control step (a low-pass like Franka's filtered estimate). Then
``wrench_ext = pinv(J^T) tau_ext`` (6,) at the EE site.

SIGN CONVENTION (project-wide):
    * ``f_ext`` (3,) [N] is the force the environment exerts ON the end effector, world frame.
      Pressing the button down gives ``f_ext_z > 0``.
    * ``force`` (3,) [N] = ``-f_ext`` is the force the end effector exerts ON the environment:
      what the stiffness estimator consumes. Pressing down gives ``force_z < 0``.
    * ``delta = x_ee - x_contact`` (3,) [m] in the task frame (world-aligned by default): pressing
      the button by d gives ``delta_z = -d``. Then ``force ~= K delta`` with K SPD
      (for the upright button K = k e_z e_z^T). :func:`estimator_inputs` returns that pair.

Actions (see :mod:`forte_torch.control.osc`): ``control_step(u)`` with ``u`` (3,) [m] the
offset of the EE position target from the measured EE position, clipped per axis to
``max_offset``; the orientation target is the home orientation.

Failures: a NaN or huge ``qacc`` or any MuJoCo warning raises :class:`PlantError` with the
physics step and a state dict; no silent NaNs, no silent MuJoCo auto-reset.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import pytorch_kinematics as pk
import torch

from forte_torch.control.osc import osc_torque, osc_torque_numpy
from forte_torch.exceptions import ConfigError, PlantError, ShapeError
from forte_torch.kinematics.mjcf_chain import build_serial_chain
from forte_torch.kinematics.panda import PANDA_JOINTS
from forte_torch.sim.config import CorruptionKind, OSCBackend, PlantConfig
from forte_torch.sim.scenes import Scene, make_scene

__all__ = [
    "GroundTruth",
    "OSCBackend",
    "Observation",
    "Plant",
    "PlantConfig",
    "estimator_inputs",
]


@dataclass(frozen=True, kw_only=True)
class Observation:
    """What the controller side sees after a control step (all float64 CPU tensors).

    Attributes:
        time: simulated time [s]. step: control-step index since reset.
        q, dq, tau_measured: (7,) [rad], [rad/s], [N m].
        ee_pos: (3,) [m], ee_rot: (3, 3): EE site pose from FK of the measured q (world).
        ee_vel: (6,) [m/s; rad/s] = J dq.
        wrench_ext: (6,) external wrench ON the EE [N; N m] at the site, world frame,
            from joint torques (noise and latency applied to all six).
        f_ext: (3,) = wrench_ext[:3], force ON the EE [N].
        force: (3,) = -f_ext, force the EE exerts ON the environment [N] (estimator input).
        object_pos: label -> (3,) sensed position [m]; object_quat: label -> (4,) wxyz.
        saturated: True if any joint torque hit its limit during the step.
    """

    time: float
    step: int
    q: torch.Tensor
    dq: torch.Tensor
    tau_measured: torch.Tensor
    ee_pos: torch.Tensor
    ee_rot: torch.Tensor
    ee_vel: torch.Tensor
    wrench_ext: torch.Tensor
    f_ext: torch.Tensor
    force: torch.Tensor
    object_pos: dict[str, torch.Tensor]
    object_quat: dict[str, torch.Tensor]
    saturated: bool = False


@dataclass(frozen=True, kw_only=True)
class GroundTruth:
    """Simulator truth, for validation and logs only (never fed to the controller).

    Attributes:
        ee_pos: (3,) [m]; ee_rot: (3, 3): MuJoCo's EE site pose.
        contact_forces: ``"a->b"`` -> (3,) world force [N] that group a exerts on group b,
            summed over their contacts (e.g. ``"hand->button"``).
        object_pos / object_quat: true object poses.
        joint_qpos: scene (non-arm) joint name -> position (e.g. ``button_slide`` [m]).
    """

    ee_pos: np.ndarray
    ee_rot: np.ndarray
    contact_forces: dict[str, np.ndarray]
    object_pos: dict[str, np.ndarray]
    object_quat: dict[str, np.ndarray]
    joint_qpos: dict[str, float]


def estimator_inputs(obs: Observation, contact_point: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(force, delta)`` for the stiffness estimator, both (3,) in the world-aligned task frame.

    ``force`` [N] is what the EE exerts on the environment (``obs.force``);
    ``delta = obs.ee_pos - contact_point`` [m]. With these, force ~= K delta, K SPD.
    """
    if contact_point.shape != (3,):
        raise ShapeError(f"contact_point must have shape (3,), got {tuple(contact_point.shape)}")
    return obs.force, obs.ee_pos - contact_point.to(obs.ee_pos)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(x, dtype=np.float64, copy=True))


class Plant:
    """The Panda in a scene, stepped by MuJoCo. See the module docstring for the contract.

    Args:
        scene: a :class:`Scene` or a registered scene name (default parameters).
        config: plant settings.
    """

    def __init__(self, scene: Scene | str, config: PlantConfig | None = None) -> None:
        self.scene = make_scene(scene) if isinstance(scene, str) else scene
        self.config = config if config is not None else PlantConfig()
        cfg = self.config
        self.model = mujoco.MjModel.from_xml_string(self.scene.xml)
        self.model.opt.timestep = cfg.timestep
        self.data = mujoco.MjData(self.model)
        m = self.model
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in PANDA_JOINTS]
        if min(jids) < 0:
            raise ConfigError(f"scene {self.scene.name!r} lacks the Panda joints {PANDA_JOINTS}")
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self._dadr = np.array([m.jnt_dofadr[j] for j in jids])
        if not (np.array_equal(self._dadr, np.arange(7)) and np.array_equal(self._qadr, np.arange(7))):
            raise ConfigError("the Panda joints must be the first 7 qpos/dof entries of the model")
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.scene.ee_site)
        if self._site < 0:
            raise ConfigError(f"no site {self.scene.ee_site!r} in scene {self.scene.name!r}")
        acts = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor{i}") for i in range(1, 8)]
        if min(acts) < 0 or m.nu != 7:
            raise ConfigError("the model must have exactly the 7 Panda motors motor1..motor7")
        self._home = np.asarray(self.scene.home_qpos, dtype=np.float64)
        self._obj_ids = {
            label: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
            for label, body in self.scene.object_bodies.items()
        }
        self._group_of_body: dict[int, list[str]] = collections.defaultdict(list)
        for label, bodies in self.scene.contact_groups.items():
            for b in bodies:
                bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
                if bid < 0:
                    raise ConfigError(f"contact group {label!r} names unknown body {b!r}")
                self._group_of_body[bid].append(label)
        self._scene_joints = [
            (m.joint(j).name, int(m.jnt_qposadr[j])) for j in range(m.njnt)
            if j not in jids and int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_SLIDE),
                                                      int(mujoco.mjtJoint.mjJNT_HINGE))
        ]
        self._kin: pk.SerialChain | None = None  # torch chain, built on first use (torch backend)
        self._jac = np.zeros((6, m.nv))
        self._buf7x6 = np.zeros((6, m.nv))
        self._posture = np.zeros(m.nv)
        self._mp = np.zeros(m.nv)
        self._qdd = np.zeros(m.nv)
        self._mq = np.zeros(m.nv)
        self.reset(seed=cfg.seed)

    # ------------------------------------------------------------------ state

    def reset(self, seed: int | None = None) -> Observation:
        """Reset to the home pose at rest; reseed the sensing noise (``seed`` or config.seed)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = self._home
        mujoco.mj_forward(m, d)
        self._rng = np.random.default_rng(self.config.seed if seed is None else seed)
        self._physics_step = 0
        self._control_step = 0
        self._warn_counts = d.warning.number.copy()
        self._rot_target = d.site_xmat[self._site].reshape(3, 3).copy()
        self._tau_ext = np.zeros(7)
        self._tau_meas = np.zeros(7)
        self._saturated = False
        f = self.config.faults
        n_hist = max(f.force_latency_steps, f.pose_latency_steps) + 1
        self._hist: collections.deque = collections.deque(maxlen=n_hist)
        self._push_sensing()
        return self.observe()

    @property
    def q(self) -> torch.Tensor:
        """(7,) joint positions [rad]."""
        return _t(self.data.qpos[self._qadr])

    @property
    def dq(self) -> torch.Tensor:
        """(7,) joint velocities [rad/s]."""
        return _t(self.data.qvel[self._dadr])

    @property
    def tau_measured(self) -> torch.Tensor:
        """(7,) torques the motors applied in the last physics step [N m]."""
        return _t(self._tau_meas)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def physics_steps(self) -> int:
        """Physics steps since reset."""
        return self._physics_step

    @property
    def rot_target(self) -> np.ndarray:
        """(3, 3) fixed orientation target (the home EE orientation)."""
        return self._rot_target.copy()

    def _refresh(self) -> None:
        # position- and velocity-dependent quantities at the current state
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fwdVelocity(self.model, self.data)

    def mass_matrix(self) -> torch.Tensor:
        """(7, 7) arm joint-space inertia M(q) [kg m^2] (``mj_fullM``)."""
        self._refresh()
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, full)
        return _t(full[:7, :7])

    def bias(self) -> torch.Tensor:
        """(7,) gravity + Coriolis/centrifugal torques [N m] at (q, dq)."""
        self._refresh()
        return _t(self.data.qfrc_bias[:7])

    def gravity(self) -> torch.Tensor:
        """(7,) gravity torques g(q) [N m] (bias at zero velocity)."""
        m = self.model
        d2 = mujoco.MjData(m)
        d2.qpos[:] = self.data.qpos
        mujoco.mj_fwdPosition(m, d2)
        mujoco.mj_fwdVelocity(m, d2)
        return _t(d2.qfrc_bias[:7])

    # ------------------------------------------------------------------ stepping

    def _check(self) -> None:
        d = self.data
        counts = d.warning.number
        peak = float(np.abs(d.qacc).max(initial=0.0))  # NaN propagates: fails the test below
        if peak <= self.config.max_qacc and not (counts > self._warn_counts).any():
            return
        bad_warn = counts > self._warn_counts
        finite = bool(np.isfinite(d.qacc).all() and np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(bad_warn)]
        why = ("MuJoCo warning(s) " + ", ".join(names)) if names else (
            "non-finite state" if not finite else f"|qacc| = {peak:.3g} > {self.config.max_qacc:g}")
        # MuJoCo resets the data itself after a bad-qacc warning: report the time of the step
        t = self._pre_time + self.model.opt.timestep
        raise PlantError(
            f"physics blew up at physics step {self._physics_step} (control step "
            f"{self._control_step}, t={t:.4f} s): {why}",
            step=self._physics_step,
            state={"q": d.qpos.copy(), "dq": d.qvel.copy(), "qacc": d.qacc.copy(),
                   "q_before": self._pre_state[0], "dq_before": self._pre_state[1],
                   "warnings": names, "time": t, "control_step": self._control_step},
        )

    def _check_state(self, t_before: float) -> None:
        """Raise :class:`PlantError` (with the real time and step) on a non-finite state or a
        MuJoCo warning after ``mj_step1``, before the OSC reads the state. MuJoCo resets the
        data itself on a NaN position, so the time reported is the one before the step."""
        d = self.data
        counts = d.warning.number
        new = counts > self._warn_counts
        if np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and not new.any():
            return
        names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(new)]
        why = ("MuJoCo warning(s) " + ", ".join(names)) if names else "non-finite state"
        raise PlantError(
            f"{why} at physics step {self._physics_step} (control step "
            f"{self._control_step}, t={t_before:.4f} s)",
            step=self._physics_step,
            state={"q": d.qpos.copy(), "dq": d.qvel.copy(), "time": t_before,
                   "control_step": self._control_step, "warnings": names},
        )

    def _inject(self) -> bool:
        """Apply this control step's physics faults; returns whether a torque spike is on."""
        f = self.config.faults
        k = self._control_step
        if f.corrupt_state_at_step is not None and k == f.corrupt_state_at_step:
            if f.corrupt_kind is CorruptionKind.NAN_QPOS:
                self.data.qpos[self._qadr[0]] = np.nan
            else:
                self.data.qvel[self._dadr] = 1e6
        return f.torque_spike_at_step is not None and k == f.torque_spike_at_step

    def _physics_step_with(self, tau: np.ndarray) -> None:
        """mj_step2 with ``tau`` after a fresh mj_step1 (the caller did step1)."""
        m, d = self.model, self.data
        d.ctrl[:] = tau
        self._pre_state = (d.qpos.copy(), d.qvel.copy())  # for the error report: MuJoCo
        self._pre_time = float(d.time)  # resets the data itself after a bad-qacc warning
        dq0 = d.qvel[:7].copy()
        bias = d.qfrc_bias[:7].copy()
        mujoco.mj_step2(m, d)
        self._physics_step += 1
        self._check()
        tau_meas = d.qfrc_actuator[:7].copy()
        # tau_ext from measurable signals: M (dq+ - dq)/dt + bias - tau_measured, with M at
        # the pre-step state (qM still holds that state's inertia until the next step1)
        qdd = self._qdd
        np.subtract(d.qvel[:7], dq0, out=qdd[:7])
        qdd[:7] *= 1.0 / m.opt.timestep
        mujoco.mj_mulM(m, d, self._mq, qdd)
        self._tau_ext_acc += self._mq[:7] + bias - tau_meas
        self._tau_meas = tau_meas

    def step(self, tau: torch.Tensor | np.ndarray, n: int = 1) -> None:
        """Apply joint torques ``tau`` (7,) [N m] (clipped to the motor limits) for ``n`` physics steps."""
        tau = np.asarray(tau.detach().cpu() if isinstance(tau, torch.Tensor) else tau, dtype=np.float64)
        if tau.shape != (7,):
            raise ShapeError(f"tau must have shape (7,), got {tau.shape}")
        if not np.isfinite(tau).all():
            raise PlantError("non-finite joint torques commanded", step=self._physics_step,
                             state={"tau": tau.copy()})
        self._tau_ext_acc = np.zeros(7)
        for _ in range(n):
            t_before = float(self.data.time)
            mujoco.mj_step1(self.model, self.data)
            self._check_state(t_before)
            self._physics_step_with(tau)
        self._tau_ext = self._tau_ext_acc / n
        self._push_sensing()

    def _osc_numpy(self, target: np.ndarray) -> tuple[np.ndarray, bool]:
        m, d, cfg = self.model, self.data, self.config.osc
        J = self._jac
        mujoco.mj_jacSite(m, d, J[:3], J[3:], self._site)
        minv_jt = self._buf7x6
        mujoco.mj_solveM(m, d, minv_jt, J)  # rows: M^-1 J^T columns
        q, dq = d.qpos[:7], d.qvel[:7]
        self._posture[:7] = cfg.null_kp * (self._home - q) - cfg.null_kd * dq
        mujoco.mj_mulM(m, d, self._mp, self._posture)
        tau, _, sat = osc_torque_numpy(
            jacobian=J[:, :7], minv_jt=minv_jt[:, :7].T, mass_posture=self._mp[:7],
            bias=d.qfrc_bias[:7], pos=d.site_xpos[self._site],
            rot=d.site_xmat[self._site].reshape(3, 3), target_pos=target,
            target_rot=self._rot_target, dq=dq, config=cfg,
        )
        return tau, sat

    def osc_torque_torch(self, target: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Reference OSC torques (7,) at the current state via the torch law and our chain."""
        self._refresh()
        return self._osc_torch(np.asarray(target, dtype=np.float64))[0]

    def _osc_torch(self, target: np.ndarray) -> tuple[torch.Tensor, bool]:
        if self._kin is None:
            self._kin = build_serial_chain(self.model, root_body="link0", end_frame=self.scene.ee_site)
        kin = self._kin
        m, d = self.model, self.data
        q = _t(d.qpos[:7])
        J, T = kin.jacobian(q.unsqueeze(0), ret_eef_pose=True)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        out = osc_torque(
            jacobian=J[0], mass_matrix=_t(full[:7, :7]), bias=_t(d.qfrc_bias[:7]),
            pos=T[0, :3, 3], rot=T[0, :3, :3], target_pos=_t(target),
            target_rot=_t(self._rot_target), q=q, dq=_t(d.qvel[:7]), q_posture=_t(self._home),
            config=self.config.osc,
        )
        return out.tau, bool(out.saturated)

    def control_step(self, action: torch.Tensor | np.ndarray) -> Observation:
        """One control step: target = measured EE position + clip(action); ``substeps`` OSC steps.

        Args:
            action: (3,) target offset [m], world frame; clipped per axis to
                ``config.osc.max_offset``.
        Returns:
            the :class:`Observation` at the end of the step.
        """
        u = np.asarray(action.detach().cpu() if isinstance(action, torch.Tensor) else action,
                       dtype=np.float64)
        if u.shape != (3,):
            raise ShapeError(f"action must have shape (3,) (EE target offset [m]), got {u.shape}")
        if not np.isfinite(u).all():
            raise PlantError("non-finite action", step=self._physics_step, state={"action": u})
        lim = self.config.osc.max_offset
        self._refresh()
        target = self.data.site_xpos[self._site] + np.clip(u, -lim, lim)
        return self.control_step_to(target, _refreshed=True)

    def control_step_to(self, target_pos: torch.Tensor | np.ndarray, *, _refreshed: bool = False) -> Observation:
        """One control step towards an absolute EE target (3,) [m], without the offset clip."""
        target = np.asarray(target_pos.detach().cpu() if isinstance(target_pos, torch.Tensor)
                            else target_pos, dtype=np.float64).copy()
        if target.shape != (3,):
            raise ShapeError(f"target_pos must have shape (3,), got {target.shape}")
        m, d = self.model, self.data
        use_torch = self.config.backend is OSCBackend.TORCH
        self._tau_ext_acc = np.zeros(7)
        sat_any = False
        n = self.config.substeps
        spike = self._inject()
        if spike:
            d.qfrc_applied[self._dadr] = self.config.faults.torque_spike_Nm
        for _ in range(n):
            t_before = float(d.time)
            mujoco.mj_step1(m, d)
            self._check_state(t_before)
            try:
                if use_torch:
                    tau_t, sat = self._osc_torch(target)
                    tau = tau_t.numpy()
                else:
                    tau, sat = self._osc_numpy(target)
            except (np.linalg.LinAlgError, FloatingPointError) as exc:
                raise PlantError(f"the OSC failed at physics step {self._physics_step} (control "
                                 f"step {self._control_step}, t={t_before:.4f} s): {exc}",
                                 step=self._physics_step,
                                 state={"time": t_before, "control_step": self._control_step}) from None
            sat_any |= sat
            self._physics_step_with(tau)
        if spike:
            d.qfrc_applied[self._dadr] = 0.0
        self._tau_ext = self._tau_ext_acc / n
        self._saturated = sat_any
        self._control_step += 1
        self._push_sensing()
        return self.observe()

    def target_to_action(self, target_pos: np.ndarray | torch.Tensor) -> np.ndarray:
        """The action (3,) [m] that commands ``target_pos``, clipped to ``max_offset``."""
        self._refresh()
        t = np.asarray(target_pos, dtype=np.float64)
        lim = self.config.osc.max_offset
        return np.clip(t - self.data.site_xpos[self._site], -lim, lim)

    # ------------------------------------------------------------------ sensing

    def _push_sensing(self) -> None:
        """Record this control step's sensor readings (noise drawn now) for latency."""
        m, d, cfg = self.model, self.data, self.config
        self._refresh()
        J = np.zeros((6, m.nv))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], self._site)
        wrench = np.linalg.pinv(J[:, :7].T) @ self._tau_ext
        f = cfg.faults
        if f.force_noise_std > 0:
            wrench = wrench + self._rng.normal(0.0, f.force_noise_std, size=6)
        if f.nan_force_prob > 0 and self._rng.random() < f.nan_force_prob:
            wrench = np.full(6, np.nan)
        poses = {}
        for label, bid in self._obj_ids.items():
            pos = d.xpos[bid].copy()
            if f.pose_noise_m > 0:
                pos = pos + self._rng.normal(0.0, f.pose_noise_m, size=3)
            quat = d.xquat[bid].copy()
            if f.pose_noise_deg > 0:
                axis = self._rng.normal(size=3)
                axis /= np.linalg.norm(axis) or 1.0
                half = 0.5 * np.radians(self._rng.normal(0.0, f.pose_noise_deg))
                noise = np.concatenate([[np.cos(half)], np.sin(half) * axis])
                out = np.zeros(4)
                mujoco.mju_mulQuat(out, noise, quat)
                quat = out
            poses[label] = (pos, quat)
        self._hist.append((wrench, poses))

    def observe(self) -> Observation:
        """The controller-side view of the current state (sensing latency applied)."""
        m, d, cfg = self.model, self.data, self.config
        self._refresh()
        J = np.zeros((6, m.nv))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], self._site)
        wrench = self._hist[max(0, len(self._hist) - 1 - cfg.faults.force_latency_steps)][0]
        poses = self._hist[max(0, len(self._hist) - 1 - cfg.faults.pose_latency_steps)][1]
        w = _t(wrench)
        return Observation(
            time=float(d.time), step=self._control_step,
            q=_t(d.qpos[:7]), dq=_t(d.qvel[:7]), tau_measured=_t(self._tau_meas),
            ee_pos=_t(d.site_xpos[self._site]), ee_rot=_t(d.site_xmat[self._site].reshape(3, 3)),
            ee_vel=_t(J[:, :7] @ d.qvel[:7]), wrench_ext=w, f_ext=w[:3].clone(),
            force=-w[:3], object_pos={k: _t(v[0]) for k, v in poses.items()},
            object_quat={k: _t(v[1]) for k, v in poses.items()}, saturated=self._saturated,
        )

    def ee_jacobian(self) -> torch.Tensor:
        """(6, 7) EE Jacobian at the current q (MuJoCo's; equals our torch chain's, tested)."""
        self._refresh()
        J = np.zeros((6, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, J[:3], J[3:], self._site)
        return _t(J[:, :7])

    def controller_stiffness(self) -> torch.Tensor:
        """(3, 3) task-space controller stiffness kp (J_p M^-1 J_p^T)^-1 [N/m] at the current q."""
        from forte_torch.control.osc import task_stiffness

        return task_stiffness(self.ee_jacobian(), self.mass_matrix(), self.config.osc.kp)

    def hand_support(self, direction) -> float:
        """How far the hand's collision geometry reaches past the EE site along
        ``direction`` at the current pose [m] (:func:`forte_torch.sim.reach.hand_support`)."""
        from forte_torch.sim.reach import hand_support

        self._refresh()
        return hand_support(self.model, self.data, self.scene.ee_site, direction)

    # ------------------------------------------------------------------ ground truth

    def ground_truth(self) -> GroundTruth:
        """Simulator truth for validation and logs. Never feed this to the controller."""
        m, d = self.model, self.data
        self._refresh()
        mujoco.mj_collision(m, d)
        # contact forces need the constraint solve of the current state
        mujoco.mj_forward(m, d)
        forces: dict[str, np.ndarray] = {f"{a}->{b}": np.zeros(3) for a, b in self.scene.contact_pairs}
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            g1, g2 = self._group_of_body.get(b1, []), self._group_of_body.get(b2, [])
            if not g1 or not g2:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            # contact frame rows: normal (geom1 -> geom2) then tangents; f6 is the force
            # geom1 exerts on geom2, in that frame
            fw = c.frame.reshape(3, 3).T @ f6[:3]
            for a in g1:
                for b in g2:
                    if f"{a}->{b}" in forces:
                        forces[f"{a}->{b}"] += fw
                    if f"{b}->{a}" in forces:
                        forces[f"{b}->{a}"] -= fw
        return GroundTruth(
            ee_pos=d.site_xpos[self._site].copy(),
            ee_rot=d.site_xmat[self._site].reshape(3, 3).copy(),
            contact_forces=forces,
            object_pos={k: d.xpos[b].copy() for k, b in self._obj_ids.items()},
            object_quat={k: d.xquat[b].copy() for k, b in self._obj_ids.items()},
            joint_qpos={name: float(d.qpos[adr]) for name, adr in self._scene_joints},
        )

    def snapshot(self) -> dict[str, Any]:
        """Small dict of the state for logs (q, dq, time, steps)."""
        d = self.data
        return {"time": float(d.time), "physics_step": self._physics_step,
                "control_step": self._control_step, "qpos": d.qpos.tolist(),
                "qvel": d.qvel.tolist()}
