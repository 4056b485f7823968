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
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import mujoco
import numpy as np
import pytorch_kinematics as pk
import torch

from forte_torch.control.config import OSCConfig
from forte_torch.control.osc import osc_torque, osc_torque_numpy, osc_torques_numpy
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
    "control_steps",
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
        cfg = config if config is not None else PlantConfig()
        if cfg.osc.kp_rot is None:  # the scene's rotational gain
            cfg = replace(cfg, osc=replace(cfg.osc, kp_rot=self.scene.kp_rot))
        self.config = cfg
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
        self._v = _Views(m, self.data, self._site)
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
        self._warn_total = int(self._warn_counts.sum())  # counts only grow until a reset
        self._max_qacc2 = float(self.config.max_qacc) ** 2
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
        qacc = d.qacc
        # fast path: no new warning and |qacc|^2 within max_qacc^2 (NaN fails the test);
        # anything else takes the full check below, which decides
        if qacc @ qacc <= self._max_qacc2 and int(d.warning.number.sum()) == self._warn_total:
            return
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
        if int(d.warning.number.sum()) == self._warn_total:
            # mj_step1 itself checks qpos and qvel (NaN, inf or beyond 1e10 raises a MuJoCo
            # warning and resets the data): no new warning, nothing non-finite
            return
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

    def _physics_step_with(self, tau: np.ndarray, dq0: np.ndarray | None = None,
                           bias: np.ndarray | None = None) -> np.ndarray:
        """mj_step2 with ``tau`` after a fresh mj_step1 (the caller did step1); returns this
        physics step's external-torque estimate (7,). ``dq0`` and ``bias`` (7,): copies of
        the arm's qvel and qfrc_bias after step1, if the caller has them."""
        m, d = self.model, self.data
        d.ctrl[:] = tau
        self._pre_state = (d.qpos.copy(), d.qvel.copy())  # for the error report: MuJoCo
        self._pre_time = float(d.time)  # resets the data itself after a bad-qacc warning
        if dq0 is None or bias is None:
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
        self._tau_meas = tau_meas
        return self._mq[:7] + bias - tau_meas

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
            self._tau_ext_acc += self._physics_step_with(tau)
        self._tau_ext = self._tau_ext_acc / n
        self._push_sensing()

    def _osc_one(self, target: np.ndarray) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
        """The NumPy OSC law at the current state (after mj_step1 or a refresh), with
        MuJoCo's products M^-1 J^T and M posture (no dense M): ``(tau, saturated, dq, bias)``,
        the last two copies of the arm's qvel and qfrc_bias."""
        m, d, v, cfg = self.model, self.data, self._v, self.config.osc
        mujoco.mj_jacSite(m, d, v.jacp, v.jacr, self._site)
        mujoco.mj_solveM(m, d, v.minv, v.jac)  # rows: M^-1 J^T columns
        dq0, bias = v.dq7.copy(), v.bias7.copy()
        v.posture7[:] = cfg.null_kp * (self._home - v.q7) - cfg.null_kd * dq0
        mujoco.mj_mulM(m, d, v.mp, v.posture)
        tau, _, sat = osc_torque_numpy(
            jacobian=v.jac7, minv_jt=v.minv_t7, mass_posture=v.mp7, bias=bias, pos=v.xpos,
            rot=v.xmat.reshape(3, 3), target_pos=target, target_rot=self._rot_target, dq=dq0,
            config=cfg)
        return tau, sat, dq0, bias

    def osc_torque_fast(self, target: np.ndarray | torch.Tensor) -> np.ndarray:
        """The inner loop's OSC torques (7,) at the current state (the NumPy law with
        MuJoCo's sparse products), to compare with :meth:`osc_torque_torch`."""
        self._refresh()
        return self._osc_one(np.asarray(target, dtype=np.float64))[0]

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
        return self.control_step_to(self.action_target(action), _refreshed=True)

    def action_target(self, action: torch.Tensor | np.ndarray) -> np.ndarray:
        """The EE target (3,) [m] that ``action`` commands at the current state: measured EE
        position + the action clipped per axis to ``config.osc.max_offset``."""
        u = np.asarray(action.detach().cpu() if isinstance(action, torch.Tensor) else action,
                       dtype=np.float64)
        if u.shape != (3,):
            raise ShapeError(f"action must have shape (3,) (EE target offset [m]), got {u.shape}")
        if not np.isfinite(u).all():
            raise PlantError("non-finite action", step=self._physics_step, state={"action": u})
        lim = self.config.osc.max_offset
        self._refresh()
        return self.data.site_xpos[self._site] + np.clip(u, -lim, lim)

    def control_step_to(self, target_pos: torch.Tensor | np.ndarray, *, _refreshed: bool = False) -> Observation:
        """One control step towards an absolute EE target (3,) [m], without the offset clip."""
        target = np.asarray(target_pos.detach().cpu() if isinstance(target_pos, torch.Tensor)
                            else target_pos, dtype=np.float64).copy()
        if target.shape != (3,):
            raise ShapeError(f"target_pos must have shape (3,), got {target.shape}")
        out = control_steps([self], target[None])[0]
        if isinstance(out, PlantError):
            raise out
        return out

    def _begin_control_step(self) -> bool:
        """Faults and accumulators before the substeps; returns whether a spike is on."""
        self._tau_ext_acc = np.zeros(7)
        spike = self._inject()
        if spike:
            self.data.qfrc_applied[self._dadr] = self.config.faults.torque_spike_Nm
        return spike

    def _end_control_step(self, spike: bool, saturated: bool) -> Observation:
        if spike:
            self.data.qfrc_applied[self._dadr] = 0.0
        self._tau_ext = self._tau_ext_acc / self.config.substeps
        self._saturated = saturated
        self._control_step += 1
        self._push_sensing()
        return self.observe()

    def _osc_error(self, exc: Exception, t_before: float) -> PlantError:
        return PlantError(f"the OSC failed at physics step {self._physics_step} (control "
                          f"step {self._control_step}, t={t_before:.4f} s): {exc}",
                          step=self._physics_step,
                          state={"time": t_before, "control_step": self._control_step})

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


class _Views:
    """Live NumPy views into one plant's MjData (no binding wrapper built per access) and
    its scratch rows, for the inner loop of :func:`control_steps`."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, site: int) -> None:
        nv = model.nv
        self.qpos, self.qvel, self.qacc, self.ctrl = data.qpos, data.qvel, data.qacc, data.ctrl
        self.q7, self.dq7 = data.qpos[:7], data.qvel[:7]
        self.bias7, self.act7 = data.qfrc_bias[:7], data.qfrc_actuator[:7]
        self.warn = data.warning.number
        self.xpos, self.xmat = data.site_xpos[site], data.site_xmat[site]
        self.pre_q, self.pre_dq = np.zeros(model.nq), np.zeros(nv)
        # one row's scratch (a plant stepped alone)
        self.jac, self.minv = np.zeros((6, nv)), np.zeros((6, nv))  # minv rows: M^-1 J^T columns
        self.jacp, self.jacr, self.jac7, self.minv_t7 = self.jac[:3], self.jac[3:], self.jac[:, :7], self.minv[:, :7].T
        self.posture, self.mp = np.zeros(nv), np.zeros(nv)
        self.posture7, self.mp7 = self.posture[:7], self.mp[:7]


class _Goals(NamedTuple):
    """What each row's OSC aims at during one control step: the EE target (B, 3), the
    posture (B, 7) and the orientation (B, 3, 3)."""

    targets: np.ndarray
    home: np.ndarray
    rot_target: np.ndarray


def control_steps(plants: Sequence[Plant], targets: np.ndarray) -> list[Observation | PlantError]:
    """One control step of every plant towards its absolute EE target, in lockstep.

    Each physics step runs ``mj_step1`` for every plant, then the OSC once for all plants
    that share an :class:`OSCConfig` (:func:`~forte_torch.control.osc.osc_torques_numpy`),
    then ``mj_step2`` and the external-torque estimate, again batched. MuJoCo steps each
    plant's data in turn (its C calls are the inner loop); the NumPy work between them is
    done once for all rows. A plant's physics does not depend on the others: each row goes
    through the same operations as alone (``Plant.control_step_to`` is this function for
    one plant).

    Args:
        plants: B plants (any scenes; their physics step counts may differ).
        targets: (B, 3) EE position targets [m], world.

    Returns:
        per plant, its :class:`Observation` after the step, or the :class:`PlantError` that
        ended it (a blow-up, a MuJoCo warning, a failed OSC); the other plants go on.
    """
    b = len(plants)
    targets = np.asarray(targets, dtype=np.float64).reshape(b, 3)
    out: list[Observation | PlantError | None] = [None] * b
    spikes = [p._begin_control_step() for p in plants]
    saturated = np.zeros(b, dtype=bool)
    acc = np.zeros((b, 7))  # each row's tau_ext, summed over the substeps
    substeps = [p.config.substeps for p in plants]
    goals = _Goals(targets, np.stack([p._home for p in plants]) if b else np.zeros((0, 7)),
                   np.stack([p._rot_target for p in plants]) if b else np.zeros((0, 3, 3)))
    for s in range(max(substeps, default=0)):
        rows = [i for i in range(b) if out[i] is None and s < substeps[i]]
        if rows:
            _substep(plants, rows, goals, acc, saturated, out)
    for i, p in enumerate(plants):
        if out[i] is None:
            p._tau_ext_acc = acc[i]
            out[i] = p._end_control_step(spikes[i], bool(saturated[i]))
        elif spikes[i]:
            p.data.qfrc_applied[p._dadr] = 0.0
    return out  # type: ignore[return-value]


def _substep(plants: Sequence[Plant], rows: list[int], goals: _Goals, acc: np.ndarray,
             saturated: np.ndarray, out: list[Any]) -> None:
    """One physics step of ``rows``: mj_step1, the OSC, mj_step2, tau_ext into ``acc``; a row
    that fails gets its :class:`PlantError` in ``out`` and leaves."""
    t_before: dict[int, float] = {}
    for i in rows:
        p = plants[i]
        t_before[i] = p.data.time
        mujoco.mj_step1(p.model, p.data)
    if len(rows) == 1 and plants[rows[0]].config.backend is not OSCBackend.TORCH:  # a row alone
        i = rows[0]
        p = plants[i]
        if int(p._v.warn.sum()) != p._warn_total:
            try:
                p._check_state(t_before[i])
            except PlantError as exc:
                out[i] = exc
                return
        _osc_substep_one(p, i, goals.targets, acc, saturated, out, t_before)
        return
    rows = _checked(plants, rows, out, lambda p, i: p._check_state(t_before[i]))
    groups: list[tuple[OSCConfig, list[int]]] = []
    for i in rows:
        p = plants[i]
        if p.config.backend is OSCBackend.TORCH:  # the reference law, row by row
            try:
                tau_t, sat = p._osc_torch(goals.targets[i])
            except (np.linalg.LinAlgError, FloatingPointError, RuntimeError) as exc:
                out[i] = p._osc_error(exc, t_before[i])
                continue
            saturated[i] |= sat
            try:
                acc[i] += p._physics_step_with(tau_t.numpy())
            except PlantError as exc:
                out[i] = exc
            continue
        for cfg, members in groups:
            if cfg == p.config.osc:
                members.append(i)
                break
        else:
            groups.append((p.config.osc, [i]))
    for cfg, members in groups:
        if len(members) == 1:
            _osc_substep_one(plants[members[0]], members[0], goals.targets, acc, saturated, out, t_before)
        else:
            _osc_substep(plants, members, cfg, goals, acc, saturated, out, t_before)


def _osc_substep_one(p: Plant, i: int, targets: np.ndarray, acc: np.ndarray, saturated: np.ndarray,
                     out: list[Any], t_before: dict[int, float]) -> None:
    """:func:`_osc_substep` for a row alone (a single episode): the plant's own buffers and
    unbatched arrays, fewer NumPy calls; the same operations, the same bits."""
    try:
        tau, sat, dq0, bias = p._osc_one(targets[i])
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        out[i] = p._osc_error(exc, t_before[i])
        return
    saturated[i] |= sat
    try:
        acc[i] += p._physics_step_with(tau, dq0, bias)
    except PlantError as exc:
        out[i] = exc


def _checked(plants: Sequence[Plant], rows: list[int], out: list[Any], check: Any) -> list[int]:
    """``rows`` without those whose MuJoCo warning count grew (their full ``check`` decides,
    and an error goes to ``out``)."""
    warn = np.stack([plants[i]._v.warn for i in rows]).sum(axis=1)
    kept = []
    for i, w in zip(rows, warn.tolist(), strict=True):
        if w != plants[i]._warn_total:
            try:
                check(plants[i], i)
            except PlantError as exc:
                out[i] = exc
                continue
        kept.append(i)
    return kept


def _osc_substep(plants: Sequence[Plant], rows: list[int], cfg: OSCConfig, goals: _Goals,
                 acc: np.ndarray, saturated: np.ndarray, out: list[Any],
                 t_before: dict[int, float]) -> None:
    """The OSC (NumPy law, one call for ``rows``), mj_step2 and tau_ext of rows that share
    ``cfg``, after their mj_step1. MuJoCo writes J, M^-1 J^T and the M products straight
    into batch rows; NumPy works on the batch."""
    k = len(rows)
    nvs = {plants[i].model.nv for i in rows}
    if len(nvs) > 1:  # batch rows need one width: split by the models' dof count
        for nv in sorted(nvs):
            _osc_substep(plants, [i for i in rows if plants[i].model.nv == nv], cfg, goals, acc,
                         saturated, out, t_before)
        return
    nv = nvs.pop()
    vs = [plants[i]._v for i in rows]
    jac, minv = np.zeros((k, 6, nv)), np.zeros((k, 6, nv))
    q, dq, bias = np.empty((k, 7)), np.empty((k, 7)), np.empty((k, 7))
    pos, rot = np.empty((k, 3)), np.empty((k, 9))
    for j, (i, v) in enumerate(zip(rows, vs, strict=True)):
        p = plants[i]
        jj = jac[j]
        mujoco.mj_jacSite(p.model, p.data, jj[:3], jj[3:], p._site)
        mujoco.mj_solveM(p.model, p.data, minv[j], jj)  # rows: M^-1 J^T columns
        q[j], dq[j], bias[j], pos[j], rot[j] = v.q7, v.dq7, v.bias7, v.xpos, v.xmat
    home, rot_target = goals.home[rows], goals.rot_target[rows]
    posture = np.zeros((k, nv))
    posture[:, :7] = cfg.null_kp * (home - q) - cfg.null_kd * dq
    mass_posture = np.zeros((k, nv))
    for j, i in enumerate(rows):
        mujoco.mj_mulM(plants[i].model, plants[i].data, mass_posture[j], posture[j])
    inputs = dict(jacobian=jac[:, :, :7], minv_jt=np.swapaxes(minv[:, :, :7], -1, -2),
                  mass_posture=mass_posture[:, :7], bias=bias, pos=pos, rot=rot.reshape(k, 3, 3),
                  target_rot=rot_target, dq=dq)
    try:
        tau, _, sat = osc_torques_numpy(target_pos=goals.targets[rows], config=cfg, **inputs)
    except (np.linalg.LinAlgError, FloatingPointError):
        # find the row(s) that failed: each alone (the others' torques are the same)
        tau, sat = np.zeros((k, 7)), np.zeros(k, dtype=bool)
        for j, i in enumerate(rows):
            try:
                t1, _, s1 = osc_torques_numpy(target_pos=goals.targets[i:i + 1], config=cfg,
                                              **{name: a[j:j + 1] for name, a in inputs.items()})
                tau[j], sat[j] = t1[0], s1[0]
            except (np.linalg.LinAlgError, FloatingPointError) as exc:
                out[i] = plants[i]._osc_error(exc, t_before[i])
    warn = np.empty((k, len(vs[0].warn)), dtype=vs[0].warn.dtype)
    ok = []
    for j, (i, v) in enumerate(zip(rows, vs, strict=True)):
        if out[i] is not None:
            continue
        p = plants[i]
        saturated[i] |= sat[j]
        v.ctrl[:] = tau[j]
        np.copyto(v.pre_q, v.qpos)  # for the error report: MuJoCo resets the data itself
        np.copyto(v.pre_dq, v.qvel)  # after a bad-qacc warning
        p._pre_time = t_before[i]
        mujoco.mj_step2(p.model, p.data)
        p._physics_step += 1
        warn[j] = v.warn
        # the blow-up check: |qacc| and new warnings (anything odd: the full check decides)
        if not (v.qacc @ v.qacc <= p._max_qacc2):
            if not _passes(p, out, i):
                continue
        ok.append(j)
    wsum = warn.sum(axis=1)
    ok = [j for j in ok if wsum[j] == plants[rows[j]]._warn_total or _passes(plants[rows[j]], out, rows[j])]
    if not ok:
        return
    # tau_ext from measurable signals: M (dq+ - dq)/dt + bias - tau_measured, with M at the
    # pre-step state (qM still holds that state's inertia until the next step1)
    n = len(ok)
    dq_after, tau_meas = np.empty((n, 7)), np.empty((n, 7))
    for r, j in enumerate(ok):
        dq_after[r], tau_meas[r] = vs[j].dq7, vs[j].act7
    qdd = np.zeros((n, nv))
    np.subtract(dq_after, dq[ok], out=qdd[:, :7])
    qdd[:, :7] *= np.array([1.0 / plants[rows[j]].model.opt.timestep for j in ok])[:, None]
    mq = np.zeros((n, nv))
    for r, j in enumerate(ok):
        p = plants[rows[j]]
        mujoco.mj_mulM(p.model, p.data, mq[r], qdd[r])
    idx = [rows[j] for j in ok]
    acc[idx] += mq[:, :7] + bias[ok] - tau_meas
    for r, i in enumerate(idx):
        plants[i]._tau_meas = tau_meas[r]


def _passes(p: Plant, out: list[Any], i: int) -> bool:
    """The full blow-up check of a row after mj_step2 (its error to ``out``)."""
    try:
        _check_after_step(p, i)
    except PlantError as exc:
        out[i] = exc
        return False
    return True


def _check_after_step(p: Plant, i: int) -> None:
    p._pre_state = (p._v.pre_q.copy(), p._v.pre_dq.copy())
    p._check()
