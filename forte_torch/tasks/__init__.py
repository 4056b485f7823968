"""Task families: one module per kind of task, and the registry that finds them.

Built in:

- :mod:`~forte_torch.tasks.spring` (``spring``): the spring button (``spring_button``,
  ``tilted_spring``), the paper's Table I task.
- :mod:`~forte_torch.tasks.force_hold` (``force_hold``): hold the box against the foam
  wall (``foam_wall``).
- :mod:`~forte_torch.tasks.wall_lift` (``wall_lift``): slide the box up a rigid wall
  (``wall_lift``).

A family (:class:`TaskFamily`) owns its scenes and facts, prompt section, scripted template,
validator rules and feasibility check, metrics, evaluation band, success predicate, monitor
watchers and contact geometry. A new family is one module, defined anywhere::

    from forte_torch.tasks import TaskFamily, register_family
    register_family(MyFamily())        # its scenes are now available to make_scene, forte run
"""

from __future__ import annotations

from forte_torch._registry import family_names, get_family, register_family, unregister_family
from forte_torch.sim.scenes import SceneSpec, available_scenes, make_scene, scene_facts
from forte_torch.tasks.base import StepReading, TaskFamily, TaskMetrics, plan_dict, plan_phase
from forte_torch.tasks.force_hold import ForceHoldFamily
from forte_torch.tasks.spring import SpringFamily
from forte_torch.tasks.wall_lift import WallLiftFamily

__all__ = [
    "ForceHoldFamily",
    "SceneSpec",
    "SpringFamily",
    "StepReading",
    "TaskFamily",
    "TaskMetrics",
    "WallLiftFamily",
    "available_scenes",
    "families",
    "family_names",
    "family_of_scene",
    "get_family",
    "make_scene",
    "plan_dict",
    "plan_phase",
    "register_family",
    "scene_facts",
    "unregister_family",
]


def families() -> dict[str, TaskFamily]:
    """Every registered family by name, in registration order (built-ins first)."""
    return {name: get_family(name) for name in family_names()}


def family_of_scene(scene: str) -> TaskFamily:
    """The family that declares ``scene`` (the error lists the available scenes)."""
    from forte_torch._registry import scene_entry

    return scene_entry(scene)[0]


for _family in (SpringFamily(), ForceHoldFamily(), WallLiftFamily()):
    register_family(_family)
del _family
