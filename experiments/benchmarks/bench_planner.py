"""Planner numbers for the closing note and Table II's data.

Reads the shipped plan cache (default experiments/plans) and reports:
- schema validity of the stored raw model text (parse -> schema, no validator);
- how many plans needed each validator repair kind (per k and overall);
- cached replay time (CachedPlanner: lookup + parse + schema + validator);
- with --cold: SmolLM2 plan time. The first-ever GGUF load + conversion (into a fresh
  temporary cache folder), then each arm (compact: the default planner, the compact prompt
  style with the jump-forward decoder; full: the full prompt decoded with model.generate,
  as the first shipped plans were) in a
  fresh process: load from the converted copy + the first plan (cold), then one plan per
  further seed (warm). Tokens per plan, tok/s, seconds, schema and validator outcomes.
  One torch thread unless --threads says otherwise.

Usage: python experiments/benchmarks/bench_planner.py [--cache DIR] [--cold]
       [--arms compact full] [--seeds 0 1 2 3 4] [--threads 1] [--out FILE]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from forte_torch.planning import (
    CachedPlanner,
    TransformersPlanner,
    TransformersPlannerConfig,
    load_cache_entries,
    load_model,
    propose,
)
from forte_torch.planning.cache import prompt_style_of
from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan
from forte_torch.sim.scenes import scene_facts


def _facts_of(entry):
    f = entry.data["facts"]
    return scene_facts(f["scene"], k=f["declared_stiffness"]) if f["task_family"] == "spring" \
        else scene_facts(f["scene"])


def _kind(r) -> str:
    """Repair kind; trigger repairs also name what they replaced."""
    if r.kind == "phases.trigger" and isinstance(r.old, dict):
        what = r.old.get("kind")
        if what == "proximity" and "not in the scene" in r.reason:
            what = "proximity to an absent object"
        return f"phases.trigger (was {what})"
    return r.kind


def cache_report(cache: Path, replays: int) -> dict:
    # the spring-button plans (reported per k); the box and tilted-cap plans are Table III's
    entries = [e for e in load_cache_entries(cache) if e.data["planner"] == "transformers"
               and e.data["facts"]["scene"] == "spring_button"]
    per_k: dict[str, dict] = {}
    kinds_all: collections.Counter = collections.Counter()
    valid = 0
    replay_s = []
    gen_s, tok_s = [], []
    for e in entries:
        facts = _facts_of(e)
        k = f"{facts.declared_stiffness:g}"
        schema = process_raw_text(e.raw_text or "", facts, checks=False)
        full = process_raw_text(e.raw_text or "", facts, checks=True)
        valid += schema.ok
        kinds = sorted({_kind(r) for r in full.repairs})
        kinds_all.update(kinds)
        slot = per_k.setdefault(k, {"plans": 0, "schema_valid": 0, "validated_ok": 0,
                                    "repairs_per_plan": [], "plans_needing": {}})
        slot["plans"] += 1
        slot["schema_valid"] += schema.ok
        slot["validated_ok"] += full.ok
        slot["repairs_per_plan"].append(len(full.repairs))
        for kind in kinds:
            slot["plans_needing"][kind] = slot["plans_needing"].get(kind, 0) + 1
        gen_s.append(e.data["elapsed_s"])
        tok_s.append(e.data["meta"].get("tokens_per_s"))
        cp = CachedPlanner(cache, model_id=e.model_id, seed=e.seed,
                           prompt_style=prompt_style_of(e.data.get("meta", {})))
        example = e.data["meta"].get("example")  # a memory-arm entry: its prompt shows one
        ctx = PlanContext(facts=facts, n_phases=e.data["meta"].get("n_phases", 3),
                          example=None if example is None else PhasePlan.model_validate(example))
        for _ in range(replays):
            t0 = time.perf_counter()
            prop = propose(cp, ctx)
            replay_s.append(time.perf_counter() - t0)
            assert prop.output.raw_text == e.raw_text
    return {
        "plans": len(entries),
        "schema_valid": valid,
        "plans_needing_repair_kind": dict(sorted(kinds_all.items())),
        "per_k": per_k,
        "generation_s": {"mean": statistics.mean(gen_s), "min": min(gen_s), "max": max(gen_s)}
        if gen_s else None,
        "tokens_per_s_mean": statistics.mean(t for t in tok_s if t) if tok_s else None,
        "cached_replay_s": {"mean": statistics.mean(replay_s), "max": max(replay_s),
                            "n": len(replay_s)} if replay_s else None,
    }


#: Model arms: (prompt_style, decoder, draft_tokens). "compact" is the default planner (the
#: compact prompt, jump-forward decoding); "full" is the full prompt decoded as the first
#: shipped plans were; "compact_spec" adds prompt-lookup speculation; the other two separate
#: the prompt from the decoder.
ARMS = {
    "compact": ("compact", "jump_forward", 0),
    "full": ("full", "generate", 0),
    "compact_spec": ("compact", "jump_forward", 16),
    "full_jf": ("full", "jump_forward", 0),
    "compact_generate": ("compact", "generate", 0),
}


def convert_report(cache_dir: str, threads: int) -> dict:
    """First-ever GGUF load + conversion into an empty cache folder (this process)."""
    import torch

    torch.set_num_threads(threads)
    cfg = TransformersPlannerConfig(model="smollm2", cache_dir=cache_dir, num_threads=threads)
    t0 = time.perf_counter()
    lm = load_model(cfg)
    return {"gguf_load_and_convert_s": time.perf_counter() - t0, "source": lm.source}


def arm_report(arm: str, seeds: list[int], threads: int, cache_dir: str, scene: str,
               model: str = "smollm2") -> dict:
    """One arm in a fresh process: load from the converted copy, then one plan per seed.

    Cold = load + the first plan (grammar compilation included); warm = the later plans.
    """
    import torch

    torch.set_num_threads(threads)
    style, decoder, draft = ARMS[arm]
    from forte_torch.tasks import planner_facts

    facts = planner_facts(scene, {"k": 200.0} if scene in ("spring_button", "tilted_spring") else {})
    cfg = TransformersPlannerConfig(model=model, cache_dir=cache_dir, seed=seeds[0],
                                    num_threads=threads, prompt_style=style, decoder=decoder,
                                    draft_tokens=draft)
    planner = TransformersPlanner(cfg)
    t0 = time.perf_counter()
    lm = planner.loaded
    load_s = time.perf_counter() - t0
    plans = []
    for seed in seeds:
        t1 = time.perf_counter()
        prop = propose(planner.with_config(seed=seed), PlanContext(facts=facts))
        wall = time.perf_counter() - t1
        m = prop.output.meta

        plans.append({
            "seed": seed, "wall_s": wall, "generate_s": prop.output.elapsed_s,
            "new_tokens": m.get("new_tokens"), "tokens_per_s": m.get("tokens_per_s"),
            "prompt_tokens": m.get("prompt_tokens"), "sampled_tokens": m.get("sampled_tokens"),
            "forced_tokens": m.get("forced_tokens"), "forward_passes": m.get("forward_passes"),
            "prefill_s": m.get("prefill_s"), "grammar_s": m.get("grammar_s"),
            "draft_accepted": m.get("draft_accepted"),
            "schema_valid": prop.schema_plan is not None,
            "validated_ok": prop.ok, "repairs": len(prop.repairs),
            "failure": prop.failure,
        })
    first, rest = plans[0], plans[1:]
    return {
        "arm": arm, "prompt_style": style, "decoder": decoder, "draft_tokens": draft,
        "scene": scene,
        "threads": threads, "load_s": load_s, "load_source": lm.source,
        "cold_s": load_s + first["wall_s"], "cold_plan_s": first["wall_s"],
        "warm_plan_s": statistics.mean(p["wall_s"] for p in rest) if rest else None,
        "tokens_per_plan": statistics.mean(p["new_tokens"] or 0 for p in plans),
        "tokens_per_s": statistics.mean(p["tokens_per_s"] or 0 for p in plans),
        "schema_valid": sum(p["schema_valid"] for p in plans),
        "validated_ok": sum(p["validated_ok"] for p in plans), "plans": plans,
    }


def _child(args: list[str]) -> dict:
    """Run this script in a fresh process (cold means fresh) and read its JSON reply."""
    res = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         check=False)
    if res.returncode != 0:
        raise RuntimeError(f"child {' '.join(args)} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def model_report(arms: list[str], seeds: list[int], threads: int, scene: str,
                 model: str = "smollm2") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        conv = (_child(["--child-convert", tmp, "--threads", str(threads)])
                if model == "smollm2" else {"gguf_load_and_convert_s": None, "source": None})
        rows = [_child(["--child-arm", arm, tmp, "--seeds", *map(str, seeds),
                        "--threads", str(threads), "--scene", scene, "--model", model])
                for arm in arms]
    return {"conversion": conv, "arms": rows, "cpu_count": os.cpu_count(),
            "note": "cold_s = load from the converted safetensors copy + the first plan "
                    "(grammar compilation included), in a fresh process; warm_plan_s = mean of "
                    "the later plans; the first-ever GGUF conversion is conversion."}


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def print_table(rep: dict) -> None:
    conv = rep["conversion"]
    print(f"first-ever GGUF load + conversion: {_fmt(conv['gguf_load_and_convert_s'], '.1f')} s")
    head = ("arm", "threads", "load_s", "cold_s", "warm_s", "tok/plan", "tok/s",
            "prompt_tok", "fwd/plan", "schema_ok", "valid_ok")
    print(" | ".join(head))
    for r in rep["arms"]:
        fwd = [p["forward_passes"] for p in r["plans"] if p["forward_passes"] is not None]
        print(" | ".join([
            r["arm"], str(r["threads"]), _fmt(r["load_s"], ".1f"), _fmt(r["cold_s"], ".1f"),
            _fmt(r["warm_plan_s"], ".1f"), _fmt(r["tokens_per_plan"], ".0f"),
            _fmt(r["tokens_per_s"], ".1f"),
            _fmt(r["plans"][0]["prompt_tokens"], "d") if r["plans"][0]["prompt_tokens"] else "-",
            _fmt(statistics.mean(fwd), ".0f") if fwd else "-",
            f"{r['schema_valid']}/{len(r['plans'])}", f"{r['validated_ok']}/{len(r['plans'])}"]))


def main() -> None:
    argv = sys.argv[1:]
    if argv[:1] == ["--child-convert"]:
        threads = int(argv[argv.index("--threads") + 1])
        print(json.dumps(convert_report(argv[1], threads)))
        return
    if argv[:1] == ["--child-arm"]:
        ap = argparse.ArgumentParser()
        ap.add_argument("--child-arm", nargs=2)
        ap.add_argument("--seeds", type=int, nargs="+")
        ap.add_argument("--threads", type=int)
        ap.add_argument("--scene")
        ap.add_argument("--model")
        a = ap.parse_args(argv)
        print(json.dumps(arm_report(a.child_arm[0], a.seeds, a.threads, a.child_arm[1], a.scene,
                                    a.model)))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=str(Path(__file__).resolve().parents[1] / "plans"))
    ap.add_argument("--replays", type=int, default=5)
    ap.add_argument("--cold", action="store_true",
                    help="run SmolLM2: conversion, then each arm cold and warm")
    ap.add_argument("--arms", nargs="+", default=["compact", "full"], choices=list(ARMS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                    help="one plan per seed and arm; the first is the cold plan")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--scene", default="spring_button")
    ap.add_argument("--model", default="smollm2",
                    help="smollm2 (default) or a local model folder (the smoke test's tiny one)")
    ap.add_argument("--no-cache-report", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    report: dict = {}
    if not args.no_cache_report:
        report["cache"] = cache_report(Path(args.cache), args.replays)
    if args.cold:
        report["model"] = model_report(args.arms, args.seeds, args.threads, args.scene,
                                       args.model)
    text = json.dumps(report, indent=1)
    print(text)
    if args.cold:
        print_table(report["model"])
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
