"""Revisions that take time: the spring sweep with the planner's answer arriving late.

A real robot cannot stop while its language model writes a revision (SmolLM2 took 65-105 s
a plan on 2 CPU cores). With ``planner.sim_latency_s = L`` the loop keeps executing the plan
in force and a revision lands L simulated seconds after the monitor asked for it (the
monitor asks every 20 steps, 1 s at 20 Hz, and on events; while one is in flight, a due
revision is the bounded rule edit's). L = 0 is the synchronous loop (Table I's runs, when
``stop_on_success`` is on).

spring_button at k ∈ {50, 200, 800} N/m × seeds × L ∈ {0, 5, 30} s × two planners: the
scripted template (its revisions adapt the stiffness prior to the estimate) and the cached
SmolLM2 plan of each k (``file``: every call replays the model's text through the full
validator). Episodes run the whole 200-step budget (``stop_on_success=False``: 10 s
simulated, so a 30 s revision never lands), so the in-band ratio covers the same 10 s for
every L; success is the paper's 20 consecutive in-band steps, at any time. The summary's
in-band count stops at success (the paper's measure), so the in-band ratios here are read
from the step log's ``in_band`` flags: over all steps, and over the steps after success.

Writes under --out: latency.csv / latency.md (per planner and L: success, steps to success,
in-band ratio, revisions asked / landed, max F_n) and latency.json.

    python experiments/latency_sweep.py [--seeds 3] [--latencies 0 5 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

HEADER = ["planner", "latency [s]", "success", "steps to success (median)",
          "in-band ratio, all steps", "in-band ratio after success",
          "revisions asked", "revisions landed (model)", "still in flight at the end",
          "rule edits", "planner failures",
          "max F_n max [N]"]


def smollm2_plan(k: float) -> Path:
    """The lowest-seed shipped SmolLM2 cache entry of spring_button at k."""
    import json

    best = None
    for path in sorted(C.PLANS_DIR.glob("spring-button-*.json")):
        if path.name.endswith(".plan.json"):
            continue
        d = json.loads(path.read_text(encoding="utf-8"))
        if d.get("facts", {}).get("declared_stiffness") == k and d.get("raw_text"):
            seed = int(d["meta"]["seed"])
            if best is None or seed < best[0]:
                best = (seed, path)
    if best is None:
        raise SystemExit(f"no SmolLM2 plan for k = {k:g} in {C.PLANS_DIR}")
    return best[1]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "latency_sweep")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--latencies", type=float, nargs="+", default=[0.0, 5.0, 30.0])
    p.add_argument("--ks", type=float, nargs="+", default=list(C.KS))
    p.add_argument("--planners", nargs="+", choices=("scripted", "smollm2"), default=["scripted", "smollm2"])
    args = p.parse_args(argv)
    C.resolve_out(args, "latency_sweep")
    t0 = time.perf_counter()
    ks = [200.0] if args.tiny else args.ks
    seeds = 1 if args.tiny else args.seeds
    runs, meta = [], {}
    for planner in args.planners:
        for lat in args.latencies:
            for k in ks:
                for seed in range(seeds):
                    name = f"{planner}_L={lat:g}_{C.k_label(k)}_seed={seed}"
                    opts = (C.planner_options("scripted") if planner == "scripted"
                            else C.planner_options("file", plan_file=smollm2_plan(k)))
                    runs.append(C.episode(name, tiny=args.tiny, scene="spring_button",
                                          scene_params={"k": k}, seed=seed, stop_on_success=False,
                                          planner={**opts, "sim_latency_s": lat}))
                    meta[name] = (planner, lat, k, seed)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    groups = defaultdict(list)
    asked: dict[tuple, int] = defaultdict(int)
    ratio_all: dict[tuple, list[float]] = defaultdict(list)
    ratio_after: dict[tuple, list[float]] = defaultdict(list)
    per_run = {}
    for name, (planner, lat, k, seed) in meta.items():
        s = summaries[name]
        groups[(planner, lat)].append(s)
        steps = C.steps_of(s)
        n_asked = sum(1 for r in steps if (r.get("revision") or {}).get("mode") == "model"
                      and (r["revision"].get("outcome") in ("asked", "accepted", "failed")
                           and (lat == 0 or r["revision"].get("outcome") == "asked")))
        asked[(planner, lat)] += n_asked
        flags = [bool(r.get("in_band")) for r in steps if "in_band" in r]
        after = flags[s.success_step + 1:] if s.success_step is not None else []
        ratio_all[(planner, lat)].append(sum(flags) / len(flags) if flags else 0.0)
        if after:
            ratio_after[(planner, lat)].append(sum(after) / len(after))
        per_run[name] = {"in_band_ratio_all": ratio_all[(planner, lat)][-1],
                         "in_band_ratio_after_success": sum(after) / len(after) if after else None,
                         "planner": planner, "latency_s": lat, "k": k, "seed": seed,
                         "revisions_asked": n_asked, "summary": s.to_dict()}
    rows = []
    for (planner, lat), g in groups.items():
        succ = [s.success_step for s in g if s.success_step is not None]
        rows.append([planner, f"{lat:g}", f"{sum(s.success for s in g)}/{len(g)}",
                     C.fmt(statistics.median(succ) if succ else None, "g"),
                     C.fmt(statistics.mean(ratio_all[(planner, lat)])),
                     C.fmt(statistics.mean(ratio_after[(planner, lat)]) if ratio_after[(planner, lat)] else None),
                     asked[(planner, lat)], sum(s.revisions_model for s in g),
                     sum(s.events.get("revision_not_landed", 0) for s in g),
                     sum(s.revisions_rule for s in g), sum(s.planner_failures for s in g),
                     C.fmt(max(s.max_force_n for s in g))])
    C.write_csv(args.out / "latency.csv", HEADER, rows)
    md = ["# Revisions with simulated latency (spring_button)", "",
          f"k ∈ {[f'{k:g}' for k in ks]}, seeds 0..{seeds - 1}, 200-step budget without stopping "
          "at success; a revision lands L simulated seconds after it was asked for.", "",
          C.markdown_table(HEADER, rows)]
    (args.out / "latency.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    C.write_json(args.out / "latency.json", {"runs": per_run, "wall_s": round(time.perf_counter() - t0, 2)})
    print("\n".join(md[2:]))
    print(f"\nwrote {args.out / 'latency.md'} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
