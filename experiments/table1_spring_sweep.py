"""Table I, Fig. 1 and Fig. 2 from one spring-button sweep (the README's main command).

spring_button at k ∈ {50, 200, 800} N/m, the riemannian estimator (eq. 2 with the
normalised step, the runner's default), the validator on, the scripted planner by default
(no model needed; ``--planner smollm2`` runs the real local SmolLM2, ``--planner cache``
replays the shipped SmolLM2 plans in experiments/plans). The estimate steers the MPPI:
the controller never sees the true k (only the validator reads the declared k, as the
paper allows; the evaluation uses it to score).

Runs, each in its own folder under --out/runs (finished runs are reused; Ctrl-C and rerun
resumes):
  * k × seeds 0..S-1 with Σ̂ kept across revisions (ours): seed 0 is Table I's row, the
    seeds give the spread;
  * k × seed 0 with Σ̂ reset to the prior on each revision (the paper's code), for Fig. 1.

Writes under --out: table1.csv / table1.md (ours beside the paper's: success, steps,
steps in band, max F_n, revisions, and our Σ̂ press-axis error at the success step),
table1_seeds.csv (over seeds), table1.json, fig1_stiffness_tracking.png and
fig2_force_band.png.

    python experiments/table1_spring_sweep.py [--planner scripted|smollm2|cache] [--seeds 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C
from fig1_stiffness_tracking import by_policy, describe, fig1_runs, plot_stiffness_tracking
from fig2_force_band import plot_force_band

from forte_torch.runner import EpisodeSummary

TABLE1_HEADER = [
    "k [N/m]", "success (paper / ours)", "steps (paper / ours)", "steps in band (paper / ours)",
    "max F_n [N] (paper / ours)", "revisions (paper / ours m+r)", "band [N]",
    "Σ̂ press at success [N/m]", "Σ̂ press err at success",
]
SEEDS_HEADER = [
    "k [N/m]", "success", "steps mean", "steps in band mean", "in-band ratio mean",
    "max F_n mean [N]", "revisions mean", "Σ̂ err at success (per seed)", "|Σ̂ err| max",
]


def kept_name(k: float, seed: int) -> str:
    return f"{C.k_label(k)}_kept_seed={seed}"


def table1_rows(main: dict[float, EpisodeSummary]) -> list[list[Any]]:
    rows = []
    for k in sorted(main):
        s = main[k]
        p = C.PAPER_TABLE1.get(k)
        band = "-" if s.band is None else f"[{s.band[0]:.2f}, {s.band[1]:.2f}]"

        def pair(paper: Any, ours: str, spec: str = "d") -> str:
            return f"{C.fmt(paper, spec)} / {ours}" if p is not None else f"- / {ours}"

        rows.append([
            f"{k:g}", pair("yes" if p else None, "yes" if s.success else f"no ({s.status})", "s"),
            pair(p and p["steps"], str(s.steps)),
            pair(p and p["steps_in_band"], str(s.steps_in_band)),
            pair(p and p["max_force_n"], f"{s.max_force_n:.2f}", ".2f"),
            pair(p and p["revisions"], f"{s.revisions_model}+{s.revisions_rule}"),
            band, C.fmt(s.sigma_press_at_success, ".1f"), C.pct(s.sigma_press_rel_error_at_success),
        ])
    return rows


def seeds_rows(groups: dict[float, list[EpisodeSummary]]) -> list[list[Any]]:
    rows = []
    for k in sorted(groups):
        g = groups[k]
        errs = [s.sigma_press_rel_error_at_success for s in g]
        known = [abs(e) for e in errs if e is not None]
        rows.append([
            f"{k:g}", f"{sum(s.success for s in g)}/{len(g)}",
            C.fmt(statistics.mean(s.steps for s in g), ".1f"),
            C.fmt(statistics.mean(s.steps_in_band for s in g), ".1f"),
            C.fmt(statistics.mean(s.in_band_ratio for s in g)),
            C.fmt(statistics.mean(s.max_force_n for s in g)),
            C.fmt(statistics.mean(s.revisions_model + s.revisions_rule for s in g), ".1f"),
            " ".join(C.pct(e) for e in errs), C.pct(max(known)) if known else "-",
        ])
    return rows


def targets(main: dict[float, EpisodeSummary]) -> list[str]:
    """The issue's targets, measured (met or not)."""
    ok = sum(s.success for s in main.values())
    lines = [f"target 3/3 success with the validator: {ok}/{len(main)} "
             f"({'met' if ok == len(main) == 3 else 'NOT met' if len(main) == 3 else 'partial sweep'})"]
    within = []
    for k in sorted(main):
        e = main[k].sigma_press_rel_error_at_success
        within.append(e is not None and abs(e) <= 0.10)
        lines.append(f"  k={k:g}: Σ̂ press err at success {C.pct(e)} "
                     f"({'within' if within[-1] else 'NOT within'} ±10 %)")
    lines.insert(1, f"target Σ̂ press within ±10 % of k at the success step for every k: "
                 f"{'met' if all(within) else 'NOT met'}")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "table1_spring_sweep")
    p.add_argument("--planner", choices=("scripted", "smollm2", "cache"), default="scripted",
                   help="scripted (default, no model), smollm2 (real local model), cache "
                        "(the shipped SmolLM2 plans)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per k for the spread (default 3)")
    p.add_argument("--revision-period", type=int, default=None,
                   help="monitor.revision_period for every run (default: the runner's, 20 steps)")
    p.add_argument("--ks", type=float, nargs="+", default=list(C.KS))
    args = p.parse_args(argv)
    C.resolve_out(args, "table1_spring_sweep")
    t0 = time.perf_counter()
    ks = [200.0] if args.tiny else args.ks
    seeds = 1 if args.tiny else max(1, args.seeds)

    runs = [r for r in fig1_runs(ks, planner=args.planner, tiny=args.tiny,  # seed 0, both policies
                                 revision_period=args.revision_period)]
    for k in ks:
        for seed in range(1, seeds):
            runs.append(C.episode(kept_name(k, seed), tiny=args.tiny, scene="spring_button",
                                  scene_params={"k": k},
                                  planner=C.planner_options(args.planner, seed=seed), seed=seed,
                                  **({"monitor": {"revision_period": args.revision_period}}
                                     if args.revision_period is not None else {})))
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)

    main_runs = {k: summaries[kept_name(k, 0)] for k in ks}
    groups = {k: [summaries[kept_name(k, s)] for s in range(seeds)] for k in ks}
    rows = table1_rows(main_runs)
    srows = seeds_rows(groups)
    C.write_csv(args.out / "table1.csv", TABLE1_HEADER, rows)
    C.write_csv(args.out / "table1_seeds.csv", SEEDS_HEADER, srows)
    md = [f"# Table I: spring_button, planner {args.planner}, riemannian estimator, validator on",
          "", "Seed 0, Σ̂ kept across revisions (ours) beside the paper's numbers:", "",
          C.markdown_table(TABLE1_HEADER, rows), "",
          f"Over seeds 0..{seeds - 1} (same config):", "", C.markdown_table(SEEDS_HEADER, srows),
          "", *targets(main_runs)]
    (args.out / "table1.md").write_text("\n".join(md) + "\n", encoding="utf-8")

    fig_data = by_policy(summaries, ks)
    fig1 = plot_stiffness_tracking(args.out / "fig1_stiffness_tracking.png", fig_data)
    fig2 = plot_force_band(args.out / "fig2_force_band.png", fig_data["kept"])
    fig1_text = describe(fig_data)
    wall = time.perf_counter() - t0
    C.write_json(args.out / "table1.json", {
        "planner": args.planner, "ks": ks, "seeds": seeds, "paper": C.PAPER_TABLE1,
        "runs": {name: s.to_dict() for name, s in summaries.items()},
        "targets": targets(main_runs), "fig1": fig1_text, "wall_s": round(wall, 2)})
    print("\n".join(md[2:]))
    print("\nFig. 1:", fig1_text)
    print(f"\nwrote {args.out / 'table1.md'}, {fig1.name}, {fig2.name} under {args.out} "
          f"({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
