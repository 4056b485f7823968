"""What the two box-and-wall families share: the 16 cm box, the wall, their contact pair, the
box-wall validator, the scripted template and the box metrics (lift, wall gap, tilt).

The box-wall friction is set explicitly to ``mu`` through an MJCF ``<pair>`` (and the
default pair is excluded), instead of MuJoCo's max-of-geoms rule that gave the authors
μ = 1.0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from forte_torch.planning.monitor import Metrics
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import (
    Feasibility,
    InfeasibleTaskError,
    PlanEditor,
    ValidationResult,
    ValidatorConfig,
    common_rules,
    face_for,
    round6,
)
from forte_torch.sim.scenes import (
    HAND_BODIES,
    NOMINAL_FORCE_BUDGET,
    SceneSpec,
    band_param,
    floor_xml,
    fmt,
    merge_robot_xml,
    num_param,
    resolve_params,
)
from forte_torch.tasks.base import StepReading, TaskFamily, TaskMetrics, plan_dict, plan_phase
from forte_torch.types import SceneFacts, StiffnessLevel

if TYPE_CHECKING:
    from forte_torch.sim.plant import Observation
    from forte_torch.tasks.geometry import Face, FaceGeometry

__all__ = ["BOX_HALF", "BOX_XY", "WALL_HALF", "BoxWallFamily", "BoxWallValidator", "box_wall_facts",
           "box_wall_spec"]

#: Half edge [m] of the 16 cm box.
BOX_HALF = 0.08
#: Box centre (x, y) [m] in the box scenes; the wall lies beyond its +y face.
BOX_XY: tuple[float, float] = (0.5, -0.1)
WALL_HALF: tuple[float, float, float] = (0.45, 0.02, 0.5)

OBJECT_BODIES = {"box": "box", "wall": "wall"}
CONTACT_GROUPS = {"hand": HAND_BODIES, "box": ("box",), "wall": ("wall",)}
CONTACT_PAIRS = (("hand", "box"), ("box", "wall"))


def box_params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    p = resolve_params(name, defaults, params)
    p["box_mass"] = num_param("box_mass", p["box_mass"], lo=0.0, hi=20.0, what=" [kg]")
    p["mu"] = num_param("mu", p["mu"], lo=0.0, hi=5.0, what=" (friction coefficient)")
    p["gap"] = num_param("gap", p["gap"], lo=0.0, lo_open=False, hi=0.4, what=" [m]")
    if "k_eff" in p:
        p["k_eff"] = num_param("k_eff", p["k_eff"], lo=0.0, what=" [N/m]")
    if "force_band" in p:
        p["force_band"] = band_param("force_band", p["force_band"])
    return p



def box_face_point() -> tuple[float, float, float]:
    return (BOX_XY[0], BOX_XY[1] - BOX_HALF, BOX_HALF)


def box_xml(p: dict[str, Any]) -> str:
    m = p["box_mass"]
    i = m * (2 * BOX_HALF) ** 2 / 6
    return (
        f'<body name="box" pos="{fmt(BOX_XY[0], BOX_XY[1], BOX_HALF)}">'
        '<freejoint name="box_free"/>'
        f'<inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{fmt(i, i, i)}"/>'
        f'<geom name="box_geom" type="box" size="{fmt(BOX_HALF, BOX_HALF, BOX_HALF)}" mass="0" '
        'rgba="0.8 0.6 0.3 1" contype="2" conaffinity="3" friction="0.5 0.005 0.0001"/>'
        "</body>"
    )


def wall_y(p: dict[str, Any]) -> float:
    """Centre y [m] of the wall plate at rest."""
    return BOX_XY[1] + BOX_HALF + p["gap"] + WALL_HALF[1]


def wall_xml(p: dict[str, Any], *, compliant: bool) -> str:
    y = wall_y(p)
    size = fmt(*WALL_HALF)
    z = WALL_HALF[2] + 0.001  # 1 mm off the floor: no floor contact under the plate
    if not compliant:
        return (
            f'<body name="wall" pos="{fmt(BOX_XY[0], y, z)}">'
            f'<geom name="wall_geom" type="box" size="{size}" rgba="0.55 0.6 0.7 1" '
            'contype="0" conaffinity="3" friction="0.5 0.005 0.0001"/></body>'
        )
    back_y = y + WALL_HALF[1] + 0.06
    return (
        f'<body name="wall_back" pos="{fmt(BOX_XY[0], back_y, z)}">'
        f'<geom name="wall_back_geom" type="box" size="{size}" rgba="0.5 0.5 0.55 1" '
        'contype="0" conaffinity="0"/></body>'
        f'<body name="wall" pos="{fmt(BOX_XY[0], y, z)}">'
        '<inertial pos="0 0 0" mass="0.5" diaginertia="0.05 0.05 0.05"/>'
        f'<joint name="wall_slide" type="slide" axis="0 1 0" range="0 0.05" limited="true" '
        f'stiffness="{p["k_eff"]:.9g}" damping="{2.0 * math.sqrt(p["k_eff"] * 0.5):.9g}"/>'
        f'<geom name="wall_geom" type="box" size="{size}" mass="0" rgba="0.35 0.7 0.45 1" '
        'contype="0" conaffinity="3" friction="0.5 0.005 0.0001"/></body>'
    )


def box_wall_contact_xml(p: dict[str, Any]) -> str:
    mu = p["mu"]
    return (
        '<contact><exclude body1="box" body2="wall"/>'
        f'<pair name="box_wall" geom1="box_geom" geom2="wall_geom" condim="3" '
        f'friction="{fmt(mu, mu, 0.005, 0.0001, 0.0001)}"/></contact>'
    )



def box_wall_facts(name: str, p: dict[str, Any], *, family: str, description: str,
                   **declared: Any) -> SceneFacts:
    """The facts every box-and-wall scene shares (the box's wall-side face is pressed along
    +y), plus what a scene declares besides (``declared_stiffness``, ``force_band``)."""
    return SceneFacts(
        scene=name, task_family=family, objects=("box", "wall"), press_axis=(0.0, 1.0, 0.0),
        contact_point=box_face_point(), force_budget=NOMINAL_FORCE_BUDGET,
        object_mass=p["box_mass"], friction=p["mu"], description=description,
        extra={"gap": p["gap"], "wall_normal": (0.0, -1.0, 0.0)}, **declared)


def box_wall_spec(defaults: dict[str, Any], facts: Callable[[str, dict[str, Any]], SceneFacts], *,
                  compliant: bool) -> SceneSpec:
    """A box-and-wall scene: the floor, the box, a rigid or compliant wall and their pair."""
    def xml(name: str, p: dict[str, Any]) -> str:
        return merge_robot_xml(name, floor_xml() + box_xml(p) + wall_xml(p, compliant=compliant),
                               box_wall_contact_xml(p))

    return SceneSpec(defaults=defaults, validate=box_params, facts=facts, xml=xml,
                     object_bodies=OBJECT_BODIES, contact_groups=CONTACT_GROUPS,
                     contact_pairs=CONTACT_PAIRS)


@dataclass(frozen=True, kw_only=True)
class BoxWallValidator:
    """Validator of a box-and-wall family.

    Proximity triggers naming an object absent from the scene are replaced by a proximity
    to the manipulated object; only the first phase may be ``initial``; bands are capped by
    the force budget (and the declared band where there is one). An infeasible task
    (``feasibility``) raises :class:`InfeasibleTaskError` with the numbers. With
    ``band_floor_from_feasibility`` (lifting by friction) no band may fall below the
    normal force the task needs.
    """

    family: str
    feasibility: Callable[[SceneFacts], Feasibility]
    config: ValidatorConfig = field(default_factory=ValidatorConfig)
    manipulated: str = "box"
    band_floor_from_feasibility: bool = False

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        cfg = self.config
        feas = self.feasibility(facts)
        if not feas.feasible:
            raise InfeasibleTaskError(feas.message, feasibility=feas)
        ed = PlanEditor(plan)
        common_rules(ed, facts)
        hi_b = facts.force_budget
        lo_b = 0.0
        if facts.force_band is not None:
            lo_b, hi_b = float(facts.force_band[0]), min(float(facts.force_band[1]), hi_b)
        target_obj = self.manipulated if self.manipulated in facts.objects else (
            facts.objects[0] if facts.objects else self.manipulated)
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
            if i == 0:
                continue
            floor = max(lo_b, round6(feas.required_N)) if self.band_floor_from_feasibility else lo_b
            lo, hi = ed.data["phases"][i]["force_band"]
            new_lo, new_hi = round6(max(lo, floor)), round6(min(hi, hi_b))
            if new_lo > new_hi:
                new_lo, new_hi = round6(floor), round6(hi_b)
            if [new_lo, new_hi] != [lo, hi]:
                ed.set(f"phases.{i}.force_band", [new_lo, new_hi],
                       f"band [{lo:g}, {hi:g}] N outside the achievable [{floor:g}, {hi_b:g}] N")
        return ed.result()




class BoxWallFamily(TaskFamily):
    """Base of the families that push the box against the wall.

    Metrics: besides the EE distance and F_n, ``height_m`` (the box centre's rise above its
    start [m]; only with ``lift`` set, which arms the stall and height-drop watchers),
    ``wall_gap_m`` (the gap between the box's far face and the wall's near face along the
    press axis [m]) and, logged, ``tilt_deg`` (the box's tilt from upright).
    """

    manipulated = "box"
    lift = False
    hold_phase = "hold"
    lift_prior = (0.0, 0.0, 0.0)

    def validator(self, config: ValidatorConfig) -> BoxWallValidator:
        return BoxWallValidator(family=self.name, feasibility=self.feasibility, config=config,
                                band_floor_from_feasibility=self.lift)

    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        axis, sign = face_for(facts.press_axis)
        push = [round(0.005 * c, 6) for c in facts.press_axis]
        obj = "box" if "box" in facts.objects else (facts.objects[0] if facts.objects else "box")
        lo, hi = facts.force_band if facts.force_band is not None else (3.0, 7.0)
        lo, hi = float(lo), float(min(hi, facts.force_budget))
        phases = [
            plan_phase("approach", [400.0, 400.0, 400.0], 0.0, 0.0, 0.0, [0.0, 1.0], axis, sign,
                       0.03, [round(0.01 * c, 6) for c in facts.press_axis], {"kind": "initial"}),
            plan_phase("push", [200.0, 200.0, 200.0], 1.0, 20.0, 20.0, [lo, hi], axis, sign, 0.0,
                       push, {"kind": "proximity", "distance_m": 0.02, "target": obj}),
            plan_phase(self.hold_phase, [200.0, 200.0, 400.0], 1.0, 50.0, 50.0, [lo, hi], axis,
                       sign, 0.0, [round(a + b, 6) for a, b in zip(push, self.lift_prior, strict=True)],
                       {"kind": "force_threshold", "target_N": round(lo, 6)}),
        ]
        return plan_dict(self.name, [level, level, level], phases,
                         ["if the box tilts, lower the contact point", "keep pressing the wall"])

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
                _, x, y, _ = (float(v) for v in q)
                n = math.sqrt(sum(float(v) ** 2 for v in q)) or 1.0
                cos_tilt = 1.0 - 2.0 * ((x / n) ** 2 + (y / n) ** 2)  # R[2, 2]
                extra["tilt_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
            wall = obs.object_pos.get("wall")
            if wall is not None:
                press = [float(c) for c in geometry.press]
                along = sum(p * (float(w_) - float(b)) for p, w_, b in zip(press, wall, box, strict=True))
                gap = along - BOX_HALF - WALL_HALF[1]
                extra["wall_gap_m"] = gap
        m = Metrics(step=base.step, ee_to_contact_m=base.ee_to_contact_m, force_n=base.force_n,
                    in_contact=base.in_contact, wall_gap_m=gap, height_m=height)
        return TaskMetrics(m, extra)
