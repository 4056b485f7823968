"""Rollout models the MPPI can plan through, behind one small protocol.

The protocol (:class:`RolloutModel`): a callable

    model(state: ContactState, params: CostParams, actions) -> Rollout

with ``actions`` ``(B, N, H, 3)`` target offsets [m] (the OSC tracks ``x_k + u_k``), and
:class:`Rollout` holding

* ``positions`` ``(B, N, H, 3)`` [m]: the predicted EE position after each action;
* ``force`` ``(B, N, H, 3)`` [N]: the predicted force the EE exerts on the environment at
  that position (zeros out of contact), the quantity eq. (3) predicts as ``Sigma_hat delta``.

A model may also offer ``fused_cost(state, params, actions) -> CostTerms`` (B, N): the
eq. (3) terms it can compute faster than from its :class:`Rollout` (the task-space contact
model does, and that fused path is the MPPI's default, so the default numbers are exactly
those of :func:`forte_torch.control.contact_cost.sample_cost`).

Two attributes tell the MPPI what it may do with a model, so that it never asks which class
a model is (every model here sets both; a model that sets neither reads as differentiable
and not the contact model):

* ``differentiable``: gradients flow through the rollout (``mppi.refine_steps`` needs it);
* ``is_contact_model``: the model is the task-space contact model, so eq. (3) of it is the
  fused :func:`~forte_torch.control.contact_cost.sample_cost` the MPPI takes as its default
  path (and ``mppi.compile`` may compile).

Four models ship:

* :class:`ContactRollout`: the task-space contact model of
  :mod:`forte_torch.control.rollout` (the default), force ``Sigma_hat delta``;
* :class:`MujocoRollout`: the simulator rollouts of the paper's scheme, through
  ``mujoco.rollout`` (multithreaded, one call per control step for all B x N samples) of a
  reduced scene: a point-mass end effector driven by the OSC's task-space spring ``K_c``
  and damping (the arm's task-space inertia ``Lambda = K_c / Kp``), pressing a one-sided
  spring along the contact normal whose stiffness is the controller's estimate
  ``n^T Sigma_hat n`` (never the true k). Not differentiable;
* :class:`MujocoBodyRollout`: the same reduced scene with the manipulated body as a free
  box against its wall and floor, where a phase has a motion goal (``mppi.rollout=
  mujoco_body``); it also returns the box's simulated rise and tilt. Not differentiable;
* :class:`ModuleRollout`: any ``torch.nn.Module`` stepping the relative position
  ``e = x - x_c`` one control step: ``module(e (B, N, 3), u (B, N, 3), state) -> e_next`` or
  ``(e_next, force)``; without a force the force is ``Sigma_hat delta``.

:func:`rollout_cost_terms` scores any :class:`Rollout` with eq. (3) (energy as
``delta . F``, ``F_pred = |n . F|``), so a model that predicts force its own way is scored
by the same four terms. :func:`make_rollout` builds the model an :class:`MPPIConfig` names.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch

from forte_torch.control.config import MPPIConfig, RolloutKind
from forte_torch.control.contact_cost import face_state, sample_cost
from forte_torch.control.cost import (
    CostParams,
    CostTerms,
    outside_rectangle,
    penetration,
    push_cone_cost,
)
from forte_torch.control.object_model import body_cost, force_motion_cost
from forte_torch.control.rollout import ContactState, contact_step_matrices, rollout_relative
from forte_torch.exceptions import ConfigError, MissingDependencyError, ShapeError

__all__ = [
    "ContactRollout",
    "ContactStepModule",
    "ModuleRollout",
    "MujocoBodyRollout",
    "MujocoRollout",
    "MujocoRolloutConfig",
    "Rollout",
    "RolloutModel",
    "body_scene_xml",
    "check_actions",
    "make_rollout",
    "rollout_cost_terms",
]


class Rollout(NamedTuple):
    """What a rollout model predicts for B problems x N samples x H steps.

    Attributes:
        positions: ``(B, N, H, 3)`` EE position after each action [m], task frame.
        force: ``(B, N, H, 3)`` force the EE exerts on the environment there [N]
            (zeros out of contact).
        body_rise, body_tilt: ``(B, N, H)`` the manipulated body's rise [m] and tilt [rad]
            after each action, for a model that simulates the body
            (:class:`MujocoBodyRollout`); None: the object
            model predicts them from ``force``.
    """

    positions: torch.Tensor
    force: torch.Tensor
    body_rise: torch.Tensor | None = None
    body_tilt: torch.Tensor | None = None


@runtime_checkable
class RolloutModel(Protocol):
    """``model(state, params, actions (B, N, H, 3)) -> Rollout``; see the module docstring
    (also for the ``differentiable`` and ``is_contact_model`` attributes the MPPI reads; they
    are not members here, so that any callable still passes ``isinstance``)."""

    def __call__(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> Rollout: ...


def check_actions(actions: torch.Tensor, state: ContactState) -> tuple[int, int, int]:
    """``(B, N, H)`` of ``actions``; raises ShapeError unless it is ``(B, N, H, 3)`` with the
    state's B."""
    if not isinstance(actions, torch.Tensor) or actions.ndim != 4 or actions.shape[-1] != 3:
        shape = tuple(actions.shape) if isinstance(actions, torch.Tensor) else type(actions).__name__
        raise ShapeError(f"actions must be a (B, N, H, 3) tensor of target offsets [m], got {shape}")
    b, n, h, _ = actions.shape
    if b != state.batch_size:
        raise ShapeError(f"actions have batch {b}, the state has batch {state.batch_size}")
    return b, n, h


def face_sigma(state: ContactState, params: CostParams) -> torch.Tensor:
    """The ``(B, 3, 3)`` stiffness the contact (set) predicts force with (see
    :func:`forte_torch.control.contact_cost.face_state`)."""
    if not params.has_set:
        return state.sigma_hat
    return face_state(state, params).sigma_hat


def rollout_cost_terms(rollout: Rollout, actions: torch.Tensor, state: ContactState,
                       params: CostParams) -> CostTerms:
    """Eq. (3) of any :class:`Rollout`, summed over the horizon: :class:`CostTerms` of (B, N).

    ``delta`` is the penetration of the predicted positions past ``x_contact`` along the
    normal (the cost module's definition); the energy is ``lambda_E delta . F`` (which is
    ``lambda_E delta^T Sigma_hat delta`` for the contact model) and ``F_pred = |n . F|``.
    With a contact set the tracking term is measured to its rectangle and the push-cone
    term is added, as in :func:`forte_torch.control.contact_cost.sample_cost`; with a motion
    goal (``params.body``) the object model's term, from the predicted force
    (:func:`forte_torch.control.object_model.force_motion_cost`).
    """
    pos, force = rollout.positions, rollout.force
    b = pos.shape[0]
    if pos.shape != actions.shape or force.shape != actions.shape:
        raise ShapeError(f"a Rollout's positions and force must be {tuple(actions.shape)} like the actions, "
                         f"got {tuple(pos.shape)} and {tuple(force.shape)}")
    nrm = params.normal.expand(b, 3)
    col = lambda t: t.expand(b).reshape(b, 1, 1)  # noqa: E731
    delta = penetration(pos, state.x_contact, nrm)                               # (B, N, H, 3)
    err = pos - params.goal.expand(b, 3).reshape(b, 1, 1, 3)
    if params.has_set:
        err = outside_rectangle(err, params)
    tracking = (err * err * params.q.expand(b, 3).reshape(b, 1, 1, 3)).sum(-1)
    energy = col(params.lambda_e) * (delta * force).sum(-1)
    f_pred = (force * nrm.reshape(b, 1, 1, 3)).sum(-1).abs()
    upper = col(params.rho) * torch.relu(f_pred - col(params.f_max)).square()
    lower = col(params.gamma) * torch.relu(col(params.f_min) - f_pred).square()
    if params.has_set:
        rel = (pos - state.x_contact.reshape(b, 1, 1, 3)).transpose(1, 2)        # (B, H, N, 3)
        cone = push_cone_cost(actions, rel, params, state.k_c)
    else:
        cone = torch.zeros_like(tracking[..., 0])
    motion = None
    if params.body is not None and rollout.body_rise is not None:  # the model simulated the body
        motion = body_cost(rollout.body_rise, rollout.body_tilt, params.body, dim=2)
    elif params.body is not None:  # the object model, from the force this model predicts
        motion = force_motion_cost(force, params.body, nrm, state.k_c, state.alpha)
    return CostTerms(tracking.sum(-1), energy.sum(-1), upper.sum(-1), lower.sum(-1), cone, motion)


class ContactRollout:
    """The task-space contact model (:func:`forte_torch.control.rollout.rollout_relative`):
    the default rollout model. Differentiable; its ``fused_cost`` is the MPPI's default
    cost path (:func:`forte_torch.control.contact_cost.sample_cost`)."""

    differentiable = True
    is_contact_model = True

    def __call__(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> Rollout:
        b, _, _ = check_actions(actions, state)
        sigma = face_sigma(state, params)
        st = ContactState(x_ee=state.x_ee, x_contact=state.x_contact, sigma_hat=sigma,
                          k_c=state.k_c, alpha=state.alpha)
        rel = rollout_relative(st, params.normal.expand(b, 3), actions).transpose(1, 2)  # (B, N, H, 3)
        pos = rel + state.x_contact.reshape(b, 1, 1, 3)
        delta = penetration(pos, state.x_contact, params.normal.expand(b, 3))
        force = torch.einsum("bij,bnhj->bnhi", sigma, delta)
        return Rollout(pos, force)

    def fused_cost(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> CostTerms:
        return sample_cost(state, params, actions)

    def __repr__(self) -> str:
        return "ContactRollout()"


class ContactStepModule(torch.nn.Module):
    """The contact model's one control step as an ``nn.Module`` (for :class:`ModuleRollout`
    and as the template of a learned model): ``forward(e (B, N, 3), u (B, N, 3), state) ->
    e_next`` with the state's Sigma_hat, K_c and alpha."""

    def forward(self, e: torch.Tensor, u: torch.Tensor, state: ContactState,
                normal: torch.Tensor) -> torch.Tensor:
        m, g = contact_step_matrices(state.sigma_hat, state.k_c, state.alpha)
        a = state.alpha.reshape(-1, 1, 1)
        contact = ((e + u) * normal.unsqueeze(1)).sum(-1, keepdim=True) > 0      # (B, N, 1)
        inside = e @ m.transpose(-1, -2) + u @ g.transpose(-1, -2)
        return torch.where(contact, inside, e + a * u)


class ModuleRollout(torch.nn.Module):
    """Any ``torch.nn.Module`` as a rollout model.

    ``module(e, u, state, normal)`` steps the relative position ``e = x - x_c`` ``(B, N, 3)``
    [m] under the action ``u`` ``(B, N, 3)`` [m] one control step (``state`` is the
    :class:`ContactState`, ``normal`` ``(B, 3)``) and returns ``e_next`` or
    ``(e_next, force)`` with ``force`` ``(B, N, 3)`` [N]; without a force, the force is
    ``Sigma_hat delta`` of the predicted penetration. Differentiable wherever the module is.
    The module's parameters are this module's, so ``.to()`` and optimisers see them.
    """

    differentiable = True
    is_contact_model = False

    def __init__(self, module: torch.nn.Module) -> None:
        super().__init__()
        if not isinstance(module, torch.nn.Module):
            raise ConfigError(f"ModuleRollout needs a torch.nn.Module, got {type(module).__name__}")
        self.module = module

    def forward(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> Rollout:
        b, n, h = check_actions(actions, state)
        nrm = params.normal.expand(b, 3).to(actions.dtype)
        sigma = face_sigma(state, params)
        e = (state.x_ee - state.x_contact).unsqueeze(1).expand(b, n, 3)
        pos, forces = [], []
        for k in range(h):
            out = self.module(e, actions[:, :, k], state, nrm)
            if isinstance(out, tuple):
                e, f = out
            else:
                e, f = out, None
            if e.shape != (b, n, 3) or (f is not None and f.shape != (b, n, 3)):
                raise ShapeError(f"the module must return e_next (and force) of shape ({b}, {n}, 3), got "
                                 f"{tuple(e.shape)}" + ("" if f is None else f" and {tuple(f.shape)}"))
            if f is None:
                depth = (e * nrm.unsqueeze(1)).sum(-1, keepdim=True)
                f = torch.einsum("bij,bnj->bni", sigma, e * (depth > 0).to(e.dtype))
            pos.append(e)
            forces.append(f)
        rel = torch.stack(pos, dim=2)                                            # (B, N, H, 3)
        return Rollout(rel + state.x_contact.reshape(b, 1, 1, 3), torch.stack(forces, dim=2))


# ---------------------------------------------------------------- MuJoCo rollouts
@dataclass(frozen=True, kw_only=True)
class MujocoRolloutConfig:
    """The reduced scene and its integration.

    Attributes:
        dt: control period [s] (one action is held this long).
        timestep: physics step [s]; ``round(dt / timestep)`` physics steps per control step.
            0.01 s (5 steps) by default: the reduced scene has no contact solver and no
            light bodies (its stiffest mode is the environment spring on the arm's
            task-space inertia, ~16 rad/s at 800 N/m), so this integrates it to within
            a fraction of a millimetre of the plant's 0.002 s (``bench_mppi.py`` prints the
            difference); 0.002 s gives the plant's and the paper's 25 steps.
        nthread: worker threads of ``mujoco.rollout`` (None: the cores this process may use).
        damping_ratio: the OSC's damping ratio zeta (Kp and Kd follow from alpha with it).
    """

    dt: float = 0.05
    timestep: float = 0.01
    nthread: int | None = None
    damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        for name in ("dt", "timestep", "damping_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"MujocoRolloutConfig.{name} must be a finite number > 0, got {v!r}")
        if self.timestep > self.dt:
            raise ConfigError(f"MujocoRolloutConfig.timestep ({self.timestep}) must be <= dt ({self.dt})")
        if self.nthread is not None and (not isinstance(self.nthread, int) or self.nthread < 1):
            raise ConfigError(f"MujocoRolloutConfig.nthread must be an int >= 1 or None, got {self.nthread!r}")

    @property
    def substeps(self) -> int:
        return max(1, round(self.dt / self.timestep))


def _reduced_mjcf(cfg: MujocoRolloutConfig) -> str:
    joints = "\n".join(f'      <joint name="a{i}" type="slide" axis="{" ".join("1" if j == i else "0" for j in range(3))}" '
                       'armature="1"/>' for i in range(3))
    coefs = "".join(f'<joint joint="a{i}" coef="0"/>' for i in range(3))
    acts = "\n".join(f'    <position name="p{i}" joint="a{i}" kp="1" kv="1"/>' for i in range(3))
    return f"""
<mujoco model="forte_reduced_contact">
  <option timestep="{cfg.timestep}" gravity="0 0 0" integrator="implicitfast"/>
  <worldbody>
    <body name="ee" pos="0 0 0">
{joints}
      <geom name="ee" type="sphere" size="0.005" mass="1e-6" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="depth" stiffness="200" springlength="-1e6 0">{coefs}</fixed>
  </tendon>
  <actuator>
{acts}
  </actuator>
</mujoco>
"""


class MujocoRollout:
    """Simulator rollouts through ``mujoco.rollout`` of a reduced scene (see the module
    docstring), one multithreaded call per control step for all B x N samples.

    Per problem b: the EE is a point mass on three slide joints along the eigenvectors of
    ``K_c`` (so the full SPD ``K_c`` acts), with position actuators of stiffness its
    eigenvalues, damping ``Lambda Kd`` and the inertia ``Lambda = K_c / Kp`` as joint
    armature (``Kp``, ``Kd`` from ``alpha`` and zeta: ``alpha = 1 - exp(-dt Kp / Kd)``). The
    OSC target ``x_k + u_k`` is set at the start of each control step and held for
    ``dt / timestep`` physics steps; the EE starts at rest. The environment is a fixed
    tendon measuring the depth ``n . (x - x_c)`` with a one-sided spring of stiffness
    ``k_n = n^T Sigma_hat n`` (MuJoCo's spring dead band: no force while the depth is
    negative), i.e. a spring button along n with the controller's estimate, no contact
    solver; the force is ``k_n max(depth, 0) n``. Lateral stiffness is not modelled (the
    face of a contact set in :func:`~forte_torch.control.contact_cost.face_state`). Not
    differentiable: the returned tensors carry no graph.
    """

    differentiable = False
    is_contact_model = False

    def __init__(self, config: MujocoRolloutConfig | None = None) -> None:
        try:
            import mujoco
            from mujoco import rollout as mj_rollout
        except ImportError as exc:  # pragma: no cover - mujoco is a core dependency
            raise MissingDependencyError("MujocoRollout needs mujoco >= 3.2: pip install mujoco") from exc
        self.config = config or MujocoRolloutConfig()
        self._mj = mujoco
        self._base = mujoco.MjModel.from_xml_string(_reduced_mjcf(self.config))
        self._models: list[Any] = []
        nthread = self.config.nthread
        if nthread is None:
            import os

            nthread = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self._nthread = max(1, nthread)
        self._datas = [mujoco.MjData(self._base) for _ in range(self._nthread)]
        self._pool = mj_rollout.Rollout(nthread=self._nthread) if self._nthread > 1 else None
        self._finalizer = weakref.finalize(self, self._pool.close) if self._pool is not None else (lambda: None)
        self._rollout_fn = mj_rollout.rollout
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(self._base, self._spec)
        self._wrap = int(self._base.tendon_adr[0])

    def close(self) -> None:
        """Shut the thread pool down (also done when the object is collected)."""
        self._finalizer()
        self._pool = None

    def _model(self, b: int):
        import copy

        while len(self._models) <= b:
            self._models.append(copy.deepcopy(self._base))
        return self._models[b]

    def _configure(self, b: int, sigma: np.ndarray, k_c: np.ndarray, alpha: float,
                   normal: np.ndarray) -> tuple[Any, np.ndarray, float]:
        """Set problem b's model; returns (model, V (3, 3) joint axes as columns, k_n)."""
        mj, cfg = self._mj, self.config
        m = self._model(b)
        lam, vec = np.linalg.eigh(0.5 * (k_c + k_c.T))
        lam = np.clip(lam, 1e-6, None)
        rate = -math.log(max(1.0 - alpha, 1e-12)) / cfg.dt                       # Kp / Kd [1/s]
        kp = (2.0 * cfg.damping_ratio * rate) ** 2                                # Kd = 2 zeta sqrt(Kp)
        kd = 2.0 * cfg.damping_ratio * math.sqrt(kp)
        k_n = max(float(normal @ sigma @ normal), 0.0)
        for i in range(3):
            m.jnt_axis[i] = vec[:, i]
            mass = lam[i] / kp
            m.dof_armature[i] = mass
            m.actuator_gainprm[i, 0] = lam[i]
            m.actuator_biasprm[i, 1] = -lam[i]
            m.actuator_biasprm[i, 2] = -mass * kd
            m.wrap_prm[self._wrap + i] = float(normal @ vec[:, i])                # depth = n . V q
        m.tendon_stiffness[0] = k_n
        mj.mj_setConst(m, self._datas[0])
        return m, vec, k_n

    def __call__(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> Rollout:
        b, n, h = check_actions(actions, state)
        mj, cfg = self._mj, self.config
        dt, dev = actions.dtype, actions.device
        sig = face_sigma(state, params).detach().cpu().double().numpy()
        kc = state.k_c.detach().cpu().double().numpy()
        al = state.alpha.detach().cpu().double().numpy()
        nrm = params.normal.expand(b, 3).detach().cpu().double().numpy()
        nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
        rel0 = (state.x_ee - state.x_contact).detach().cpu().double().numpy()
        act = actions.detach().cpu().double().numpy()                             # (B, N, H, 3)
        models, axes, kns = [], [], []
        init = np.empty((b, self._nstate))
        d = self._datas[0]
        for i in range(b):
            m, vec, k_n = self._configure(i, sig[i], kc[i], float(al[i]), nrm[i])
            models.append(m)
            axes.append(vec)
            kns.append(k_n)
            mj.mj_resetData(m, d)
            d.qpos[:3] = vec.T @ rel0[i]
            mj.mj_getState(m, d, init[i], self._spec)
        model_arg = models[0] if b == 1 else [m for m in models for _ in range(n)]
        v = np.stack(axes)                                                       # (B, 3, 3)
        state_now = np.repeat(init, n, axis=0)                                   # (B N, nstate)
        q = np.repeat(np.einsum("bji,bj->bi", v, rel0), n, axis=0)               # joint coords (B N, 3)
        u_j = np.einsum("bji,bnhj->bnhi", v, act).reshape(b * n, h, 3)            # V^T u
        pos = np.empty((b * n, h, 3))
        sub = cfg.substeps
        ctrl = np.empty((b * n, 1, 3))
        for k in range(h):
            ctrl[:, 0] = q + u_j[:, k]                                           # the OSC target x_k + u_k
            if self._pool is not None:
                out, _ = self._pool.rollout(model_arg, self._datas, state_now, ctrl, nstep=sub)
            else:
                out, _ = self._rollout_fn(model_arg, self._datas, state_now, ctrl, nstep=sub)
            state_now = out[:, -1]
            q = state_now[:, 1:4]
            pos[:, k] = q
        rel = np.einsum("bij,bnhj->bnhi", v, pos.reshape(b, n, h, 3))            # x - x_c, task frame
        depth = np.clip(np.einsum("bnhi,bi->bnh", rel, nrm), 0.0, None)
        force = (np.asarray(kns).reshape(b, 1, 1) * depth)[..., None] * nrm.reshape(b, 1, 1, 3)
        xc = state.x_contact.detach().cpu().double().numpy().reshape(b, 1, 1, 3)
        return Rollout(torch.as_tensor(rel + xc, dtype=dt, device=dev),
                       torch.as_tensor(force, dtype=dt, device=dev))

    def __repr__(self) -> str:
        return f"MujocoRollout({self.config})"


# --------------------------------------------------------------------------- with the body

#: Radius [m] of the hand's sphere in the reduced scene.
HAND_RADIUS = 0.005
#: The box scenes' floor friction.
FLOOR_MU = 0.1


def _fr(mu: float) -> str:
    return f"{mu:.6g} {mu:.6g} 0.005 0.0001 0.0001"


def body_scene_xml(*, axes: np.ndarray, gains: np.ndarray, kp: float, kd: float, normal: np.ndarray,
                   up: np.ndarray, mass: float, mu_wall: float, mu_hand: float, lever: float,
                   half_height: float, depth: float, rise: float, k_n: float, timestep: float) -> str:
    """The MJCF of one problem's reduced scene (see the module docstring); ``axes`` (3, 3)
    the joint axes as columns, ``gains`` (3,) the servo stiffnesses along them [N/m]."""
    side = np.cross(up, normal)
    side = side / (np.linalg.norm(side) or 1.0)
    centre = 0.5 * depth * normal - lever * half_height * up
    rot = np.stack([normal, side, up], axis=1)                      # box frame: x = n, y, z = up
    quat = _quat(rot)
    floor_h = -lever * half_height - half_height - max(rise, 0.0)   # along up, from x_c
    joints = "".join(
        f'<joint name="a{i}" type="slide" axis="{axes[0, i]:.9g} {axes[1, i]:.9g} {axes[2, i]:.9g}" '
        f'armature="{gains[i] / kp:.9g}"/>' for i in range(3))
    acts = "".join(f'<position name="p{i}" joint="a{i}" kp="{gains[i]:.9g}" kv="{gains[i] / kp * kd:.9g}"/>'
                   for i in range(3))
    sensors = ("".join(f'<actuatorfrc actuator="p{i}"/>' for i in range(3))
               + '<framepos objtype="body" objname="box"/><framequat objtype="body" objname="box"/>')
    i_box = mass * (depth ** 2 + (2 * half_height) ** 2) / 12.0
    damp = 2.0 * math.sqrt(max(k_n, 1e-6) * mass)
    wall_pos = depth * normal
    fz = floor_h * up
    return f"""<mujoco model="forte_reduced_body">
  <option timestep="{timestep}" gravity="{-9.81 * up[0]:.9g} {-9.81 * up[1]:.9g} {-9.81 * up[2]:.9g}"
          cone="elliptic" impratio="20" noslip_iterations="8"/>
  <worldbody>
    <body name="ee" pos="0 0 0" gravcomp="1">{joints}
      <geom name="ee" type="sphere" size="{HAND_RADIUS}" pos="{-HAND_RADIUS * normal[0]:.9g} {-HAND_RADIUS * normal[1]:.9g} {-HAND_RADIUS * normal[2]:.9g}" mass="1e-6" contype="1" conaffinity="0"/>
    </body>
    <body name="box" pos="{centre[0]:.9g} {centre[1]:.9g} {centre[2]:.9g}" quat="{quat}">
      <freejoint/>
      <inertial pos="0 0 0" mass="{mass:.9g}" diaginertia="{i_box:.9g} {i_box:.9g} {i_box:.9g}"/>
      <geom name="box" type="box" size="{0.5 * depth:.9g} {half_height:.9g} {half_height:.9g}" mass="0" contype="2" conaffinity="3"/>
    </body>
    <geom name="wall" type="plane" size="2 2 0.1" pos="{wall_pos[0]:.9g} {wall_pos[1]:.9g} {wall_pos[2]:.9g}"
          zaxis="{-normal[0]:.9g} {-normal[1]:.9g} {-normal[2]:.9g}" contype="0" conaffinity="2"/>
    <geom name="floor" type="plane" size="2 2 0.1" pos="{fz[0]:.9g} {fz[1]:.9g} {fz[2]:.9g}"
          zaxis="{up[0]:.9g} {up[1]:.9g} {up[2]:.9g}" contype="0" conaffinity="2"/>
  </worldbody>
  <contact>
    <exclude body1="ee" body2="world"/>
    <pair geom1="ee" geom2="box" condim="3" friction="{_fr(mu_hand)}" solref="{-max(k_n, 1.0):.9g} {-damp:.9g}"/>
    <pair geom1="box" geom2="wall" condim="3" friction="{_fr(mu_wall)}"/>
    <pair geom1="box" geom2="floor" condim="3" friction="{_fr(FLOOR_MU)}"/>
  </contact>
  <actuator>{acts}</actuator>
  <sensor>{sensors}</sensor>
</mujoco>"""


def _quat(rot: np.ndarray) -> str:
    """(w x y z) of a rotation matrix (columns: the body's axes in the task frame)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    return " ".join(f"{v:.9g}" for v in q)


class MujocoBodyRollout:
    """``mppi.rollout=mujoco_body``: simulator rollouts with the manipulated box where a phase
    has a motion goal; ``MujocoRollout`` elsewhere: the reduced scene of
    :class:`MujocoRollout` plus a free box, its wall and its floor.

    Where a phase states a motion goal (``params.body``, a
    :class:`~forte_torch.control.cost.BodyParams`), each problem's scene is built from what the
    controller knows, in the task frame relative to the contact point x_c:

    * the hand: a point mass on three slide joints along the eigenvectors of ``K_c``, driven to
      the OSC target ``x_k + u_k`` by position servos of those stiffnesses, with the arm's
      task-space inertia ``K_c / Kp`` and its damping (as in ``MujocoRollout``), gravity
      compensated; a 5 mm sphere that touches the box;
    * the box: a free body of the body's weight, ``depth`` deep along the push normal n and
      ``2 half_height`` tall along the motion axis (as wide as tall), its near face on the plane
      ``n . (x - x_c) = 0`` (the contact rollout's surface) and its centre ``half_height * lever``
      below the hand;
    * the wall, a plane at the box's far face, and the floor, a plane ``rise`` below the box's
      bottom when it started;
    * the frictions as explicit pairs: hand-box ``mu_hand``, box-wall ``mu_wall``, box-floor 0.1
      (the box scenes' floor); the hand-box contact's stiffness is the controller's estimate
      ``n^T Sigma_hat n`` (MuJoCo's direct ``solref = (-stiffness, -damping)``), never the true k.

    The rollout returns the hand's positions, the force it exerts (the servos' force, the
    quasi-static balance of the contact), and the box's rise and tilt, which the motion term
    scores directly (:func:`~forte_torch.control.models.rollout_cost_terms`). Problems without a
    motion goal fall to ``MujocoRollout``. Not differentiable; one scene is compiled per problem
    and control step (the box moves between steps).
    """

    differentiable = False
    is_contact_model = False

    def __init__(self, config: MujocoRolloutConfig | None = None) -> None:
        import mujoco
        from mujoco import rollout as mj_rollout

        self.config = config or MujocoRolloutConfig()
        self._plain = MujocoRollout(self.config)
        self._mj = mujoco
        self._rollout_fn = mj_rollout.rollout

    def close(self) -> None:
        self._plain.close()

    def __call__(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> Rollout:
        if params.body is None:
            return self._plain(state, params, actions)
        b, _, _ = check_actions(actions, state)
        outs = []
        for i in range(b):
            st, pr, act = state.index(i), params.index(i), actions[i:i + 1]
            if float(pr.body.weight[0]) > 0:
                outs.append(self._one(st, pr, act))
            else:  # a row stacked with the others without a goal (BodyParams.inert): no body
                ro = self._plain(st, pr, act)
                zero = torch.zeros(act.shape[:3], dtype=act.dtype, device=act.device)
                outs.append((ro.positions, ro.force, zero, zero))
        return Rollout(*(torch.cat([o[k] for o in outs], 0) for k in range(4)))

    def _one(self, state: ContactState, params: CostParams, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        mj, cfg = self._mj, self.config
        dt, dev = actions.dtype, actions.device
        _, n, h, _ = actions.shape
        body = params.body
        assert body is not None
        kc = state.k_c[0].detach().cpu().double().numpy()
        lam, vec = np.linalg.eigh(0.5 * (kc + kc.T))
        lam = np.clip(lam, 1e-6, None)
        alpha = float(state.alpha[0])
        rate = -math.log(max(1.0 - alpha, 1e-12)) / cfg.dt
        kp = (2.0 * cfg.damping_ratio * rate) ** 2
        kd = 2.0 * cfg.damping_ratio * math.sqrt(kp)
        nrm = params.normal[0].detach().cpu().double().numpy()
        nrm = nrm / np.linalg.norm(nrm)
        sig = state.sigma_hat[0].detach().cpu().double().numpy()
        up = body.up[0].detach().cpu().double().numpy()
        val = {k: float(getattr(body, k)[0]) for k in ("weight", "mu_wall", "mu_hand", "lever", "half_height",
                                                        "depth", "rise")}
        xml = body_scene_xml(axes=vec, gains=lam, kp=kp, kd=kd, normal=nrm, up=up, mass=max(val["weight"], 1e-3) / 9.81,
                             mu_wall=val["mu_wall"], mu_hand=val["mu_hand"], lever=val["lever"],
                             half_height=val["half_height"], depth=val["depth"], rise=val["rise"],
                             k_n=float(nrm @ sig @ nrm), timestep=cfg.timestep)
        m = mj.MjModel.from_xml_string(xml)
        d = mj.MjData(m)
        rel0 = (state.x_ee - state.x_contact)[0].detach().cpu().double().numpy()
        d.qpos[:3] = vec.T @ rel0
        mj.mj_forward(m, d)
        spec = mj.mjtState.mjSTATE_FULLPHYSICS
        init = np.empty(mj.mj_stateSize(m, spec))
        mj.mj_getState(m, d, init, spec)
        state_now = np.repeat(init[None], n, axis=0)
        z0 = float(d.xpos[m.body("box").id] @ up)
        act = actions[0].detach().cpu().double().numpy()                        # (N, H, 3)
        u_j = np.einsum("ji,nhj->nhi", vec, act)
        q = np.repeat((vec.T @ rel0)[None], n, axis=0)
        pos = np.empty((n, h, 3))
        frc = np.empty((n, h, 3))
        rise = np.empty((n, h))
        tilt = np.empty((n, h))
        ctrl = np.empty((n, 1, 3))
        datas = [mj.MjData(m) for _ in range(1)]
        for k in range(h):
            ctrl[:, 0] = q + u_j[:, k]
            out, sens = self._rollout_fn(m, datas, state_now, ctrl, nstep=cfg.substeps)
            state_now = out[:, -1]
            q = state_now[:, 1:4]
            s = sens[:, -1]                                                     # (N, 3 + 3 + 4)
            pos[:, k] = q
            frc[:, k] = np.einsum("ij,nj->ni", vec, s[:, :3])
            rise[:, k] = s[:, 3:6] @ up - z0
            qw = s[:, 6:10]
            zx = 2.0 * (qw[:, 1] * qw[:, 3] + qw[:, 0] * qw[:, 2])
            zy = 2.0 * (qw[:, 2] * qw[:, 3] - qw[:, 0] * qw[:, 1])
            zz = 1.0 - 2.0 * (qw[:, 1] ** 2 + qw[:, 2] ** 2)
            tilt[:, k] = np.arccos(np.clip(np.stack([zx, zy, zz], -1) @ up, -1.0, 1.0))
        rel = np.einsum("ij,nhj->nhi", vec, pos)
        xc = state.x_contact[0].detach().cpu().double().numpy()
        t = lambda a: torch.as_tensor(a, dtype=dt, device=dev).unsqueeze(0)  # noqa: E731
        return t(rel + xc), t(frc), t(rise), t(tilt)

    def __repr__(self) -> str:
        return f"MujocoBodyRollout({self.config})"


def make_rollout(config: MPPIConfig) -> RolloutModel | None:
    """The rollout model ``config.rollout`` names: None for the built-in contact model (the
    MPPI's default path), a :class:`MujocoRollout` for ``mujoco``. It lives with the models
    it picks from, so the MPPI itself knows only the protocol."""
    if config.rollout is RolloutKind.CONTACT:
        return None
    cfg = MujocoRolloutConfig(dt=config.dt, timestep=config.sim_timestep)
    if config.rollout is RolloutKind.MUJOCO_BODY:
        return MujocoBodyRollout(cfg)
    return MujocoRollout(cfg)
