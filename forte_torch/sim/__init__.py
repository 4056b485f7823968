"""The MuJoCo world: scene registry, the plant (robot interface), sensing and rendering;
:class:`MujocoPlant` holds B plants behind the plant protocol.

``import forte_torch.sim`` compiles nothing; models are built by :func:`make_scene` (MJCF
text) and compiled by :class:`Plant`. Rendering lives in :mod:`forte_torch.sim.render` and
is imported only when used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

# each exported name is spelled once, in the block below: lazy_exports reads it from this file
__getattr__, __dir__, __all__ = lazy_exports(__name__, __file__)

if TYPE_CHECKING:  # the public names, for type checkers and IDEs; loaded lazily at run time
    from forte_torch.sim.batch import MujocoPlant
    from forte_torch.sim.config import CorruptionKind, FaultConfig, OSCBackend, PlantConfig
    from forte_torch.sim.plant import GroundTruth, Observation, Plant
    from forte_torch.sim.scenes import Scene, SceneSpec, available_scenes, make_scene, scene_facts
