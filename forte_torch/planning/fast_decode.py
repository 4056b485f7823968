"""A grammar-constrained decoding loop with jump-forward, for batch-one CPU planning.

``model.generate`` with a logits processor runs one forward pass per output token, even
where the grammar leaves a single continuation (a key, a closing bracket, the rest of an
enum value). This loop asks the grammar matcher for the forced continuation after every
sampled token (:meth:`xgrammar.GrammarMatcher.find_jump_forward_tokens`), accepts it
without sampling, and feeds the sampled token plus the forced ones to the model in one
forward pass. On a CPU a k-token forward pass costs far less than k one-token passes (the
weights are read once), so a plan costs about one pass per *free* token.

The loop also stops as soon as the grammar allows nothing but a stop token (no pass is
spent on sampling the end-of-sequence token), and where the grammar allows only a few
tokens (a digit, a comma or a bracket) it computes the output head for those tokens only.

With ``jump_forward=False``, ``subset_head=False`` and greedy decoding it emits the same
tokens as ``model.generate`` under xgrammar's logits processor (tested); with jump-forward
the forced text is the same, but its tokenization may differ from what the model would
have picked, so the sampled text differs from ``generate``'s for the same seed.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from typing import Any

from forte_torch.exceptions import ConfigError

__all__ = ["PLAIN_HEAD_MODEL_TYPES", "DecodeResult", "constrained_decode"]


@dataclass(frozen=True)
class DecodeResult:
    """What :func:`constrained_decode` produced.

    Attributes:
        tokens: the new token ids (sampled and forced, in order; no stop token).
        sampled: how many of them were sampled.
        forced: how many were accepted from the grammar's forced continuation.
        forwards: forward passes after the prefill.
        subset_passes: how many of them computed the allowed tokens' logits only.
        drafted, accepted: prompt-lookup draft tokens verified, and how many were accepted
            (accepted tokens count neither as sampled nor as forced).
        prompt_tokens: length of the prompt.
        prefill_s: the prompt's forward pass [s].
        decode_s: everything after the prefill [s].
        mask_s: time spent outside forward passes: grammar (bitmask, accept, jump-forward),
            sampling and draft checks [s].
        stopped: ``"grammar"`` (the grammar allows only a stop token), ``"stop_token"``,
            ``"max_new_tokens"`` or ``"max_time"``.
    """

    tokens: tuple[int, ...]
    sampled: int
    forced: int
    forwards: int
    subset_passes: int
    drafted: int
    accepted: int
    prompt_tokens: int
    prefill_s: float
    decode_s: float
    mask_s: float
    stopped: str


def _distribution(logits: Any, *, temperature: float, top_p: float) -> Any:
    """The sampling distribution (V,) of masked ``logits``: temperature, then nucleus."""
    import torch

    probs = torch.softmax(logits.float() / temperature, dim=-1)
    if top_p < 1.0:
        sorted_p, order = torch.sort(probs, descending=True)
        cum = torch.cumsum(sorted_p, dim=-1)
        drop = (cum - sorted_p) > top_p  # keep the smallest prefix whose mass reaches top_p
        probs = torch.zeros_like(probs).scatter(0, order, sorted_p.masked_fill(drop, 0.0))
    return probs


def _sample(logits: Any, *, do_sample: bool, temperature: float, top_p: float,
            generator: Any) -> int:
    """One token id from masked ``logits`` (V,): greedy, or temperature + nucleus sampling."""
    import torch

    if not do_sample:
        return int(torch.argmax(logits))
    probs = _distribution(logits, temperature=temperature, top_p=top_p)
    return int(torch.multinomial(probs, 1, generator=generator))


def _verify(logits: Any, draft: int, *, do_sample: bool, temperature: float, top_p: float,
            generator: Any) -> int | None:
    """Speculative check of one drafted token against masked ``logits`` (V,).

    None: ``draft`` is accepted. Otherwise the token to emit instead. Greedy: accepted iff it
    is the argmax. Sampling (the draft is a deterministic proposal): accepted with
    probability p(draft), else a sample of p with ``draft`` removed, renormalised; the
    emitted token is then distributed exactly as p.
    """
    import torch

    if not do_sample:
        best = int(torch.argmax(logits))
        return None if best == draft else best
    probs = _distribution(logits, temperature=temperature, top_p=top_p)
    p = float(probs[draft])
    if p > 0 and float(torch.rand((), generator=generator)) < p:
        return None
    probs[draft] = 0.0
    if not float(probs.sum()) > 0:  # p(draft) is 1 up to rounding: nothing else to emit
        return None
    return int(torch.multinomial(probs, 1, generator=generator))


def _lookup_draft(history: list[int], ngram: int, limit: int) -> list[int]:
    """Prompt-lookup draft: the tokens that followed the latest earlier occurrence of the
    last ``ngram`` tokens of ``history`` (plans repeat their own structure and numbers)."""
    if limit < 1 or len(history) <= ngram:
        return []
    tail = history[-ngram:]
    first = tail[0]
    for j in range(len(history) - ngram - 1, -1, -1):
        if history[j] == first and history[j:j + ngram] == tail:
            return history[j + ngram:j + ngram + limit]
    return []


#: Architectures whose logits are exactly ``lm_head(final hidden state)`` (no soft-capping or
#: scaling), where the decoder may compute the logits of the grammar's allowed tokens only.
PLAIN_HEAD_MODEL_TYPES = ("llama", "mistral", "qwen2", "qwen3")
#: Use the allowed-token head while the grammar allows at most this share of the vocabulary.
SUBSET_HEAD_SHARE = 0.25


def _split_head(model: Any) -> tuple[Any, Any, Any] | None:
    """(decoder, head weight (V, H), head bias or None) of a plain-head causal LM, or None."""
    import torch

    cfg = getattr(model, "config", None)
    if getattr(cfg, "model_type", None) not in PLAIN_HEAD_MODEL_TYPES:
        return None
    if any(getattr(cfg, k, None) not in (None, 1.0) for k in
           ("final_logit_softcapping", "logit_scale", "logits_scaling")):
        return None
    head = model.get_output_embeddings()
    get_decoder = getattr(model, "get_decoder", None)
    if not isinstance(head, torch.nn.Linear) or get_decoder is None:
        return None
    return get_decoder(), head.weight, head.bias


def _allowed_ids(bitmask: Any, vocab_size: int) -> Any:
    """The token ids a filled bitmask allows, ascending (1-D long tensor)."""
    import torch
    import xgrammar as xgr

    probe = torch.zeros(1, vocab_size)
    xgr.apply_token_bitmask_inplace(probe, bitmask)
    return torch.isfinite(probe[0]).nonzero().flatten()


def constrained_decode(model: Any, inputs: dict[str, Any], compiled_grammar: Any, vocab_size: int,
                       *, max_new_tokens: int, max_time: float, do_sample: bool = True,
                       temperature: float = 0.7, top_p: float = 0.95, seed: int = 0,
                       stop_token_ids: tuple[int, ...] = (), jump_forward: bool = True,
                       subset_head: bool = True, draft_tokens: int = 0,
                       draft_ngram: int = 3) -> DecodeResult:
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
        subset_head: on plain-head architectures (:data:`PLAIN_HEAD_MODEL_TYPES`), compute
            the logits of the allowed tokens only when the grammar allows few (a digit, a
            separator): the output head is a fifth of a 135M model's weights. The sampled
            distribution is the same up to float rounding.
        draft_tokens: prompt-lookup speculation: after each step, up to this many tokens
            that followed the latest earlier occurrence of the last ``draft_ngram`` tokens
            (in the prompt or the output) are fed in the same forward pass and verified
            against the grammar-masked distribution (exact: greedy keeps the argmax,
            sampling accepts with probability p and resamples the rest). 0: off.
    """
    import torch
    import xgrammar as xgr

    if max_new_tokens < 1:
        raise ConfigError(f"max_new_tokens must be >= 1, got {max_new_tokens}")
    if draft_tokens < 0 or draft_ngram < 1:
        raise ConfigError(f"draft_tokens must be >= 0 and draft_ngram >= 1, got "
                          f"{draft_tokens} and {draft_ngram}")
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
    split = _split_head(model) if subset_head else None
    # transformers >= 5.2x names the KV cache argument ``cache`` (``past_key_values`` before)
    cache_arg = "cache" if "cache" in inspect.signature(model.forward).parameters else "past_key_values"
    from transformers import DynamicCache

    cache = DynamicCache()
    with torch.inference_mode():
        out = model(**inputs, use_cache=True, logits_to_keep=1, **{cache_arg: cache})
    prefill_s = time.perf_counter() - t0
    logits = out.logits[0, -1]
    sub_ids: Any = None  # the allowed ids ``logits`` covers (None: the whole vocabulary)
    tm = time.perf_counter()
    matcher.fill_next_token_bitmask(bitmask)
    mask_s = time.perf_counter() - tm
    tokens: list[int] = []
    history = [int(t) for t in ids[0].tolist()]  # prompt + output: the draft source
    sampled = forced = forwards = subset_passes = drafted = accepted = 0
    stopped = "max_new_tokens"
    pos = n_prompt
    carry: int | None = None  # a token already chosen (a rejected draft's replacement)
    done = False
    while not done and len(tokens) < max_new_tokens:
        if time.perf_counter() - t0 >= max_time:
            stopped = "max_time"
            break
        tm = time.perf_counter()
        if carry is None:
            if sub_ids is None:
                row = logits.float().unsqueeze(0)
                xgr.apply_token_bitmask_inplace(row, bitmask)
                cand = row[0]
            else:
                cand = logits.float()
            pick = _sample(cand, do_sample=do_sample, temperature=temperature, top_p=top_p,
                           generator=gen)
            nxt = pick if sub_ids is None else int(sub_ids[pick])
        else:
            nxt, carry = carry, None
        if nxt in stops:
            stopped = "stop_token"
            break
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
        tokens.extend(step)
        history.extend(step)
        if matcher.is_terminated():
            stopped = "grammar"
            break
        # the next step's mask, before the forward pass (the grammar state is known)
        matcher.fill_next_token_bitmask(bitmask)
        allowed = (_allowed_ids(bitmask, vocab_size)
                   if split is not None or matcher.is_completed() else None)
        mask_s += time.perf_counter() - tm
        if (matcher.is_completed() and allowed is not None
                and all(int(a) in stops for a in allowed)):
            stopped = "grammar"  # only a stop token may follow: no pass spent on it
            break
        if len(tokens) >= max_new_tokens:
            break
        draft = _lookup_draft(history, draft_ngram, min(draft_tokens,
                                                        max_new_tokens - len(tokens)))
        if any(d in stops for d in draft):
            draft = draft[:next(i for i, d in enumerate(draft) if d in stops)]
        step_ids = torch.tensor([step + draft], dtype=ids.dtype)
        positions = torch.arange(pos, pos + len(step) + len(draft))
        use_sub = (not draft and split is not None and allowed is not None
                   and 0 < len(allowed) <= SUBSET_HEAD_SHARE * vocab_size)
        with torch.inference_mode():
            if use_sub:
                assert split is not None and allowed is not None
                decoder, weight, bias = split
                hidden = decoder(input_ids=step_ids, use_cache=True, cache_position=positions,
                                 **{cache_arg: cache}).last_hidden_state[0, -1]
                logits = torch.nn.functional.linear(
                    hidden, weight.index_select(0, allowed),
                    None if bias is None else bias.index_select(0, allowed))
                sub_ids = allowed
                subset_passes += 1
            else:
                out = model(input_ids=step_ids, use_cache=True, cache_position=positions,
                            logits_to_keep=len(draft) + 1, **{cache_arg: cache})
                rows = out.logits[0]  # (len(draft) + 1, V): the next token after each input
                logits, sub_ids = rows[-1], None
        forwards += 1
        pos += len(step)
        if not draft:
            continue
        # verify the draft in order; the first rejection emits its replacement instead
        drafted += len(draft)
        tm = time.perf_counter()
        for i, d in enumerate(draft):
            if i > 0:
                matcher.fill_next_token_bitmask(bitmask)
            row = rows[i].float().unsqueeze(0)
            xgr.apply_token_bitmask_inplace(row, bitmask)
            instead = _verify(row[0], d, do_sample=do_sample, temperature=temperature,
                              top_p=top_p, generator=gen)
            if instead is not None:
                cache.crop(-(len(draft) - i))  # drop the rejected drafts' keys and values
                carry = instead
                break
            if not matcher.accept_token(d):  # pragma: no cover - p(d) > 0 means allowed
                raise RuntimeError(f"grammar matcher refused accepted draft token {d}")
            tokens.append(d)
            history.append(d)
            accepted += 1
            pos += 1
            if matcher.is_terminated():
                stopped, done = "grammar", True
                break
        else:
            matcher.fill_next_token_bitmask(bitmask)  # all accepted: rows[-1] is next
            if matcher.is_completed() and all(int(a) in stops
                                              for a in _allowed_ids(bitmask, vocab_size)):
                stopped, done = "grammar", True
        mask_s += time.perf_counter() - tm
    end = time.perf_counter()
    return DecodeResult(tuple(tokens), sampled, forced, forwards, subset_passes, drafted,
                        accepted, n_prompt, prefill_s, end - t0 - prefill_s, mask_s, stopped)
