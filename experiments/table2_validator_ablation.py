"""Table II: the typed validator's effect on plans from the real local model (SmolLM2).

For every shipped SmolLM2-135M plan in experiments/plans (4 sampled plans per k ∈ {50, 200,
800}, see experiments/plans/README.md) it runs the spring_button episode twice: with the
validator (the full system) and without it (the raw model plan, schema-checked only). Both
go through the same parse -> schema -> (validator) path from the same raw model text, so
the only difference is the validator.

Planner (``--planner``):
  * ``file`` (default, no model needed): each run replays its cache entry's raw text at
    every planner call, the first plan and each revision (the monitor still asks every 20
    steps and on events); the replayed text is re-validated (or not) each time.
  * ``cache``: the cache keyed by prompt; the first call hits, revision prompts (which carry
    the current plan and metrics) miss and count as planner failures, after which the
    monitor's rule edits take over.
  * ``smollm2``: the real model regenerates every plan (the first and each revision) with
    the entry's sampling seed (slow: about 1.5 min per call on 2 CPU cores).

Writes under --out: table2.csv / table2.md (per k and overall, with the paper's Table II
beside ours), runs.csv (one row per run), repairs.csv (what the validator changed, by
field, from the runs' logs), table2.json and table2.png.

    python experiments/table2_validator_ablation.py [--planner file|cache|smollm2]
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

#: config -> validator rule set (None: no validator). "validator" is ours: the paper's
#: rules plus the contact-target contract; "paper rules" is the paper's rule set alone.
CONFIGS: dict[str, str | None] = {"validator": "full", "paper rules": "paper", "no validator": None}


def cache_entries(plans_dir: Path) -> dict[float, list[dict[str, Any]]]:
    """Cache entries (path, k, seed, model, recorded repairs) grouped by k, sorted by seed."""
    out: dict[float, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(plans_dir.glob("*.json")):
        if path.name.endswith(".plan.json"):
            continue
        d = json.loads(path.read_text(encoding="utf-8"))
        if "raw_text" not in d or d.get("raw_text") is None:
            continue
        k = d["facts"].get("declared_stiffness")
        if k is None or d.get("scene") != "spring_button":
            continue
        facts = scene_facts("spring_button", k=float(k))
        approach = {}
        for cfg, rules in CONFIGS.items():
            outcome = process_raw_text(d["raw_text"], facts, validate=rules or False)
            approach[cfg] = approach_of(None if outcome.plan is None else outcome.plan.model_dump(mode="json"))
        out[float(k)].append({"path": path, "k": float(k), "seed": int(d["meta"]["seed"]),
                              "model_id": d["model_id"],
                              "recorded_repairs": (d.get("validation") or {}).get("repairs", []),
                              "approach": approach})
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


def group_row(label: str, config: str, g: list[EpisodeSummary], paper: dict[str, Any] | None
              ) -> list[Any]:
    return [
        label, config, f"{sum(s.success for s in g)}/{len(g)}",
        C.fmt(statistics.mean(s.in_band_ratio for s in g)),
        f"{sum(s.first_contact_step is not None for s in g)}/{len(g)}",
        f"{sum(s.press_step is not None for s in g)}/{len(g)}",
        C.fmt(statistics.mean(s.max_force_n for s in g)), C.fmt(max(s.max_force_n for s in g)),
        "-" if paper is None else paper["success"],
        "-" if paper is None else C.fmt(paper["in_band_ratio"]),
    ]


TABLE_HEADER = ["k [N/m]", "config", "success", "in-band ratio", "reached contact",
                "entered press phase", "max F_n mean [N]", "max F_n max [N]",
                "paper success", "paper in-band ratio"]
RUN_HEADER = ["k", "plan seed", "config", "status", "steps", "steps in band", "in-band ratio",
              "max F_n", "first contact", "press step", "revisions m+r", "planner failures",
              "repairs first+revisions", "approach Q max", "approach prior down [m/step]",
              "approach goal above cap [m]", "Σ̂ err (success, else final)"]


def plot(path: Path, groups: dict[tuple[str, str], list[EpisodeSummary]], ks: list[str]) -> Path:
    plt = C.pyplot()
    labels = [*ks, "all"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.3))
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
        ax.legend(fontsize=8)
    axes[0].axhline(1.0, color="k", lw=0.6, ls=":")
    fig.suptitle("Table II: validator ablation with real SmolLM2-135M plans (spring_button)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "table2_validator_ablation")
    p.add_argument("--planner", choices=("file", "cache", "smollm2"), default="file")
    p.add_argument("--plans-dir", type=Path, default=C.PLANS_DIR)
    p.add_argument("--plans-per-k", type=int, default=4)
    p.add_argument("--seed", type=int, default=0, help="episode (MPPI) seed")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    entries = cache_entries(args.plans_dir)
    if not entries:
        raise SystemExit(f"no spring_button cache entries in {args.plans_dir}")
    if args.tiny:
        entries = {200.0: entries[200.0][:1]} if 200.0 in entries else dict([next(iter(entries.items()))])
    else:
        entries = {k: v[: args.plans_per_k] for k, v in entries.items()}

    runs, meta = [], {}
    for k, es in entries.items():
        for e in es:
            for cfg, rules in CONFIGS.items():
                name = run_name(k, e["seed"], cfg)
                planner = (C.planner_options("file", plan_file=e["path"]) if args.planner == "file"
                           else C.planner_options(args.planner, seed=e["seed"]))
                runs.append(C.episode(name, tiny=args.tiny, scene="spring_button",
                                      scene_params={"k": k}, planner=planner,
                                      use_validator=rules is not None,
                                      validator_rules=rules or "full", seed=args.seed))
                meta[name] = (k, e, cfg)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)

    groups: dict[tuple[str, str], list[EpisodeSummary]] = defaultdict(list)
    run_rows, repair_rows = [], []
    repair_counts: dict[str, Counter] = defaultdict(Counter)
    per_run: dict[str, Any] = {}
    for name, (k, e, cfg) in meta.items():
        s = summaries[name]
        groups[(f"{k:g}", cfg)].append(s)
        groups[("all", cfg)].append(s)
        reps = logged_repairs(C.steps_of(s))
        first = [r for r in reps if r["at"] == "first plan"]
        for r in first:
            repair_counts[f"{k:g}"][repair_kind(r["field"])] += 1
        for r in reps:
            repair_rows.append([f"{k:g}", e["seed"], cfg, r["at"], r["field"],
                                json.dumps(r["old"]), json.dumps(r["new"]), r["reason"]])
        ap = e["approach"][cfg] or {}
        run_rows.append([f"{k:g}", e["seed"], cfg, s.status, s.steps, s.steps_in_band,
                         C.fmt(s.in_band_ratio), C.fmt(s.max_force_n),
                         C.fmt(s.first_contact_step, "d"), C.fmt(s.press_step, "d"),
                         f"{s.revisions_model}+{s.revisions_rule}", s.planner_failures,
                         f"{len(first)}+{len(reps) - len(first)}", C.fmt(ap.get("q_max"), "g"),
                         C.fmt(ap.get("prior_down"), ".3f"), C.fmt(ap.get("goal_above_cap"), ".3f"),
                         C.pct(C.press_error(s))])
        per_run[name] = {"summary": s.to_dict(), "plan_file": e["path"].name,
                         "repairs": reps, "recorded_repairs": len(e["recorded_repairs"])}
    ks = [f"{k:g}" for k in entries]
    rows = []
    for lab in [*ks, "all"]:
        for cfg in CONFIGS:
            paper = C.PAPER_TABLE2.get(cfg) if lab == "all" else None
            rows.append(group_row(lab, cfg, groups[(lab, cfg)], paper))
    kinds = sorted({kind for c in repair_counts.values() for kind in c})
    rep_header = ["repair (field)", *[f"k={k}" for k in ks], "all"]
    rep_rows = [[kind, *[repair_counts[k][kind] for k in ks],
                 sum(repair_counts[k][kind] for k in ks)] for kind in kinds]
    rep_rows.append(["total", *[sum(repair_counts[k].values()) for k in ks],
                     sum(sum(c.values()) for c in repair_counts.values())])

    C.write_csv(args.out / "table2.csv", TABLE_HEADER, rows)
    C.write_csv(args.out / "runs.csv", RUN_HEADER, run_rows)
    C.write_csv(args.out / "repairs.csv", ["k", "plan seed", "config", "at", "field", "old",
                                           "new", "reason"], repair_rows)
    model = sorted({e["model_id"] for es in entries.values() for e in es})
    n_per = {k: len(v) for k, v in entries.items()}
    md = [f"# Table II: validator ablation, {', '.join(model)} plans (planner mode {args.planner})",
          "", f"Plans per k: {n_per}; episode seed {args.seed}. The paper's Table II (3 runs, one "
          "per k) sits beside our overall row.", "", C.markdown_table(TABLE_HEADER, rows), "",
          "Validator repairs of the first plan (as logged at step 0 of each run), by field "
          "(each accepted revision replays the same text and repeats them; repairs.csv lists "
          "all):",
          "", C.markdown_table(rep_header, rep_rows), "", "Per run (the approach columns "
          "describe the first phase of the plan the run used; the scripted template's approach "
          "has Q = (400, 400, 200), a 0.01 m/step downward prior and its goal 0.02 m below the "
          "cap):", "", C.markdown_table(RUN_HEADER, run_rows)]
    (args.out / "table2.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    png = plot(args.out / "table2.png", groups, ks)
    wall = time.perf_counter() - t0
    C.write_json(args.out / "table2.json", {"planner": args.planner, "models": model,
                                            "paper": C.PAPER_TABLE2, "runs": per_run,
                                            "repair_counts": repair_counts, "wall_s": round(wall, 2)})
    print("\n".join(md[2:]))
    print(f"\nwrote {args.out / 'table2.md'} and {png.name} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
