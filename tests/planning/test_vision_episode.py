"""A vision-language planner inside a whole episode: the episode renders the scene offscreen
and the planner gets that image in its prompt (a tiny random LLaVA, constrained decoding)."""

from __future__ import annotations

import numpy as np
import pytest

from forte_torch.planning import TransformersPlanner, make_planner
from forte_torch.runner import EpisodeConfig, run_episode
from forte_torch.runner.episode import Episode
from forte_torch.runner.scene_image import SceneImager, planner_needs_image

pytest.importorskip("transformers")
pytest.importorskip("xgrammar")
pytestmark = [pytest.mark.slow, pytest.mark.render]


@pytest.fixture
def gl_backend(monkeypatch):
    from forte_torch.sim.render import available_gl_backend

    backend, why = available_gl_backend()
    if backend is None:
        pytest.skip(f"no offscreen GL backend: {why}")
    monkeypatch.setenv("MUJOCO_GL", backend)
    return backend


def _config(vlm_dir, **kw) -> EpisodeConfig:
    # isolation "thread": the test spies on the model's inputs, so the call runs in this process
    return EpisodeConfig(scene="spring_button", scene_params={"k": 200.0}, steps=3,
                         plots=False, planner={"name": f"hf:{vlm_dir}", "n_phases": 1,
                                               "max_new_tokens": 1500, "timeout_s": 300.0,
                                               "isolation": "thread"},
                         **kw)


def test_hf_vision_planner_gets_the_rendered_scene_in_an_episode(tiny_vlm_dir, gl_backend,
                                                                  monkeypatch):
    assert planner_needs_image(make_planner(f"hf:{tiny_vlm_dir}"))
    seen: list = []
    inputs = TransformersPlanner._inputs

    def spy(self, lm, messages, image):
        seen.append(image)
        return inputs(self, lm, messages, image)

    monkeypatch.setattr(TransformersPlanner, "_inputs", spy)
    summary = run_episode(_config(tiny_vlm_dir))
    assert summary.planner_calls == 1 and len(seen) == 1
    # the first plan went through parse -> schema -> validator and the loop ran
    assert summary.status in ("budget", "success"), (summary.status, summary.error)
    assert summary.steps > 0
    image = seen[0]
    assert isinstance(image, np.ndarray) and image.dtype == np.uint8
    assert image.shape == (240, 320, 3)
    assert image.std() > 0  # a rendering, not a blank frame
    # it is the scene as the episode started: the same frame of a fresh episode's plant
    fresh = Episode(_config(tiny_vlm_dir))
    np.testing.assert_array_equal(image, SceneImager(fresh.plant)())


def test_text_planners_get_no_image(tiny_llama_dir):
    from forte_torch.planning import ScriptedPlanner

    assert not planner_needs_image(ScriptedPlanner())
    assert not planner_needs_image(make_planner(f"hf:{tiny_llama_dir}"))
    assert not planner_needs_image(make_planner("smollm2"))
    ep = Episode(EpisodeConfig(scene="spring_button", scene_params={"k": 200.0}, steps=3,
                               plots=False))
    assert ep.plans.image_fn is None
