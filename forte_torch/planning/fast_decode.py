"""A grammar-constrained decoding loop with jump-forward, for batch-one CPU planning.

``model.generate`` with a logits processor runs one forward pass per output token, even
where the grammar leaves a single continuation (a key, a closing bracket, the rest of an
enum value). This loop asks the grammar matcher for the forced continuation after every
sampled token (:meth:`xgrammar.GrammarMatcher.find_jump_forward_tokens`), accepts it
without sampling, and feeds the sampled token plus the forced ones to the model in one
forward pass. On a CPU a k-token forward pass costs far less than k one-token passes (the
weights are read once), so a plan costs about one pass per *free* token.

The loop also stops as soon as the grammar allows nothing but a stop token (no pass is
spent on sampling the end-of-sequence token).

With ``jump_forward=False`` and greedy decoding it emits the same tokens as
``model.generate`` under xgrammar's logits processor (tested); with jump-forward the forced
text is the same, but its tokenization may differ from what the model would have picked,
so the sampled text differs from ``generate``'s for the same seed.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from typing import Any

from forte_torch.exceptions import ConfigError

__all__ = ["DecodeResult", "constrained_decode"]


@dataclass(frozen=True)
class DecodeResult:
    """What :func:`constrained_decode` produced.

    Attributes:
        tokens: the new token ids (sampled and forced, in order; no stop token).
        sampled: how many of them were sampled.
        forced: how many were accepted from the grammar's forced continuation.
        forwards: forward passes after the prefill.
        prompt_tokens: length of the prompt.
        prefill_s: the prompt's forward pass [s].
        decode_s: everything after the prefill [s].
        mask_s: time spent in the grammar (bitmask, accept, jump-forward) [s].
        stopped: ``"grammar"`` (the grammar allows only a stop token), ``"stop_token"``,
            ``"max_new_tokens"`` or ``"max_time"``.
    """

    tokens: tuple[int, ...]
    sampled: int
    forced: int
    forwards: int
    prompt_tokens: int
    prefill_s: float
    decode_s: float
    mask_s: float
    stopped: str


def _sample(logits: Any, *, do_sample: bool, temperature: float, top_p: float,
            generator: Any) -> int:
    """One token id from masked ``logits`` (V,): greedy, or temperature + nucleus sampling."""
    import torch

    if not do_sample:
        return int(torch.argmax(logits))
    scaled = logits.float() / temperature
    probs = torch.softmax(scaled, dim=-1)
    if top_p < 1.0:
        sorted_p, order = torch.sort(probs, descending=True)
        cum = torch.cumsum(sorted_p, dim=-1)
        drop = (cum - sorted_p) > top_p  # keep the smallest prefix whose mass reaches top_p
        sorted_p = sorted_p.masked_fill(drop, 0.0)
        pick = torch.multinomial(sorted_p, 1, generator=generator)
        return int(order[pick])
    return int(torch.multinomial(probs, 1, generator=generator))


def _only_stops(matcher: Any, bitmask: Any, vocab_size: int, stops: set[int]) -> bool:
    """Whether the grammar, where it is now, allows nothing but a stop token."""
    import torch
    import xgrammar as xgr

    if not matcher.is_completed():
        return False
    matcher.fill_next_token_bitmask(bitmask)
    probe = torch.zeros(1, vocab_size)
    xgr.apply_token_bitmask_inplace(probe, bitmask)
    allowed = torch.isfinite(probe[0]).nonzero().flatten().tolist()
    return all(a in stops for a in allowed)


def constrained_decode(model: Any, inputs: dict[str, Any], compiled_grammar: Any, vocab_size: int,
                       *, max_new_tokens: int, max_time: float, do_sample: bool = True,
                       temperature: float = 0.7, top_p: float = 0.95, seed: int = 0,
                       stop_token_ids: tuple[int, ...] = (), jump_forward: bool = True,
                       ) -> DecodeResult:
    """Decode one sequence (batch 1) under ``compiled_grammar`` (an xgrammar grammar).

    Args:
        model: a transformers causal LM or image-text-to-text model in eval mode.
        inputs: the processor's or tokenizer's output (``input_ids`` (1, T), optionally
            ``attention_mask`` and vision inputs such as ``pixel_values``), for the prefill.
        compiled_grammar: what ``xgrammar.GrammarCompiler.compile_*`` returned.
        vocab_size: the model's output vocabulary size (the logits' last dim).
        max_new_tokens, max_time: caps on new tokens and on wall time [s].
        do_sample, temperature, top_p, seed: sampling (a private ``torch.Generator``).
        stop_token_ids: extra stop tokens (the grammar's own are always stops).
        jump_forward: feed grammar-forced tokens without sampling them.
    """
    import torch
    import xgrammar as xgr

    if max_new_tokens < 1:
        raise ConfigError(f"max_new_tokens must be >= 1, got {max_new_tokens}")
    ids = inputs["input_ids"]
    if ids.dim() != 2 or ids.shape[0] != 1:
        raise ConfigError(f"constrained_decode decodes one sequence: input_ids must be (1, T), "
                          f"got {tuple(ids.shape)}")
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    matcher = xgr.GrammarMatcher(compiled_grammar)
    stops = set(int(s) for s in matcher.stop_token_ids) | set(int(s) for s in stop_token_ids)
    bitmask = xgr.allocate_token_bitmask(1, vocab_size)
    n_prompt = int(ids.shape[1])
    # transformers >= 5.2x names the KV cache argument ``cache`` (``past_key_values`` before)
    cache_arg = "cache" if "cache" in inspect.signature(model.forward).parameters else "past_key_values"
    from transformers import DynamicCache

    cache = DynamicCache()
    with torch.inference_mode():
        out = model(**inputs, use_cache=True, logits_to_keep=1, **{cache_arg: cache})
    prefill_s = time.perf_counter() - t0
    logits = out.logits[0, -1]
    tokens: list[int] = []
    sampled = forced = forwards = 0
    mask_s = 0.0
    stopped = "max_new_tokens"
    pos = n_prompt
    while len(tokens) < max_new_tokens:
        if time.perf_counter() - t0 >= max_time:
            stopped = "max_time"
            break
        tm = time.perf_counter()
        matcher.fill_next_token_bitmask(bitmask)
        row = logits.float().unsqueeze(0)
        xgr.apply_token_bitmask_inplace(row, bitmask)
        mask_s += time.perf_counter() - tm
        nxt = _sample(row[0], do_sample=do_sample, temperature=temperature, top_p=top_p,
                      generator=gen)
        if nxt in stops:
            stopped = "stop_token"
            break
        tm = time.perf_counter()
        if not matcher.accept_token(nxt):
            raise RuntimeError(f"grammar matcher refused sampled token {nxt}")
        step = [nxt]
        sampled += 1
        if jump_forward:
            room = max_new_tokens - len(tokens) - 1
            for tid in matcher.find_jump_forward_tokens()[:room]:
                if not matcher.accept_token(tid):
                    raise RuntimeError(f"grammar matcher refused its own forced token {tid}")
                step.append(int(tid))
                forced += 1
        mask_s += time.perf_counter() - tm
        tokens.extend(step)
        if matcher.is_terminated() or _only_stops(matcher, bitmask, vocab_size, stops):
            stopped = "grammar"
            break
        if len(tokens) >= max_new_tokens:
            break
        step_ids = torch.tensor([step], dtype=ids.dtype)
        positions = torch.arange(pos, pos + len(step))
        with torch.inference_mode():
            out = model(input_ids=step_ids, use_cache=True, cache_position=positions,
                        logits_to_keep=1, **{cache_arg: cache})
        forwards += 1
        pos += len(step)
        logits = out.logits[0, -1]
    end = time.perf_counter()
    return DecodeResult(tuple(tokens), sampled, forced, forwards, n_prompt, prefill_s,
                        end - t0 - prefill_s, mask_s, stopped)
