"""Shared fixtures for the planning tests: scene facts and tiny local models."""

from __future__ import annotations

import json

import pytest
import torch

from forte_torch.planning.planners import ScriptedPlanner
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import plan_json_schema
from forte_torch.types import SceneFacts


def spring_facts(k: float = 200.0) -> SceneFacts:
    return SceneFacts(
        scene="spring_button", task_family="spring", objects=("button",),
        press_axis=(0.0, 0.0, -1.0), contact_point=(0.55, 0.0, 0.12),
        declared_stiffness=k, target_depth=0.02,
        description="A spring-loaded push button stands on the floor in front of the robot.",
    )


def wall_facts(family: str = "force_hold", mass: float = 0.573) -> SceneFacts:
    return SceneFacts(
        scene="foam_wall" if family == "force_hold" else "wall_lift", task_family=family,
        objects=("box", "wall"), press_axis=(0.0, 1.0, 0.0), contact_point=(0.5, -0.18, 0.08),
        declared_stiffness=200.0 if family == "force_hold" else None,
        force_band=(3.0, 8.0) if family == "force_hold" else None,
        object_mass=mass, friction=0.5,
        description="A box rests on the floor in front of a wall.",
    )


@pytest.fixture
def spring200() -> SceneFacts:
    return spring_facts(200.0)


def scripted_plan_dict(facts: SceneFacts) -> dict:
    return json.loads(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text)


_CORPUS = None


def _corpus() -> list[str]:
    global _CORPUS
    if _CORPUS is None:
        facts = spring_facts()
        _CORPUS = [json.dumps(plan_json_schema(3)), json.dumps(scripted_plan_dict(facts)),
                   "approach press hold button box wall initial force_threshold proximity "
                   "0123456789 .,-+:[]{}\" true false null"]
    return _CORPUS


def build_tiny_tokenizer(extra_special: tuple[str, ...] = ()):
    """A byte-level BPE tokenizer trained here on plan-like text, with a chat template."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=600, special_tokens=["<s>", "</s>", "<pad>", *extra_special],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(_corpus(), trainer)
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>",
                                   pad_token="<pad>")
    fast.chat_template = (
        "{% for m in messages %}<s>{{ m['role'] }}\n{{ m['content'] }}</s>{% endfor %}"
        "{% if add_generation_prompt %}<s>assistant\n{% endif %}")
    return fast


def tiny_llama_config(tok, **kw):
    from transformers import LlamaConfig

    return LlamaConfig(
        vocab_size=len(tok), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
        num_attention_heads=2, num_key_value_heads=2, max_position_embeddings=8192,
        bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id,
        pad_token_id=tok.pad_token_id, **kw)


@pytest.fixture(scope="session")
def tiny_llama_dir(tmp_path_factory):
    """A randomly initialised 2-layer Llama plus tokenizer, saved with save_pretrained."""
    from transformers import LlamaForCausalLM

    folder = tmp_path_factory.mktemp("tiny_llama")
    tok = build_tiny_tokenizer()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = LlamaForCausalLM(tiny_llama_config(tok))
    model.save_pretrained(folder)
    tok.save_pretrained(folder)
    return folder


@pytest.fixture(scope="session")
def tiny_vlm_dir(tmp_path_factory):
    """A randomly initialised tiny LLaVA (CLIP vision tower + 2-layer Llama) and processor."""
    from transformers import (
        CLIPImageProcessor,
        CLIPVisionConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
    )

    folder = tmp_path_factory.mktemp("tiny_vlm")
    tok = build_tiny_tokenizer(extra_special=("<image>",))
    image_id = tok.convert_tokens_to_ids("<image>")
    vision = CLIPVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                              num_attention_heads=2, image_size=32, patch_size=8,
                              projection_dim=32)
    cfg = LlavaConfig(vision_config=vision, text_config=tiny_llama_config(tok),
                      image_token_index=image_id, vision_feature_layer=-1,
                      vision_feature_select_strategy="default")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = LlavaForConditionalGeneration(cfg)
    template = (
        "{% for m in messages %}<s>{{ m['role'] }}\n{% for c in m['content'] %}"
        "{% if c['type'] == 'image' %}<image>{% else %}{{ c['text'] }}{% endif %}"
        "{% endfor %}</s>{% endfor %}{% if add_generation_prompt %}<s>assistant\n{% endif %}")
    proc = LlavaProcessor(
        image_processor=CLIPImageProcessor(size={"shortest_edge": 32},
                                           crop_size={"height": 32, "width": 32}),
        tokenizer=tok, patch_size=8, vision_feature_select_strategy="default",
        chat_template=template, image_token="<image>", num_additional_image_tokens=1)
    model.save_pretrained(folder)
    proc.save_pretrained(folder)
    return folder
