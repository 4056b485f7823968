"""The rendered scene for vision-language planners: one offscreen frame per planner call.

An episode whose planner reads images (``planner.needs_image``) hands a
:class:`SceneImager` to its :class:`~forte_torch.planning.PlanManager`, which calls it when
it builds each :class:`~forte_torch.planning.prompts.PlanContext` (the first plan and every
model revision), so the model sees the scene as it stands at that moment. Rendering needs
an offscreen GL backend (``MUJOCO_GL=egl`` or ``osmesa``); the renderer is created on the
first call, so a text planner never touches GL.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

__all__ = ["PLANNER_CAMERA", "SceneImager", "planner_needs_image"]

#: The camera planners see the scene from (every scene defines it).
PLANNER_CAMERA = "overview"


def planner_needs_image(planner: Any) -> bool:
    """Whether ``planner`` reads ``PlanContext.image`` (a vision-language model)."""
    return bool(getattr(planner, "needs_image", False))


class SceneImager:
    """Renders the plant's current state from ``camera`` as an (H, W, 3) uint8 RGB array.

    Args:
        plant: a :class:`~forte_torch.sim.plant.Plant` (its ``model`` and ``data``).
        camera: a camera of the scene (default :data:`PLANNER_CAMERA`).
        width, height: image size [px].
    """

    def __init__(self, plant: Any, camera: str = PLANNER_CAMERA, *, width: int = 320,
                 height: int = 240) -> None:
        self.plant, self.camera, self.width, self.height = plant, camera, width, height
        self._renderer: Any = None
        self.calls = 0

    def __call__(self) -> np.ndarray:
        if self._renderer is None:
            from forte_torch.sim.render import FrameRenderer

            self._renderer = FrameRenderer(self.plant.model, width=self.width, height=self.height)
            weakref.finalize(self, self._renderer.close)
        self.calls += 1
        return self._renderer.render(self.plant.data, self.camera)
