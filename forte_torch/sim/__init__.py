"""The MuJoCo world: scene registry, the plant (robot interface), sensing and rendering;
:class:`MujocoPlant` holds B plants behind the plant protocol.

``import forte_torch.sim`` compiles nothing; models are built by :func:`make_scene` (MJCF
text) and compiled by :class:`Plant`. Rendering lives in :mod:`forte_torch.sim.render` and
is imported only when used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

_EXPORTS = {
    "MujocoPlant": "forte_torch.sim.batch",
    "CorruptionKind": "forte_torch.sim.config",
    "FaultConfig": "forte_torch.sim.config",
    "OSCBackend": "forte_torch.sim.config",
    "PlantConfig": "forte_torch.sim.config",
    "GroundTruth": "forte_torch.sim.plant",
    "Observation": "forte_torch.sim.plant",
    "Plant": "forte_torch.sim.plant",
    "estimator_inputs": "forte_torch.sim.plant",
    "HOME_QPOS": "forte_torch.sim.scenes",
    "Scene": "forte_torch.sim.scenes",
    "SceneSpec": "forte_torch.sim.scenes",
    "available_scenes": "forte_torch.sim.scenes",
    "make_scene": "forte_torch.sim.scenes",
    "scene_facts": "forte_torch.sim.scenes",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "HOME_QPOS",
    "CorruptionKind",
    "FaultConfig",
    "GroundTruth",
    "MujocoPlant",
    "OSCBackend",
    "Observation",
    "Plant",
    "PlantConfig",
    "Scene",
    "SceneSpec",
    "available_scenes",
    "estimator_inputs",
    "make_scene",
    "scene_facts",
]

if TYPE_CHECKING:  # static re-exports for type checkers and IDEs
    from forte_torch.sim.batch import MujocoPlant
    from forte_torch.sim.config import CorruptionKind, FaultConfig, OSCBackend, PlantConfig
    from forte_torch.sim.plant import GroundTruth, Observation, Plant, estimator_inputs
    from forte_torch.sim.scenes import (
        HOME_QPOS,
        Scene,
        SceneSpec,
        available_scenes,
        make_scene,
        scene_facts,
    )
