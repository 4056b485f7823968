"""The force-hold family: push the box against a compliant wall and hold the wall-normal
force inside the declared band for 20 consecutive steps (the paper's compliant RQ3 task).

Scene ``foam_wall(k_eff=200, box_mass=0.573, gap=0.155, mu=0.5, mu_hand=1.0, mu_floor=0.1,
force_band=(3, 8))``: a 16 cm cube box on the floor in front of the robot and, ``gap`` m
beyond its far (+x) face, a compliant wall (plate half-extents (0.02, 0.45, 0.5)). The foam
is the plate riding a slide joint along the wall normal with stiffness ``k_eff`` (not
through solref, so the declared stiffness is the one the box feels; measured in
``tests/sim/test_box_physics.py``). Every friction of the box is an explicit pair: box-wall
``mu``, hand-box ``mu_hand``, box-floor ``mu_floor``.

Evaluation: the declared band; the validator caps every band by the force budget and the
declared band, and the task is infeasible when the band's lower edge exceeds the budget.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from forte_torch.sim.scenes import Region, RegionAxis, SceneSpec
from forte_torch.tasks._box import BoxWallFamily, box_wall_facts, box_wall_spec
from forte_torch.types import SceneFacts

__all__ = ["FOAM_REGION", "ForceHoldFamily"]


def _foam_band(values: Mapping[str, float]) -> dict[str, Any]:
    lo = round(values["band_lo"], 3)
    return {"k_eff": values["k_eff"], "force_band": (lo, round(lo + values["band_width"], 3))}


#: The region the foam wall claims to serve (issue 34): k_eff from 100 to 2000 N/m, a band
#: whose lower edge lies in 2-6 N and whose width in 3-6 N (those the foam's travel cannot
#: reach are refused by the scene).
FOAM_REGION = Region({"k_eff": RegionAxis(100.0, 2000.0, log=True, unit="N/m"),
                      "band_lo": RegionAxis(2.0, 6.0, unit="N"),
                      "band_width": RegionAxis(3.0, 6.0, unit="N")},
                     params=_foam_band,
                     note="k_eff 100-2000 N/m (log-uniform), band lower edge 2-6 N, width 3-6 N")

FAMILY = "force_hold"


def _foam_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box rests on the floor in front of the robot; {p['gap'] * 100:g} cm beyond "
        "its far face (along +x) stands a wall padded with compliant foam. Push the box against "
        f"the wall and hold a wall-normal force between {p['force_band'][0]:g} and "
        f"{p['force_band'][1]:g} N."
    )
    return box_wall_facts(name, p, family=FAMILY, description=desc,
                          declared_stiffness=p["k_eff"], force_band=p["force_band"])


class ForceHoldFamily(BoxWallFamily):
    """Hold the box against the foam wall with a force inside the declared band."""

    name = FAMILY
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "foam_wall": box_wall_spec(
            {"k_eff": 200.0, "box_mass": 0.573, "gap": 0.155, "mu": 0.5, "mu_hand": 1.0,
             "mu_floor": 0.1, "force_band": (3.0, 8.0)},
            _foam_facts, compliant=True, region=FOAM_REGION),
    }
    task_prompt = (
        "Push the box against the wall and hold the wall-normal force inside the force band "
        "for 20 consecutive control steps."
    )
    hold_phase = "hold"
