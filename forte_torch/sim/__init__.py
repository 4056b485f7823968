"""The MuJoCo world: scene registry, the plant (robot interface), sensing and rendering.

``import forte_torch.sim`` compiles nothing; models are built by :func:`make_scene` (MJCF
text) and compiled by :class:`Plant`.
"""

from forte_torch.sim.scenes import HOME_QPOS, Scene, available_scenes, make_scene, scene_facts

__all__ = ["HOME_QPOS", "Scene", "available_scenes", "make_scene", "scene_facts"]
