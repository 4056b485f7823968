"""Planner numbers for the closing note and Table II's data.

Reads the shipped plan cache (default experiments/plans) and reports:
- schema validity of the stored raw model text (parse -> schema, no validator);
- how many plans needed each validator repair kind (per k and overall);
- cached replay time (CachedPlanner: lookup + parse + schema + validator);
- with --cold: a cold SmolLM2 plan (GGUF load + conversion into a fresh temporary cache dir,
  then one generation) and the warm reload time from that safetensors copy.

Usage: python experiments/benchmarks/bench_planner.py [--cache DIR] [--cold] [--out FILE]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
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
from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.prompts import PlanContext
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
        schema = process_raw_text(e.raw_text or "", facts, validate=False)
        full = process_raw_text(e.raw_text or "", facts, validate=True)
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
        cp = CachedPlanner(cache, model_id=e.model_id, seed=e.seed)
        ctx = PlanContext(facts=facts, n_phases=e.data["meta"].get("n_phases", 3))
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


def cold_report() -> dict:
    facts = scene_facts("spring_button", k=200.0)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TransformersPlannerConfig(model="smollm2", cache_dir=tmp, seed=0, num_threads=1)
        t0 = time.perf_counter()
        planner = TransformersPlanner(cfg)
        prop = propose(planner, PlanContext(facts=facts))
        cold = time.perf_counter() - t0
        t1 = time.perf_counter()
        warm = load_model(cfg)
        reload_s = time.perf_counter() - t1
    return {"cold_plan_s": cold, "gguf_load_and_convert_s": planner.loaded.load_s,
            "note": "cold_plan_s = GGUF load + conversion + generation, one call",
            "generate_s": prop.output.elapsed_s, "new_tokens": prop.output.meta.get("new_tokens"),
            "safetensors_reload_s": reload_s, "reload_source": warm.source,
            "schema_valid": prop.outcome is not None and prop.outcome.schema_plan is not None,
            "threads": 1, "cpu_count": os.cpu_count()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=str(Path(__file__).resolve().parents[1] / "plans"))
    ap.add_argument("--replays", type=int, default=5)
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    report = {"cache": cache_report(Path(args.cache), args.replays)}
    if args.cold:
        report["cold"] = cold_report()
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
