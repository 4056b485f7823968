"""The default prompt style and decoder, and how the plan cache keys each style."""

from __future__ import annotations

import json

import pytest
from planning_helpers import scripted_plan_dict, spring_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning.cache import CachedPlanner, decoding_config, write_cache_entry
from forte_torch.planning.compact import (
    DEFAULT_PROMPT_STYLE,
    build_messages_for,
    check_prompt_style,
)
from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.prompts import PlanContext, prompt_hash, render_messages
from forte_torch.planning.results import PlannerOutput
from forte_torch.planning.transformers_backend import DEFAULT_DECODER, TransformersPlannerConfig


def _output(ctx: PlanContext, style: str, decoder: str, seed: int) -> PlannerOutput:
    messages = build_messages_for(ctx, style)
    meta = {"seed": seed, "do_sample": True, "temperature": 0.7, "top_p": 0.95,
            "max_new_tokens": 1024, "constrained": True, "n_phases": 3,
            "prompt_style": style, "decoder": decoder}
    return PlannerOutput("smollm2", "test-model", json.dumps(scripted_plan_dict(ctx.facts)),
                         render_messages(messages), prompt_hash(messages), 1.0, None, meta)


def test_the_defaults_are_the_compact_prompt_and_jump_forward():
    assert (DEFAULT_PROMPT_STYLE, DEFAULT_DECODER) == ("compact", "jump_forward")
    cfg = PlannerConfig(name="smollm2")
    assert (cfg.prompt_style, cfg.decoder) == ("compact", "jump_forward")
    assert TransformersPlannerConfig().decoder == "jump_forward"
    assert TransformersPlannerConfig(constrained=False).decoder == "generate"
    with pytest.raises(ConfigError, match="once called 'default' is now 'full'"):
        check_prompt_style("default")


def test_each_style_has_its_own_entries_and_a_styled_cache_replays_its_own(tmp_path):
    ctx = PlanContext(facts=spring_facts())
    write_cache_entry(tmp_path, _output(ctx, "compact", "jump_forward", 0), ctx.facts)
    write_cache_entry(tmp_path, _output(ctx, "full", "generate", 1), ctx.facts)
    assert len([p for p in tmp_path.glob("*-s*.json") if not p.name.endswith(".plan.json")]) == 2
    compact = CachedPlanner(tmp_path, prompt_style="compact")
    full = CachedPlanner(tmp_path, prompt_style="full")
    either = CachedPlanner(tmp_path)
    assert compact.lookup(ctx).seed == 0 and full.lookup(ctx).seed == 1
    assert CachedPlanner(tmp_path, prompt_style="compact", seed=1).lookup(ctx) is None
    assert {either.__class__(tmp_path, seed=s).lookup(ctx).seed for s in (0, 1)} == {0, 1}
    miss = CachedPlanner(tmp_path / "empty", prompt_style="full").generate(ctx)
    assert "--prompt-style full" in str(miss.error)


def test_the_decoder_is_part_of_the_key_and_old_entries_read_as_generate():
    old = {"do_sample": True, "temperature": 0.7, "top_p": 0.95, "max_new_tokens": 1024,
           "constrained": True, "seed": 3}
    assert decoding_config(old)["decoder"] == "generate"
    assert decoding_config({**old, "decoder": "jump_forward"}) != decoding_config(old)
    assert "seed" not in decoding_config(old)
