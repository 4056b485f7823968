"""What the two box-and-wall families share: the 16 cm box, the wall, their contact pair, the
box-wall validator, the scripted template and the box metrics (lift, wall gap, tilt).

The box-wall friction is set explicitly to ``mu`` through an MJCF ``<pair>`` (and the
default pair is excluded), instead of MuJoCo's max-of-geoms rule that gave the authors
μ = 1.0.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from forte_torch.exceptions import SceneRefusal
from forte_torch.planning.monitor import Metrics
from forte_torch.planning.schema import MAX_FORCE_N, PhasePlan
from forte_torch.planning.validators import (
    GRAVITY,
    Feasibility,
    InfeasibleTaskError,
    PlanEditor,
    ValidationResult,
    ValidatorConfig,
    common_rules,
    round6,
)
from forte_torch.sim.scenes import (
    HAND_BODIES,
    NOMINAL_FORCE_BUDGET,
    ParamRange,
    Region,
    SceneSpec,
    floor_xml,
    fmt,
    merge_robot_xml,
    resolve_params,
)
from forte_torch.tasks.base import StepReading, TaskFamily, TaskMetrics, plan_dict, plan_phase
from forte_torch.types import SceneFacts, StiffnessLevel

if TYPE_CHECKING:
    from forte_torch.sim.plant import Observation
    from forte_torch.sim.reach import ForceCapacity
    from forte_torch.tasks.geometry import Face, FaceGeometry

__all__ = ["BOX_HALF", "BOX_HOME_QPOS", "BOX_XY", "GOAL_MARGIN_M", "LIFT_V", "TILT_MAX_DEG", "WALL_HALF", "BoxWallFamily", "BoxWallValidator",
           "box_wall_facts", "box_wall_spec", "capacity_along", "lift_requirement", "robot_capacity",
           "robot_push_stiffness",
           "set_trims", "tilt_deg"]

#: Half edge [m] of the 16 cm box.
BOX_HALF = 0.08
#: Box centre (x, y) [m] at the start; the wall stands beyond its +x face (away from the
#: robot), so the hand pushes along +x.
BOX_XY: tuple[float, float] = (0.58, 0.0)
#: Half-extents [m] of the wall plate (thin along the push axis x).
WALL_HALF: tuple[float, float, float] = (0.02, 0.45, 0.5)
#: Arm configuration [rad] the box scenes start from: the fingertips at (0.42, 0, 0.20) m,
#: the gripper pitched 30 degrees from the home pose about world y so that the fingertips,
#: not the palm, lead a push along +x (the palm would meet a 16 cm face above its centre).
#: ``tests/sim/test_box_physics.py`` checks this pose by forward kinematics.
BOX_HOME_QPOS: tuple[float, ...] = (0.0, -0.233498, 0.0, -2.93066, 0.0, 3.163961, 0.785398)
#: MuJoCo solver settings of the box scenes: elliptic friction cones with a high impratio
#: and noslip iterations, so that a box held by friction does not creep (the soft-contact
#: default lets it slide slowly under any static load).
BOX_OPTION = {"cone": "elliptic", "impratio": "20", "noslip_iterations": "8", "tolerance": "1e-10"}

#: The OSC's rotational gain [1/s^2] of the box scenes. At the paper's 150 a push of 10 N up
#: the wall at 36 degrees from the normal turned the hand 15 degrees in pitch (26.7 -> 11
#: degrees from straight down) within 30 steps; its palm, flange and wrist then met the
#: box's near face at v = 0.1 to 1.0 and tipped it about the wall's upper edge (92 degrees
#: at the end of the run). At 600 and 1000 the same push keeps the fingertips the only
#: contact, and the box lifts with under 1 degree of tilt.
BOX_KP_ROT = 1000.0

#: The motion goal a lifting phase gets where it states none (the template's too): the
#: scene's lift target plus this [m], so that the target is met, and this tilt limit [deg]
#: (the issue's target; the paper's box tilted 16-21 degrees).
GOAL_MARGIN_M = 0.01
TILT_MAX_DEG = 10.0

OBJECT_BODIES = {"box": "box", "wall": "wall"}
CONTACT_GROUPS = {"hand": HAND_BODIES, "box": ("box",), "wall": ("wall",), "floor": ("world",)}
CONTACT_PAIRS = (("hand", "box"), ("box", "wall"), ("box", "floor"))
#: Contact softness of the hand-box pairs (MuJoCo solref: time constant [s], damping
#: ratio): a compliant finger pad, a few millimetres deep at the task's forces, so that the
#: contact gate (1 mm) sees it and the force loop does not chatter on a rigid contact.
PAD_SOLREF = "0.05 1"
#: The hand's collision geoms (models/panda/panda.xml), paired with the box explicitly.
HAND_GEOMS = ("hand_geom", "hand_flange_geom", "left_finger_geom", "right_finger_geom")
#: Lightest box [kg] a scene accepts (10 g: an empty paper box of this size; MuJoCo refuses a
#: body lighter than 1e-15 kg).
BOX_MASS_MIN = 0.01
#: Stiffest foam wall [N/m] a scene accepts. Measured: 200-step foam_wall episodes (scripted
#: plan) ran clean at k_eff up to 5.07e6 N/m and blew up (|qacc| > 1e6) at 6.13e6, 8.3e6,
#: 1.17e7 and 2.3e7 N/m (the 0.5 kg plate's spring is integrated explicitly); 1e6 N/m keeps
#: a factor of 5 and is far stiffer than any foam (7.5 N deflect it by 7.5 um).
K_EFF_MAX = 1e6
#: The foam's travel [m]: the plate slides this far along the wall normal before a rigid stop
#: (the slide joint's range). A foam of stiffness k_eff gives at most ``k_eff * FOAM_TRAVEL_M``
#: before the stop, so a band whose top lies above that is refused (:func:`box_params`).
FOAM_TRAVEL_M = 0.05


#: MuJoCo clamps a friction coefficient below this to it (mjMINMU): a smaller declared one
#: would not be the friction in effect.
MU_MIN = 1e-5

#: The one range of each box-scene parameter (:func:`~forte_torch.sim.scenes.check_params`).
BOX_RANGES: dict[str, ParamRange] = {
    "box_mass": ParamRange(BOX_MASS_MIN, 20.0, unit="kg", note="10 g to 20 kg"),
    "mu": ParamRange(MU_MIN, 5.0, note="box-wall friction coefficient; MuJoCo clamps one below 1e-5"),
    "mu_hand": ParamRange(MU_MIN, 5.0, note="hand-box pad friction coefficient; MuJoCo clamps one "
                          "below 1e-5"),
    "mu_floor": ParamRange(MU_MIN, 5.0, note="box-floor friction coefficient; MuJoCo clamps one "
                           "below 1e-5"),
    "gap": ParamRange(0.0, 0.25, unit="m"),
    "k_eff": ParamRange(0.0, K_EFF_MAX, lo_open=True, unit="N/m",
                        note="stiffer walls are not simulated stably"),
    "force_band": ParamRange(hi=MAX_FORCE_N, band=True),
    "lift_target": ParamRange(0.0, 0.5, lo_open=True, unit="m"),
}


def box_params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """How a box scene's parameters fit together (each one's own range is
    :data:`BOX_RANGES`, checked before this)."""
    p = resolve_params(name, defaults, params)
    if "k_eff" in p and "force_band" in p:
        reach = p["k_eff"] * FOAM_TRAVEL_M
        top = p["force_band"][1]
        if reach < top:
            raise SceneRefusal(
                f"k_eff={p['k_eff']:g} N/m with force_band top {top:g} N: the foam's "
                f"{100 * FOAM_TRAVEL_M:g} cm travel gives at most {reach:g} N before its rigid stop, "
                f"below the band top; use k_eff >= {top / FOAM_TRAVEL_M:g} N/m or a band top <= {reach:g} N",
                required_n=float(top), available_n=float(reach), limit="the foam's travel")
    return p


def wall_x(p: Mapping[str, Any]) -> float:
    """x [m] of the wall's near face at rest (the face the box meets)."""
    return BOX_XY[0] + BOX_HALF + p["gap"]


def reaction_point(p: Mapping[str, Any]) -> tuple[float, float, float]:
    """Where the box's near face is when its far face touches the wall at rest [m]: the
    surface whose compliance the hand feels through the box (the declared contact point)."""
    return (wall_x(p) - 2 * BOX_HALF, BOX_XY[1], BOX_HALF)


def box_xml(p: dict[str, Any]) -> str:
    m = p["box_mass"]
    i = m * (2 * BOX_HALF) ** 2 / 6
    return (
        f'<body name="box" pos="{fmt(BOX_XY[0], BOX_XY[1], BOX_HALF)}">'
        '<freejoint name="box_free"/>'
        f'<inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{fmt(i, i, i)}"/>'
        f'<geom name="box_geom" type="box" size="{fmt(BOX_HALF, BOX_HALF, BOX_HALF)}" mass="0" '
        'rgba="0.8 0.6 0.3 1" contype="2" conaffinity="3"/>'
        "</body>"
    )


def wall_xml(p: dict[str, Any], *, compliant: bool) -> str:
    x = wall_x(p) + WALL_HALF[0]
    size = fmt(*WALL_HALF)
    z = WALL_HALF[2] + 0.001  # 1 mm off the floor: no floor contact under the plate
    if not compliant:
        return (
            f'<body name="wall" pos="{fmt(x, BOX_XY[1], z)}">'
            f'<geom name="wall_geom" type="box" size="{size}" rgba="0.55 0.6 0.7 1" '
            'contype="0" conaffinity="3"/></body>'
        )
    back_x = x + WALL_HALF[0] + 0.06
    k = p["k_eff"]
    return (
        f'<body name="wall_back" pos="{fmt(back_x, BOX_XY[1], z)}">'
        f'<geom name="wall_back_geom" type="box" size="{size}" rgba="0.5 0.5 0.55 1" '
        'contype="0" conaffinity="0"/></body>'
        f'<body name="wall" pos="{fmt(x, BOX_XY[1], z)}">'
        '<inertial pos="0 0 0" mass="0.5" diaginertia="0.05 0.05 0.05"/>'
        f'<joint name="wall_slide" type="slide" axis="1 0 0" range="0 {FOAM_TRAVEL_M:g}" limited="true" '
        f'stiffness="{k:.9g}" damping="{2.0 * math.sqrt(k * 0.5):.9g}"/>'
        f'<geom name="wall_geom" type="box" size="{size}" mass="0" rgba="0.35 0.7 0.45 1" '
        'contype="0" conaffinity="3"/></body>'
    )


def _friction(mu: float) -> str:
    return fmt(mu, mu, 0.005, 0.0001, 0.0001)


def box_contact_xml(p: dict[str, Any]) -> str:
    """Every contact of the box as an explicit pair with its declared friction (so the
    declared mu is the mu in effect; MuJoCo's default takes the larger geom's value)."""
    hand_pairs = "".join(
        f'<pair geom1="{g}" geom2="box_geom" condim="3" friction="{_friction(p["mu_hand"])}" '
        f'solref="{PAD_SOLREF}"/>'
        for g in HAND_GEOMS)
    excludes = "".join(f'<exclude body1="{b}" body2="box"/>' for b in (*HAND_BODIES, "wall", "world"))
    return (
        f"<contact>{excludes}"
        f'<pair name="box_wall" geom1="box_geom" geom2="wall_geom" condim="3" '
        f'friction="{_friction(p["mu"])}"/>'
        f'<pair name="box_floor" geom1="box_geom" geom2="floor" condim="3" '
        f'friction="{_friction(p["mu_floor"])}"/>'
        f"{hand_pairs}</contact>"
        "<option " + " ".join(f'{k}="{v}"' for k, v in BOX_OPTION.items()) + "/>"
    )


def box_wall_facts(name: str, p: dict[str, Any], *, family: str, description: str,
                   **declared: Any) -> SceneFacts:
    """The facts every box-and-wall scene shares (the box's near face is pressed along +x
    towards the wall), plus what a scene declares besides (``declared_stiffness``,
    ``force_band``). The contact point is :func:`reaction_point`."""
    return SceneFacts(
        scene=name, task_family=family, objects=("box", "wall"), press_axis=(1.0, 0.0, 0.0),
        contact_point=reaction_point(p), force_budget=NOMINAL_FORCE_BUDGET,
        object_mass=p["box_mass"], friction=p["mu"], description=description,
        extra={"gap": p["gap"], "wall_normal": (-1.0, 0.0, 0.0), "wall_x": wall_x(p),
               "mu_hand": p["mu_hand"], "mu_floor": p["mu_floor"],
               "half_extents": {"box": (BOX_HALF, BOX_HALF, BOX_HALF)},
               "box_start": (BOX_XY[0], BOX_XY[1], BOX_HALF)},
        **declared)


def box_wall_spec(defaults: dict[str, Any], facts: Callable[[str, dict[str, Any]], SceneFacts], *,
                  compliant: bool, region: Region | None = None) -> SceneSpec:
    """A box-and-wall scene: the floor, the box, a rigid or compliant wall and their pairs."""
    def xml(name: str, p: dict[str, Any]) -> str:
        return merge_robot_xml(name, floor_xml() + box_xml(p) + wall_xml(p, compliant=compliant),
                               box_contact_xml(p))

    return SceneSpec(defaults=defaults, validate=box_params, facts=facts, xml=xml,
                     object_bodies=OBJECT_BODIES, contact_groups=CONTACT_GROUPS,
                     contact_pairs=CONTACT_PAIRS, home_qpos=BOX_HOME_QPOS, kp_rot=BOX_KP_ROT,
                     ranges={k: r for k, r in BOX_RANGES.items() if k in defaults}, region=region)


# --------------------------------------------------------------------------- robot capacity


@functools.lru_cache(maxsize=8)
def _robot_model() -> Any:
    import mujoco

    return mujoco.MjModel.from_xml_string(merge_robot_xml("robot_only", floor_xml()))


@functools.lru_cache(maxsize=64)
def robot_capacity(contact: tuple[float, float, float], rise: float, kp: float,
                   max_offset: float) -> dict[str, Any]:
    """The robot's data for force capacity at the box's contact pose and ``rise`` m above it.

    The pose: the fingertip site 1 cm before ``contact`` along +x (its leading point is about
    that far ahead of it) with the box scenes' start orientation, by IK on the robot model
    alone (no object). Returns ``kp``, ``max_offset`` and, per pose, its target and IK
    residual with :func:`forte_torch.sim.reach.capacity_data` (K_c, J_p^T, gravity torques,
    motor limits), as lists (JSON-ready); :func:`capacity_along` reads them.
    """
    import numpy as np

    from forte_torch.sim.reach import capacity_data, site_rotation, solve_ik

    m = _robot_model()
    rot = site_rotation(m, BOX_HOME_QPOS, "ee_site")
    poses = []
    q = np.asarray(BOX_HOME_QPOS, dtype=np.float64)
    for dz in (0.0, rise):
        target = (contact[0] - 0.01, contact[1], contact[2] + dz)
        q, res = solve_ik(m, "ee_site", target, rot, q)
        poses.append({"ee_target": [float(v) for v in target], "ik_residual": float(res),
                      **capacity_data(m, q, "ee_site", kp=kp)})
    return {"kp": kp, "max_offset": max_offset, "poses": poses}


def capacity_along(robot: Mapping[str, Any], direction) -> ForceCapacity:
    """The force [N] the controller can exert along ``direction``: the least over the poses
    of :func:`forte_torch.sim.reach.force_capacity` (min(offset-limited, torque-limited))."""
    from forte_torch.sim.reach import ForceCapacity, force_capacity

    caps = (force_capacity(pose, direction, max_offset=robot["max_offset"]) for pose in robot["poses"])
    return min(caps, key=lambda c: c.available_n, default=ForceCapacity(math.inf, math.inf, math.inf))


def robot_push_stiffness(facts: SceneFacts) -> float | None:
    """``k_n = n^T K_c n`` [N/m] at the contact pose along the press axis, from the facts'
    robot data (:func:`robot_capacity`); None where the facts carry none."""
    robot = facts.extra.get("robot")
    try:
        kc = robot["poses"][0]["k_c"]  # type: ignore[index]
        n = [float(c) for c in facts.press_axis]
        k = sum(n[i] * float(kc[i][j]) * n[j] for i in range(3) for j in range(3))
    except (KeyError, IndexError, TypeError, ValueError):
        return None
    return k if math.isfinite(k) and k > 0 else None


#: The lift prior [m per step] the template had for every box (tuned on the 90 g box), used
#: where the robot's stiffness at the contact pose or the box's mass is not in the facts.
FIXED_LIFT_PRIOR = (0.006, 0.0, 0.0054)
#: Where in the lift window the prior's push along the face lies: the wall's resistance R
#: plus this share of the window up to the hand's friction (or the tip threshold).
WINDOW_SHARE = 0.6


def _window_at(facts: SceneFacts, f_n: float, lever: float | None) -> Any:
    """The object model's :class:`~forte_torch.control.object_model.LiftWindow` at normal
    force ``f_n`` for the facts' box (declared mass and frictions) with the contact at
    ``lever`` (the template's :data:`LIFT_V` when None); needs ``object_mass`` and
    ``friction``."""
    from forte_torch.control.object_model import lift_window

    return lift_window(f_n, weight=float(facts.object_mass) * GRAVITY, mu_wall=float(facts.friction),
                       mu_hand=float(facts.extra.get("mu_hand", 1.0)),
                       lever=0.5 * (LIFT_V[0] + LIFT_V[1]) if lever is None else float(lever),
                       half_height=BOX_HALF, depth=2 * BOX_HALF)


def _window_push(win: Any) -> float:
    """The push along the face :data:`WINDOW_SHARE` into an open lift window [N]."""
    return win.lo_n + WINDOW_SHARE * (win.hi_n - win.lo_n)


def lift_prior(facts: SceneFacts, lo: float, hi: float, lever: float | None = None) -> list[float]:
    """The lifting phase's action prior, a push ``v`` [m per step] with ``k_n v`` the hand
    force of the lift (the plan's pushes command ``K_c u = k_n v``, ``k_n`` the robot's
    stiffness along the press axis at the contact pose): the normal force a quarter into the
    band ``[lo, hi]``, and the push along the face :data:`WINDOW_SHARE` into the object
    model's lift window at that normal force
    (:func:`~forte_torch.control.object_model.lift_window`: from the wall's resistance up to
    the hand's friction and the tip threshold), from the declared mass and frictions.
    :data:`FIXED_LIFT_PRIOR` where the robot's stiffness or the box's mass is unknown, or the
    window is shut. (A variant that also kept the force within 90 % of the robot's capacity
    along it lifted 33 of the 44 served points of the region sweep's draw seed 1, against 34
    for this one.)"""
    k_n = robot_push_stiffness(facts)
    if k_n is None or facts.object_mass is None or facts.friction is None:
        return list(FIXED_LIFT_PRIOR)
    f_n = lo + 0.25 * (hi - lo)
    win = _window_at(facts, f_n, lever)
    if not win.ok:
        return list(FIXED_LIFT_PRIOR)
    f_t = _window_push(win)
    press = [float(c) for c in facts.press_axis]
    v = [round((f_n * press[k] + (f_t if k == 2 else 0.0)) / k_n, 6) for k in range(3)]
    v[2] = max(v[2], LIFT_PRIOR_M)  # the contract's least upward push
    return v


#: The push phase's least push [m per step] (the contract's floor, 12 mm a step).
PUSH_FLOOR = 0.012
#: The push phase presses this much past the lift's force trigger.
TRIGGER_MARGIN = 1.2


def push_prior(facts: SceneFacts, trigger: float) -> float:
    """The push phase's push along the press axis [m per step]: at least :data:`PUSH_FLOOR`,
    and enough that its force ``k_n v`` passes the lifting phase's force trigger by
    :data:`TRIGGER_MARGIN` (the push phase has no force term below its band: it presses
    with what its prior commands, and at 12 mm a step that is about 9.5 N, under the
    trigger of the heavier boxes, which then never start their lift)."""
    k_n = robot_push_stiffness(facts)
    if k_n is None:
        return PUSH_FLOOR
    return round(max(PUSH_FLOOR, TRIGGER_MARGIN * trigger / k_n), 6)


def lift_requirement(mode: str, *, mass: float, mu_wall: float, mu_hand: float,
                     cone_deg: float) -> tuple[float, float, str]:
    """The least hand force that slides the box up the wall in ``mode``, as (normal N [N],
    upward T [N], how) (``inf`` where no force suffices), from the object model's slide
    threshold ``R = m g + mu_wall N`` (:mod:`forte_torch.control.object_model`).

    * ``squeeze``: the hand's friction carries the box, ``T <= mu_hand N`` and ``T >= R``:
      ``N >= m g / (mu_hand - mu_wall)`` (:func:`~forte_torch.control.object_model.min_lift_normal`);
      impossible when mu_hand <= mu_wall.
    * ``edge_push``: a push of size F at angle theta (the cone) from the normal at the lower
      edge, ``T = F sin(theta) >= R`` at ``N = F cos(theta)``:
      ``F >= m g / (sin theta - mu_wall cos theta)``; impossible when tan(theta) <= mu_wall.
    """
    from forte_torch.control.object_model import min_lift_normal, slide_threshold

    w = mass * GRAVITY
    if mode == "edge_push":
        th = math.radians(cone_deg)
        # T(F) - R(N(F)) is linear in F: its slope per newton of push
        den = math.sin(th) - (float(slide_threshold(math.cos(th), w, mu_wall)) - w)
        if den <= 0:
            return math.inf, math.inf, (f"edge push at {cone_deg:g} deg: tan(theta) <= mu_wall "
                                        f"({mu_wall:g}), no force lifts the box")
        f = w / den
        return f * math.cos(th), f * math.sin(th), (
            f"edge push at {cone_deg:g} deg: F >= m g / (sin - mu_wall cos) = {f:.2f} N")
    n = min_lift_normal(weight=w, mu_wall=mu_wall, mu_hand=mu_hand)
    if not math.isfinite(n):
        return math.inf, math.inf, (f"friction squeeze: mu_hand {mu_hand:g} <= mu_wall {mu_wall:g}, "
                                    "the hand slips on the box at any normal force")
    t = float(slide_threshold(n, w, mu_wall))
    return n, t, (f"friction squeeze: N >= m g / (mu_hand - mu_wall) = {mass:.3f} * "
                  f"{GRAVITY} / ({mu_hand:g} - {mu_wall:g}) = {n:.2f} N, with an upward "
                  f"push T = m g + mu_wall N = {t:.2f} N")


#: Least height [m] of a contact above the floor: the fingertips' lowest corner is about
#: 5 mm below the site at the box scenes' pitch, and they must not scrape the floor.
FLOOR_CLEARANCE_M = 0.02
#: Half-thickness [m] of a finger pad (models/panda/panda.xml): a fingertip pushing nearer
#: than this to the face's top edge rides over it.
FINGER_PAD_M = 0.0105
#: Half-width [m] of the two fingers across the push direction (models/panda/panda.xml).
HAND_HALF_WIDTH_M = 0.0345


def set_trims(cs: Mapping[str, Any], *, facts: SceneFacts, band_lo: float, lifting: bool,
              ) -> list[tuple[str, Any, str]]:
    """The contact-set repairs of one phase as (key, new value, reason): the body, the order
    of the ranges, the reachable part of the face (the fingertips above the floor, the
    fingers' width inside the face), the push cone inside the hand's friction cone, and,
    for a friction-squeeze lift, a contact low enough that the wall can balance the moment
    (else the box pivots: the paper's tilt)."""
    out: list[tuple[str, Any, str]] = []
    half = BOX_HALF
    if cs["body"] != "box":
        out.append(("body", "box", f"{cs['body']!r} is not the manipulated body (box)"))
    ru, rv = [sorted(cs["range_u"]), sorted(cs["range_v"])]
    # the face pressed along +x: u is y, v is z (the box's other axes in x, y, z order)
    u_max = round6(1.0 - HAND_HALF_WIDTH_M / half)
    v_min = round6((FLOOR_CLEARANCE_M - half) / half)
    why_v = [f"the fingertips stay {FLOOR_CLEARANCE_M * 100:g} cm above the floor (v >= {v_min:g})"]
    v_max = round6(1.0 - FINGER_PAD_M / half)
    why_v.append(f"the fingertips stay {FINGER_PAD_M * 1000:g} mm below the top edge (v <= {v_max:g})")
    mu_h = float(facts.extra.get("mu_hand", 1.0))
    mu_w = float(facts.friction or 0.0)
    if lifting and cs["mode"] == "squeeze" and facts.object_mass is not None and band_lo > 0:
        # the object model's moment balance: sliding up at the band's lower edge, the box
        # does not tip about the wall's upper edge below v = 1 - m g / F_n - 2 mu_w
        from forte_torch.control.object_model import max_lever

        top = max_lever(band_lo, weight=facts.object_mass * GRAVITY, mu_wall=mu_w, half_height=half,
                        depth=2 * half)
        v_max = round6(max(v_min, min(v_max, top)))
        why_v.append(f"the contact is low enough for the wall to balance the moment at "
                     f"{band_lo:g} N (v <= {v_max:g})")
    new_u = [round6(min(max(x, -u_max), u_max)) for x in ru]
    new_v = [round6(min(max(x, v_min), v_max)) for x in rv]
    if new_u != list(cs["range_u"]):
        out.append(("range_u", new_u, f"range_u {list(cs['range_u'])} trimmed to the fingers' "
                    f"width inside the face (|u| <= {u_max:g})"))
    if new_v != list(cs["range_v"]):
        out.append(("range_v", new_v, f"range_v {list(cs['range_v'])} trimmed: " + "; ".join(why_v)))
    cone_max = round6(math.degrees(math.atan(mu_h)))
    if cs["cone_deg"] > cone_max:
        out.append(("cone_deg", cone_max, f"cone {cs['cone_deg']:g} deg wider than the hand's "
                    f"friction cone atan({mu_h:g}) = {cone_max:g} deg (the pad would slip)"))
    return out


def motion_trims(motion: Mapping[str, Any] | None, facts: SceneFacts) -> list[tuple[str, Any, str]]:
    """The motion-goal repairs of a lifting phase as (key, new value, reason): a goal where
    the phase states none (the scene's lift target plus :data:`GOAL_MARGIN_M`, and
    :data:`TILT_MAX_DEG`), and a lift raised to the scene's target where it falls short."""
    target = facts.extra.get("lift_target")
    if target is None:
        return []
    goal = round6(float(target) + GOAL_MARGIN_M)
    if motion is None:
        return [("motion", {"lift_m": goal, "tilt_max_deg": TILT_MAX_DEG},
                 f"a lifting phase states no motion goal: the scene asks for a lift of "
                 f"{float(target) * 100:g} cm (goal {goal * 100:g} cm, tilt at most {TILT_MAX_DEG:g} deg)")]
    if float(motion["lift_m"]) < float(target):
        return [("motion.lift_m", goal, f"lift {float(motion['lift_m']):g} m short of the scene's "
                 f"target {float(target):g} m")]
    return []


#: The box families' contact-target contract (rule set ``full``; the paper's rules lack it),
#: each number the template's:
#: least tracking weight of the approach (the model writes 0 to 3 there); least push per
#: control step of the phase that closes the gap to the face (until contact the rollouts
#: predict no force, so only the prior moves the hand to the box) and its largest
#: force-upper weight; least push per control step along the push axis after the approach
#: [m] (the hold's); largest tracking weight along the push axis after the approach;
#: largest vertical tracking weight and least upward push per step [m] of a lifting phase.
APPROACH_Q_MIN = 400.0
CLOSE_PRIOR_M = 0.012
CLOSE_RHO_MAX = 20.0
PUSH_PRIOR_M = 0.001
PUSH_Q_MAX = 100.0
LIFT_Q_Z_MAX = 10.0
LIFT_PRIOR_M = 0.005
#: Narrowest push cone [deg] the contract keeps (a narrower one is switched off: 0).
MIN_CONE_DEG = 5.0


def ensure_lift(ed: Any) -> None:
    """A lift family's contract, before the contact sets are trimmed: the phase after the
    approach closes the gap to the box and does not lift (a press, no upward prior) where a
    later phase can lift, and the last phase lifts (the friction squeeze where it said
    ``press``; its motion goal follows from :func:`motion_trims`)."""
    phases = ed.data["phases"]
    last = len(phases) - 1
    if last > 1 and _lifts(phases[1]):
        prior = list(phases[1]["action_prior"])
        if prior[2] > 0:
            ed.set("phases.1.action_prior", [prior[0], prior[1], 0.0],
                   "the phase after the approach closes the gap to the box: it does not move "
                   "up (a later phase lifts)")
        cs = phases[1]["contact"].get("contact_set")
        if cs is not None and cs["mode"] != "press":
            ed.set("phases.1.contact.contact_set.mode", "press",
                   "the phase after the approach closes the gap to the box: it presses (a "
                   "later phase lifts)")
    if last > 0 and phases[last]["contact"].get("contact_set") is not None:
        if phases[last]["contact"]["contact_set"]["mode"] == "press":
            ed.set(f"phases.{last}.contact.contact_set.mode", "squeeze",
                   "the last phase lifts the box: it carries it up by the hand's friction "
                   "(squeeze)")


def contact_target_rules(ed: Any, facts: SceneFacts, cfg: ValidatorConfig, *,
                         lift_family: bool) -> None:
    """The box families' contact-target contract, phase by phase (after the other rules).

    - The approach (phase 0) reaches the contact set of the phase after it (its ranges are
      that phase's): each tracking weight is at least
      :data:`APPROACH_Q_MIN` (and ``q_floor``), its action prior moves only towards the face (along +x), and it carries
      no energy or force weight (it ends at first contact).
    - The second phase closes the gap: it starts on the proximity of the box (the template's
      push) and its prior pushes by at least :data:`CLOSE_PRIOR_M` per step, with no energy
      or force-lower weight, rho at most :data:`CLOSE_RHO_MAX`, no push cone, and an upper
      band edge that lets the force reach the next phase's threshold; every phase
      after it starts when the force reaches its band's lower edge.
    - Every later phase pushes: the goal sits on the face (no standoff), the hand stays on
      the contact set (tracking weights across the push at least ``q_floor``), the weight
      along the push is at most :data:`PUSH_Q_MAX`, and the action prior pushes along +x by
      at least :data:`PUSH_PRIOR_M` with nothing sideways (a phase after the second starts at
      its band's lower edge where its own threshold lies above the band's middle).
    - The last phase regulates the band: rho and gamma at least their floors.
    - Every phase's vertical offset keeps the goal inside its contact set's ``range_v``.
    - A push cone is off (0) in a squeeze and where it is narrower than
      :data:`MIN_CONE_DEG`.
    - A lift family's phases between the approach and the last push at the last phase's
      contact height (``range_v``).
    - A lift family's plan lifts: a lifting phase (:func:`_lifts`) has a vertical tracking
      weight of at most :data:`LIFT_Q_Z_MAX` and pushes up by at least
      :data:`LIFT_PRIOR_M` per step (a plan with no lifting phase got its last phase made
      one before the contact sets were trimmed: :func:`ensure_lift`).
    """
    phases = ed.data["phases"]
    last = len(phases) - 1
    lift_set = phases[last]["contact"].get("contact_set") if lift_family and last > 1 else None
    if lift_set is not None:
        for i in range(1, last):
            cs = phases[i]["contact"].get("contact_set")
            if cs is not None and list(cs["range_v"]) != list(lift_set["range_v"]):
                ed.set(f"phases.{i}.contact.contact_set.range_v", list(lift_set["range_v"]),
                       "the hand pushes the box to the wall at the height the last phase lifts "
                       "it from (the hand does not move on the face between the two)")
    first, second = phases[0]["contact"].get("contact_set"), (
        phases[1]["contact"].get("contact_set") if last > 0 else None)
    if first is not None and second is not None:
        for key in ("range_u", "range_v"):
            if list(first[key]) != list(second[key]):
                ed.set(f"phases.0.contact.contact_set.{key}", list(second[key]),
                       "the approach brings the hand to where the next phase pushes (its "
                       f"contact set's {key})")
    for i, ph in enumerate(phases[1:], start=1):
        trig = ph["trigger"]
        if i == 1 and trig["kind"] != "proximity":
            ed.set("phases.1.trigger", {"kind": "proximity", "distance_m": cfg.proximity_distance_m,
                                        "target": "box"},
                   "the phase after the approach closes the gap to the box: it starts on the "
                   "box's proximity (no force acts before contact)")
        elif i > 1 and (trig["kind"] != "force_threshold" or trig["target_N"] > 0.5 * (
                float(ph["force_band"][0]) + float(ph["force_band"][1]))):
            lo = round6(float(ph["force_band"][0]))
            ed.set(f"phases.{i}.trigger", {"kind": "force_threshold", "target_N": lo},
                   f"after the gap is closed a phase starts when the force reaches its band's "
                   f"lower edge ({lo:g} N)")
    for i, ph in enumerate(phases):
        c = ph["contact"]
        q, prior = list(ph["Q"]), list(ph["action_prior"])
        lifting = lift_family and i > 0 and _lifts(ph)
        if i == 0:
            floor = max(cfg.q_floor, APPROACH_Q_MIN)
            new_q = [round6(max(v, floor)) for v in q]
            why_q = f"tracking weights >= {floor:g} bring the hand to the contact set"
            new_prior = [round6(max(prior[0], 0.0)), 0.0, 0.0]
            why_p = "the approach's action prior moves only towards the face (+x)"
            for name in ("lambda_E", "rho", "gamma"):
                if ph[name] > 0:
                    ed.set(f"phases.0.{name}", 0.0,
                           f"the approach ends at first contact: {name} there only stops it "
                           "short of the box (the later phases regulate the force)")
        else:
            along_max = 0.0 if i == 1 and last > 1 else PUSH_Q_MAX
            new_q = [round6(min(q[0], along_max)), round6(max(q[1], cfg.q_floor)),
                     round6(min(q[2], LIFT_Q_Z_MAX) if lifting else max(q[2], cfg.q_floor))]
            why_q = (f"after the approach the hand stays on the contact set (weights across "
                     f"the push >= {cfg.q_floor:g}) and pushes (weight along it <= {along_max:g})"
                     + (f"; a lifting phase lets the box rise (vertical weight <= "
                        f"{LIFT_Q_Z_MAX:g})" if lifting else ""))
            least = CLOSE_PRIOR_M if i == 1 else PUSH_PRIOR_M
            new_prior = [round6(max(prior[0], least)), 0.0,
                         round6(max(prior[2], LIFT_PRIOR_M)) if lifting else 0.0]
            why_p = (f"after the approach the action prior pushes along +x by >= "
                     f"{least:g} m/step" + (" (it closes the gap to the face)" if i == 1 else "")
                     + ", nothing sideways"
                     + (f", and a lifting phase moves up by >= {LIFT_PRIOR_M:g} m/step"
                        if lifting else ", nor up or down"))
            if i == 1 and last > 1:
                for name in ("lambda_E", "gamma"):
                    if ph[name] > 0:
                        ed.set(f"phases.1.{name}", 0.0,
                               f"the phase that closes the gap ends at the next phase's force "
                               f"threshold: {name} there holds the hand back from the box")
                nxt = phases[2]
                hi, nxt_hi = float(ph["force_band"][1]), float(nxt["force_band"][1])
                if nxt["trigger"]["kind"] == "force_threshold" and hi < nxt_hi:
                    ed.set("phases.1.force_band", [round6(min(float(ph["force_band"][0]), nxt_hi)),
                                                   round6(nxt_hi)],
                           f"the next phase starts at F >= {nxt['trigger']['target_N']:g} N, which "
                           f"F_max = {hi:g} N here holds back (raised to the next phase's "
                           f"{nxt_hi:g} N)")
                cs1 = c.get("contact_set")
                if cs1 is not None and cs1["cone_deg"] > 0:
                    ed.set("phases.1.contact.contact_set.cone_deg", 0.0,
                           "the phase that closes the gap slides the box over the floor ahead of "
                           "the hand: a push cone there stalls it (no cone term)")
                if ph["rho"] > CLOSE_RHO_MAX:
                    ed.set("phases.1.rho", CLOSE_RHO_MAX,
                           f"the phase that closes the gap pushes the box ahead of the hand: rho "
                           f"at most {CLOSE_RHO_MAX:g} (the template's push)")
            if c["standoff_m"] > 0:
                ed.set(f"phases.{i}.contact.standoff_m", 0.0,
                       "after the approach the goal sits on the face: a standoff pulls the hand "
                       "off the box")
        if new_q != q:
            ed.set(f"phases.{i}.Q", new_q, why_q)
        if any(abs(a - b) > 1e-9 for a, b in zip(prior, new_prior, strict=True)):
            ed.set(f"phases.{i}.action_prior", new_prior, why_p)
        if i == last and i > 0:
            for name, floor in (("rho", cfg.rho_floor), ("gamma", cfg.gamma_floor)):
                if ph[name] < floor:
                    ed.set(f"phases.{i}.{name}", floor,
                           f"the last phase holds the band: {name} >= {floor:g}")
        cs = c.get("contact_set")
        if cs is not None and cs["cone_deg"] > 0 and (cs["mode"] == "squeeze"
                                                      or cs["cone_deg"] < MIN_CONE_DEG):
            why_c = ("a friction squeeze carries the box by the hand's tangential force, which a "
                     "push cone around the normal penalizes" if cs["mode"] == "squeeze" else
                     f"a push cone narrower than {MIN_CONE_DEG:g} deg penalizes the sampling "
                     "noise of every push")
            ed.set(f"phases.{i}.contact.contact_set.cone_deg", 0.0, why_c + ": no cone term")
        if cs is not None:
            vc = 0.5 * (float(cs["range_v"][0]) + float(cs["range_v"][1]))
            lo = (float(cs["range_v"][0]) - vc) * BOX_HALF
            hi = (float(cs["range_v"][1]) - vc) * BOX_HALF
            dz = float(c["vertical_offset_m"])
            if not lo - 1e-9 <= dz <= hi + 1e-9:
                ed.set(f"phases.{i}.contact.vertical_offset_m", round6(min(max(dz, lo), hi)),
                       f"vertical offset {dz:g} m moves the goal off the contact set (range_v "
                       f"{list(cs['range_v'])} allows [{lo:g}, {hi:g}] m)")


@dataclass(frozen=True, kw_only=True)
class BoxWallValidator:
    """Validator of a box-and-wall family.

    Proximity triggers naming an object absent from the scene are replaced by a proximity
    to the manipulated object; only the first phase may be ``initial``; bands are capped by
    the force budget (and the declared band where there is one); contact sets are trimmed
    (:func:`set_trims`). A plan whose contact mode the robot cannot supply (``feasibility``)
    raises :class:`InfeasibleTaskError` with both forces, unless the config's
    ``check_feasibility`` is off. With ``band_floor_from_feasibility`` (lifting) no band
    after the approach may fall below the normal force the lift needs.
    """

    family: str
    feasibility: Callable[[SceneFacts, PhasePlan | None], Feasibility]
    budget: Callable[[SceneFacts], float]
    config: ValidatorConfig = field(default_factory=ValidatorConfig)
    manipulated: str = "box"
    band_floor_from_feasibility: bool = False
    with_robot: Callable[[SceneFacts], SceneFacts] | None = None

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        cfg = self.config
        feas = self.feasibility(facts, plan)
        if not feas.feasible and cfg.contact_target and self.band_floor_from_feasibility:
            # the lift contract moves a lift the robot cannot carry from the plan's contact
            # height to the template's (_lift_within_reach): judge the mode there
            low = self.feasibility(facts, _at_height(plan, LIFT_V))
            feas = low if low.feasible else feas
        if not feas.feasible and cfg.check_feasibility:
            raise InfeasibleTaskError(feas.message, feasibility=feas)
        ed = PlanEditor(plan)
        common_rules(ed, facts)
        hi_b = self.budget(facts)
        lo_b = 0.0
        if facts.force_band is not None:
            lo_b, hi_b = float(facts.force_band[0]), min(float(facts.force_band[1]), hi_b)
        target_obj = self.manipulated if self.manipulated in facts.objects else (
            facts.objects[0] if facts.objects else self.manipulated)
        need_n = float(feas.details.get("floor_n", feas.details.get("normal_n", feas.required_N)))
        if cfg.contact_target and self.band_floor_from_feasibility:
            ensure_lift(ed)
        for i, ph in enumerate(ed.data["phases"]):
            trig = ph["trigger"]
            if i > 0 and trig["kind"] == "initial":
                ed.set(f"phases.{i}.trigger",
                       {"kind": "proximity", "distance_m": cfg.proximity_distance_m,
                        "target": target_obj},
                       "only the first phase may be initial")
            elif trig["kind"] == "proximity" and trig["target"] not in facts.objects:
                ed.set(f"phases.{i}.trigger.target", target_obj,
                       f"{trig['target']!r} is not in the scene (objects: "
                       f"{', '.join(facts.objects)})")
            elif trig["kind"] == "force_threshold" and trig["target_N"] > hi_b:
                ed.set(f"phases.{i}.trigger.target_N", round6(hi_b),
                       f"threshold {trig['target_N']:g} N above the force budget {hi_b:g} N")
            if i > 0:
                lifting = self.band_floor_from_feasibility and _lifts(ph)
                floor = lo_b
                if lifting and math.isfinite(need_n):
                    floor = max(lo_b, round6(need_n))
                lo, hi = ed.data["phases"][i]["force_band"]
                new_lo, new_hi = round6(max(lo, floor)), round6(min(hi, hi_b))
                if new_lo > new_hi:
                    new_lo, new_hi = round6(min(floor, hi_b)), round6(hi_b)
                if [new_lo, new_hi] != [lo, hi]:
                    ed.set(f"phases.{i}.force_band", [new_lo, new_hi],
                           f"band [{lo:g}, {hi:g}] N outside the achievable [{floor:g}, {hi_b:g}] N")
            cs = ed.data["phases"][i]["contact"].get("contact_set")
            if cs is not None:
                band_lo = float(ed.data["phases"][i]["force_band"][0])
                lifting = self.band_floor_from_feasibility and _lifts(ph)
                for key, value, why in set_trims(cs, facts=facts, band_lo=band_lo, lifting=lifting):
                    ed.set(f"phases.{i}.contact.contact_set.{key}", value, why)
                if lifting and i > 0:
                    for key, value, why in motion_trims(cs.get("motion"), facts):
                        ed.set(f"phases.{i}.contact.contact_set.{key}", value, why)
                elif cs.get("motion") is not None:
                    ed.set(f"phases.{i}.contact.contact_set.motion", None,
                           "only a lifting phase after the approach moves the box: this one's "
                           "motion goal is dropped")
        if cfg.contact_target:
            contact_target_rules(ed, facts, cfg, lift_family=self.band_floor_from_feasibility)
            if self.band_floor_from_feasibility and feas.feasible:
                self._lift_within_reach(ed, facts)
                lift_force_rules(ed, self.with_robot(facts) if self.with_robot is not None else facts)
        phases = ed.data["phases"]
        for i in range(len(phases) - 1):  # after the triggers are repaired
            nxt, standoff = phases[i + 1]["trigger"], phases[i]["contact"]["standoff_m"]
            if nxt["kind"] == "proximity" and standoff >= nxt["distance_m"]:
                ed.set(f"phases.{i}.contact.standoff_m", round6(0.5 * nxt["distance_m"]),
                       f"standoff {standoff:g} m never lets the next phase's proximity trigger "
                       f"({nxt['distance_m']:g} m) fire")
        res = ed.result()
        # the verdict the attempt carries is on the plan that will run
        return dataclasses.replace(res, feasibility=feas if res.plan == plan else self.feasibility(facts, res.plan))


    def _lift_within_reach(self, ed: Any, facts: SceneFacts) -> None:
        """The lift contract's last step, on the plan as repaired so far: where its contact
        height asks more force than the robot has (the proposal's own height passed the
        feasibility check), every phase moves to the template's height :data:`LIFT_V`; then
        each lifting phase's band starts at no less than the normal force the lift needs at
        the plan's height (the main loop's floor came from the proposal's height)."""
        phases = ed.data["phases"]
        now = self.feasibility(facts, PhasePlan.model_validate(ed.data))
        if not now.feasible and len(phases) > 1:
            for i in range(len(phases)):
                if phases[i]["contact"].get("contact_set") is not None:
                    ed.set(f"phases.{i}.contact.contact_set.range_v", list(LIFT_V),
                           f"at the repaired contact height the lift needs {now.required_N:.2f} N, "
                           f"more than the robot's {now.budget_N:.2f} N: the hand lifts from the "
                           f"template's height v in {list(LIFT_V)}")
            now = self.feasibility(facts, PhasePlan.model_validate(ed.data))
        need = round6(float(now.details.get("floor_n", now.details.get("normal_n", now.required_N))))
        if not (now.feasible and math.isfinite(need)):
            return
        for i in range(1, len(phases)):
            if _lifts(phases[i]):
                lo, hi = phases[i]["force_band"]
                if lo < need:
                    ed.set(f"phases.{i}.force_band", [need, round6(max(hi, need))],
                           f"the lift needs N >= {need:g} N at the plan's contact height")


def _at_height(plan: PhasePlan, v: tuple[float, float]) -> PhasePlan:
    """``plan`` with every contact set's ``range_v`` at ``v``."""
    data = plan.model_dump(mode="json")
    for ph in data["phases"]:
        if ph["contact"].get("contact_set") is not None:
            ph["contact"]["contact_set"]["range_v"] = list(v)
    return PhasePlan.model_validate(data)


#: A lifting band's floor, where the contract lowers it: this many times the least normal
#: force that lifts (the template's), and at least :data:`LIFT_BAND_FLOOR_N`.
LIFT_BAND_FLOOR_FACTOR = 1.3
LIFT_BAND_FLOOR_N = 2.0
#: The share of the robot's force capacity a lift's push may ask for in the contract.
LIFT_CAPACITY_SHARE = 0.9


def _lift_band_top(facts: SceneFacts, lever: float, hi: float) -> tuple[float, float] | None:
    """``(top, floor)`` for a squeeze at contact height ``lever``: ``top`` the largest
    normal force up to ``hi`` at which the window's push (:func:`lift_prior`'s) fits
    :data:`LIFT_CAPACITY_SHARE` of the robot's force along it, ``floor`` the least normal
    force that lifts at all; None where the facts cannot say (no robot data, or no normal
    force opens the window within reach)."""
    from forte_torch.control.object_model import min_lift_normal, min_upright_normal

    robot = facts.extra.get("robot")
    if not isinstance(robot, dict) or facts.object_mass is None or facts.friction is None:
        return None
    w, mu_w = float(facts.object_mass) * GRAVITY, float(facts.friction)
    mu_h = float(facts.extra.get("mu_hand", 1.0))
    floor = max(min_lift_normal(weight=w, mu_wall=mu_w, mu_hand=mu_h),
                min_upright_normal(lever, weight=w, mu_wall=mu_w, half_height=BOX_HALF, depth=2 * BOX_HALF))
    if not math.isfinite(floor) or floor >= hi:
        return None
    press = [float(c) for c in facts.press_axis]
    top = None
    for k in range(61):
        f_n = floor + (hi - floor) * k / 60
        win = _window_at(facts, f_n, lever)
        if not win.ok:
            continue
        f_t = _window_push(win)
        force = [f_n * press[j] + (f_t if j == 2 else 0.0) for j in range(3)]
        size = math.sqrt(sum(c * c for c in force))
        try:
            cap = capacity_along(robot, [c / size for c in force]).available_n
        except (KeyError, IndexError, TypeError, ValueError):
            return None
        if size <= LIFT_CAPACITY_SHARE * cap:
            top = f_n
    return None if top is None else (top, floor)


def lift_force_rules(ed: Any, facts: SceneFacts) -> None:
    """The lift contract's forces, on the plan as repaired so far (its bands, triggers and
    contact heights final), where the facts carry the robot's stiffness ``k_n`` at the
    contact pose (a push ``v`` commands ``k_n v``):

    - the phase that closes the gap pushes past the next phase's force trigger
      (:func:`push_prior`: at 12 mm a step the push stayed at about 9.5 N, under the
      trigger of the heavier boxes, and the lift never started);
    - a squeezing phase's prior lies in the object model's lift window: its normal force
      within the band and its push along the face between the wall's resistance and the
      least of the hand's friction and the tip threshold; else it is the window's push
      (:func:`lift_prior`; a SmolLM2 plan's 1 mm in and 10 mm up a step pushed with 0.8 N
      of normal force and slipped).
    """
    k_n = robot_push_stiffness(facts)
    if k_n is None or facts.object_mass is None or facts.friction is None:
        return
    phases = ed.data["phases"]
    last = len(phases) - 1
    nxt = phases[2]["trigger"] if last > 1 else None
    if nxt is not None and nxt["kind"] == "force_threshold":
        need = push_prior(facts, float(nxt["target_N"]))
        prior = list(phases[1]["action_prior"])
        if prior[0] < need - 1e-9:
            ed.set("phases.1.action_prior", [round6(need), prior[1], prior[2]],
                   f"the push commands k_n v = {k_n * prior[0]:.2f} N, under the next phase's "
                   f"trigger {float(nxt['target_N']):g} N: it pushes {need:g} m/step "
                   f"({TRIGGER_MARGIN:g} x the trigger)")
    for i in range(2, last + 1):
        ph = phases[i]
        cs = ph["contact"].get("contact_set")
        if cs is None or cs["mode"] != "squeeze" or not _lifts(ph):
            continue
        lo, hi = (float(v) for v in ph["force_band"])
        lever = 0.5 * (float(cs["range_v"][0]) + float(cs["range_v"][1]))
        top = _lift_band_top(facts, lever, hi)
        if top is not None and lo > top[0]:
            new_lo = round6(max(LIFT_BAND_FLOOR_N, LIFT_BAND_FLOOR_FACTOR * top[1]))
            if new_lo < lo and new_lo <= hi:
                ed.set(f"phases.{i}.force_band", [new_lo, round6(hi)],
                       f"at a normal force of {lo:g} N the push up that lifts the box does not fit "
                       f"the robot's force at the contact pose (it fits up to {top[0]:.2f} N): the "
                       f"band starts at {LIFT_BAND_FLOOR_FACTOR:g} x the least lifting force "
                       f"{top[1]:.2f} N (the template's floor)")
                lo = new_lo
                trig = ph["trigger"]
                if trig["kind"] == "force_threshold" and float(trig["target_N"]) > lo:
                    ed.set(f"phases.{i}.trigger.target_N", lo,
                           f"the phase starts at its band's lower edge ({lo:g} N)")
        prior = [float(v) for v in ph["action_prior"]]
        f_n, f_t = k_n * prior[0], k_n * prior[2]
        win = _window_at(facts, f_n, lever)
        top_t = max(win.hi_n, k_n * LIFT_PRIOR_M)  # the contract's least upward push may pass it
        if lo - 1e-6 <= f_n <= hi + 1e-6 and win.ok and win.lo_n < f_t <= top_t + 1e-6:
            continue
        want = lift_prior(facts, lo, hi, lever=lever)
        if want == list(FIXED_LIFT_PRIOR):  # no window in the band: nothing better to offer
            continue
        ed.set(f"phases.{i}.action_prior", want,
               f"the prior pushes with {f_n:.2f} N into the face and {f_t:.2f} N up, outside the "
               f"lift window ({win.why}; band [{lo:g}, {hi:g}] N): the window's push, "
               f"{k_n * want[0]:.2f} N in and {k_n * want[2]:.2f} N up")


def _lifts(phase: Mapping[str, Any]) -> bool:
    """A phase lifts when its action prior moves up or its contact set's mode is a lift."""
    cs = phase["contact"].get("contact_set")
    return float(phase["action_prior"][2]) > 0 or (cs is not None and cs["mode"] != "press")


def plan_lift_mode(plan: PhasePlan | None) -> tuple[str, float]:
    """(mode, cone_deg) of the plan's lifting phase: the first phase after the approach whose
    contact set says ``squeeze`` or ``edge_push``, else the friction squeeze (the family's
    way to slide a box up a wall) with no cone."""
    if plan is not None:
        for ph in plan.phases[1:]:
            cs = ph.contact.contact_set
            if cs is not None and cs.mode in ("squeeze", "edge_push"):
                return cs.mode, float(cs.cone_deg)
    return "squeeze", 0.0


#: The template's contact height on the near face for a lift (fractions of the half-height).
LIFT_V: tuple[float, float] = (-0.7, -0.5)


def plan_lift_lever(plan: PhasePlan | None) -> float:
    """The contact height ``v`` of the plan's lifting phase: the middle of its contact set's
    ``range_v`` (the template's :data:`LIFT_V` without a plan or a set)."""
    if plan is not None:
        for ph in plan.phases[1:]:
            cs = ph.contact.contact_set
            if cs is not None and cs.mode in ("squeeze", "edge_push"):
                return 0.5 * (float(cs.range_v[0]) + float(cs.range_v[1]))
    return 0.5 * (LIFT_V[0] + LIFT_V[1])


def set_dict(v: tuple[float, float], *, u: tuple[float, float] = (-0.25, 0.25), cone: float = 0.0,
             mode: str = "press", motion: tuple[float, float] | None = None) -> dict[str, Any]:
    """A contact set on the box's pushed face, as the JSON a model would write; ``motion``:
    (lift [m], tilt limit [deg]) of its motion goal."""
    out: dict[str, Any] = {"body": "box", "range_u": [u[0], u[1]], "range_v": [v[0], v[1]],
                           "cone_deg": cone, "mode": mode}
    if motion is not None:
        out["motion"] = {"lift_m": motion[0], "tilt_max_deg": motion[1]}
    return out


class BoxWallFamily(TaskFamily):
    """Base of the families that push the box against the wall.

    Sensed metrics (the monitor's): the EE distance to the contact set's rectangle, F_n,
    ``height_m`` (the box centre's rise above its start [m]; only with ``lift`` set, which
    arms the stall and height-drop watchers) and ``wall_gap_m`` (the gap between the box's
    far face and the wall's near face [m]), all from the sensed box pose.

    Ground truth (logged under ``gt.task``, never fed back): ``lift_m`` (the box centre of
    mass height change [m]), ``tilt_deg`` (the angle between the box's z axis and world z,
    0-180 deg), ``wall_gap_m`` and ``wall_force_n`` (the sum of the box-wall contact-pair
    forces along the wall normal [N]). The force-hold is judged on ``wall_force_n``.
    """

    manipulated = "box"
    lift = False
    hold_phase = "hold"
    lift_prior = (0.0, 0.0, 0.0)
    uses_hand_support = True
    push_prior = True

    def validator(self, config: ValidatorConfig) -> BoxWallValidator:
        return BoxWallValidator(family=self.name, feasibility=self.feasibility,
                                budget=self.force_budget, config=config,
                                band_floor_from_feasibility=self.lift, with_robot=self._with_robot)

    def force_budget(self, facts: SceneFacts) -> float:
        """The robot's capacity along the press axis at the contact pose [N] (the facts'
        own when :meth:`robot_facts` completed them)."""
        if "robot" in facts.extra:
            return float(facts.force_budget)
        return round(capacity_along(self._robot(facts), facts.press_axis).available_n, 3)

    def plans_contact_set(self, facts: SceneFacts) -> bool:
        return True

    # ---- the robot's force capacity
    def robot_facts(self, facts: SceneFacts, osc: Any) -> SceneFacts:
        """The facts with the robot's capacity at the contact pose: ``force_budget`` is the
        force along the press axis, ``extra["robot"]`` the data for any direction."""
        robot = robot_capacity(tuple(facts.contact_point), 0.1 if self.lift else 0.0,
                               float(osc.kp), float(osc.max_offset))
        cap = capacity_along(robot, facts.press_axis)
        extra = dict(facts.extra)
        extra["robot"] = robot
        return dataclasses.replace(facts, force_budget=round(cap.available_n, 3), extra=extra)

    def _robot(self, facts: SceneFacts) -> Mapping[str, Any]:
        robot = facts.extra.get("robot")
        return robot if robot is not None else self._with_robot(facts).extra["robot"]

    def _with_robot(self, facts: SceneFacts) -> SceneFacts:
        """The facts with the robot's numbers: their own, or (facts without the plant's
        numbers) the default OSC gains'."""
        if facts.extra.get("robot") is not None:
            return facts
        from forte_torch.control.config import OSCConfig

        return self.robot_facts(facts, OSCConfig())

    def required_force(self, facts: SceneFacts, plan: PhasePlan | None) -> dict[str, Any]:
        """The least force the task needs and its direction (a hold presses the band's lower
        edge along the press axis)."""
        lo = float(self.evaluation_band(facts)[0]) if self.evaluation_band(facts) else 0.0
        return {"mode": "press", "normal_n": lo, "up_n": 0.0, "how": f"hold {lo:g} N against the wall"}

    def feasibility(self, facts: SceneFacts, plan: PhasePlan | None = None) -> Feasibility:
        """The required force (:meth:`required_force`) against the robot's capacity along
        its direction at the contact pose (:func:`capacity_along`)."""
        req = self.required_force(facts, plan)
        n, up = float(req["normal_n"]), float(req["up_n"])
        press = [float(c) for c in facts.press_axis]
        if not (math.isfinite(n) and math.isfinite(up)):
            need, avail = math.inf, capacity_along(self._robot(facts), press)
        else:
            need = math.hypot(n, up)
            direction = [n * p + (up if k == 2 else 0.0) for k, p in enumerate(press)]
            avail = capacity_along(self._robot(facts), direction if need > 0 else press)
        ok = need <= avail.available_n
        details = {"normal_n": n, "up_n": up, "osc_n": avail.osc_n, "torque_n": avail.torque_n,
                   "how": req["how"]}
        if "floor_n" in req:  # the least normal force that moves the object at all (the band's floor)
            details["floor_n"] = float(req["floor_n"])
        if facts.object_mass is not None and facts.friction:
            details["paper_rule_n"] = facts.object_mass * GRAVITY / facts.friction
        msg = (f"{facts.task_family} ({req['mode']}): {req['how']}; needs {need:.2f} N, the robot "
               f"can exert {avail.available_n:.2f} N in that direction at the contact pose "
               f"(offset limit {avail.osc_n:.2f} N, torque limit {avail.torque_n:.2f} N): "
               + ("feasible" if ok else "infeasible"))
        return Feasibility(feasible=ok, required_N=need, budget_N=avail.available_n,
                           message=msg, mode=req["mode"], details=details)

    # ---- the plan
    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        lo, hi = facts.force_band if facts.force_band is not None else (3.0, 7.0)
        lo, hi = float(lo), float(min(hi, self.force_budget(facts)))
        face_v = (-0.6, -0.3)
        phases = [
            plan_phase("approach", [400.0, 400.0, 400.0], 0.0, 0.0, 0.0, [0.0, 1.0], "x", "-",
                       0.015, [0.0, 0.0, 0.0], {"kind": "initial"},
                       contact_set=set_dict(face_v)),
            plan_phase("push", [0.0, 1000.0, 1000.0], 0.0, 20.0, 0.0, [lo, hi], "x", "-", 0.0,
                       [0.012, 0.0, 0.0], {"kind": "proximity", "distance_m": 0.025, "target": "box"},
                       contact_set=set_dict(face_v)),
            plan_phase(self.hold_phase, [100.0, 1000.0, 1000.0], 1.0, 50.0, 50.0, [lo, hi], "x", "-",
                       0.0, [0.001, 0.0, 0.0], {"kind": "force_threshold", "target_N": round(lo, 6)},
                       contact_set=set_dict(face_v)),
        ]
        return plan_dict(self.name, [level, level, level], phases,
                         ["if the box tilts, push lower on the face", "keep pressing the wall"])

    # ---- metrics and evaluation
    def metrics(self, reading: StepReading, obs: Observation, geometry: FaceGeometry, face: Face,
                plan: PhasePlan, phase_index: int) -> TaskMetrics:
        base = super().metrics(reading, obs, geometry, face, plan, phase_index).monitor
        extra: dict[str, float] = {}
        height = gap = None
        box = obs.object_pos.get("box")
        if box is not None and geometry.center is not None:
            rise = float(box[2] - geometry.center[2])
            height = rise if self.lift else None
            extra["box_rise_m"] = rise
            q = obs.object_quat.get("box")
            if q is not None:
                extra["tilt_deg"] = tilt_deg(q)
            wall = obs.object_pos.get("wall")
            if wall is not None:
                gap = float(wall[0]) - WALL_HALF[0] - float(box[0]) - BOX_HALF
                extra["wall_gap_m"] = gap
        m = Metrics(step=base.step, ee_to_contact_m=base.ee_to_contact_m, force_n=base.force_n,
                    in_contact=base.in_contact, wall_gap_m=gap, height_m=height, clear=base.clear)
        return TaskMetrics(m, extra)

    def ground_truth_metrics(self, gt: Any, facts: SceneFacts) -> dict[str, float]:
        """Lift, tilt, wall gap and wall-normal force from the simulator (logged; see the
        class docstring)."""
        box = gt.object_pos["box"]
        start = facts.extra.get("box_start", (BOX_XY[0], BOX_XY[1], BOX_HALF))
        wall = gt.object_pos.get("wall")
        gap = (float(wall[0]) - WALL_HALF[0] - float(box[0]) - BOX_HALF) if wall is not None else math.nan
        f_wall = gt.contact_forces.get("box->wall")
        press = facts.press_axis
        wall_force = sum(float(a) * float(b) for a, b in zip(f_wall, press, strict=True)) if f_wall is not None else 0.0
        return {"lift_m": float(box[2]) - float(start[2]), "tilt_deg": tilt_deg(gt.object_quat["box"]),
                "wall_gap_m": gap, "wall_force_n": max(wall_force, 0.0)}

    def body_params(self, facts: SceneFacts, phase: Any, geometry: FaceGeometry, x_ee: Any, *,
                    friction: tuple[float, float] | None, control: Any, dtype: Any) -> Any:
        """The box for the object model where ``phase``'s contact set states a motion goal:
        its weight, the wall's and the hand's friction (declared, or ``friction``), the
        hand's height on the near face from the sensed poses, the rise still to go and the
        sensed tilt (:class:`~forte_torch.control.cost.BodyParams`)."""
        cs = phase.contact.contact_set
        if (cs is None or cs.motion is None or facts.object_mass is None or geometry.now_pos is None
                or geometry.center is None):
            return None
        from forte_torch.control.cost import BodyParams

        mu_w, mu_h = friction if friction is not None else (float(facts.friction or 0.0),
                                                            float(facts.extra.get("mu_hand", 1.0)))
        centre, start = geometry.now_pos, geometry.center
        rot = geometry.now_rot
        tilt = math.acos(max(-1.0, min(1.0, float(rot[2, 2])))) if rot is not None else 0.0
        lever = max(-1.0, min(1.0, (float(x_ee[2]) - float(centre[2])) / BOX_HALF))
        return BodyParams.create(
            up=(0.0, 0.0, 1.0), weight=facts.object_mass * GRAVITY, mu_wall=mu_w, mu_hand=mu_h,
            lever=lever, half_height=BOX_HALF, depth=2 * BOX_HALF,
            goal=float(cs.motion.lift_m) - (float(centre[2]) - float(start[2])),
            rise=float(centre[2]) - float(start[2]), goal_weight=control.motion_weight, tilt_now=tilt,
            tilt_max=math.radians(cs.motion.tilt_max_deg), tilt_weight=control.tilt_weight, dtype=dtype)

    def evaluation_force(self, task: Mapping[str, float], f_n: float) -> float | None:
        return float(task["wall_force_n"]) if "wall_force_n" in task else None

    def summary_fields(self, steps: list[Mapping[str, float]], facts: SceneFacts) -> dict[str, Any]:
        """``lift_m`` (the largest centre-of-mass rise [m]), ``final_lift_m``,
        ``max_tilt_deg``, ``max_wall_force_n`` and ``final_wall_gap_m`` over the episode."""
        if not steps:
            return {}
        finite = [s for s in steps if all(v == v for v in s.values())]
        if not finite:
            return {}
        return {"lift_m": round(max(s["lift_m"] for s in finite), 6),
                "final_lift_m": round(finite[-1]["lift_m"], 6),
                "max_tilt_deg": round(max(s["tilt_deg"] for s in finite), 4),
                "max_wall_force_n": round(max(s["wall_force_n"] for s in finite), 6),
                "final_wall_gap_m": round(finite[-1]["wall_gap_m"], 6)}

    def in_band(self, reading: StepReading, phase_index: int, band: tuple[float, float],
                min_force: float) -> bool:
        """The force-hold's in-band step: after the approach, the wall-normal force
        (ground truth, ``reading.eval_force``) inside the band and at least ``min_force``
        (wall contact)."""
        f = reading.eval_force if reading.eval_force is not None else reading.f_n
        return bool(phase_index > 0 and band[0] <= f <= band[1] and f >= min_force)


def tilt_deg(q: Any) -> float:
    """Angle [deg] between a body's z axis and world z from its quaternion (w, x, y, z), 0-180."""
    _, x, y, _ = (float(v) for v in q)
    n = math.sqrt(sum(float(v) ** 2 for v in q)) or 1.0
    cos_tilt = 1.0 - 2.0 * ((x / n) ** 2 + (y / n) ** 2)  # R[2, 2]
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
