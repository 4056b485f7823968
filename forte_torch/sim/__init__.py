"""The MuJoCo world: scene registry, the plant (robot interface), sensing and rendering.

``import forte_torch.sim`` compiles nothing; models are built by :func:`make_scene` (MJCF
text) and compiled by :class:`Plant`. Rendering lives in :mod:`forte_torch.sim.render` and
is imported only when used.
"""

from forte_torch.sim.plant import (
    GroundTruth,
    Observation,
    OSCBackend,
    Plant,
    PlantConfig,
    estimator_inputs,
)
from forte_torch.sim.scenes import HOME_QPOS, Scene, available_scenes, make_scene, scene_facts

__all__ = [
    "HOME_QPOS",
    "GroundTruth",
    "OSCBackend",
    "Observation",
    "Plant",
    "PlantConfig",
    "Scene",
    "available_scenes",
    "estimator_inputs",
    "make_scene",
    "scene_facts",
]
