"""Plan verification on the box-and-wall tasks: K ∈ {1, 2, 4, 8} SmolLM2 candidates per run.

For each scene with cached SmolLM2 plans (force-hold on the foam wall; wall-lift 90 g and
the tilted spring where their pools allow), every cached plan starts one run. Run i's K
candidates are its own plan and the next K-1 of the scene's pool (cyclic; K is capped at
the pool size), each validated with the full rules against the facts the episode's planner
sees, and scored by the surrogate episode (:mod:`forte_torch.runner.verify`: the torch
contact model under each plan's own prior Sigma_hat, the box pushed ahead of the hand to
its reaction surface, no simulator, no k). The best candidate runs in MuJoCo (contact set
on, the episode seed is the run's own plan seed). K = 1 is the run's own plan. The
scripted template runs once per episode seed beside them.

What the surrogate cannot see on these tasks: the wall-lift's lift (no friction, tilt or
lift in the surrogate: its score there checks the force part only) and the box's extent
(contact is a half-space at each face).

Writes under --out: verify_box.csv / verify_box.md (one row per scene x arm), runs.csv
(one row per run with every candidate's score) and verify_box.json.

    python experiments/plan_verification_box.py [--tiny] [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C
import table3_box_wall as T3

#: Table III's task rows (row key, scene, scene params, label): the force-hold, the 90 g lift
#: and the tilted spring. Not the forced 573 g lift (the validator rejects its plans as
#: infeasible) nor the lift's controller variants, whose settings this script does not apply.
ROWS: tuple[tuple[str, str, dict[str, Any], str], ...] = tuple(
    r for r in T3.ROWS if r[0] in ("force_hold", "lift_90g", "tilted_spring"))
KS = (1, 2, 4, 8)
HEADER = ["task", "arm", "pool", "runs", "success", "in-band ratio (mean)", "steps in band (median)",
          "max F_n [N] (median)", "model share", "model share beyond template",
          "runs whose chosen plan is not their own", "distinct chosen plans",
          "surrogate successes among candidates", "surrogate s per candidate (mean)"]
RUN_HEADER = ["task", "arm", "run plan seed", "chosen plan seed", "status", "steps in band",
              "in-band ratio", "max F_n [N]", "model share", "candidates (seed: surrogate success/step/in-band)"]


def pool_of(scene: str, params: dict[str, Any], plans_dir: Path) -> list[dict[str, Any]]:
    """The scene's cached SmolLM2 entries for the episode's first-plan prompt, by seed."""
    return [{"path": e.path, "seed": int(e.seed), "raw_text": e.raw_text, "model_id": e.model_id}
            for e in C.cached_entries(scene, params, plans_dir) if e.raw_text is not None]


def candidates_of(pool: list[dict[str, Any]], i: int, k_count: int) -> list[int]:
    """Run i's candidates (pool indices): its own plan, then the next K-1 (cyclic)."""
    return [(i + j) % len(pool) for j in range(min(k_count, len(pool)))]


def main(argv: Sequence[str] | None = None) -> int:
    from forte_torch.planning import PlanContext, ScriptedPlanner, model_share, process_raw_text
    from forte_torch.runner.verify import VerifyConfig, score_plans, surrogate_start

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "plan_verification_box")
    p.add_argument("--plans", type=Path, default=C.PLANS_DIR, help="plan cache (default experiments/plans)")
    p.add_argument("--min-pool", type=int, default=1, help="skip scenes with fewer cached plans")
    args = p.parse_args(argv)
    C.resolve_out(args, "plan_verification_box")
    t0 = time.perf_counter()
    vcfg = VerifyConfig(steps=40, num_samples=32, horizon=8) if args.tiny else VerifyConfig()
    rows_used = ROWS[:1] if args.tiny else ROWS

    runs, meta, per_scene = [], {}, {}
    for row, scene, params, _label in rows_used:
        pool = pool_of(scene, params, args.plans)
        if args.tiny:
            pool = pool[:2]  # smoke test: two plans, K = 1 and 2
        if len(pool) < args.min_pool:
            print(f"[{row}] {len(pool)} cached plans < --min-pool {args.min_pool}: skipped")
            continue
        facts = C.robot_facts(scene, params)
        tmpl = process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text, facts).plan
        outs = [process_raw_text(e["raw_text"], facts, checks="full") for e in pool]
        ok = [j for j, o in enumerate(outs) if o.ok]
        ts = time.perf_counter()
        start = surrogate_start({"scene": scene, "scene_params": params,
                                 "control": {"contact_set": True}})
        scored = score_plans([outs[j].plan for j in ok], start, vcfg)  # batch-independent
        per_cand = (time.perf_counter() - ts) / max(len(ok), 1)
        scores = dict(zip(ok, scored, strict=True))
        per_scene[row] = {"pool": pool, "outs": outs, "scores": scores, "tmpl": tmpl,
                          "s_per_candidate": per_cand,
                          "template_score": score_plans([tmpl], start, vcfg)[0]}
        fields = {"scene": scene, "scene_params": params, "control": {"contact_set": True}}
        for i, e in enumerate(pool):
            name = f"{row}_template_seed={e['seed']}"
            runs.append(C.episode(name, tiny=args.tiny, planner=C.planner_options("scripted"),
                                  seed=e["seed"], **fields))
            meta[name] = (row, "template", i, None, [])
            for kk in KS:
                if kk > len(pool) and kk != 1:
                    continue
                cands = candidates_of(pool, i, kk)
                valid = [j for j in cands if j in scores]
                best = min(valid, key=lambda j: scores[j].rank_key) if valid and kk > 1 else cands[0]
                name = f"{row}_K{kk}_seed={e['seed']}"
                runs.append(C.episode(name, tiny=args.tiny, seed=e["seed"], **fields,
                                      planner=C.planner_options("file", plan_file=pool[best]["path"])))
                meta[name] = (row, f"K{kk}", i, best, cands)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)

    groups: dict[tuple[str, str], list[Any]] = defaultdict(list)
    run_rows, per_run = [], {}
    for name, (row, arm, i, best, cands) in meta.items():
        s, sc = summaries[name], per_scene[row]
        if best is None:
            share = None
        else:
            out = sc["outs"][best]
            share = (model_share(out.schema_plan, out.plan, template=sc["tmpl"]).to_dict()
                     if out.plan is not None else None)
        groups[(row, arm)].append((s, share, i, best, cands))
        cand_txt = "; ".join(
            f"{sc['pool'][j]['seed']}: " + ("invalid" if j not in sc["scores"] else
                                             f"{'yes' if sc['scores'][j].success else 'no'}/"
                                             f"{C.fmt(sc['scores'][j].success_step, 'd')}/"
                                             f"{sc['scores'][j].steps_in_band}") for j in cands)
        run_rows.append([row, arm, sc["pool"][i]["seed"],
                         "template" if best is None else sc["pool"][best]["seed"], s.status,
                         s.steps_in_band, C.fmt(s.in_band_ratio), C.fmt(s.max_force_n),
                         C.fmt(None if share is None else share["share"]), cand_txt])
        per_run[name] = {"summary": s.deterministic(), "share": share,
                         "candidates": [{"seed": sc["pool"][j]["seed"],
                                         "score": sc["scores"][j].to_dict() if j in sc["scores"] else None}
                                        for j in cands]}

    def mean(xs: list[float]) -> float | None:
        return statistics.mean(xs) if xs else None

    rows = []
    for row, _scene, _params, label in rows_used:
        if row not in per_scene:
            continue
        sc = per_scene[row]
        for arm in ("template", *[f"K{kk}" for kk in KS]):
            g = groups.get((row, arm))
            if not g:
                continue
            ss = [x[0] for x in g]
            shares = [x[1] for x in g if x[1] is not None]
            moved = sum(1 for x in g if x[3] is not None and x[3] != x[2])
            chosen = {x[3] for x in g}
            surr = (f"{int(sc['template_score'].success)}/1" if arm == "template" else
                    f"{sum(1 for x in g for j in x[4] if j in sc['scores'] and sc['scores'][j].success)}"
                    f"/{sum(len(x[4]) for x in g)}")
            rows.append([label, arm, len(sc["pool"]), len(ss), f"{sum(x.success for x in ss)}/{len(ss)}",
                         C.fmt(mean([x.in_band_ratio for x in ss])),
                         C.fmt(statistics.median(x.steps_in_band for x in ss), ".1f"),
                         C.fmt(statistics.median(x.max_force_n for x in ss)),
                         "-" if arm == "template" else C.fmt(mean([x["share"] for x in shares])),
                         "-" if arm == "template" else C.fmt(mean([x["beyond_template_share"] for x in shares])),
                         "-" if arm == "template" else f"{moved}/{len(ss)}",
                         "-" if arm == "template" else len(chosen), surr,
                         C.fmt(sc["s_per_candidate"])])
    C.write_csv(args.out / "verify_box.csv", HEADER, rows)
    C.write_csv(args.out / "runs.csv", RUN_HEADER, run_rows)
    wall = time.perf_counter() - t0
    md = ["# Plan verification on the box-and-wall tasks", "",
          f"Surrogate: {vcfg.steps} steps, N = {vcfg.num_samples}, H = {vcfg.horizon}; K = 1 is "
          "the run's own plan; candidates are the run's plan and the next K-1 of the scene's "
          "pool; the MuJoCo episode seed is the run's own plan seed. Surrogate successes: "
          "candidates the surrogate scored a success, of all candidates scored.", "",
          C.markdown_table(HEADER, rows), "", "Per run:", "", C.markdown_table(RUN_HEADER, run_rows)]
    (args.out / "verify_box.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    C.write_json(args.out / "verify_box.json", {"verify_config": vcfg.__dict__, "runs": per_run,
                                                "wall_s": round(wall, 2)})
    print("\n".join(md[:5]))
    print(f"\nwrote {args.out / 'verify_box.md'} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
