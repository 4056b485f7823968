"""Simulator rollouts with the manipulated body: the reduced scene of
:class:`~forte_torch.control.models.MujocoRollout` plus a free box, its wall and its floor.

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

from __future__ import annotations

import math

import numpy as np
import torch

from forte_torch.control.cost import CostParams
from forte_torch.control.models import MujocoRollout, MujocoRolloutConfig, Rollout, check_actions
from forte_torch.control.rollout import ContactState

__all__ = ["MujocoBodyRollout", "body_scene_xml"]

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
    has a motion goal (see the module docstring); ``MujocoRollout`` elsewhere."""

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
