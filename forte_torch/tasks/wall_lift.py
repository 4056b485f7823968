"""The wall-lift family: press the box against a rigid wall and slide it upwards by friction
(the paper's RQ3 lift).

Scene ``wall_lift(box_mass=0.57, mu=0.5, gap=0.155)``: the 16 cm box and a rigid wall; the
box-wall friction is exactly ``mu``.

Feasibility: holding the box by friction needs a normal force N >= m g / mu; the validator
raises :class:`~forte_torch.planning.InfeasibleTaskError` when that exceeds the force budget,
and no band may fall below it. The monitor watches the box height (stall, drop).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from forte_torch.exceptions import ConfigError
from forte_torch.planning.validators import GRAVITY, Feasibility
from forte_torch.sim.scenes import SceneSpec
from forte_torch.tasks._box import BoxWallFamily, box_wall_facts, box_wall_spec
from forte_torch.types import SceneFacts

__all__ = ["WallLiftFamily"]

FAMILY = "wall_lift"


def _lift_facts(name: str, p: dict[str, Any]) -> SceneFacts:
    desc = (
        f"A 16 cm cube box of {p['box_mass'] * 1000:g} g rests on the floor in front of the robot; "
        f"{p['gap'] * 100:g} cm beyond its far face (along +y) stands a rigid vertical wall. "
        "Push the box against the wall and slide it upwards along the wall using friction."
    )
    return box_wall_facts(name, p, family=FAMILY, description=desc)


class WallLiftFamily(BoxWallFamily):
    """Slide the box up the wall, held by friction."""

    name = FAMILY
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "wall_lift": box_wall_spec({"box_mass": 0.57, "mu": 0.5, "gap": 0.155}, _lift_facts, compliant=False),
    }
    task_prompt = "Press the box against the wall and slide it upwards along the wall using friction."
    watchers = ("over_force", "contact_lost", "drop", "stall")
    lift = True
    hold_phase = "lift"
    lift_prior = (0.0, 0.0, 0.004)

    def feasibility(self, facts: SceneFacts) -> Feasibility:
        """N >= m g / mu must fit the force budget."""
        if facts.object_mass is None or not facts.friction:
            raise ConfigError(
                f"{FAMILY} feasibility needs SceneFacts.object_mass and a friction > 0; "
                f"got mass={facts.object_mass}, friction={facts.friction}"
            )
        need = facts.object_mass * GRAVITY / facts.friction
        ok = need <= facts.force_budget
        msg = (
            f"{FAMILY} needs N >= m g / mu = {facts.object_mass:.3f} * {GRAVITY} / "
            f"{facts.friction:.2f} = {need:.2f} N; force budget {facts.force_budget:.2f} N: "
            + ("feasible" if ok else "infeasible")
        )
        return Feasibility(feasible=ok, required_N=need, budget_N=facts.force_budget, message=msg)
