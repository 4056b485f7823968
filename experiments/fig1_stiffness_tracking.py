"""Fig. 1: the stiffness estimate along the press axis in the closed loop, for both revision
policies.

For k ∈ {50, 200, 800} N/m (spring_button, scripted planner, riemannian estimator, validator
on) it plots n^T Σ̂ n (solid) and Σ̂_max (dotted) against the control steps since first
contact, with the true k dashed, on a log axis. Two rows:

* reset (the paper's code): every accepted plan revision re-initialises Σ̂ to the new
  plan's prior (``keep_matrix=False``);
* kept (ours): a revision keeps Σ̂ and changes only the prior topology (``keep_matrix=True``).

Revisions are real, not forced: the monitor asks the planner again every 20 steps
(``monitor.revision_period``, the paper's policy), and the scripted planner's revision picks
the prior level from Σ̂'s largest eigenvalue. Vertical lines mark accepted revisions. If
no run revised, the script says so (the two rows are then the same episode) and
``--revision-period`` makes them more frequent.

    python experiments/fig1_stiffness_tracking.py [--out results/fig1_stiffness_tracking]

Writes fig1_stiffness_tracking.png, fig1.csv (per run: revisions, Σ̂ before/after each,
success, Σ̂ error) and fig1.json under --out.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

from forte_torch.runner import EpisodeSummary

POLICIES = {"reset": False, "kept": True}
POLICY_TITLES = {"reset": "reset to prior on revision (paper's code)",
                 "kept": "kept matrix on revision (ours)"}

Run = tuple[EpisodeSummary, list[dict[str, Any]]]


def plot_stiffness_tracking(path: Path, runs: Mapping[str, Mapping[float, Run]]) -> Path:
    """Draw Fig. 1: one row per policy, one column per k.

    Args:
        path: the PNG to write.
        runs: ``{policy: {k: (summary, step records)}}``, policy in ``reset`` / ``kept``.
    """
    plt = C.pyplot()
    policies = [p for p in ("reset", "kept") if p in runs] or list(runs)
    ks = sorted({k for p in policies for k in runs[p]})
    fig, axes = plt.subplots(len(policies), len(ks), figsize=(4.2 * len(ks), 3.2 * len(policies)),
                             squeeze=False, sharey=True)
    for i, pol in enumerate(policies):
        for j, k in enumerate(ks):
            ax = axes[i][j]
            if k not in runs[pol]:
                ax.set_visible(False)
                continue
            s, steps = runs[pol][k]
            t0 = s.first_contact_step if s.first_contact_step is not None else 0
            recs = [r for r in steps if r["step"] >= t0]
            x = [r["step"] - t0 for r in recs]
            ax.plot(x, [r["sigma_press"] for r in recs], color="tab:blue",
                    label=r"$n^T\hat\Sigma n$ (press axis)")
            ax.plot(x, [r["sigma_eig"][-1] for r in recs], ":", color="tab:purple",
                    label=r"$\hat\Sigma_{max}$")
            ax.axhline(k, color="k", ls="--", lw=1, label=f"true k = {k:g} N/m")
            for rs in C.revision_steps(recs):
                ax.axvline(rs - t0, color="tab:orange", lw=0.8, alpha=0.7)
            if s.success_step is not None:
                ax.axvline(s.success_step - t0, color="tab:green", lw=1.2, ls="-.",
                           label="success")
            ax.set_yscale("log")
            ax.set_title(f"{pol}: k = {k:g} N/m ({s.status})", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{POLICY_TITLES.get(pol, pol)}\nstiffness [N/m]", fontsize=8)
            if i == len(policies) - 1:
                ax.set_xlabel("control steps since first contact")
            if i == 0 and j == 0:
                ax.plot([], [], color="tab:orange", lw=0.8, label="plan revision")
                ax.legend(fontsize=7, loc="best")
    fig.suptitle("Fig. 1: stiffness estimate in the closed loop (spring_button)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def revision_effects(steps: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """For each accepted revision: its step, n^T Σ̂ n the step before and at it, the new
    prior topology, and whether Σ̂ was re-initialised to that prior (``reset``)."""
    import torch

    from forte_torch.estimation import prior_matrix

    out = []
    prev = None
    for r in steps:
        if r["step"] in C.revision_steps([r]):
            top = tuple(r.get("topology") or ())
            sig = torch.tensor(r["sigma_hat"], dtype=torch.float64)
            reset = bool(top) and bool(torch.allclose(
                sig, prior_matrix(top, dtype=torch.float64), rtol=1e-6, atol=1e-6))
            out.append({"step": r["step"], "before": prev, "after": r["sigma_press"],
                        "topology": list(top), "reset": reset})
        prev = r["sigma_press"]
    return out


def tracking_rows(runs: Mapping[str, Mapping[float, Run]]) -> tuple[list[str], list[list[Any]]]:
    header = ["policy", "k", "status", "steps", "first contact", "revisions (model+rule)",
              "Σ̂ press at revisions (before->after)", "Σ̂ press at success", "Σ̂ err at success",
              "Σ̂ press final"]
    rows = []
    for pol, by_k in runs.items():
        for k in sorted(by_k):
            s, steps = by_k[k]
            eff = revision_effects(steps)
            jumps = "; ".join(f"t{e['step']}: {C.fmt(e['before'], '.0f')}->{C.fmt(e['after'], '.0f')}"
                              for e in eff) or "none"
            rows.append([pol, f"{k:g}", s.status, s.steps, C.fmt(s.first_contact_step, "d"),
                         f"{s.revisions_model}+{s.revisions_rule}", jumps,
                         C.fmt(s.sigma_press_at_success, ".1f"),
                         C.pct(s.sigma_press_rel_error_at_success), C.fmt(s.sigma_press, ".1f")])
    return header, rows


def describe(runs: Mapping[str, Mapping[float, Run]]) -> str:
    """One paragraph saying what happened to the two policies."""
    n_rev = sum(len(revision_effects(steps)) for by_k in runs.values() for _, steps in by_k.values())
    if n_rev == 0:
        return ("No run revised its plan, so both policies ran the same episode; rerun with a "
                "smaller --revision-period to force periodic revisions.")
    lines = [f"{n_rev} accepted plan revisions in all (periodic every revision_period steps "
             "and on monitor events)."]
    for pol, by_k in runs.items():
        parts = []
        for k in sorted(by_k):
            s, steps = by_k[k]
            eff = revision_effects(steps)
            resets = sum(e["reset"] for e in eff)
            parts.append(f"k={k:g}: {s.status} in {s.steps} steps, {len(eff)} revisions, "
                         f"{resets} re-initialised Σ̂ to the prior, Σ̂ err "
                         f"{C.pct(C.press_error(s))}")
        lines.append(f"{pol}: " + "; ".join(parts))
    return "\n".join(lines)


def fig1_runs(ks: Sequence[float], *, planner: str, tiny: bool, seed: int = 0,
              revision_period: int | None = None) -> list[dict[str, Any]]:
    runs = []
    for pol, keep in POLICIES.items():
        for k in ks:
            extra: dict[str, Any] = {}
            if revision_period is not None:
                extra["monitor"] = {"revision_period": revision_period}
            runs.append(C.episode(f"{C.k_label(k)}_{pol}_seed={seed}", tiny=tiny,
                                  scene="spring_button", scene_params={"k": k},
                                  planner=C.planner_options(planner, seed=seed),
                                  keep_matrix=keep, seed=seed, **extra))
    return runs


def by_policy(summaries: Mapping[str, EpisodeSummary], ks: Sequence[float], seed: int = 0
              ) -> dict[str, dict[float, Run]]:
    out: dict[str, dict[float, Run]] = {}
    for pol in POLICIES:
        for k in ks:
            s = summaries[f"{C.k_label(k)}_{pol}_seed={seed}"]
            out.setdefault(pol, {})[k] = (s, C.steps_of(s))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "fig1_stiffness_tracking")
    p.add_argument("--planner", choices=("scripted", "smollm2", "cache"), default="scripted")
    p.add_argument("--ks", type=float, nargs="+", default=list(C.KS))
    p.add_argument("--revision-period", type=int, default=None,
                   help="monitor.revision_period (default: the runner's, 20 steps)")
    args = p.parse_args(argv)
    C.resolve_out(args, "fig1_stiffness_tracking")
    t0 = time.perf_counter()
    ks = [200.0] if args.tiny else args.ks
    runs = fig1_runs(ks, planner=args.planner, tiny=args.tiny, revision_period=args.revision_period)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    data = by_policy(summaries, ks)
    png = plot_stiffness_tracking(args.out / "fig1_stiffness_tracking.png", data)
    header, rows = tracking_rows(data)
    C.write_csv(args.out / "fig1.csv", header, rows)
    text = describe(data)
    C.write_json(args.out / "fig1.json", {
        "description": text,
        "runs": {pol: {f"{k:g}": {"summary": s.to_dict(), "revisions": revision_effects(st)}
                       for k, (s, st) in by_k.items()} for pol, by_k in data.items()}})
    print(C.markdown_table(header, rows))
    print(text)
    print(f"wrote {png} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
