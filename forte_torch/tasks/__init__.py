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

from collections.abc import Mapping
from typing import Any, Protocol

from forte_torch._registry import family_names, get_family, register_family, unregister_family
from forte_torch.control.config import OSCConfig
from forte_torch.sim.config import PlantConfig
from forte_torch.sim.scenes import SceneSpec, available_scenes, make_scene, scene_facts
from forte_torch.tasks.base import StepReading, TaskFamily, TaskMetrics, plan_dict, plan_phase
from forte_torch.tasks.force_hold import ForceHoldFamily
from forte_torch.tasks.spring import SpringFamily
from forte_torch.tasks.wall_lift import WallLiftFamily
from forte_torch.types import SceneFacts

__all__ = [
    "ForceHoldFamily",
    "SceneSpec",
    "SpringFamily",
    "StepReading",
    "TaskFamily",
    "TaskMetrics",
    "WallLiftFamily",
    "available_scenes",
    "episode_facts",
    "families",
    "family_names",
    "family_of_scene",
    "get_family",
    "make_scene",
    "plan_dict",
    "plan_phase",
    "planner_facts",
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


def planner_facts(scene: str, params: Mapping[str, Any] | None = None,
                  osc: OSCConfig | None = None) -> SceneFacts:
    """The facts the planner and the validator of an episode in ``scene`` read: the scene's
    declared facts for ``params`` (validated as :func:`scene_facts` does) completed by its
    family's :meth:`~TaskFamily.robot_facts` under the plant's OSC configuration ``osc``
    (None: the default plant's), e.g. the force the arm can exert at the contact pose.

    Every caller (the runner, the verification surrogate, ``forte plan``, the experiment
    scripts) derives them here, so they cannot drift apart: the plan cache is keyed by a
    hash of these facts, and a cached plan is found only when they agree exactly."""
    declared = scene_facts(scene, **(params or {}))
    return family_of_scene(scene).robot_facts(declared, osc if osc is not None else PlantConfig().osc)


class EpisodeScene(Protocol):
    """What :func:`episode_facts` reads of an episode configuration (the runner's
    :class:`~forte_torch.runner.config.EpisodeConfig`, a layer above this one)."""

    @property
    def scene(self) -> str: ...

    @property
    def scene_params(self) -> Mapping[str, Any]: ...

    @property
    def plant(self) -> PlantConfig: ...


def episode_facts(cfg: EpisodeScene) -> SceneFacts:
    """:func:`planner_facts` of an episode configuration: its scene and scene parameters,
    completed under its plant's OSC configuration (the plant's seed does not enter)."""
    return planner_facts(cfg.scene, cfg.scene_params, cfg.plant.osc)


for _family in (SpringFamily(), ForceHoldFamily(), WallLiftFamily()):
    register_family(_family)
del _family
