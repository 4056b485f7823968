"""The wall-lift family: press the box against a rigid wall and slide it upwards by friction
(the paper's RQ3 lift).

Scene ``wall_lift(box_mass=0.573, mu=0.5, mu_hand=1.0, mu_floor=0.1, gap=0.155)``: the
16 cm box and, ``gap`` m beyond its far (+x) face, a rigid wall; every friction of the box is
an explicit pair (box-wall ``mu``, hand-box ``mu_hand``, box-floor ``mu_floor``).

Feasibility: holding the box by friction needs a normal force N >= m g / mu; the validator
raises :class:`~forte_torch.planning.InfeasibleTaskError` when that exceeds the force budget,
and no band may fall below it. The monitor watches the box height (stall, drop).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import GRAVITY
from forte_torch.sim.scenes import Region, RegionAxis, SceneSpec
from forte_torch.tasks._box import (  # the lift's pushes, shared with the validator's contract
    BOX_HALF,
    FIXED_LIFT_PRIOR,
    GOAL_MARGIN_M,
    LIFT_V,
    PUSH_FLOOR,
    TILT_MAX_DEG,
    TRIGGER_MARGIN,
    WINDOW_SHARE,
    BoxWallFamily,
    box_wall_facts,
    box_wall_spec,
    lift_prior,
    lift_requirement,
    plan_lift_lever,
    plan_lift_mode,
    push_prior,
    set_dict,
)
from forte_torch.tasks.base import StepReading, plan_dict, plan_phase
from forte_torch.types import SceneFacts, StiffnessLevel

__all__ = ["FIXED_LIFT_PRIOR", "LIFT_MARGIN_N", "LIFT_REGION", "PUSH_FLOOR", "TRIGGER_MARGIN", "WINDOW_SHARE",
           "WallLiftFamily", "lift_prior", "push_prior"]

FAMILY = "wall_lift"
#: The box counts as on the wall while its gap to the wall is at most this [m] (the authors').
ON_WALL_M = 0.005


#: The region the wall lift claims to serve (issue 34): box mass 30-300 g, box-wall friction
#: 0.2-0.8, hand-box friction 0.7-1.2; points the arm cannot lift are refused with both forces.
LIFT_REGION = Region({"box_mass": RegionAxis(0.03, 0.3, unit="kg"),
                      "mu": RegionAxis(0.2, 0.8), "mu_hand": RegionAxis(0.7, 1.2)},
                     note="box mass 30-300 g, mu_wall 0.2-0.8, mu_hand 0.7-1.2")


def _lift_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box of {p['box_mass'] * 1000:g} g rests on the floor in front of the robot; "
        f"{p['gap'] * 100:g} cm beyond its far face (along +x) stands a rigid vertical wall. "
        "Push the box against the wall and slide it upwards along the wall, "
        f"at least {p['lift_target'] * 100:g} cm."
    )
    facts = box_wall_facts(name, p, family=FAMILY, description=desc)
    facts.extra["lift_target"] = p["lift_target"]
    return facts


#: The least width [N] of the lift window the feasibility check asks for: the pushes along
#: the face between the wall's resistance and the least of the hand's friction and the tip
#: threshold. On the region sweep's draw seeds 1 and 2 (90 served points, the scripted
#: planner), every served lift whose widest window within the robot's reach was under
#: 0.35 N failed (10 of 10, 0-2.6 cm of lift), and every one above 1.25 N succeeded.
LIFT_MARGIN_N = 0.35


class WallLiftFamily(BoxWallFamily):
    """Slide the box up the wall: push it to the wall, press, and carry it up."""

    name = FAMILY
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "wall_lift": box_wall_spec({"box_mass": 0.573, "mu": 0.5, "mu_hand": 1.0, "mu_floor": 0.1,
                                    "gap": 0.155, "lift_target": 0.10}, _lift_facts, compliant=False,
                                   region=LIFT_REGION),
    }
    task_prompt = "Press the box against the wall and slide it upwards along the wall."
    watchers = ("over_force", "contact_lost", "drop", "stall")
    lift = True
    hold_phase = "lift"

    def required_force(self, facts: SceneFacts, plan: PhasePlan | None,
                       margin_n: float | None = None) -> dict[str, Any]:
        """The least hand force that the object model says lifts the box without tipping it:
        the plan's lifting mode (:func:`lift_requirement`: the hand's friction must carry
        the wall's resistance), and at the plan's contact height the normal force at which
        the wall still balances the moment
        (:func:`~forte_torch.control.object_model.min_upright_normal`)."""
        from forte_torch.control.object_model import (
            min_lift_normal,
            min_upright_normal,
            slide_threshold,
        )

        mode, cone = plan_lift_mode(plan)
        mass, mu_w = float(facts.object_mass or 0.0), float(facts.friction or 0.0)
        n, up, how = lift_requirement(mode, mass=mass, mu_wall=mu_w,
                                      mu_hand=float(facts.extra.get("mu_hand", 1.0)), cone_deg=cone)
        lever = plan_lift_lever(plan)
        upright = min_upright_normal(lever, weight=mass * GRAVITY, mu_wall=mu_w, half_height=BOX_HALF,
                                     depth=2 * BOX_HALF)
        if math.isfinite(n) and upright > n:
            if not math.isfinite(upright):
                n = up = math.inf
                how += (f"; at the contact height v = {lever:g} the box tips about the wall's upper "
                        f"edge at any normal force (mu_wall {mu_w:g})")
            else:
                n, up = upright, max(up, float(slide_threshold(upright, mass * GRAVITY, mu_w)))
                how += (f"; at the contact height v = {lever:g} the box slides without tipping from "
                        f"N = {upright:.2f} N (upward push {up:.2f} N)")
        m = LIFT_MARGIN_N if margin_n is None else float(margin_n)
        floor = n
        if mode == "squeeze" and m > 0 and math.isfinite(n):
            # the lift window (the pushes between the wall's resistance and the least of the
            # hand's friction and the tip threshold) must be m wide for the box to rise (the thresholds' margins over W and W / 2 read as a heavier body's)
            w = mass * GRAVITY
            n = max(min_lift_normal(weight=w + m, mu_wall=mu_w, mu_hand=float(facts.extra.get("mu_hand", 1.0))),
                    min_upright_normal(lever, weight=w + 2 * m, mu_wall=mu_w, half_height=BOX_HALF,
                                       depth=2 * BOX_HALF))
            up = w + mu_w * n + m if math.isfinite(n) else math.inf
            how += (f"; a lift window of {m:g} N (the box rises within the step budget) needs "
                    + (f"N = {n:.2f} N with an upward push {up:.2f} N" if math.isfinite(n)
                       else "more than any normal force gives"))
        return {"mode": mode, "normal_n": n, "up_n": up, "how": how, "floor_n": floor}

    def success(self, consecutive_in_band: int, need: int, reading: StepReading | None = None,
                facts: SceneFacts | None = None) -> bool:
        """The centre of mass ``lift_target`` above its start, the box on the wall and tilted
        at most :data:`~forte_torch.tasks._box.TILT_MAX_DEG` (a box lifted by tipping it over
        is not lifted)."""
        if reading is None or not reading.task:
            return False
        target = float((facts.extra if facts is not None else {}).get("lift_target", 0.10))
        return bool(reading.task["lift_m"] >= target and reading.task["wall_gap_m"] <= ON_WALL_M
                    and reading.task.get("tilt_deg", 0.0) <= TILT_MAX_DEG)

    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        """Approach the lower part of the near face, push the box to the wall, then press
        and carry it up by the hand's friction (a squeeze), low on the face."""
        facts = self._with_robot(facts)  # the pushes read the robot's stiffness at the contact pose
        # the band's floor from the least force that lifts at all (no window margin)
        need = float(self.required_force(facts, None, margin_n=0.0)["normal_n"])
        budget = self.force_budget(facts)
        lo = round(min(max(1.3 * need, 2.0), 0.8 * budget), 3) if need == need and need != float("inf") \
            else round(0.5 * budget, 3)
        hi = round(budget, 3)
        low = LIFT_V
        # the goal: a centimetre past the scene's lift target, so that the target is met
        goal = round(float(facts.extra.get("lift_target", 0.10)) + GOAL_MARGIN_M, 6)
        prior = lift_prior(facts, lo, hi)
        phases = [
            plan_phase("approach", [400.0, 400.0, 400.0], 0.0, 0.0, 0.0, [0.0, 1.0], "x", "-",
                       0.015, [0.0, 0.0, 0.0], {"kind": "initial"}, contact_set=set_dict(low)),
            plan_phase("push", [0.0, 1000.0, 1000.0], 0.0, 20.0, 0.0, [lo, hi], "x", "-", 0.0,
                       [push_prior(facts, lo), 0.0, 0.0],
                       {"kind": "proximity", "distance_m": 0.025, "target": "box"},
                       contact_set=set_dict(low)),
            plan_phase("lift", [100.0, 1000.0, 0.0], 1.0, 50.0, 50.0, [lo, hi], "x", "-", 0.0,
                       prior, {"kind": "force_threshold", "target_N": lo},
                       contact_set=set_dict(low, cone=0.0, mode="squeeze",
                                            motion=(goal, TILT_MAX_DEG))),
        ]
        return plan_dict(self.name, [level, level, level], phases,
                         ["if the box tilts, push lower on the face", "keep pressing the wall"])
