"""Offscreen rendering (marked ``render``): PNG, MP4 and the ``show`` entry point."""

from __future__ import annotations

import os

import numpy as np
import pytest

from forte_torch.exceptions import ConfigError
from forte_torch.sim.plant import Plant
from forte_torch.sim.scenes import make_scene

pytestmark = pytest.mark.render

_ENV_KEYS = ("MUJOCO_GL", "PYOPENGL_PLATFORM")


@pytest.fixture
def gl_env():
    """Set MUJOCO_GL=egl for the test and restore both GL variables afterwards."""
    saved = {k: os.environ.get(k) for k in _ENV_KEYS}
    os.environ["MUJOCO_GL"] = "egl"
    from forte_torch.sim.render import available_gl_backend

    backend, reasons = available_gl_backend(("egl", "osmesa"))
    if backend is None:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        pytest.skip(f"no offscreen GL backend: {reasons}")
    os.environ["MUJOCO_GL"] = backend
    yield backend
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_render_writes_nonempty_png(gl_env, tmp_path) -> None:
    from forte_torch.sim.render import FrameRenderer, write_png

    plant = Plant(make_scene("spring_button", k=800))
    with FrameRenderer(plant.model, width=160, height=120) as r:
        img = r.render(plant.data, "overview")
        with pytest.raises(ConfigError, match="available: overview"):
            r.render(plant.data, "nope")
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.std() > 5.0  # not a blank frame
    path = write_png(tmp_path / "f.png", img)
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) > 1000


def test_show_entry_point(gl_env, tmp_path, capsys) -> None:
    from forte_torch.cli.show import main

    out = tmp_path / "frame.png"
    assert main(["spring_button", "--k", "800", "--out", str(out), "--width", "96", "--height", "72"]) == 0
    assert out.stat().st_size > 500
    assert "wrote" in capsys.readouterr().out


def test_mp4(gl_env, tmp_path) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="MP4 needs imageio-ffmpeg")
    from forte_torch.sim.render import FrameRenderer, write_mp4

    plant = Plant(make_scene("spring_button"))
    frames = []
    with FrameRenderer(plant.model, width=64, height=48) as r:
        for _ in range(5):
            plant.control_step(np.array([0.0, 0.0, -0.02]))
            frames.append(r.render(plant.data))
    path = write_mp4(tmp_path / "v.mp4", frames, fps=20)
    assert path.stat().st_size > 100
