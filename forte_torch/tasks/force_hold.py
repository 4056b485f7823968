"""The force-hold family: push the box against a compliant wall and hold the wall-normal
force inside the declared band for 20 consecutive steps (the paper's compliant RQ3 task).

Scene ``foam_wall(k_eff=200, box_mass=0.573, gap=0.155, mu=0.5, force_band=(3, 8))``: a
16 cm cube box on the floor and, ``gap`` m beyond its +y face, a compliant wall (plate
half-extents (0.45, 0.02, 0.5)). The foam is the plate riding a slide joint along the wall
normal with stiffness ``k_eff`` (not through solref, so the declared stiffness is the one the
box feels).

Evaluation: the declared band; the validator caps every band by the force budget and the
declared band, and the task is infeasible when the band's lower edge exceeds the budget.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from forte_torch.sim.scenes import NOMINAL_FORCE_BUDGET, SceneSpec, floor_xml, merge_robot_xml
from forte_torch.tasks._box import (
    CONTACT_GROUPS,
    CONTACT_PAIRS,
    OBJECT_BODIES,
    BoxWallFamily,
    box_face_point,
    box_params,
    box_wall_contact_xml,
    box_xml,
    wall_xml,
)
from forte_torch.types import SceneFacts

__all__ = ["ForceHoldFamily"]

FAMILY = "force_hold"


def _foam_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box rests on the floor in front of the robot; {p['gap'] * 100:g} cm beyond "
        "its far face (along +y) stands a wall padded with compliant foam. Push the box against "
        f"the wall and hold a wall-normal force between {p['force_band'][0]:g} and "
        f"{p['force_band'][1]:g} N."
    )
    return SceneFacts(
        scene=name,
        task_family=FAMILY,
        objects=("box", "wall"),
        press_axis=(0.0, 1.0, 0.0),
        contact_point=box_face_point(),
        declared_stiffness=p["k_eff"],
        force_band=p["force_band"],
        force_budget=NOMINAL_FORCE_BUDGET,
        object_mass=p["box_mass"],
        friction=p["mu"],
        description=desc,
        extra={"gap": p["gap"], "wall_normal": (0.0, -1.0, 0.0)},
    )




def _foam_xml(name: str, p: dict[str, Any]) -> str:
    return merge_robot_xml(name, floor_xml() + box_xml(p) + wall_xml(p, compliant=True),
                           box_wall_contact_xml(p))


class ForceHoldFamily(BoxWallFamily):
    """Hold the box against the foam wall with a force inside the declared band."""

    name = FAMILY
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "foam_wall": SceneSpec(
            defaults={"k_eff": 200.0, "box_mass": 0.573, "gap": 0.155, "mu": 0.5,
                      "force_band": (3.0, 8.0)},
            validate=box_params, facts=_foam_facts, xml=_foam_xml,
            object_bodies=OBJECT_BODIES, contact_groups=CONTACT_GROUPS, contact_pairs=CONTACT_PAIRS,
        ),
    }
    task_prompt = (
        "Push the box against the wall and hold the wall-normal force inside the force band "
        "for 20 consecutive control steps."
    )
    hold_phase = "hold"
