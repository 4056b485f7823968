"""The episode's optional MP4: one offscreen frame every ``every`` control steps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["VideoRecorder"]


class VideoRecorder:
    """Grabs frames of the plant from a named camera (needs an offscreen GL backend)."""

    def __init__(self, plant: Any, camera: str, every: int, *, width: int = 480, height: int = 360) -> None:
        from forte_torch.sim.render import FrameRenderer

        self.renderer = FrameRenderer(plant.model, width=width, height=height)
        self.plant, self.camera, self.every = plant, camera, every
        self.frames: list[Any] = []

    def grab(self, step: int) -> None:
        if step % self.every == 0:
            self.frames.append(self.renderer.render(self.plant.data, self.camera))

    def write(self, path: Path) -> Path | None:
        """Write the MP4 (None when no frame was grabbed)."""
        if not self.frames:
            return None
        from forte_torch.sim.render import write_mp4

        write_mp4(path, self.frames, fps=self.plant.config.control_hz / self.every)
        return path
