"""The object model against MuJoCo: forced pushes on the wall-lift box, predicted against
simulated lift and tilt (issue 22, item 1).

The scene: the wall-lift box (16 cm, ``--mass``) on the floor against the rigid wall, with
the declared frictions as explicit pairs (box-wall ``--mu``, pad-box ``--mu-hand``,
box-floor 0.1) and the box scenes' solver settings. The hand is a 1 kg pad (4 x 4 x 1 cm)
on two slide joints (along the push normal x and up z), gravity-compensated, driven like
the OSC drives the hand: each control step (20 Hz) its target is reset to where it is plus
an offset ``u``, through position servos of stiffness ``Kp m = 150 N/m`` and critical
damping. Each cell commands the same push every step, ``K_c u = F (cos theta, 0, sin theta)``
at height ``v`` on the near face (a fraction of the half-height), for ``--steps`` steps.

The prediction is the MPPI's own: the task-space contact model
(:func:`forte_torch.control.rollout.rollout_relative`, ``K_c = 150 I``, the settling fraction
of the same gains, a sticking face of stiffness ``--sigma``) and the object model on its
predicted force (:func:`forte_torch.control.object_model.rollout_motion`): the centre of
mass rises with the predicted slide and, where the box turns by phi about the wall's upper
edge, by ``a sin(phi) + a (1 - cos(phi))``; the rollout starts from the settled push. A cell agrees
when lift and tilt are each within 20 % of the simulated value, or within 0.5 cm and 2
degrees.

Writes under --out: object_model_check.md, object_model_check.csv.

    python experiments/object_model_check.py [--angles 20 30 40 50] [--levers -0.6 0 0.6] [--forces 6 10]
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

HEADER = ["push angle [deg]", "v on face", "push [N]", "sim lift [cm]", "model lift [cm]",
          "sim tilt [deg]", "model tilt [deg]", "lift ok", "tilt ok"]
KP = 150.0          # the OSC's translational gain [1/s^2]
PAD_MASS = 1.0      # [kg]: K_c = KP * PAD_MASS
DT = 0.05           # control step [s]
PHYS = 0.002        # physics step [s]


def scene_xml(mass: float, mu_wall: float, mu_hand: float, z_contact: float) -> str:
    from forte_torch.tasks._box import BOX_HALF, BOX_OPTION, BOX_XY, PAD_SOLREF

    h = BOX_HALF
    i = mass * (2 * h) ** 2 / 6
    near = BOX_XY[0] - h
    wall_x = BOX_XY[0] + h + 0.02
    fr = lambda mu: f"{mu:g} {mu:g} 0.005 0.0001 0.0001"  # noqa: E731
    opt = " ".join(f'{k}="{v}"' for k, v in BOX_OPTION.items())
    return f"""<mujoco model="object_model_check">
  <option timestep="{PHYS}" {opt}/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" contype="1" conaffinity="1"/>
    <body name="wall" pos="{wall_x} 0 0.5"><geom name="wall_geom" type="box" size="0.02 0.45 0.5"/></body>
    <body name="box" pos="{BOX_XY[0]} 0 {h}">
      <freejoint/><inertial pos="0 0 0" mass="{mass}" diaginertia="{i} {i} {i}"/>
      <geom name="box_geom" type="box" size="{h} {h} {h}" mass="0"/>
    </body>
    <body name="pad" pos="{near - 0.01} 0 {z_contact}" gravcomp="1">
      <joint name="pad_x" type="slide" axis="1 0 0"/>
      <joint name="pad_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{PAD_MASS}" diaginertia="0.001 0.001 0.001"/>
      <geom name="pad_geom" type="box" size="0.01 0.02 0.005" mass="0"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="pad" body2="wall"/>
    <pair geom1="box_geom" geom2="wall_geom" condim="3" friction="{fr(mu_wall)}"/>
    <pair geom1="box_geom" geom2="floor" condim="3" friction="{fr(0.1)}"/>
    <pair geom1="pad_geom" geom2="box_geom" condim="3" friction="{fr(mu_hand)}" solref="{PAD_SOLREF}"/>
  </contact>
  <actuator>
    <position name="ax" joint="pad_x" kp="{KP * PAD_MASS}" kv="{2 * math.sqrt(KP) * PAD_MASS}"/>
    <position name="az" joint="pad_z" kp="{KP * PAD_MASS}" kv="{2 * math.sqrt(KP) * PAD_MASS}"/>
  </actuator>
</mujoco>"""


def simulate(theta: float, lever: float, force: float, *, mass: float, mu_wall: float, mu_hand: float,
             steps: int) -> tuple[float, float]:
    """(lift [m], tilt [deg]) of the box after ``steps`` control steps of the push."""
    import mujoco
    import numpy as np

    from forte_torch.tasks._box import BOX_HALF, tilt_deg

    m = mujoco.MjModel.from_xml_string(scene_xml(mass, mu_wall, mu_hand, BOX_HALF * (1 + lever)))
    d = mujoco.MjData(m)
    for _ in range(int(0.3 / PHYS)):  # the box settles on the floor
        mujoco.mj_step(m, d)
    z0 = float(d.body("box").xpos[2])
    u = force / (KP * PAD_MASS) * np.array([math.cos(math.radians(theta)), math.sin(math.radians(theta))])
    n_sub = round(DT / PHYS)
    tilt = 0.0
    for _ in range(steps):
        d.ctrl[:] = d.qpos[m.jnt_qposadr[m.joint("pad_x").id]], d.qpos[m.jnt_qposadr[m.joint("pad_z").id]]
        d.ctrl[:] += u
        for _ in range(n_sub):
            mujoco.mj_step(m, d)
        tilt = max(tilt, tilt_deg(d.body("box").xquat))
    return float(d.body("box").xpos[2]) - z0, tilt


def predict(theta: float, lever: float, force: float, *, mass: float, mu_wall: float, mu_hand: float,
            steps: int, sigma: float) -> tuple[float, float]:
    """(lift [m], tilt [deg]) the MPPI's contact model and object model predict."""
    import torch

    from forte_torch.control.cost import BodyParams
    from forte_torch.control.object_model import rollout_motion
    from forte_torch.control.rollout import ContactState, osc_settling_fraction, rollout_relative
    from forte_torch.tasks._box import BOX_HALF

    dt = torch.float64
    k_c = torch.eye(3, dtype=dt) * KP * PAD_MASS
    state = ContactState.create(x_ee=torch.zeros(3, dtype=dt), x_contact=torch.zeros(3, dtype=dt),
                                sigma_hat=torch.eye(3, dtype=dt) * sigma, k_c=k_c,
                                alpha=osc_settling_fraction(DT, kp=KP), dtype=dt)
    th = math.radians(theta)
    push = torch.tensor([math.cos(th), 0.0, math.sin(th)], dtype=dt) * force
    u = push / (KP * PAD_MASS)
    normal = torch.tensor([[1.0, 0.0, 0.0]], dtype=dt)
    # the rollout starts from the settled push (Sigma e = K_c u), as the loop starts it from
    # the sensed force: the pad, blocked by the box, feels its servo's spring at once
    state = ContactState(x_ee=state.x_contact + push / sigma, x_contact=state.x_contact,
                         sigma_hat=state.sigma_hat, k_c=state.k_c, alpha=state.alpha)
    rel = rollout_relative(state, normal, u.expand(1, 1, steps, 3))
    body = BodyParams.create(up=(0.0, 0.0, 1.0), weight=mass * 9.81, mu_wall=mu_wall, mu_hand=mu_hand,
                             lever=lever, half_height=BOX_HALF, depth=2 * BOX_HALF, goal=0.0, goal_weight=0.0,
                             tilt_now=0.0, tilt_max=0.0, tilt_weight=0.0, dtype=dt)
    rise, tilt, _ = rollout_motion(rel, body, normal, state.sigma_hat, state.k_c, state.alpha)
    phi = float(tilt[0, -1, 0])
    # the centre of mass rises with the slide, and with a turn about the wall's upper edge
    pivot = BOX_HALF * math.sin(phi) + BOX_HALF * (1.0 - math.cos(phi))
    return float(rise[0, -1, 0]) + pivot, math.degrees(phi)


def close(sim: float, model: float, tol_abs: float) -> bool:
    return abs(model - sim) <= max(tol_abs, 0.2 * abs(sim))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "object_model_check")
    p.add_argument("--angles", type=float, nargs="+", default=[20.0, 30.0, 40.0, 50.0])
    p.add_argument("--levers", type=float, nargs="+", default=[-0.6, 0.0, 0.6])
    p.add_argument("--forces", type=float, nargs="+", default=[6.0, 10.0])
    p.add_argument("--mass", type=float, default=0.09)
    p.add_argument("--mu", type=float, default=0.5)
    p.add_argument("--mu-hand", type=float, default=1.0)
    p.add_argument("--steps", type=int, default=10, help="control steps of each push (20 Hz)")
    p.add_argument("--sigma", type=float, default=4000.0,
                   help="the face stiffness the contact model predicts force with [N/m]")
    args = p.parse_args(argv)
    C.resolve_out(args, "object_model_check")
    angles, levers, forces = ((args.angles[:2], args.levers[:1], args.forces[:1]) if args.tiny
                              else (args.angles, args.levers, args.forces))
    kw = dict(mass=args.mass, mu_wall=args.mu, mu_hand=args.mu_hand, steps=args.steps)
    rows, ok_lift, ok_tilt = [], 0, 0
    for th in angles:
        for v in levers:
            for f in forces:
                s_lift, s_tilt = simulate(th, v, f, **kw)
                m_lift, m_tilt = predict(th, v, f, sigma=args.sigma, **kw)
                a, b = close(s_lift, m_lift, 0.005), close(s_tilt, m_tilt, 2.0)
                ok_lift += a
                ok_tilt += b
                rows.append([f"{th:g}", f"{v:g}", f"{f:g}", C.fmt(100 * s_lift), C.fmt(100 * m_lift),
                             C.fmt(s_tilt, ".1f"), C.fmt(m_tilt, ".1f"), C.fmt(a), C.fmt(b)])
                print(*rows[-1], flush=True)
    n = len(rows)
    both = sum(1 for r in rows if r[-1] == "yes" and r[-2] == "yes")
    text = (C.markdown_table(HEADER, rows) + "\n\n"
            f"lift within 20 % or 0.5 cm: {ok_lift}/{n}; tilt within 20 % or 2 deg: {ok_tilt}/{n}; "
            f"both: {both}/{n} ({args.steps} control steps a push; box {args.mass:g} kg, mu {args.mu:g}, "
            f"mu_hand {args.mu_hand:g}; model face stiffness {args.sigma:g} N/m)\n")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "object_model_check.md").write_text(text, encoding="utf-8")
    C.write_csv(args.out / "object_model_check.csv", HEADER, rows)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
