"""The episode's optional MP4: one offscreen frame every ``every`` control steps.

Rendering is slow (tens of milliseconds a frame on a CPU), so on a terminal a tqdm bar
(the ``viz`` extra) counts the frames as they are grabbed and the MP4 as it is written.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

__all__ = ["VideoRecorder"]


def _bar(progress: bool | None, **kw: Any) -> Any:
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(**kw, dynamic_ncols=True, leave=False)


class VideoRecorder:
    """Grabs frames of the plant from a named camera (needs an offscreen GL backend).

    ``progress``: a tqdm bar over the frames (None: when stderr is a terminal).
    """

    def __init__(self, plant: Any, camera: str, every: int, *, width: int = 480, height: int = 360,
                 progress: bool | None = None) -> None:
        from forte_torch.sim.render import FrameRenderer

        self.renderer = FrameRenderer(plant.model, width=width, height=height)
        self.plant, self.camera, self.every = plant, camera, every
        self.frames: list[Any] = []
        self.progress = progress
        self._bar = _bar(progress, desc="video frames", unit="frame")

    def grab(self, step: int) -> None:
        if step % self.every == 0:
            self.frames.append(self.renderer.render(self.plant.data, self.camera))
            if self._bar is not None:
                self._bar.update(1)

    def write(self, path: Path) -> Path | None:
        """Write the MP4 (None when no frame was grabbed)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if not self.frames:
            return None
        from forte_torch.sim.render import write_mp4

        bar = _bar(self.progress, total=1, desc=f"writing {path.name} ({len(self.frames)} frames)",
                   unit="file")
        try:  # write_mp4 gives ffmpeg a path in a private folder, then renames it into place
            write_mp4(path, self.frames, fps=self.plant.config.control_hz / self.every)
        finally:
            if bar is not None:
                bar.update(1)
                bar.close()
        return path
