"""Offscreen rendering of a plant to RGB frames, PNG files and MP4 videos (optional, lazy).

The GL backend is chosen when a :class:`FrameRenderer` is created, from its ``backend``
argument or else the ``MUJOCO_GL`` environment variable (``egl`` when unset; ``osmesa`` and
``glfw`` also work where installed). This module never sets ``MUJOCO_GL``; entry points such
as ``python -m forte_torch.sim.show`` do. We create the GL context ourselves (MuJoCo's
``mujoco.egl`` / ``mujoco.osmesa`` / ``mujoco.glfw`` modules), so the choice holds even when
``mujoco`` was imported before the variable was set.

PNG files are written with the standard library (zlib); MP4 needs ``imageio`` with
``imageio-ffmpeg`` (``pip install "forte-torch[viz]" imageio-ffmpeg``).
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from forte_torch.exceptions import ConfigError, MissingDependencyError

__all__ = ["FrameRenderer", "available_gl_backend", "write_mp4", "write_png"]

_BACKENDS = ("egl", "osmesa", "glfw")


def _context_class(backend: str) -> Any:
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise ConfigError(f"unknown GL backend {backend!r}; accepted: {', '.join(_BACKENDS)}")
    return GLContext


def available_gl_backend(candidates: tuple[str, ...] = ("egl", "osmesa")) -> tuple[str | None, str]:
    """The first backend in ``candidates`` that can create a context, and why others failed.

    Returns ``(backend, reasons)``; ``backend`` is None when none works.
    """
    reasons = []
    for name in candidates:
        try:
            ctx = _context_class(name)(16, 16)
            ctx.free()
            return name, ""
        except Exception as err:  # any failure means this backend is unusable; it is reported
            reasons.append(f"{name}: {type(err).__name__}: {err}")
    return None, "; ".join(reasons)


class FrameRenderer:
    """Render a MuJoCo model/data pair offscreen.

    Args:
        model: the compiled model (its offscreen buffer is enlarged if needed).
        width, height: image size [px].
        backend: ``"egl"``, ``"osmesa"`` or ``"glfw"``; default ``$MUJOCO_GL`` or ``"egl"``.
    """

    def __init__(self, model: mujoco.MjModel, *, width: int = 640, height: int = 480,
                 backend: str | None = None) -> None:
        if width <= 0 or height <= 0:
            raise ConfigError(f"width and height must be > 0 px, got {width}x{height}")
        backend = (backend or os.environ.get("MUJOCO_GL") or "egl").lower()
        self.backend = backend
        self.model = model
        self.width, self.height = width, height
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._ctx = _context_class(backend)(width, height)
        self._ctx.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._cam = mujoco.MjvCamera()
        self._rect = mujoco.MjrRect(0, 0, width, height)

    def render(self, data: mujoco.MjData, camera: str | int = "overview") -> np.ndarray:
        """(height, width, 3) uint8 RGB image of ``data`` seen from a named or numbered camera."""
        m = self.model
        cam_id = camera if isinstance(camera, int) else mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if not 0 <= cam_id < m.ncam:
            names = [m.camera(i).name for i in range(m.ncam)]
            raise ConfigError(f"unknown camera {camera!r}; available: {', '.join(names) or '(none)'}")
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = cam_id
        self._ctx.make_current()
        mujoco.mjv_updateScene(m, data, self._opt, self._pert, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.ascontiguousarray(rgb[::-1])

    def close(self) -> None:
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG (standard library only)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ConfigError(f"image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[i].tobytes() for i in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    from forte_torch._safe_io import write_bytes_nofollow

    # atomically, never through a symlink or onto a FIFO or device
    return write_bytes_nofollow(Path(path), png, what="PNG image")


def write_mp4(path: str | Path, frames: list[np.ndarray], fps: float = 20.0) -> Path:
    """Write RGB frames as an MP4 (needs ``imageio`` and ``imageio-ffmpeg``)."""
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise MissingDependencyError(
            "writing MP4 needs imageio and imageio-ffmpeg: pip install \"forte-torch[viz]\" imageio-ffmpeg"
        ) from err
    if not frames:
        raise ConfigError("write_mp4 needs at least one frame")
    from forte_torch._safe_io import replaced_via_private_dir

    path = Path(path)
    with replaced_via_private_dir(path, what="MP4 video") as tmp:  # ffmpeg opens the path
        _write_mp4_at(tmp, frames, fps, imageio)
    return path


def _write_mp4_at(path: Path, frames: list[np.ndarray], fps: float, imageio: Any) -> None:
    try:
        writer = imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=1)
    except (ImportError, ValueError, RuntimeError) as err:
        raise MissingDependencyError(
            f"imageio cannot write MP4 ({err}); install the ffmpeg plugin: pip install imageio-ffmpeg"
        ) from err
    with writer:
        for f in frames:
            writer.append_data(np.asarray(f, dtype=np.uint8))
