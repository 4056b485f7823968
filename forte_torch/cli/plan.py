"""``forte plan``: write phase plans ahead of time into a plan cache.

Example: ``forte plan --task spring_button --k 200 --planner smollm2 --seed 0 1 --out plans``.
Each sample writes a new cache entry (model id, prompt and its hash, decoding settings, raw
text, parsed plan, the full validator's repairs and its version), the raw text as
``.raw.txt`` and the validated plan as ``.plan.json``, and prints the validator's repairs.
An existing entry is never overwritten: the sample is refused with a message. With
``--planner cache`` it only prints what the cache holds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from forte_torch.exceptions import ConfigError, Interrupted
from forte_torch.planning.compact import DEFAULT_PROMPT_STYLE, PROMPT_STYLES
from forte_torch.planning.transformers_backend import DECODERS, DEFAULT_DECODER

__all__ = ["HELP", "add_arguments", "run"]

HELP = "write validated phase plans (and the raw model text) into a plan cache"


def _param(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--param wants name=value, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key, float(value)
    except ValueError:
        return key, value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", required=True, help="scene name, e.g. spring_button")
    p.add_argument("--k", type=float, default=None, help="scene stiffness parameter k [N/m]")
    p.add_argument("--param", type=_param, action="append", default=[],
                   metavar="NAME=VALUE", help="other scene parameter (repeatable)")
    p.add_argument("--planner", default="smollm2",
                   help="scripted, smollm2, transformers, cache or hf:<local folder or model "
                        "id> (default smollm2)")
    p.add_argument("--model", default=None, help="local model folder (planner transformers)")
    p.add_argument("--seed", type=int, nargs="+", default=None,
                   help="sampling seed(s) (default 0; for --planner cache: any stored one)")
    p.add_argument("--greedy", action="store_true", help="greedy decoding instead of sampling")
    p.add_argument("--temperature", type=float, default=0.7)
    p.add_argument("--n-phases", type=int, default=3)
    p.add_argument("--max-new-tokens", type=int, default=1024)
    p.add_argument("--timeout", type=float, default=180.0, help="seconds per plan")
    p.add_argument("--threads", type=int, default=1, help="torch threads while generating")
    p.add_argument("--out", default="plans", help="output folder (the plan cache)")
    p.add_argument("--prompt-style", choices=PROMPT_STYLES, default=DEFAULT_PROMPT_STYLE,
                   help="model planners: compact (default) asks for short keys and integer "
                        "units; full puts the JSON schema text in the prompt (more tokens; a "
                        "different prompt, so separate cache entries)")
    p.add_argument("--decoder", choices=DECODERS, default=DEFAULT_DECODER,
                   help="model planners: jump_forward (default) feeds grammar-forced tokens "
                        "unsampled; generate samples every token through model.generate")
    p.add_argument("--memory", default=None,
                   help="plan-memory folder: the prompt shows the nearest remembered successful "
                        "plan as an example (its own cache entries)")
    p.add_argument("--cache-dir", default=None,
                   help="where GGUF models are converted (default $FORTE_TORCH_CACHE or "
                        "~/.cache/forte_torch)")


def _planner(args: argparse.Namespace, seed: int | None) -> Any:
    from forte_torch.planning.factory import make_planner

    if args.planner == "cache":
        return make_planner("cache", directory=args.out, seed=seed)
    if args.planner in ("smollm2", "transformers") or args.planner.startswith("hf:"):
        if args.planner == "transformers" and not args.model:
            raise ConfigError("--planner transformers needs --model <local folder>")
        kw: dict[str, Any] = dict(
            seed=seed or 0, do_sample=not args.greedy, temperature=args.temperature,
            n_phases=args.n_phases, max_new_tokens=args.max_new_tokens,
            timeout_s=args.timeout, num_threads=args.threads, cache_dir=args.cache_dir,
            prompt_style=args.prompt_style, decoder=args.decoder, memory=args.memory)
        if args.planner == "transformers":
            kw["model"] = args.model
        return make_planner(args.planner, **kw)
    return make_planner(args.planner)


def run(args: argparse.Namespace) -> int:
    from forte_torch.planning.cache import entry_name
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.tasks import planner_facts

    params = dict(args.param)
    if args.k is not None:
        params["k"] = args.k
    # the facts an episode with the default plant plans from (the robot's force capacity
    # at the contact pose included, for the families that compute it)
    facts = planner_facts(args.task, params)
    out = Path(args.out)
    if args.planner != "cache":  # a file, a link or a read-only folder fails before any model loads
        from forte_torch._safe_io import check_output_dir

        check_output_dir(out, "--out", use="a plan cache folder")
    ctx = PlanContext(facts=facts, n_phases=args.n_phases)
    seeds = args.seed or ([None] if args.planner == "cache" else [0])
    base = _planner(args, seeds[0])
    if args.planner != "cache":
        from forte_torch.planning.compact import build_messages_for
        from forte_torch.planning.memory import with_example
        from forte_torch.planning.prompts import prompt_hash
        from forte_torch.planning.results import PlannerOutput

        style = args.prompt_style if args.planner != "scripted" else "full"
        ph = prompt_hash(build_messages_for(with_example(ctx, args.memory)[0], style))
        model_id = getattr(base, "model_id", args.planner) if args.planner != "scripted" else "scripted"
        taken = [s for s in seeds
                 if (out / entry_name(facts, PlannerOutput("", model_id, None, "", ph, 0.0,
                                                           meta={"seed": s}))).exists()]
        if taken:
            print(f"refused: {out} already holds the entries of seed(s) {taken} for this prompt and "
                  "model; entries are never overwritten (sample other seeds, or use another --out)")
            seeds = [s for s in seeds if s not in taken]
            if not seeds:
                return 1
    written: list[Any] = []
    try:
        return _sample(args, base, seeds, ctx, facts, out, written)
    except KeyboardInterrupt:
        raise Interrupted(f"{len(written)} of {len(seeds)} sample(s) written to {out} (each entry is "
                          "a complete file); run again with the remaining --seed values",
                          finished=len(written), total=len(seeds)) from None


def _sample(args: argparse.Namespace, base: Any, seeds: list[Any], ctx: Any, facts: Any,
            out: Path, written: list[Any]) -> int:
    """Plan each seed; the seeds whose entries were written are appended to ``written``."""
    from forte_torch.planning.cache import CacheEntryExistsError, write_cache_entry
    from forte_torch.planning.results import propose

    failures = 0
    for seed in seeds:
        # Transformers planners share one loaded model across seeds.
        planner = base.with_config(seed=seed) if hasattr(base, "with_config") else \
            _planner(args, seed)
        prop = propose(planner, ctx)
        if hasattr(base, "with_config"):
            base = planner
        o = prop.output
        if o.raw_text is None:
            failures += 1
            print(f"[seed {seed}] planner failed: {prop.failure}")
            continue
        if args.planner == "cache":
            path = out / str(o.meta.get("cache_file", "cached.json"))
            print(f"[seed {seed}] cached entry {path} (nothing written)")
        else:
            try:
                path = write_cache_entry(out, o, facts)
            except CacheEntryExistsError as exc:
                failures += 1
                print(f"[seed {seed}] refused: {exc}")
                continue
            written.append(seed)
            print(f"[seed {seed}] {o.model_id}: {o.elapsed_s:.1f} s, "
                  f"{o.meta.get('new_tokens', '?')} tokens -> {path}")
            print(f"  raw text: {path.with_suffix('.raw.txt')}")
        if not prop.ok:
            failures += 1
            print(f"  REJECTED ({prop.failure}); no plan written")
            continue
        assert prop.plan is not None
        if args.planner != "cache":
            print(f"  validated plan: {path.with_suffix('.plan.json')}")
        print(f"  validator repairs: {len(prop.repairs)}")
        for r in prop.repairs:
            print(f"    {r.field}: {json.dumps(r.old)} -> {json.dumps(r.new)}  ({r.reason})")
    return 1 if failures == len(seeds) else 0
