"""Estimator ablation in the closed loop (the paper's open direction: a Euclidean step with
eigenvalue clipping and a diagonal stiffness against eq. 2).

Estimators (each the controller's only source of stiffness; the true k is never fed back):
  * ``riemannian``: eq. (2) with the paper's fixed η = 5e-3;
  * ``riemannian+normalized``: eq. (2) with the scale-invariant step η₀/‖Σ̂δ‖² (the runner's
    default);
  * ``riemannian+clip2.5%``: eq. (2), η = 5e-3, each step clipped to ±2.5 % (the authors' code);
  * ``euclidean_clipped``: a Euclidean gradient step with an eigenvalue clip;
  * ``diagonal``: a log-parametrised diagonal stiffness.

Scenes: spring_button at k ∈ {50, 200, 800} N/m and tilted_spring (k = 200 N/m, axis tilted
30° towards +x, so the true stiffness k n nᵀ is coupled in the world-aligned task frame).
Scripted planner, validator on, Σ̂ kept across revisions.

Σ̂ error: the press-axis relative error (n^T Σ̂ n - k)/k at success (else at the end) and
the affine-invariant distance along the press axis, |log(n^T Σ̂ n / k)| (the SPD(1)
distance). A full 3x3 affine-invariant distance is not defined here: the true stiffness
k n nᵀ of a button is rank 1 (no stiffness across the axis), so it is not in SPD(3).

    python experiments/loop_estimator_ablation.py [--seeds 2] [--tilt 30]

Writes table.csv / table.md (per scene x estimator over seeds), runs.csv, table.json and
sigma_press.png (n^T Σ̂ n against the step, seed 0) under --out.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

from forte_torch.runner import EpisodeSummary

ESTIMATORS: dict[str, dict[str, Any]] = {
    "riemannian": {"kind": "riemannian", "step": "paper"},
    "riemannian+normalized": {"kind": "riemannian", "step": "normalized"},
    "riemannian+clip2.5%": {"kind": "riemannian", "step": "paper", "step_clip": 0.025},
    "euclidean_clipped": {"kind": "euclidean_clipped"},
    "diagonal": {"kind": "diagonal"},
}


def scenes(tilt: float, tiny: bool) -> dict[str, tuple[str, dict[str, float]]]:
    if tiny:
        return {"spring k=200": ("spring_button", {"k": 200.0})}
    out = {f"spring k={k:g}": ("spring_button", {"k": k}) for k in C.KS}
    out[f"tilted {tilt:g}deg k=200"] = ("tilted_spring", {"k": 200.0, "tilt_deg": tilt})
    return out


def slug(text: str) -> str:
    return text.replace(" ", "_").replace("%", "pct")


def ai_press(s: EpisodeSummary) -> float | None:
    """|log(n^T Σ̂ n / k)| at success (else at the end)."""
    sig = s.sigma_press_at_success if s.sigma_press_at_success is not None else s.sigma_press
    if s.k_true is None or sig is None or sig <= 0:
        return None
    return abs(math.log(sig / s.k_true))


def mean(vals: list[float | None]) -> float | None:
    known = [v for v in vals if v is not None]
    return statistics.mean(known) if known else None


HEADER = ["scene", "estimator", "success", "steps", "steps in band", "in-band ratio",
          "max F_n [N]", "Σ̂ press err (mean)", "|Σ̂ press err| (mean)",
          "d_AI press |log(σ̂/k)| (mean)"]
RUN_HEADER = ["scene", "estimator", "seed", "status", "steps", "steps in band", "max F_n",
              "revisions m+r", "Σ̂ press", "Σ̂ press err", "d_AI press", "Σ̂ eig"]


def plot(path: Path, data: dict[str, dict[str, tuple[EpisodeSummary, list[dict[str, Any]]]]]) -> Path:
    plt = C.pyplot()
    names = list(data)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.3), squeeze=False, sharey=True)
    for j, sc in enumerate(names):
        ax = axes[0][j]
        k = None
        for est, (s, steps) in data[sc].items():
            ax.plot([r["step"] for r in steps], [r["sigma_press"] for r in steps],
                    label=f"{est} ({'ok' if s.success else s.status})")
            k = s.k_true
        if k is not None:
            ax.axhline(k, color="k", ls="--", lw=1, label=f"k = {k:g}")
        ax.set_yscale("log")
        ax.set_title(sc, fontsize=9)
        ax.set_xlabel("control step")
        if j == 0:
            ax.set_ylabel(r"$n^T\hat\Sigma n$ [N/m]")
        ax.legend(fontsize=6)
    fig.suptitle("Estimators in the closed loop (seed 0)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "loop_estimator_ablation")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--tilt", type=float, default=30.0, help="tilted_spring tilt [deg]")
    p.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    args = p.parse_args(argv)
    C.resolve_out(args, "loop_estimator_ablation")
    t0 = time.perf_counter()
    scs = scenes(args.tilt, args.tiny)
    ests = args.estimators[:2] if args.tiny else args.estimators
    seeds = 1 if args.tiny else max(1, args.seeds)
    runs, meta = [], {}
    for sc, (scene, params) in scs.items():
        for est in ests:
            for seed in range(seeds):
                name = f"{slug(sc)}_{slug(est)}_seed={seed}"
                runs.append(C.episode(name, tiny=args.tiny, scene=scene, scene_params=params,
                                      estimator=ESTIMATORS[est], seed=seed))
                meta[name] = (sc, est, seed)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)

    rows, run_rows = [], []
    traces: dict[str, dict[str, Any]] = {}
    for sc in scs:
        for est in ests:
            g = [summaries[n] for n, (a, b, _) in meta.items() if a == sc and b == est]
            errs = [C.press_error(s) for s in g]
            rows.append([
                sc, est, f"{sum(s.success for s in g)}/{len(g)}",
                C.fmt(statistics.mean(s.steps for s in g), ".1f"),
                C.fmt(statistics.mean(s.steps_in_band for s in g), ".1f"),
                C.fmt(statistics.mean(s.in_band_ratio for s in g)),
                C.fmt(statistics.mean(s.max_force_n for s in g)),
                C.pct(mean(errs)), C.pct(mean([abs(e) if e is not None else None for e in errs])),
                C.fmt(mean([ai_press(s) for s in g]), ".3f"),
            ])
            for s in g:
                run_rows.append([sc, est, s.seed, s.status, s.steps, s.steps_in_band,
                                 C.fmt(s.max_force_n), f"{s.revisions_model}+{s.revisions_rule}",
                                 C.fmt(s.sigma_press_at_success or s.sigma_press, ".1f"),
                                 C.pct(C.press_error(s)), C.fmt(ai_press(s), ".3f"),
                                 " ".join(f"{v:.0f}" for v in s.sigma_eig)])
            s0 = next(s for s in g if s.seed == 0)
            traces.setdefault(sc, {})[est] = (s0, C.steps_of(s0))
    C.write_csv(args.out / "table.csv", HEADER, rows)
    C.write_csv(args.out / "runs.csv", RUN_HEADER, run_rows)
    md = ["# Estimators in the closed loop", "",
          f"Scripted planner, validator on, Σ̂ kept; {seeds} seed(s) per cell. Σ̂ errors at the "
          "success step, else at the end. d_AI press = |log(n^T Σ̂ n / k)|; the full SPD(3) "
          "distance is undefined (true K = k n nᵀ is rank 1).", "",
          C.markdown_table(HEADER, rows), "", "Per run:", "", C.markdown_table(RUN_HEADER, run_rows)]
    (args.out / "table.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    png = plot(args.out / "sigma_press.png", traces)
    wall = time.perf_counter() - t0
    C.write_json(args.out / "table.json", {
        "estimators": {e: ESTIMATORS[e] for e in ests}, "scenes": scs, "seeds": seeds,
        "runs": {n: summaries[n].to_dict() for n in meta}, "wall_s": round(wall, 2)})
    print("\n".join(md[2:7]))
    print(f"\nwrote {args.out / 'table.md'} and {png.name} ({wall:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
