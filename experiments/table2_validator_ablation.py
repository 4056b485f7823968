"""Table II, honest: what the language model contributes, arm by arm.

Every arm runs the spring_button episode at k ∈ {50, 200, 800} N/m once per SmolLM2-135M
plan in experiments/plans of one prompt style (``--prompt-style``: ``full``, the 18 plans of
the paper's prompt format, by default; the default planner's compact plans of every task
are ``table2_tasks.py``'s), without a recalled example; distinct sampling seeds per run, and
the episode's MPPI seed is the plan's seed, so runs differ in both:

  * ``template``: the task family's scripted plan, no model (the full validator);
  * ``none``: the model's plan, schema-checked only (no validator);
  * ``paper_rules``: the model's plan through the paper's validator rules;
  * ``full_rules``: the model's plan through our full validator (the paper's rules + the
    contact-target contract);
  * ``verified``: plan verification (beyond the paper): K candidates of the same prompt
    (the run's own plan and the next K-1 of the pool), each validated with the full rules
    and scored by the surrogate episode (:mod:`forte_torch.runner.verify`: the torch
    contact model under each plan's own prior, no simulator, no k); the best one runs.

The model arms replay their plan's raw text at every planner call (the first plan and each
revision: the monitor still asks every 20 steps and on events) through parse -> schema ->
(validator), so the arms differ only in the validator and the plan chosen.

Columns: success, in-band ratio, the **model share** (the fraction of the first plan's 51
cost-relevant values that are the model's own after repair,
:func:`forte_torch.planning.share.model_share`), the share that is the model's *and* differs
from the scripted template, and the numbers of distinct raw and validated plans.
``--k-sweep`` adds the verification table for K ∈ {1, 2, 4, 8} (K = 1 is ``full_rules``).

Writes under --out: table2.csv / table2.md (per k and overall, the paper's Table II beside
ours), ksweep.csv (with --k-sweep), runs.csv (one row per run), repairs.csv (what the
validator changed), table2.json (every run, every candidate's surrogate score) and
table2.png.

    python experiments/table2_validator_ablation.py [--k-sweep] [--verify-k 8]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

from forte_torch.planning import process_raw_text
from forte_torch.runner import EpisodeSummary
from forte_torch.sim import scene_facts

#: arm -> validator rule set (None: no validator). ``full`` is ours: the paper's rules plus
#: the contact-target contract; ``paper`` is the paper's rule set alone.
ARMS: dict[str, str | None] = {"template": "full", "none": None, "paper_rules": "paper",
                               "full_rules": "full", "verified": "full"}
CONFIGS = ARMS  # the plot's arms
#: the paper's Table II rows beside our arms
PAPER_OF = {"full_rules": "validator", "none": "no validator"}


def cache_entries(plans_dir: Path, prompt_style: str = "full") -> dict[float, list[dict[str, Any]]]:
    """SmolLM2 spring_button cache entries of one prompt style grouped by k, sorted by seed."""
    from forte_torch.planning.cache import prompt_style_of

    out: dict[float, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(plans_dir.glob("*.json")):
        if path.name.endswith(".plan.json"):
            continue
        d = json.loads(path.read_text(encoding="utf-8"))
        if "raw_text" not in d or d.get("raw_text") is None or d.get("scene") != "spring_button":
            continue
        if prompt_style_of(d.get("meta", {})) != prompt_style or (d.get("meta") or {}).get("example"):
            continue
        k = d["facts"].get("declared_stiffness")
        if k is None:
            continue
        out[float(k)].append({"path": path, "k": float(k), "seed": int(d["meta"]["seed"]),
                              "model_id": d["model_id"], "raw_text": d["raw_text"],
                              "prompt_hash": d["prompt_hash"],
                              "recorded_repairs": (d.get("validation") or {}).get("repairs", [])})
    return {k: sorted(v, key=lambda e: e["seed"]) for k, v in sorted(out.items())}


def approach_of(plan: dict[str, Any] | None) -> dict[str, float] | None:
    """The first (approach) phase of a plan: its largest tracking weight, its action prior
    along the press axis (-z) and how far above the cap its goal sits (standoff along -n
    plus the vertical offset, for the button's n = (0, 0, -1)) [m]."""
    if not plan or not plan.get("phases"):
        return None
    ph = plan["phases"][0]
    c = ph["contact"]
    return {"q_max": max(ph["Q"]), "prior_down": 0.0 - ph["action_prior"][2] + 0.0,
            "goal_above_cap": c["standoff_m"] + c["vertical_offset_m"]}


def run_name(k: float, seed: int, config: str) -> str:
    return f"{C.k_label(k)}_plan-s{seed}_{config.replace(' ', '-')}"


def repair_kind(field: str) -> str:
    return ".".join(p for p in field.split(".") if not p.isdigit())


def logged_repairs(steps: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Repairs in a run's log: the first plan's (step 0) and every accepted revision's."""
    out = [dict(r, at="first plan") for r in steps[0].get("repairs", [])] if steps else []
    for r in steps:
        rev = r.get("revision") or {}
        if rev.get("outcome") == "accepted":
            out += [dict(x, at=f"revision t{r['step']}") for x in rev.get("repairs", [])]
    return out


def mean(xs: Sequence[float]) -> float | None:
    return statistics.mean(xs) if xs else None


def group_row(label: str, arm: str, g: list[EpisodeSummary], shares: list[dict[str, Any]],
              raws: set[str], plans: set[str], paper: dict[str, Any] | None) -> list[Any]:
    return [
        label, arm, f"{sum(s.success for s in g)}/{len(g)}",
        C.fmt(statistics.mean(s.in_band_ratio for s in g)),
        C.fmt(mean([x["share"] for x in shares])),
        C.fmt(mean([x["beyond_template_share"] for x in shares])),
        len(raws), len(plans),
        f"{sum(s.press_step is not None for s in g)}/{len(g)}",
        C.fmt(max(s.max_force_n for s in g)),
        "-" if paper is None else paper["success"],
        "-" if paper is None else C.fmt(paper["in_band_ratio"]),
    ]


TABLE_HEADER = ["k [N/m]", "arm", "success", "in-band ratio", "model share",
                "model share beyond template", "distinct raw plans", "distinct validated plans",
                "entered press phase", "max F_n max [N]", "paper success", "paper in-band ratio"]
RUN_HEADER = ["k", "plan seed", "arm", "plan used (seed)", "status", "steps", "steps in band",
              "in-band ratio", "max F_n", "first contact", "press step", "revisions m+r",
              "planner failures", "repairs first+revisions", "model share", "beyond template",
              "approach Q max", "approach prior down [m/step]", "approach goal above cap [m]",
              "Σ̂ err (success, else final)"]
KSWEEP_HEADER = ["K", "success", "in-band ratio", "model share", "model share beyond template",
                 "runs whose chosen plan is not their own", "distinct chosen plans",
                 "surrogate score s per candidate (median)"]


def candidates_of(pool: list[dict[str, Any]], i: int, k_count: int) -> list[dict[str, Any]]:
    """Run i's K candidates: its own plan, then the next K-1 of the pool (cyclic)."""
    return [pool[(i + j) % len(pool)] for j in range(min(k_count, len(pool)))]


def plot(path: Path, groups: dict[tuple[str, str], list[EpisodeSummary]], ks: list[str]) -> Path:
    plt = C.pyplot()
    labels = [*ks, "all"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    width = 0.8 / len(CONFIGS)
    for i, cfg in enumerate(CONFIGS):
        succ = [sum(s.success for s in groups[(lab, cfg)]) / len(groups[(lab, cfg)]) for lab in labels]
        ratio = [statistics.mean(s.in_band_ratio for s in groups[(lab, cfg)]) for lab in labels]
        x = [j + (i - (len(CONFIGS) - 1) / 2) * width for j in range(len(labels))]
        axes[0].bar(x, succ, width, label=cfg)
        axes[1].bar(x, ratio, width, label=cfg)
    for ax, title in zip(axes, ("success rate", "in-band ratio (steps in band / steps)"), strict=True):
        ax.set_xticks(range(len(labels)), [f"k={lab}" if lab != "all" else "all" for lab in labels])
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7)
    axes[0].axhline(1.0, color="k", lw=0.6, ls=":")
    fig.suptitle("Table II: what SmolLM2-135M contributes, arm by arm (spring_button)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    from forte_torch.planning import ScriptedPlanner
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.planning.share import model_share
    from forte_torch.runner.verify import VerifyConfig, score_plans, surrogate_start

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "table2_validator_ablation")
    p.add_argument("--plans-dir", type=Path, default=C.PLANS_DIR)
    p.add_argument("--plans-per-k", type=int, default=None, help="use the first N plans per k")
    p.add_argument("--prompt-style", default="full", choices=("full", "compact"),
                   help="whose plans: full (the 18 plans of the paper's prompt format, the "
                        "default here) or compact (the default planner's; see table2_tasks.py)")
    p.add_argument("--verify-k", type=int, default=8, help="K of the verified arm (8)")
    p.add_argument("--k-sweep", action="store_true",
                   help="also run verification with K in {1, 2, 4, 8} (its own table)")
    args = p.parse_args(argv)
    C.resolve_out(args, "table2_validator_ablation")
    t0 = time.perf_counter()
    entries = cache_entries(args.plans_dir, args.prompt_style)
    if not entries:
        raise SystemExit(f"no spring_button cache entries in {args.plans_dir}")
    if args.tiny:
        entries = {200.0: entries[200.0][:1]} if 200.0 in entries else dict([next(iter(entries.items()))])
    elif args.plans_per_k:
        entries = {k: v[: args.plans_per_k] for k, v in entries.items()}
    prompts = {e["prompt_hash"] for es in entries.values() for e in es}
    if len(prompts) != 1:
        raise SystemExit(f"the plans come from {len(prompts)} prompts; verification pools one prompt's samples")
    # every run's plan, in one pool: the prompt never contains k, so each is a sample for any k
    pool = sorted((e for es in entries.values() for e in es), key=lambda e: e["seed"])
    index = {id(e): i for i, e in enumerate(pool)}
    ks_needed = [1, 2, 4, 8] if args.k_sweep else []
    vcfg = VerifyConfig(steps=40, num_samples=32, horizon=8) if args.tiny else VerifyConfig()

    # ---- validate every pool plan at every k, score it by the surrogate episode
    validated: dict[tuple[float, int], Any] = {}
    scores: dict[tuple[float, int], Any] = {}
    score_s: list[float] = []
    tmpl: dict[float, Any] = {}
    for k in entries:
        facts = scene_facts("spring_button", k=k)
        tmpl[k] = process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text, facts).plan
        outs = {j: process_raw_text(e["raw_text"], facts, checks="full") for j, e in enumerate(pool)}
        validated.update({(k, j): o for j, o in outs.items()})
        if args.verify_k > 1 or args.k_sweep:
            ok = [j for j, o in outs.items() if o.ok]
            ts = time.perf_counter()
            start = surrogate_start({"scene": "spring_button", "scene_params": {"k": k}})
            sc = score_plans([outs[j].plan for j in ok], start, vcfg)  # batch-independent scores
            score_s.append((time.perf_counter() - ts) / max(len(ok), 1))
            scores.update({(k, j): s for j, s in zip(ok, sc, strict=True)})

    def choose(k: float, i: int, kk: int) -> tuple[int, list[dict[str, Any]]]:
        cands = [index[id(c)] for c in candidates_of(pool, i, kk)]
        scored = [j for j in cands if (k, j) in scores]
        best = min(scored, key=lambda j: scores[(k, j)].rank_key) if scored and kk > 1 else cands[0]
        return best, [{"seed": pool[j]["seed"], "valid": validated[(k, j)].ok,
                       "score": scores[(k, j)].to_dict() if (k, j) in scores else None} for j in cands]

    runs, meta = [], {}

    def add(name: str, k: float, e: dict[str, Any], arm: str, rules: str | None,
            used: dict[str, Any] | None, extra: dict[str, Any]) -> None:
        planner = (C.planner_options("scripted") if used is None
                   else C.planner_options("file", plan_file=used["path"]))
        runs.append(C.episode(name, tiny=args.tiny, scene="spring_button", scene_params={"k": k},
                              planner=planner, use_validator=rules is not None,
                              validator_rules=rules or "full", seed=e["seed"]))
        meta[name] = (k, e, arm, used, extra)

    for k, es in entries.items():
        for e in es:
            i = index[id(e)]
            for arm, rules in ARMS.items():
                if arm == "verified":
                    best, cands = choose(k, i, args.verify_k)
                    add(run_name(k, e["seed"], arm), k, e, arm, rules, pool[best],
                        {"K": args.verify_k, "candidates": cands})
                else:
                    add(run_name(k, e["seed"], arm), k, e, arm, rules,
                        None if arm == "template" else e, {})
            for kk in ks_needed:
                if kk in (1, args.verify_k):
                    continue  # K = 1 is full_rules, K = verify_k the verified arm
                best, cands = choose(k, i, kk)
                add(run_name(k, e["seed"], f"verified-K{kk}"), k, e, f"K{kk}", "full", pool[best],
                    {"K": kk, "candidates": cands})
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)

    groups: dict[tuple[str, str], list[EpisodeSummary]] = defaultdict(list)
    share_of: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    raws_of: dict[tuple[str, str], set[str]] = defaultdict(set)
    plans_of: dict[tuple[str, str], set[str]] = defaultdict(set)
    run_rows, repair_rows = [], []
    repair_counts: dict[str, Counter] = defaultdict(Counter)
    per_run: dict[str, Any] = {}
    for name, (k, e, arm, used, extra) in meta.items():
        s = summaries[name]
        facts = scene_facts("spring_button", k=k)
        if used is None:
            raw, plan, proposal = None, tmpl[k], None
        else:
            out = process_raw_text(used["raw_text"], facts, checks=ARMS.get(arm, "full") or False)
            raw, plan, proposal = used["raw_text"], out.plan, out.schema_plan
        share = model_share(proposal, plan, template=tmpl[k]).to_dict() if plan is not None else None
        for lab in (f"{k:g}", "all"):
            groups[(lab, arm)].append(s)
            if share is not None:
                share_of[(lab, arm)].append(share)
            raws_of[(lab, arm)].add(raw or "template")
            plans_of[(lab, arm)].add(plan.model_dump_json() if plan is not None else "none")
        reps = logged_repairs(C.steps_of(s))
        first = [r for r in reps if r["at"] == "first plan"]
        if arm in ARMS:
            for r in first:
                repair_counts[f"{k:g}/{arm}"][repair_kind(r["field"])] += 1
            for r in reps:
                repair_rows.append([f"{k:g}", e["seed"], arm, r["at"], r["field"],
                                    json.dumps(r["old"]), json.dumps(r["new"]), r["reason"]])
        ap = approach_of(None if plan is None else plan.model_dump(mode="json")) or {}
        run_rows.append([f"{k:g}", e["seed"], arm, "template" if used is None else used["seed"],
                         s.status, s.steps, s.steps_in_band, C.fmt(s.in_band_ratio),
                         C.fmt(s.max_force_n), C.fmt(s.first_contact_step, "d"),
                         C.fmt(s.press_step, "d"), f"{s.revisions_model}+{s.revisions_rule}",
                         s.planner_failures, f"{len(first)}+{len(reps) - len(first)}",
                         C.fmt(None if share is None else share["share"]),
                         C.fmt(None if share is None else share["beyond_template_share"]),
                         C.fmt(ap.get("q_max"), "g"), C.fmt(ap.get("prior_down"), ".3f"),
                         C.fmt(ap.get("goal_above_cap"), ".3f"), C.pct(C.press_error(s))])
        per_run[name] = {"summary": s.to_dict(), "arm": arm,
                         "plan_file": None if used is None else used["path"].name,
                         "plan_seed": e["seed"], "used_seed": None if used is None else used["seed"],
                         "model_share": share, "repairs": reps, **extra}
    ks = [f"{k:g}" for k in entries]
    rows = []
    for lab in [*ks, "all"]:
        for arm in ARMS:
            paper = C.PAPER_TABLE2.get(PAPER_OF.get(arm, "")) if lab == "all" else None
            rows.append(group_row(lab, arm, groups[(lab, arm)], share_of[(lab, arm)],
                                  raws_of[(lab, arm)], plans_of[(lab, arm)], paper))
    ksweep_rows = []
    if args.k_sweep:
        for kk in ks_needed:
            arm = "full_rules" if kk == 1 else ("verified" if kk == args.verify_k else f"K{kk}")
            g, sh = groups[("all", arm)], share_of[("all", arm)]
            moved = sum(1 for n, m in meta.items() if m[2] == arm and m[3] is not None and m[3]["seed"] != m[1]["seed"])
            ksweep_rows.append([kk, f"{sum(x.success for x in g)}/{len(g)}",
                                C.fmt(statistics.mean(x.in_band_ratio for x in g)),
                                C.fmt(mean([x["share"] for x in sh])),
                                C.fmt(mean([x["beyond_template_share"] for x in sh])),
                                f"{moved}/{len(g)}", len(raws_of[("all", arm)]),
                                C.fmt(statistics.median(score_s) if score_s else None)])
    kinds = sorted({kind for c in repair_counts.values() for kind in c})
    cols = [f"{k}/{arm}" for k in ks for arm in ("paper_rules", "full_rules")]
    rep_header = ["repair (field)", *[f"k={c}" for c in cols]]
    rep_rows = [[kind, *[repair_counts[c][kind] for c in cols]] for kind in kinds]
    rep_rows.append(["total", *[sum(repair_counts[c].values()) for c in cols]])

    C.write_csv(args.out / "table2.csv", TABLE_HEADER, rows)
    C.write_csv(args.out / "runs.csv", RUN_HEADER, run_rows)
    C.write_csv(args.out / "repairs.csv", ["k", "plan seed", "arm", "at", "field", "old",
                                           "new", "reason"], repair_rows)
    if ksweep_rows:
        C.write_csv(args.out / "ksweep.csv", KSWEEP_HEADER, ksweep_rows)
    model = sorted({e["model_id"] for es in entries.values() for e in es})
    n_per = {f"{k:g}": len(v) for k, v in entries.items()}
    md = [f"# Table II: what the model contributes ({', '.join(model)} plans)", "",
          f"Plans per k: {n_per} (sampling seeds {sorted(e['seed'] for e in pool)}); each run's "
          "episode seed is its plan's seed. Verified arm: K = "
          f"{args.verify_k} candidates of the same prompt, scored by the surrogate episode "
          f"({vcfg.steps} steps, N = {vcfg.num_samples}, H = {vcfg.horizon}). Model share: "
          "the fraction of the first plan's cost-relevant values that are the model's own "
          "after repair; beyond template: the model's own and unlike the scripted template's. "
          "The paper's Table II (3 runs, one per k) sits beside our overall rows.", "",
          C.markdown_table(TABLE_HEADER, rows), ""]
    if ksweep_rows:
        md += ["Plan verification, K candidates per run (all k; K = 1 is full_rules):", "",
               C.markdown_table(KSWEEP_HEADER, ksweep_rows), ""]
    md += ["Validator repairs of the first plan (as logged at step 0 of each run), by field:",
           "", C.markdown_table(rep_header, rep_rows), "", "Per run:", "",
           C.markdown_table(RUN_HEADER, run_rows)]
    (args.out / "table2.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    png = plot(args.out / "table2.png", groups, ks)
    wall = time.perf_counter() - t0
    C.write_json(args.out / "table2.json", {"models": model, "paper": C.PAPER_TABLE2,
                                            "arms": list(ARMS), "verify_k": args.verify_k,
                                            "verify_config": vcfg.__dict__, "runs": per_run,
                                            "surrogate_s_per_candidate": score_s,
                                            "repair_counts": repair_counts, "wall_s": round(wall, 2)})
    print("\n".join(md[2:8 + (4 if ksweep_rows else 0)]))
    print(f"\nwrote {args.out / 'table2.md'} and {png.name} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
