"""Helpers for the planning tests: scene facts, template plans, tiny tokenizers and configs."""

from __future__ import annotations

import json

from forte_torch.planning import ScriptedPlanner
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
    """The declared facts of the box scene of ``family`` with the box's mass ``mass``."""
    from forte_torch.sim.scenes import scene_facts

    return scene_facts("foam_wall" if family == "force_hold" else "wall_lift", box_mass=mass)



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


