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
    prop = propose(planner, ctx, checks=False)
    assert prop.output.error is None, prop.failure
    # A random model under the grammar still writes a schema-valid plan.
    assert prop.ok, (prop.failure, prop.output.raw_text)
    assert isinstance(prop.plan, PhasePlan)
    assert len(prop.plan.phases) == 1
    assert prop.output.meta["new_tokens"] > 0
    # Same seed, same text.
    again = propose(planner.with_config(seed=0), ctx, checks=False)
    assert again.output.raw_text == prop.output.raw_text


def test_unconstrained_random_model_output_is_a_typed_failure(tiny_llama_dir, spring200):
    planner = TransformersPlanner(_cfg(tiny_llama_dir, constrained=False, max_new_tokens=40))
    prop = propose(planner, PlanContext(facts=spring200, n_phases=1))
    assert not prop.ok
    assert prop.stage.value in ("parse", "schema", "validate") and prop.error is not None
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
                   checks=False)
    assert prop.ok, (prop.failure, prop.output.raw_text)
    # Without an image a vision planner refuses, as a recorded failure.
    missing = propose(planner, PlanContext(facts=spring200, n_phases=1))
    assert not missing.ok and "image" in missing.failure


def test_decode_loop_without_jump_forward_matches_generate(tiny_llama_dir, spring200):
    """The jump-forward loop, with jump-forward off and greedy decoding, emits exactly the
    tokens of model.generate under xgrammar's logits processor."""
    import torch
    import xgrammar as xgr
    import xgrammar.contrib.hf

    from forte_torch.planning.fast_decode import constrained_decode
    from forte_torch.planning.prompts import build_messages
    from forte_torch.planning.transformers_backend import _vocab_size

    planner = TransformersPlanner(_cfg(tiny_llama_dir))
    lm = planner.loaded
    inputs = lm.tokenizer.apply_chat_template(build_messages(PlanContext(facts=spring200, n_phases=1)),
                                              add_generation_prompt=True, return_tensors="pt",
                                              return_dict=True)
    grammar = planner._grammar(1)
    n_new = 120
    with torch.inference_mode():
        ref = lm.model.generate(**inputs, max_new_tokens=n_new, do_sample=False,
                                pad_token_id=lm.tokenizer.pad_token_id,
                                logits_processor=[xgr.contrib.hf.LogitsProcessor(grammar)])
    ref_tokens = ref[0, inputs["input_ids"].shape[1]:].tolist()
    res = constrained_decode(lm.model, dict(inputs), grammar, _vocab_size(lm.model),
                             max_new_tokens=n_new, max_time=120.0, do_sample=False,
                             jump_forward=False, subset_head=False)
    assert list(res.tokens) == ref_tokens
    assert len(res.tokens) == n_new and res.forced == 0 and res.stopped == "max_new_tokens"
    # the allowed-token head picks the same greedy tokens as the full head
    sub = constrained_decode(lm.model, dict(inputs), grammar, _vocab_size(lm.model),
                             max_new_tokens=n_new, max_time=120.0, do_sample=False,
                             jump_forward=False)
    assert list(sub.tokens) == ref_tokens
    assert 0 < sub.subset_passes <= sub.forwards and res.subset_passes == 0
    # prompt-lookup speculation is exact under greedy decoding
    spec = constrained_decode(lm.model, dict(inputs), grammar, _vocab_size(lm.model),
                              max_new_tokens=n_new, max_time=120.0, do_sample=False,
                              jump_forward=False, subset_head=False, draft_tokens=8)
    assert list(spec.tokens) == ref_tokens
    assert spec.drafted > 0 and spec.forwards < n_new
    assert spec.sampled + spec.accepted == n_new
    jumped = constrained_decode(lm.model, dict(inputs), grammar, _vocab_size(lm.model),
                                max_new_tokens=n_new, max_time=120.0, do_sample=False)
    assert jumped.forced > 0 and jumped.forwards < jumped.sampled + jumped.forced


@pytest.mark.parametrize("style", ["full", "compact"])
def test_jump_forward_decoding_gives_schema_valid_plans(tiny_llama_dir, spring200, style):
    planner = TransformersPlanner(_cfg(tiny_llama_dir, prompt_style=style, decoder="jump_forward"))
    ctx = PlanContext(facts=spring200, n_phases=1)
    prop = propose(planner, ctx, checks=False)
    assert prop.ok, (prop.failure, prop.output.raw_text)
    assert isinstance(prop.plan, PhasePlan)
    meta = prop.output.meta
    assert meta["decoder"] == "jump_forward" and meta["prompt_style"] == style
    assert meta["stopped"] == "grammar"
    assert meta["new_tokens"] == meta["sampled_tokens"] + meta["forced_tokens"]
    assert meta["forced_tokens"] > 0
    if style == "compact":
        # the stored raw text is the expanded full JSON; the model's own text is kept too
        assert PhasePlan.model_validate_json(prop.output.raw_text) == prop.plan
        assert '"ph":[' in meta["compact_text"] and '"phases"' not in meta["compact_text"]
    again = propose(planner.with_config(seed=0), ctx, checks=False)
    assert again.output.raw_text == prop.output.raw_text


def test_each_style_keys_its_own_prompt_and_compact_is_the_default(tiny_llama_dir, spring200):
    from forte_torch.planning.compact import build_compact_messages
    from forte_torch.planning.prompts import build_messages, prompt_hash

    ctx = PlanContext(facts=spring200, n_phases=1)
    base = TransformersPlanner(_cfg(tiny_llama_dir, max_new_tokens=4, constrained=False))
    assert base.config.prompt_style == "compact" and base.config.decoder == "generate"
    assert TransformersPlannerConfig().decoder == "jump_forward"  # constrained by default
    out = base.generate(ctx)
    assert out.prompt_hash == prompt_hash(build_compact_messages(ctx))
    assert out.meta["prompt_style"] == "compact" and out.meta["decoder"] == "generate"
    full = base.with_config(prompt_style="full").generate(ctx)
    assert full.prompt_hash == prompt_hash(build_messages(ctx)) != out.prompt_hash


def test_decoder_settings_are_checked():
    from forte_torch.exceptions import ConfigError

    with pytest.raises(ConfigError, match="unknown decoder 'beam'; accepted: generate, jump_forward"):
        TransformersPlannerConfig(decoder="beam")
    with pytest.raises(ConfigError, match="needs constrained=True"):
        TransformersPlannerConfig(decoder="jump_forward", constrained=False)
    with pytest.raises(ConfigError, match="accepted: compact, full"):
        TransformersPlannerConfig(prompt_style="short")
