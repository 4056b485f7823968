"""Tuning ablation: hand-set defaults, gradient tuning through the surrogate, grid search and
Optuna, each validated in the MuJoCo loop on held-back k values.

The three searches tune the same six parameters (eta0, lambda_E, rho, gamma, band margin,
MPPI temperature: ``forte_torch.tuning.SEARCH_BOX``) on the same training episodes
of the differentiable surrogate (``forte_torch.control.surrogate``: train k x noise seeds).
Gradient tuning runs ``--iterations`` Adam steps; grid search and Optuna get the same number
of surrogate episodes (each evaluation of a parameter set runs every training episode once).
A full-factorial grid (``--full-grid-levels`` L: L^6 points, 3 by default) is run as well, at
whatever budget it takes, as the wall-time anchor of the "x full-grid wall" column.
The hand-set defaults are what ``forte run`` runs (adaptive MPPI temperature, the plan's
weights, eta0 = 0.5, band margin 0.25); the tuned arms run with a fixed temperature and
``control.cost_weights``. Every arm is then run on the MuJoCo plant at the held-back k values
x seeds (``spring_button``, scripted planner, 200-step budget).

Columns: surrogate loss (training episodes), surrogate episodes, tuning wall time, the MPPI's
effective sample size as a share of N at the arm's temperature (surrogate), and in MuJoCo:
successes, median steps to success, mean in-band ratio, largest F_n, wall time.

Run: ``python experiments/tuning_ablation.py [--out results/tuning_ablation] [--tiny]``.
Writes ``tuning_ablation.json``, ``tuning_ablation.csv`` and ``tuning_ablation.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import time
from pathlib import Path

import torch

from forte_torch.control.surrogate import (
    SurrogateConfig,
    SurrogateParams,
    surrogate_episode,
    surrogate_noise,
)
from forte_torch.tuning import (
    episode_overrides,
    gradient_tune,
    grid_search,
    optuna_search,
    plant_controller_stiffness,
    validate_in_mujoco,
)

DEFAULTS = {"eta0": 0.5, "lambda_e": 1.0, "rho": 50.0, "gamma": 50.0, "band_margin": 0.25, "temperature": 10.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="output folder (default results/tuning_ablation[_tiny])")
    ap.add_argument("--tiny", action="store_true", help="smoke test: seconds, not a result")
    ap.add_argument("--train-k", type=float, nargs="+", default=[50.0, 200.0, 800.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--holdout-k", type=float, nargs="+", default=[100.0, 400.0, 600.0])
    ap.add_argument("--holdout-seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--lr", type=float, default=0.3)
    ap.add_argument("--full-grid-levels", type=int, default=3,
                    help="also run a full-factorial grid with this many levels per parameter (L^6 points, "
                         "any budget; 0: off) to compare wall times against")
    ap.add_argument("--no-optuna", action="store_true")
    ap.add_argument("--isotropic-kc", action="store_true",
                    help="surrogate K_c = 450 I N/m instead of the plant's at the start pose")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = args.out or Path("results") / ("tuning_ablation_tiny" if args.tiny else "tuning_ablation")
    out.mkdir(parents=True, exist_ok=True)
    if args.tiny:
        cfg = SurrogateConfig(steps=12, num_samples=8, horizon=4, start_height=0.006, success_consecutive=3)
        train_k, seeds, iters = args.train_k[:2], args.seeds[:1], 2
        hold_k, hold_seeds, mj_steps = args.holdout_k[:1], args.holdout_seeds[:1], 20
    else:
        # the surrogate's K_c is the plant's at the start pose (anisotropic: ~924 N/m along z)
        cfg = SurrogateConfig(k_c=plant_controller_stiffness("spring_button", k=200.0) if not args.isotropic_kc
                              else 450.0)
        train_k, seeds, iters = args.train_k, args.seeds, args.iterations
        hold_k, hold_seeds, mj_steps = args.holdout_k, args.holdout_seeds, 200

    results = {}
    grad = gradient_tune(train_k, seeds, cfg, iterations=iters, lr=args.lr, init=DEFAULTS)
    budget = grad.episodes
    results["gradient"] = grad
    results["grid"] = grid_search(train_k, seeds, cfg, budget=budget)
    if args.full_grid_levels >= 2 and not args.tiny:
        n_pts = args.full_grid_levels ** 6
        results[f"grid, full {args.full_grid_levels}^6"] = grid_search(train_k, seeds, cfg, budget=n_pts * len(seeds) * len(train_k))
    optuna_note = ""
    if not args.no_optuna:
        try:
            results["optuna"] = optuna_search(train_k, seeds, cfg, budget=budget)
        except ImportError as exc:
            optuna_note = f"optuna arm skipped: {exc}"
            print(optuna_note)
    # the hand-set defaults scored on the same surrogate episodes (fixed temperature 10)
    import itertools

    pairs = list(itertools.product(train_k, seeds))
    k = torch.tensor([p[0] for p in pairs], dtype=torch.float64)
    noise = surrogate_noise(cfg, len(pairs), [1000 + s for _, s in pairs])
    with torch.no_grad():
        d_out = surrogate_episode(SurrogateParams.from_values(**DEFAULTS), k, cfg, noise=noise)

    rows = []
    arms = [("hand-set defaults (forte run)", None, None)] + [
        (name, r.params, r) for name, r in results.items()]
    for label, params, res in arms:
        t0 = time.perf_counter()
        runs = validate_in_mujoco(params, hold_k, hold_seeds, steps=mj_steps)
        mj_wall = time.perf_counter() - t0
        succ = [r for r in runs if r["success"]]
        rows.append({
            "arm": label,
            "params": params if params is not None else {"config": "defaults"},
            "surrogate_loss": float(d_out.loss) if res is None else res.loss,
            "surrogate_episodes": 0 if res is None else res.episodes,
            "tune_wall_s": 0.0 if res is None else res.wall_s,
            "ess_fraction": (float(d_out.ess.mean()) / cfg.num_samples) if res is None else res.ess_fraction,
            "success": f"{len(succ)}/{len(runs)}",
            "steps_to_success_median": statistics.median(r["steps"] for r in succ) if succ else None,
            "in_band_ratio_mean": statistics.mean(r["in_band_ratio"] for r in runs),
            "max_force_n": max(r["max_force_n"] for r in runs),
            "mujoco_ess_mean": statistics.mean(r["ess_mean"] for r in runs if r["ess_mean"] is not None)
            if any(r["ess_mean"] is not None for r in runs) else None,
            "mujoco_wall_s": mj_wall,
            "overrides": episode_overrides(params),
            "runs": runs,
        })
    full = [r for n, r in results.items() if n.startswith("grid, full")]
    grid_wall = (full[0] if full else results["grid"]).wall_s
    header = ["arm", "surrogate loss", "surrogate episodes", "tuning wall [s]",
              "x full-grid wall" if full else "x grid wall",
              "ESS / N (surrogate)", "ESS (MuJoCo, mean)", "MuJoCo success", "steps to success (median)", "in-band ratio (mean)",
              "max F_n [N]", "params"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    csv_rows = []
    for r in rows:
        p = r["params"]
        ptxt = "defaults" if "config" in p else ", ".join(f"{k}={v:.3g}" for k, v in p.items())
        vals = [r["arm"], f"{r['surrogate_loss']:.4f}", str(r["surrogate_episodes"]), f"{r['tune_wall_s']:.1f}",
                f"{r['tune_wall_s'] / grid_wall:.2f}" if grid_wall > 0 else "-",
                f"{r['ess_fraction']:.1%}",
                "-" if r["mujoco_ess_mean"] is None else f"{r['mujoco_ess_mean']:.1f}", r["success"],
                "-" if r["steps_to_success_median"] is None else f"{r['steps_to_success_median']:g}",
                f"{r['in_band_ratio_mean']:.3f}", f"{r['max_force_n']:.2f}", ptxt]
        lines.append("| " + " | ".join(vals) + " |")
        csv_rows.append(dict(zip(header, vals, strict=True)))
    kc_txt = "450 I" if not isinstance(cfg.k_c, tuple) else f"of the plant, zz = {cfg.k_c[2][2]:.0f} N/m"
    note = (f"training: k = {train_k} x seeds {seeds} ({len(pairs)} surrogate episodes per evaluation, "
            f"{cfg.steps} steps, N = {cfg.num_samples}, H = {cfg.horizon}, K_c "
            f"{kc_txt}); held-back MuJoCo: k = {hold_k} x seeds "
            f"{hold_seeds}, {mj_steps}-step budget; gradient: {iters} Adam steps, lr {args.lr}")
    table = "\n".join(lines)
    print(table)
    print(note)
    if optuna_note:
        print(optuna_note)
    (out / "tuning_ablation.md").write_text(table + "\n\n" + note + ("\n" + optuna_note if optuna_note else "") + "\n")
    with open(out / "tuning_ablation.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header)
        w.writeheader()
        w.writerows(csv_rows)
    (out / "tuning_ablation.json").write_text(json.dumps(
        {"rows": rows, "note": note, "history": {n: r.history for n, r in results.items()}}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
