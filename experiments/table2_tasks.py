"""Table II on every task: what the language model contributes, arm by arm, per task.

Tasks: the spring button (k = 50, 200, 800 N/m, the plan's own k), force-hold on the foam
wall, the wall lift of the 90 g box and the tilted spring (30 deg). Each task's pool is its
SmolLM2-135M plans in experiments/plans for the default planner's prompt (compact style,
jump-forward decoding; >= 8 sampled with seeds). Every pool plan starts one run per arm; the
episode seed is the plan's seed.

Arms (each a MuJoCo episode):

  * ``template``: the family's scripted plan, no model (the full validator);
  * ``none``: the model's plan, schema-checked only;
  * ``paper_rules`` / ``full_rules``: the model's plan through the paper's rules / our full
    validator (the paper's rules and the contact-target contracts);
  * ``K2``, ``K4``, ``verified`` (K = 8): plan verification, K candidates of the same prompt
    (the run's plan and the next K-1 of the pool), validated with the full rules and scored
    by the surrogate episode (:mod:`forte_torch.runner.verify`); the best one runs. K = 1 is
    ``full_rules``;
  * ``memory`` (beyond the paper): the model asked again, with the nearest successful plan
    of a plan memory in its prompt as an example (:mod:`forte_torch.planning.memory`). The
    memory holds the validated plans of this script's ``full_rules`` runs that succeeded,
    on every task; a run never recalls a plan that its own raw plan produced. The model's
    answer goes through the full validator.

Columns: success, in-band ratio, the model share (the fraction of the first plan's
cost-relevant values that are the model's own after repair), the share that is the model's
and unlike the template ("beyond template") and, for the memory arm, unlike the recalled
plan ("beyond recalled"), and the numbers of distinct raw and validated plans.

Writes under --out: table2_tasks.csv / .md (one row per task x arm), runs.csv, memory/ (the
plan memory built), table2_tasks.json.

    python experiments/table2_tasks.py [--workers 2] [--tasks spring_button foam_wall ...]
    [--no-memory] [--tiny]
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

#: task -> (scene, scene params or None: the plan's own k, the box tasks' control fields)
TASKS: dict[str, tuple[str, dict[str, Any] | None, dict[str, Any]]] = {
    "spring_button": ("spring_button", None, {}),
    "foam_wall": ("foam_wall", {}, {"contact_set": True}),
    "wall_lift": ("wall_lift", {"box_mass": 0.09}, {"contact_set": True}),
    "tilted_spring": ("tilted_spring", {"tilt_deg": 30.0}, {}),
}
SPRING_KS = (50.0, 200.0, 800.0)
#: arm -> validator rule set (None: none)
ARMS: dict[str, str | None] = {"template": "full", "none": None, "paper_rules": "paper",
                               "full_rules": "full", "K2": "full", "K4": "full",
                               "verified": "full", "memory": "full"}
KS = {"K2": 2, "K4": 4, "verified": 8}
HEADER = ["task", "arm", "runs", "success", "in-band ratio", "model share",
          "beyond template", "beyond recalled", "distinct raw plans", "distinct validated plans",
          "runs whose plan is not their own"]
RUN_HEADER = ["task", "arm", "plan seed", "k", "plan used", "status", "steps", "steps in band",
              "in-band ratio", "max F_n [N]", "model share", "beyond template", "beyond recalled"]


def pool_of(task: str, plans_dir: Path) -> list[dict[str, Any]]:
    """The task's cached plans (default prompt style) with the scene params they were
    sampled for, sorted by seed."""
    scene, params, _ = TASKS[task]
    grid = [{"k": k} for k in SPRING_KS] if params is None else [params]
    out = []
    for p in grid:
        for e in C.cached_entries(scene, p, plans_dir):
            if e.raw_text is not None:
                out.append({"path": e.path, "seed": int(e.seed), "raw_text": e.raw_text,
                            "params": dict(p), "model_id": e.model_id})
    return sorted(out, key=lambda e: e["seed"])


def _share(proposal: Any, plan: Any, template: Any, recalled: Any = None) -> dict[str, Any] | None:
    from forte_torch.planning import model_share

    if plan is None:
        return None
    d = model_share(proposal, plan, template=template).to_dict()
    if recalled is not None:
        d["beyond_recalled_share"] = model_share(proposal, plan, template=recalled).beyond_template_share
    return d


class Task:
    """One task's pool, validations, surrogate scores and runs."""

    def __init__(self, name: str, pool: list[dict[str, Any]], vcfg: Any, tiny: bool) -> None:
        from forte_torch.planning import PlanContext, ScriptedPlanner, process_raw_text
        from forte_torch.runner.verify import score_plans, surrogate_start

        self.name, self.pool = name, pool
        self.scene, _, self.control = TASKS[name]
        self.param_sets = sorted({tuple(sorted(e["params"].items())) for e in pool})
        self.facts, self.tmpl, self.outs, self.scores = {}, {}, {}, {}
        for ps in self.param_sets:
            params = dict(ps)
            facts = C.robot_facts(self.scene, params)
            self.facts[ps] = facts
            self.tmpl[ps] = process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text,
                                             facts).plan
            outs = {j: process_raw_text(e["raw_text"], facts, checks="full") for j, e in enumerate(pool)}
            self.outs.update({(ps, j): o for j, o in outs.items()})
            ok = [j for j, o in outs.items() if o.ok]
            start = surrogate_start({"scene": self.scene, "scene_params": params,
                                     "control": self.control})
            for j, s in zip(ok, score_plans([outs[j].plan for j in ok], start, vcfg), strict=True):
                self.scores[(ps, j)] = s
        self.tiny = tiny

    def key(self, e: dict[str, Any]) -> tuple:
        return tuple(sorted(e["params"].items()))

    def choose(self, i: int, k: int) -> int:
        ps = self.key(self.pool[i])
        cands = [(i + j) % len(self.pool) for j in range(min(k, len(self.pool)))]
        scored = [j for j in cands if (ps, j) in self.scores]
        return min(scored, key=lambda j: self.scores[(ps, j)].rank_key) if scored else i

    def episode(self, name: str, e: dict[str, Any], planner: dict[str, Any],
                rules: str | None) -> dict[str, Any]:
        return C.episode(name, tiny=self.tiny, scene=self.scene, scene_params=e["params"],
                         control=self.control, planner=planner, use_validator=rules is not None,
                         validator_rules=rules or "full", seed=e["seed"])


def memory_plans(tasks: dict[str, Task], summaries: dict[str, Any], memory_dir: Path,
                 plans_dir: Path) -> dict[str, dict[str, Any]]:
    """Build the plan memory from the successful full_rules runs, then ask the model (or
    the plan cache) once per run with the nearest remembered plan not of its own raw plan."""
    from forte_torch.planning import PlanContext, process_raw_text
    from forte_torch.planning.cache import CachedPlanner, write_cache_entry  # noqa: F401
    from forte_torch.planning.memory import PlanMemory
    from forte_torch.planning.transformers_backend import (
        TransformersPlanner,
        TransformersPlannerConfig,
    )

    memory = PlanMemory(memory_dir)
    for t in tasks.values():
        for i, e in enumerate(t.pool):
            s = summaries[f"{t.name}_full_rules_s{e['seed']}"]
            out = t.outs[(t.key(e), i)]
            if s.success and out.plan is not None:
                memory.add(t.facts[t.key(e)], out.plan, source=f"{t.name}/s{e['seed']}",
                           outcome={"steps": s.steps, "in_band_ratio": round(s.in_band_ratio, 4)})
    model = None
    got: dict[str, dict[str, Any]] = {}
    for t in tasks.values():
        for e in t.pool:
            facts = t.facts[t.key(e)]
            rec = memory.recall(facts, exclude={f"{t.name}/s{e['seed']}"})
            if rec is None:
                continue
            ctx = PlanContext(facts=facts, example=rec.plan)
            cache = CachedPlanner(plans_dir, seed=e["seed"])
            entry = cache.lookup(ctx)
            if entry is None:
                if model is None:
                    model = TransformersPlanner(TransformersPlannerConfig(model="smollm2", seed=e["seed"],
                                                                          timeout_s=600.0))
                fresh = CachedPlanner(plans_dir, seed=e["seed"], fallback=model.with_config(seed=e["seed"]))
                t0 = time.perf_counter()
                fresh.generate(ctx)
                print(f"[memory] {t.name} s{e['seed']}: model plan in {time.perf_counter() - t0:.1f} s")
                entry = cache.lookup(ctx)
            if entry is None or entry.raw_text is None:
                continue
            out = process_raw_text(entry.raw_text, facts, checks="full")
            got[f"{t.name}/s{e['seed']}"] = {"path": entry.path, "raw_text": entry.raw_text,
                                             "recalled": rec, "out": out,
                                             "gen_s": entry.data.get("elapsed_s")}
    return got


def main(argv: Sequence[str] | None = None) -> int:
    from forte_torch.planning import process_raw_text
    from forte_torch.runner.verify import VerifyConfig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "table2_tasks")
    p.add_argument("--plans-dir", type=Path, default=C.PLANS_DIR)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    p.add_argument("--no-memory", action="store_true", help="leave out the memory arm")
    args = p.parse_args(argv)
    C.resolve_out(args, "table2_tasks")
    t0 = time.perf_counter()
    vcfg = VerifyConfig(steps=40, num_samples=32, horizon=8) if args.tiny else VerifyConfig()
    tasks: dict[str, Task] = {}
    for name in args.tasks:
        pool = pool_of(name, args.plans_dir)
        if args.tiny:
            pool = pool[:2]
        if not pool:
            print(f"[{name}] no cached plans for the default prompt: skipped")
            continue
        tasks[name] = Task(name, pool, vcfg, args.tiny)
    runs, meta = [], {}
    for t in tasks.values():
        for i, e in enumerate(t.pool):
            for arm, rules in ARMS.items():
                if arm == "memory":
                    continue
                j = t.choose(i, KS[arm]) if arm in KS else i
                planner = (C.planner_options("scripted") if arm == "template"
                           else C.planner_options("file", plan_file=t.pool[j]["path"]))
                name = f"{t.name}_{arm}_s{e['seed']}"
                runs.append(t.episode(name, e, planner, rules))
                meta[name] = (t.name, arm, i, None if arm == "template" else j)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    mem: dict[str, dict[str, Any]] = {}
    if not args.no_memory:
        mem = memory_plans(tasks, summaries, args.out / "memory", args.plans_dir)
        mruns = []
        for t in tasks.values():
            for i, e in enumerate(t.pool):
                m = mem.get(f"{t.name}/s{e['seed']}")
                if m is None:
                    continue
                name = f"{t.name}_memory_s{e['seed']}"
                mruns.append(t.episode(name, e, C.planner_options("file", plan_file=m["path"]), "full"))
                meta[name] = (t.name, "memory", i, m)
        summaries.update(C.run_episodes(mruns, args.out / "runs", workers=args.workers,
                                        fresh=args.fresh))

    groups: dict[tuple[str, str], list[tuple[Any, Any, str, str, bool]]] = defaultdict(list)
    run_rows, per_run = [], {}
    for name, (task, arm, i, used) in meta.items():
        t, s = tasks[task], summaries[name]
        e = t.pool[i]
        ps = t.key(e)
        recalled = None
        if arm == "template":
            raw, plan, proposal = "template", t.tmpl[ps], None
        elif arm == "memory":
            raw, out, recalled = used["raw_text"], used["out"], used["recalled"].plan
            plan, proposal = out.plan, out.schema_plan
        else:
            raw = t.pool[used]["raw_text"]
            out = process_raw_text(raw, t.facts[ps], checks=ARMS[arm] or False)
            plan, proposal = out.plan, out.schema_plan
        share = None if arm == "template" else _share(proposal, plan, t.tmpl[ps], recalled)
        moved = arm in KS and used != i
        groups[(task, arm)].append((s, share, raw, "none" if plan is None else plan.model_dump_json(), moved))
        used_txt = ("template" if arm == "template" else
                    f"memory: {used['recalled'].source}" if arm == "memory" else f"s{t.pool[used]['seed']}")
        run_rows.append([task, arm, e["seed"], e["params"].get("k", "-"), used_txt, s.status, s.steps,
                         s.steps_in_band, C.fmt(s.in_band_ratio), C.fmt(s.max_force_n),
                         C.fmt(None if share is None else share["share"]),
                         C.fmt(None if share is None else share["beyond_template_share"]),
                         C.fmt(None if share is None else share.get("beyond_recalled_share"))])
        per_run[name] = {"summary": s.deterministic(), "share": share, "arm": arm, "plan_used": used_txt}

    def mean(xs: list[float]) -> float | None:
        return statistics.mean(xs) if xs else None

    rows = []
    for task in tasks:
        for arm in ARMS:
            g = groups.get((task, arm))
            if not g:
                continue
            shares = [x[1] for x in g if x[1] is not None]
            rows.append([task, arm, len(g), f"{sum(x[0].success for x in g)}/{len(g)}",
                         C.fmt(mean([x[0].in_band_ratio for x in g])),
                         "-" if arm == "template" else C.fmt(mean([x["share"] for x in shares])),
                         "-" if arm == "template" else C.fmt(mean([x["beyond_template_share"] for x in shares])),
                         C.fmt(mean([x["beyond_recalled_share"] for x in shares])) if arm == "memory" else "-",
                         len({x[2] for x in g}), len({x[3] for x in g}),
                         f"{sum(x[4] for x in g)}/{len(g)}" if arm in KS else "-"])
    gen = [m["gen_s"] for m in mem.values() if m.get("gen_s") is not None]
    C.write_csv(args.out / "table2_tasks.csv", HEADER, rows)
    C.write_csv(args.out / "runs.csv", RUN_HEADER, run_rows)
    wall = time.perf_counter() - t0
    pools = {t.name: [e["seed"] for e in t.pool] for t in tasks.values()}
    md = ["# Table II on every task (SmolLM2-135M plans, compact prompt, jump-forward decoding)", "",
          f"Pools (plan seeds): {pools}. Verified arms: K candidates scored by the surrogate "
          f"({vcfg.steps} steps, N = {vcfg.num_samples}, H = {vcfg.horizon}). Memory arm: "
          f"{len(mem)} model plans with a recalled example"
          + (f" (generation {min(gen):.1f}-{max(gen):.1f} s each)" if gen else "") + ".", "",
          C.markdown_table(HEADER, rows), "", "Per run:", "", C.markdown_table(RUN_HEADER, run_rows)]
    (args.out / "table2_tasks.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    C.write_json(args.out / "table2_tasks.json", {"verify_config": vcfg.__dict__, "pools": pools,
                                                  "runs": per_run, "wall_s": round(wall, 2)})
    print("\n".join(md[:5 + len(rows)]))
    print(f"\nwrote {args.out / 'table2_tasks.md'} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
