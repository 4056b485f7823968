"""The spring-button family: press a spring-loaded cap to a target depth and hold the force.

Scenes:

``spring_button(k=200, damping=5, d_target=0.02, cap_mass=0.02)``
    A push button on the floor 0.55 m in front of the base. The cap (cylinder, radius
    0.04 m, half-height 0.02 m) rides a slide joint along +z with range [-0.06, 0] m and
    stiffness ``k``. Its top is 0.12 m above the floor at rest. The cap's mass is explicit
    (``cap_mass``; the visual stem is massless) and the spring is preloaded by its weight
    (``springref = m g / k``), so the cap rests at q = 0 for every k and pressing it by d
    takes exactly k·d.
``tilted_spring(k=200, tilt_deg=20, damping=5, d_target=0.02, cap_mass=0.02)``
    The same button with its axis tilted by ``tilt_deg`` about the world y axis (positive
    tilts the axis towards +x). In the world-aligned task frame the stiffness is
    k n nᵀ, a coupled (non-diagonal) matrix: the anisotropic case.

Parameter bounds: ``cap_mass`` in [0.001, 1] kg (a 1 g cap at the lightest: MuJoCo refuses
a body lighter than 1e-15 kg, and a lighter cap only lowers the stable k below), ``damping``
in [0, 1000] N*s/m, ``d_target`` in (0, 0.06) m, and ``k`` bounded twice: by the plan schema
(the band top 1.3 k d* stays within 100 N) and by itself, ``k <= max_stable_k(cap_mass,
damping)`` (20000 N/m with the defaults), the stiffest spring the plant simulates stably at
its 0.002 s timestep (see :func:`max_stable_k` for the measurement). With the plant, a k
whose band floor ``max(0.5, 0.7 k d*)`` lies beyond the push the arm can make along the
press axis at the pressing pose (:func:`press_capacity`: 35.4 N upright with the default
OSC, so k <= 2526 N/m at d* = 2 cm; 14.2, 11.2 and 8.9 N on the tilted cap at 20, 30 and
45 degrees) is refused before the run (:class:`~forte_torch.exceptions.SceneRefusal`).

Evaluation (the paper's): the task band is [0.7 F*, 1.3 F*] with F* = k d*; a step is in
band in a phase after the first, in contact, with F_n in the band and F_n >= 0.25 N.

Validator rules: press phases (every phase after the first) get a force-threshold trigger
(any other is replaced by 0.5 N); the band is clipped to ``[max(0.5, 0.7F*),
max(lo + 0.5, 1.3F*)]``; the action prior pushes along the press axis; rho, gamma and
lambda_E get floors. Beyond the paper (rule set ``full``, the default), the contact-target
contract: goals past the surface, tracking-weight floors, and an action prior along the
press axis (see :class:`~forte_torch.planning.ValidatorConfig`); ``paper`` leaves it out.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from forte_torch.exceptions import SceneError, SceneRefusal
from forte_torch.planning.schema import MAX_FORCE_N, PhasePlan
from forte_torch.planning.validators import (
    Feasibility,
    PlanEditor,
    ValidationResult,
    ValidatorConfig,
    clip_band,
    common_rules,
    face_for,
    round6,
)
from forte_torch.sim.config import PlantConfig
from forte_torch.sim.scenes import (
    GRAVITY,
    HAND_BODIES,
    HOME_QPOS,
    NOMINAL_FORCE_BUDGET,
    ParamRange,
    Region,
    RegionAxis,
    SceneSpec,
    floor_xml,
    fmt,
    merge_robot_xml,
    resolve_params,
)
from forte_torch.tasks.base import TaskFamily, plan_dict, plan_phase
from forte_torch.types import SceneFacts, StiffnessLevel

__all__ = [
    "BUTTON_BASE",
    "BUTTON_TRAVEL",
    "CAP_TOP_HEIGHT",
    "SpringFamily",
    "SpringValidator",
    "max_stable_k",
    "spring_band",
]

FAMILY = "spring"

#: World position [m] of the spring button's base (on the floor).
BUTTON_BASE: tuple[float, float, float] = (0.55, 0.0, 0.0)
#: Height [m] of the cap top above the button base, at rest.
CAP_TOP_HEIGHT = 0.12
CAP_RADIUS = 0.04
#: How far past the cap's rim [m] the EE site still counts as over the cap (the fingertips'
#: pads are about 1 cm wide).
ON_FACE_TOL_M = 0.005
CAP_HALF_HEIGHT = 0.02
BUTTON_TRAVEL = 0.06
#: Lightest cap [kg] a scene accepts (1 g).
CAP_MASS_MIN = 1e-3
#: Most damping [N*s/m] of the button's slide a scene accepts.
DAMPING_MAX = 1e3
#: Share of the measured stability limit that ``k`` may use (see :func:`max_stable_k`).
STABLE_K_MARGIN = 0.8


def max_stable_k(cap_mass: float, damping: float, timestep: float = PlantConfig.timestep) -> float:
    """The stiffest button spring [N/m] a scene accepts for this cap and damping:
    ``0.8 (4 m + 2 c dt) / dt^2`` (20000 N/m for the defaults m = 0.02 kg, c = 5 N*s/m at
    the plant's dt = 0.002 s).

    Why: the plant's integrator (``implicitfast``) treats the slide's damping implicitly
    but its spring explicitly, so the free cap is the semi-implicit Euler oscillator
    ``v+ = (v - dt k/m x) / (1 + dt c/m), x+ = x + dt v+``, which is stable only while
    ``k dt^2 < 4 m + 2 c dt``. Measured, not only derived: 80-step episodes (scripted plan,
    F* = 5 N; and a forced 2 mm press) at (m [kg], c [N*s/m]) = (0.001, 5), (0.02, 0),
    (0.02, 5), (0.02, 50), (0.02, 500), (0.2, 5), (1, 0) all ran clean at 0.95 x that limit
    and all ended in a PlantError (|qacc| > 1e6, within 2-12 control steps, most before any
    contact) at 1.05 x; ``k = 1e6`` at the defaults blows up at physics step 11. The bound
    keeps 20 % below the limit. A plant run at a coarser ``plant.timestep`` than the default
    lowers the limit as 1 / dt^2; the scene check assumes the default.
    """
    return STABLE_K_MARGIN * (4.0 * cap_mass + 2.0 * damping * timestep) / timestep**2


def press_capacity(top: tuple[float, float, float], axis: tuple[float, float, float], depth: float,
                   kp: float, max_offset: float) -> float:
    """The force [N] the arm can push along the press ``axis`` at the pressing pose, rounded
    to 0.01 N.

    The pose: the EE site ``depth`` (d*) past the cap's top ``top`` along ``axis``, with the
    scenes' start orientation, by IK on the robot model alone (no button). The capacity is
    :func:`forte_torch.sim.reach.force_capacity`'s: the least of the push the action box
    allows (``max_offset / max_i |(K_c^-1 n)_i|``, the limit: the OSC's K_c couples the
    axes, so a straight push saturates one axis of the offset first) and the motors'
    torques. Measured against the loop: at k = 3000 (band [42, 78] N) the straight push
    tops out at about 39 N, and this gives 35.37 N; the tilted cap at 45 degrees gives
    8.95 N against k = 800's 11.2 N floor.
    """
    return press_capacity_parts(top, axis, depth, kp, max_offset)[0]


@functools.lru_cache(maxsize=64)
def press_capacity_parts(top: tuple[float, float, float], axis: tuple[float, float, float],
                         depth: float, kp: float, max_offset: float) -> tuple[float, float, float]:
    """:func:`press_capacity` and its two limits, each rounded to 0.01 N: ``(available,
    the OSC's action box, the motors' torques)``; the first is the least of the other two."""
    import numpy as np

    from forte_torch.sim.reach import capacity_data, force_capacity, site_rotation, solve_ik
    from forte_torch.tasks._box import _robot_model

    m = _robot_model()
    rot = site_rotation(m, HOME_QPOS, "ee_site")
    target = np.asarray(top, dtype=np.float64) + depth * np.asarray(axis, dtype=np.float64)
    q, _ = solve_ik(m, "ee_site", target, rot, np.asarray(HOME_QPOS, dtype=np.float64))
    cap = force_capacity(capacity_data(m, q, "ee_site", kp=kp), axis, max_offset=max_offset)
    return (round(float(cap.available_n), 2), round(float(cap.osc_n), 2), round(float(cap.torque_n), 2))


# --------------------------------------------------------------------------- scenes


#: The one range of each spring-scene parameter (:func:`~forte_torch.sim.scenes.check_params`);
#: how they fit together (the band within the plan schema's bound, a k the plant integrates
#: stably, the cap's weight within the travel) is :func:`_spring_params`'.
SPRING_RANGES: dict[str, ParamRange] = {
    "k": ParamRange(0.0, None, lo_open=True, unit="N/m"),
    "damping": ParamRange(0.0, DAMPING_MAX, unit="N*s/m"),
    "d_target": ParamRange(0.0, BUTTON_TRAVEL, lo_open=True, hi_open=True, unit="m",
                           note="the button travels 0.06 m"),
    "cap_mass": ParamRange(CAP_MASS_MIN, 1.0, unit="kg", note="1 g to 1 kg"),
    "tilt_deg": ParamRange(-80.0, 80.0, unit="deg"),
}


def _spring_params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """How a spring scene's parameters fit together (each one's own range is
    :data:`SPRING_RANGES`, checked before this)."""
    p = resolve_params(name, defaults, params)
    # the task band [0.7 F*, 1.3 F*] must fit the plan schema's force bound
    hi_frac = ValidatorConfig().band_hi_frac
    top = hi_frac * p["k"] * p["d_target"]
    if top > MAX_FORCE_N:
        k_max = MAX_FORCE_N / (hi_frac * p["d_target"])
        raise SceneRefusal(
            f"k={p['k']:g} N/m at d_target={p['d_target']:g} m asks for F* = "
            f"{p['k'] * p['d_target']:.4g} N, whose band top {top:.4g} N exceeds the plan "
            f"schema's {MAX_FORCE_N:g} N force bound; use k <= {math.floor(k_max)} N/m (or a "
            "smaller d_target)", required_n=float(top), available_n=float(MAX_FORCE_N),
            limit="the plan schema's force bound")
    k_top = max_stable_k(p["cap_mass"], p["damping"])
    if p["k"] > k_top:
        raise SceneError(
            f"k={p['k']:g} N/m is stiffer than the plant simulates stably with cap_mass="
            f"{p['cap_mass']:g} kg and damping={p['damping']:g} N*s/m at its "
            f"{PlantConfig.timestep:g} s timestep; use k <= {math.floor(k_top)} N/m "
            "(0.8 (4 m + 2 c dt) / dt^2: a heavier cap or more damping raises it)"
        )
    # the gravity preload must stay inside the travel: springref = m g / k
    if p["cap_mass"] * GRAVITY / p["k"] > BUTTON_TRAVEL:
        raise SceneError(
            f"k={p['k']:g} N/m is too soft for cap_mass={p['cap_mass']:g} kg: the cap's weight "
            f"alone would need more than the {BUTTON_TRAVEL} m travel; use k > "
            f"{p['cap_mass'] * GRAVITY / BUTTON_TRAVEL:.3g} N/m"
        )
    return p


def _tilt_axis(tilt_deg: float) -> tuple[float, float, float]:
    """Unit button axis (world) after tilting +z by ``tilt_deg`` about world y."""
    t = math.radians(tilt_deg)
    return (math.sin(t), 0.0, math.cos(t))


def _spring_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    tilt = p.get("tilt_deg", 0.0)
    ax = _tilt_axis(tilt)
    top = tuple(b + CAP_TOP_HEIGHT * a for b, a in zip(BUTTON_BASE, ax, strict=True))
    press = tuple(-a + 0.0 for a in ax)  # + 0.0 turns -0.0 into 0.0
    if tilt == 0.0:
        geometry = "It stands upright and travels straight down, up to 6 cm."
    else:
        geometry = (
            f"Its axis is tilted {abs(tilt):g} degrees from vertical, towards "
            f"{'+x (away from the robot)' if tilt > 0 else '-x (towards the robot)'}; the cap "
            "travels along that axis, up to 6 cm."
        )
    desc = (
        "A spring-loaded push button with a cylindrical cap (radius 4 cm) stands on the floor "
        f"{BUTTON_BASE[0]:.2f} m in front of the robot base. The cap top is "
        f"{CAP_TOP_HEIGHT:.2f} m from the button base at rest. {geometry} The task is to press "
        f"the cap {p['d_target'] * 100:g} cm deep along its axis with the open gripper's "
        "fingertips and hold it there."
    )
    return SceneFacts(
        scene=name,
        task_family=FAMILY,
        objects=("button",),
        press_axis=press,  # type: ignore[arg-type]
        contact_point=top,  # type: ignore[arg-type]
        declared_stiffness=p["k"],
        target_depth=p["d_target"],
        force_budget=NOMINAL_FORCE_BUDGET,
        description=desc,
        extra={"cap_mass": p["cap_mass"], "damping": p["damping"], "tilt_deg": tilt,
               # the tilted cap's top face carries a contact set (its half-extents: radius,
               # radius, half-height); the upright button keeps its point target and facts
               **({"half_extents": {"button": (CAP_RADIUS, CAP_RADIUS, CAP_HALF_HEIGHT)}}
                  if tilt != 0.0 else {})},
    )


def _cap_priority(p: dict[str, Any]) -> str:
    """The upright cap's contact uses its own softness (``priority``), not an average with
    the fingers' solref 0.02: the mixed contact is a ~19 kN/m spring in series with the
    cap's, and the hand read 1495 N/m at rest on a 1600 N/m cap (the estimate ended 13 %
    low there). The tilted cap keeps the mixed contact: a finger's corner meets it, and with
    the stiffer contact the corner slips (Table III's tilted set arm went 10/10 -> 6/10)."""
    return ' priority="1"' if float(p.get("tilt_deg", 0.0)) == 0.0 else ""


def _button_xml(p: dict[str, Any]) -> str:
    tilt = math.radians(p.get("tilt_deg", 0.0))
    quat = (math.cos(tilt / 2), 0.0, math.sin(tilt / 2), 0.0)  # about world y
    m, k = p["cap_mass"], p["k"]
    axis = _tilt_axis(p.get("tilt_deg", 0.0))
    # preload so the cap rests at q = 0: gravity along the axis is -g * axis_z
    springref = m * GRAVITY * axis[2] / k
    cap_z = CAP_TOP_HEIGHT - CAP_HALF_HEIGHT
    # cylinder inertia about its centre
    r, h = CAP_RADIUS, 2 * CAP_HALF_HEIGHT
    ixx = m * (3 * r * r + h * h) / 12
    izz = m * r * r / 2
    return (
        f'<body name="button_base" pos="{fmt(*BUTTON_BASE)}" quat="{fmt(*quat)}">'
        '<geom name="button_housing" type="cylinder" size="0.06 0.0075" pos="0 0 0.0075" '
        'rgba="0.25 0.25 0.28 1" contype="0" conaffinity="0" mass="0"/>'
        '<geom name="button_stem" type="cylinder" size="0.012 0.045" pos="0 0 0.05" '
        'rgba="0.6 0.6 0.6 1" contype="0" conaffinity="0" mass="0"/>'
        f'<body name="button" pos="0 0 {cap_z:.9g}">'
        f'<inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{fmt(ixx, ixx, izz)}"/>'
        f'<joint name="button_slide" type="slide" axis="0 0 1" range="{-BUTTON_TRAVEL:g} 0" '
        f'limited="true" stiffness="{k:.9g}" springref="{springref:.9g}" damping="{p["damping"]:.9g}"/>'
        f'<geom name="button_cap" type="cylinder" size="{CAP_RADIUS:g} {CAP_HALF_HEIGHT:g}" '
        'rgba="0.85 0.15 0.12 1" contype="0" conaffinity="1" mass="0" friction="1 0.005 0.0001" solref="0.004 1"'
        f'{_cap_priority(p)}/>'
        '<site name="button_top" pos="0 0 0.02" size="0.004" rgba="1 1 1 1"/>'
        "</body></body>"
    )


def _spring_xml(name: str, p: dict[str, Any]) -> str:
    return merge_robot_xml(name, floor_xml() + _button_xml(p))


#: The regions the spring scenes claim to serve (issue 34): the upright button over k from
#: 20 to 5000 N/m and d* from 1 to 3 cm; the tilted one over k from 50 to 1200 N/m and a tilt
#: from 0 to 40 degrees at the default d* (2 cm).
SPRING_REGION = Region({"k": RegionAxis(20.0, 5000.0, log=True, unit="N/m"),
                        "d_target": RegionAxis(0.01, 0.03, unit="m")},
                       note="k 20-5000 N/m (log-uniform), d* 1-3 cm")
TILTED_REGION = Region({"k": RegionAxis(50.0, 1200.0, log=True, unit="N/m"),
                        "tilt_deg": RegionAxis(0.0, 40.0, unit="deg")},
                       note="k 50-1200 N/m (log-uniform), tilt 0-40 deg")


def _spring_spec(*, region: Region, **extra_defaults: float) -> SceneSpec:
    """A spring-button scene; the tilted button only adds ``tilt_deg``."""
    return SceneSpec(
        defaults={"k": 200.0, **extra_defaults, "damping": 5.0, "d_target": 0.02,
                  "cap_mass": 0.02},
        validate=_spring_params, facts=_spring_facts, xml=_spring_xml, region=region,
        ranges={k: r for k, r in SPRING_RANGES.items() if k != "tilt_deg" or extra_defaults},
        object_bodies={"button": "button"},
        contact_groups={"hand": HAND_BODIES, "button": ("button",)},
        contact_pairs=(("hand", "button"),),
    )


# --------------------------------------------------------------------------- validator


def spring_band(target_force: float, cfg: ValidatorConfig | None = None) -> tuple[float, float]:
    """The spring band rule: [max(0.5, 0.7F*), max(lo + 0.5, 1.3F*)] [N]."""
    cfg = cfg or ValidatorConfig()
    lo = max(cfg.band_floor_N, cfg.band_lo_frac * target_force)
    hi = max(lo + cfg.min_band_width_N, cfg.band_hi_frac * target_force)
    return round6(lo), round6(hi)


@dataclass(frozen=True, kw_only=True)
class SpringValidator:
    """Validator of the spring-button family."""

    config: ValidatorConfig = field(default_factory=ValidatorConfig)
    family: str = FAMILY

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        cfg = self.config
        ed = PlanEditor(plan)
        common_rules(ed, facts)
        band = None
        if facts.target_force is not None:
            band = spring_band(facts.target_force, cfg)
            why = f"F* = k d* = {facts.target_force:g} N from the declared stiffness"
        elif facts.force_band is not None:
            band = (round6(facts.force_band[0]), round6(facts.force_band[1]))
            why = "the scene's declared band"
        for i, ph in enumerate(ed.data["phases"]):
            if i == 0:
                continue
            # Every phase after the first is a press phase in this family.
            trig = ph["trigger"]
            hi_ok = band[1] if band is not None else facts.force_budget
            if trig["kind"] != "force_threshold":
                extra = ""
                if trig["kind"] == "proximity" and trig["target"] not in facts.objects:
                    extra = f"; {trig['target']!r} is not in the scene"
                ed.set(f"phases.{i}.trigger",
                       {"kind": "force_threshold", "target_N": cfg.press_trigger_N},
                       f"press phases start on a force threshold, not {trig['kind']}{extra}")
            elif not cfg.press_trigger_N <= trig["target_N"] <= hi_ok:
                ed.set(f"phases.{i}.trigger.target_N", cfg.press_trigger_N,
                       f"threshold {trig['target_N']:g} N outside [{cfg.press_trigger_N:g}, "
                       f"{hi_ok:g}] N")
            if band is not None:
                clip_band(ed, i, band[0], band[1], why)
            _press_numbers(ed, i, facts, cfg)
        if cfg.contact_target:
            for i in range(len(ed.data["phases"])):
                _contact_target(ed, i, facts, cfg, band)
        return ed.result()


def _press_numbers(ed: PlanEditor, i: int, facts: SceneFacts, cfg: ValidatorConfig) -> None:
    ph = ed.data["phases"][i]
    prior = list(ph["action_prior"])
    along = sum(p * a for p, a in zip(prior, facts.press_axis, strict=True))
    if along < cfg.press_prior_m - 1e-6:
        # Add the missing push along the press axis; clip each component to the bound.
        add = cfg.press_prior_m - along
        new = [round6(max(-0.05, min(0.05, p + add * a))) for p, a in zip(prior, facts.press_axis, strict=True)]
        ed.set(f"phases.{i}.action_prior", new,
               f"press phases push along the press axis by >= {cfg.press_prior_m:g} m/step")
    for name, floor in (("rho", cfg.rho_floor), ("gamma", cfg.gamma_floor),
                        ("lambda_E", cfg.lambda_E_floor)):
        if ph[name] < floor:
            ed.set(f"phases.{i}.{name}", floor, f"press phases need {name} >= {floor:g}")


def _contact_target(ed: PlanEditor, i: int, facts: SceneFacts, cfg: ValidatorConfig,
                    band: tuple[float, float] | None) -> None:
    """The contact-target contract of the spring family (see ``ValidatorConfig``)."""
    phases = ed.data["phases"]
    ph = phases[i]
    nxt = phases[i + 1]["trigger"] if i + 1 < len(phases) else None
    if i == 0 and nxt is not None and nxt["kind"] == "force_threshold":
        # The approach (the one phase without the task band in this family) is followed by
        # a press phase that starts at F >= T: its force bound must let F reach T.
        lo, hi = ph["force_band"]
        need_hi = max(2.0 * nxt["target_N"], band[1] if band is not None else 0.0)
        if hi < 1.5 * nxt["target_N"]:
            ed.set(f"phases.{i}.force_band", [round6(min(lo, need_hi)), round6(need_hi)],
                   f"the next phase starts at F >= {nxt['target_N']:g} N, which F_max = {hi:g} N "
                   "forbids")
        for name in ("lambda_E", "rho"):
            if ph[name] > 0:
                ed.set(f"phases.{i}.{name}", 0.0,
                       f"the approach ends at the first contact force: {name} there only stops "
                       "it short of the trigger (the press phases regulate the force)")
        if ph["gamma"] > 0:
            ed.set(f"phases.{i}.gamma", 0.0,
                   "the approach ends at the first contact force: gamma there drives the hand "
                   "into the cap for a force the press phases regulate (it slides off a "
                   "tilted cap)")
    n = facts.press_axis
    c = ph["contact"]
    # goal = contact point - standoff n + vertical_offset e_z: its depth past the surface
    depth = -c["standoff_m"] + c["vertical_offset_m"] * n[2]
    need = facts.target_depth if facts.target_depth is not None else 0.01
    if depth < 0.5 * need - 1e-9 and abs(n[2]) > 0.2:
        # The schema keeps standoff >= 0, so the depth is set by the vertical offset.
        why = (f"goal {depth * 100:.1f} cm past the surface never trips a force-threshold "
               f"trigger; aim at the target depth {need * 100:g} cm")
        ed.set(f"phases.{i}.contact.standoff_m", 0.0, why)
        ed.set(f"phases.{i}.contact.vertical_offset_m", round6(max(-0.2, min(0.2, need / n[2]))), why)
    q = list(ph["Q"])
    floors = [cfg.q_lateral_floor if abs(a) < 0.5 else cfg.q_floor for a in n]
    if any(v < f for v, f in zip(q, floors, strict=True)):
        ed.set(f"phases.{i}.Q", [round6(max(v, f)) for v, f in zip(q, floors, strict=True)],
               f"tracking weights >= {cfg.q_floor:g} along the press and >= "
               f"{cfg.q_lateral_floor:g} across it keep the end effector on the contact target")
    prior = list(ph["action_prior"])
    along = sum(p * a for p, a in zip(prior, n, strict=True))
    new = [round6(max(along, 0.0) * a) for a in n]
    if any(abs(p - q_) > 1e-6 for p, q_ in zip(prior, new, strict=True)):
        ed.set(f"phases.{i}.action_prior", new,
               "the action prior moves along the press axis only, towards the surface")




# --------------------------------------------------------------------------- family


class SpringFamily(TaskFamily):
    """Press the spring button to the target depth and hold the force (Table I)."""

    name = FAMILY
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "spring_button": _spring_spec(region=SPRING_REGION),
        "tilted_spring": _spring_spec(region=TILTED_REGION, tilt_deg=20.0)}
    task_prompt = (
        "Press the spring-loaded button straight down with the open hand and hold a steady "
        "force for 20 consecutive control steps."
    )

    #: On the tilted cap's contact set the prior is a push (the offset that presses along
    #: the cap's axis); without a set (the upright button) nothing changes.
    push_prior = True

    def face_radius(self, facts: SceneFacts) -> float | None:
        """The upright cap's radius and :data:`ON_FACE_TOL_M`: past it the site is beside
        the cap (a reading there is the cap's rim under a finger, or the floor). A tilted
        cap is not judged (None): a finger's corner meets it, not the site, so the site's
        offset from the cap's axis does not say whether the hand is on the cap."""
        if float((facts.extra or {}).get("tilt_deg", 0.0)) != 0.0:
            return None
        return CAP_RADIUS + ON_FACE_TOL_M

    def validator(self, config: ValidatorConfig) -> SpringValidator:
        return SpringValidator(config=config)

    def robot_facts(self, facts: SceneFacts, osc: Any) -> SceneFacts:
        """The facts with the push the arm can make along the press axis at the pressing
        pose under ``osc``'s gains (:func:`press_capacity_parts`), as ``extra["robot"]``
        (``press_n``, ``osc_n``, ``torque_n``); the force budget the prompt shows stays the
        nominal one. Without a target depth, the facts as declared."""
        if facts.target_force is None or not facts.target_depth:
            return facts
        cap, osc_n, torque_n = press_capacity_parts(
            tuple(facts.contact_point), tuple(facts.press_axis), float(facts.target_depth),
            float(osc.kp), float(osc.max_offset))
        extra = dict(facts.extra)
        extra["robot"] = {"press_n": cap, "osc_n": osc_n, "torque_n": torque_n}
        return dataclasses.replace(facts, extra=extra)

    def feasibility(self, facts: SceneFacts, plan: PhasePlan | None = None) -> Feasibility:
        """The band's floor against the push the arm can make along the press axis at the
        pressing pose (the least of the OSC's action box and the motors' torques: the facts'
        ``extra["robot"]`` from :meth:`robot_facts`, else the default gains'), the same judge
        :meth:`check_plant` refuses a point by; without a target depth, the base rule (the
        band's floor against the force budget)."""
        if facts.target_force is None or not facts.target_depth:
            return super().feasibility(facts, plan)
        robot = facts.extra.get("robot")
        if not isinstance(robot, Mapping) or "press_n" not in robot:
            from forte_torch.control.config import OSCConfig

            robot = self.robot_facts(facts, OSCConfig()).extra["robot"]
        lo = spring_band(facts.target_force)[0]
        cap, osc_n, torque_n = float(robot["press_n"]), float(robot["osc_n"]), float(robot["torque_n"])
        ok = lo <= cap
        msg = (f"{facts.task_family} needs at least {lo:.2f} N (the band's floor, 0.7 k d*) along the "
               f"press axis; the arm can push {cap:.2f} N there (action box {osc_n:.2f} N, joint "
               f"torques {torque_n:.2f} N): " + ("feasible" if ok else "infeasible"))
        return Feasibility(feasible=ok, required_N=lo, budget_N=cap, message=msg, mode="press",
                           details={"normal_n": lo, "osc_n": osc_n, "torque_n": torque_n})

    def check_plant(self, facts: SceneFacts, plant: Any) -> None:
        """Refuse a k the plant cannot serve (:class:`~forte_torch.exceptions.SceneRefusal`).

        * The band's floor against the push the arm can make (:func:`press_capacity`): a k
          whose ``max(0.5, 0.7 k d*)`` lies beyond it cannot be held in band by any plan.
        * k within :func:`max_stable_k` at the plant's own timestep (the scene check
          assumes the default 0.002 s; the limit falls as 1 / dt^2).
        """
        k, dt = facts.declared_stiffness, float(plant.timestep)
        if facts.target_force is not None and facts.target_depth:
            lo = spring_band(facts.target_force)[0]
            cap, osc_n, torque_n = press_capacity_parts(
                tuple(facts.contact_point), tuple(facts.press_axis), float(facts.target_depth),
                float(plant.osc.kp), float(plant.osc.max_offset))
            if lo > cap:
                limit = ("the OSC's action box (plant.osc.max_offset)" if osc_n < torque_n
                         else "the arm's joint torques at the pressing pose")
                k_top = cap / (ValidatorConfig().band_lo_frac * float(facts.target_depth))
                raise SceneRefusal(
                    f"k={k:g} N/m puts the band's floor at {lo:g} N (0.7 k d*), beyond the {cap:g} N the "
                    f"arm can push along the press axis at the pressing pose (the OSC's action box, "
                    f"plant.osc.max_offset={plant.osc.max_offset:g} m with kp={plant.osc.kp:g}); use "
                    f"k <= {math.floor(k_top)} N/m, a smaller d_target or a larger max_offset",
                    required_n=float(lo), available_n=float(cap), limit=limit)
        if k is None or dt == PlantConfig.timestep:
            return
        m, c = float(facts.extra["cap_mass"]), float(facts.extra["damping"])
        k_top = max_stable_k(m, c, dt)
        if k > k_top:
            raise SceneRefusal(
                f"k={k:g} N/m is stiffer than the plant simulates stably with cap_mass={m:g} kg "
                f"and damping={c:g} N*s/m at plant.timestep={dt:g} s; use k <= {math.floor(k_top)} "
                "N/m or a smaller timestep (0.8 (4 m + 2 c dt) / dt^2)",
                limit="the simulation's stability at this timestep")

    def plans_contact_set(self, facts: SceneFacts) -> bool:
        """The tilted cap: a set on its top face keeps the hand on the cap."""
        return "half_extents" in facts.extra

    def evaluation_band(self, facts: SceneFacts) -> tuple[float, float] | None:
        """[0.7 F*, 1.3 F*] with F* = k d* (the paper's spring band); the declared band or
        None when the scene declares no F*."""
        if facts.target_force is not None:
            return spring_band(facts.target_force)
        return super().evaluation_band(facts)

    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        # The press phases start on a force threshold, so the approach must reach contact:
        # it aims at the target depth below the cap (the prompt states d*), not at a standoff.
        axis, sign = face_for(facts.press_axis)
        push = [round(0.005 * c, 6) for c in facts.press_axis]
        depth = -round(float(facts.target_depth or 0.02), 6)
        cap_set = ({"body": "button", "range_u": [-0.3, 0.3], "range_v": [-0.3, 0.3],
                    "cone_deg": 15.0, "mode": "press"} if self.plans_contact_set(facts) else None)
        phases = [
            plan_phase("approach", [400.0, 400.0, 200.0], 0.0, 0.0, 0.0, [0.0, 1.0], axis, sign,
                       0.0, [round(0.01 * c, 6) for c in facts.press_axis], {"kind": "initial"},
                       offset=depth),
            plan_phase("press", [400.0, 400.0, 50.0], 1.0, 20.0, 20.0, [2.0, 6.0], axis, sign,
                       0.0, push, {"kind": "force_threshold", "target_N": 0.5}, offset=depth,
                       contact_set=cap_set),
            plan_phase("hold", [400.0, 400.0, 50.0], 1.0, 50.0, 50.0, [2.0, 6.0], axis, sign,
                       0.0, [0.0, 0.0, 0.0], {"kind": "force_threshold", "target_N": 1.0},
                       offset=depth, contact_set=cap_set),
        ]
        return plan_dict(FAMILY, [StiffnessLevel.HIGH, StiffnessLevel.HIGH, level], phases,
                         ["if contact is lost, descend slowly", "if force is too high, back off"])
