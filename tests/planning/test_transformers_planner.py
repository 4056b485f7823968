"""TransformersPlanner on tiny random local models: real loading and constrained decoding."""

from __future__ import annotations

import os

import numpy as np
import pytest

from forte_torch.exceptions import PlannerError, PlannerTimeoutError
from forte_torch.planning import (
    TransformersPlanner,
    TransformersPlannerConfig,
    load_model,
    propose,
)
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan

pytest.importorskip("transformers")
pytest.importorskip("xgrammar")


def _cfg(folder, **kw) -> TransformersPlannerConfig:
    base = dict(model=str(folder), max_new_tokens=1500, timeout_s=120.0, seed=0,
                num_threads=1)
    base.update(kw)
    return TransformersPlannerConfig(**base)


def test_load_is_offline_and_restores_env(tiny_llama_dir, monkeypatch):
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    lm = load_model(_cfg(tiny_llama_dir))
    assert not lm.is_vision
    assert lm.source == "safetensors"
    assert "HF_HUB_OFFLINE" not in os.environ


def test_constrained_decoding_gives_schema_valid_plan(tiny_llama_dir, spring200):
    planner = TransformersPlanner(_cfg(tiny_llama_dir))
    ctx = PlanContext(facts=spring200, n_phases=1)
    prop = propose(planner, ctx, validate=False)
    assert prop.output.error is None, prop.failure
    # A random model under the grammar still writes a schema-valid plan.
    assert prop.ok, (prop.failure, prop.output.raw_text)
    assert isinstance(prop.plan, PhasePlan)
    assert len(prop.plan.phases) == 1
    assert prop.output.meta["new_tokens"] > 0
    # Same seed, same text.
    again = propose(planner.with_config(seed=0), ctx, validate=False)
    assert again.output.raw_text == prop.output.raw_text


def test_unconstrained_random_model_output_is_a_typed_failure(tiny_llama_dir, spring200):
    planner = TransformersPlanner(_cfg(tiny_llama_dir, constrained=False, max_new_tokens=40))
    prop = propose(planner, PlanContext(facts=spring200, n_phases=1))
    assert not prop.ok
    assert prop.outcome is not None and prop.outcome.error is not None
    assert prop.plan is None
    with pytest.raises((PlannerError, ValueError)):
        planner.plan(PlanContext(facts=spring200, n_phases=1))


def test_timeout_is_a_recorded_failure(tiny_llama_dir, spring200):
    planner = TransformersPlanner(_cfg(tiny_llama_dir, timeout_s=0.05, max_new_tokens=1500))
    prop = propose(planner, PlanContext(facts=spring200, n_phases=1))
    assert not prop.ok
    assert isinstance(prop.output.error, PlannerTimeoutError)
    assert "limit" in prop.failure


def test_missing_local_model_names_the_fix(tmp_path, spring200):
    planner = TransformersPlanner(_cfg(tmp_path / "nope"))
    prop = propose(planner, PlanContext(facts=spring200))
    assert not prop.ok
    assert "never downloads" in str(prop.output.error)


def test_vision_path_feeds_the_rendered_image(tiny_vlm_dir, spring200):
    planner = TransformersPlanner(_cfg(tiny_vlm_dir, max_new_tokens=1500))
    assert planner.loaded.is_vision
    image = np.zeros((48, 64, 3), dtype=np.uint8)
    image[10:30, 20:40] = 200
    prop = propose(planner, PlanContext(facts=spring200, n_phases=1, image=image),
                   validate=False)
    assert prop.ok, (prop.failure, prop.output.raw_text)
    # Without an image a vision planner refuses, as a recorded failure.
    missing = propose(planner, PlanContext(facts=spring200, n_phases=1))
    assert not missing.ok and "image" in missing.failure
