"""``forte tune``: tune eta0, lambda_E, rho, gamma, the band margin and the MPPI temperature by
backpropagation through the differentiable surrogate episode, then validate in MuJoCo.

Examples::

    forte tune                                   # train on k = 50, 200, 800; validate on 100, 400
    forte tune --train-k 50 800 --holdout-k 300 --iterations 30 --out tuned/
    forte tune --tiny                            # seconds: a smoke run

The surrogate's controller stiffness K_c is the plant's at the spring button's start pose.
The tuned values are printed, with the surrogate loss per iteration, the MPPI's effective
sample size at the tuned temperature and one MuJoCo episode per held-back k and seed
(success, steps, in-band ratio, max F_n). ``--out DIR`` writes ``tuned.json``: the
parameters, the episode configuration fields they set (for ``forte run --set`` or a sweep
config) and the validation rows.
"""

from __future__ import annotations

import argparse
import json

from forte_torch.exceptions import ConfigError

__all__ = ["HELP", "add_arguments", "run"]

HELP = "tune the controller's parameters by gradient through the surrogate episode, validate in MuJoCo"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--train-k", type=float, nargs="+", default=[50.0, 200.0, 800.0],
                    help="spring stiffnesses of the training episodes [N/m]")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="noise seeds of the training episodes")
    ap.add_argument("--holdout-k", type=float, nargs="*", default=[100.0, 400.0],
                    help="stiffnesses of the MuJoCo validation episodes [N/m] (none: skip validation)")
    ap.add_argument("--holdout-seeds", type=int, nargs="+", default=[0], help="seeds of the validation episodes")
    ap.add_argument("--iterations", type=int, default=20, help="Adam steps (one batched surrogate run each)")
    ap.add_argument("--lr", type=float, default=0.3, help="Adam learning rate on the log-parameters")
    ap.add_argument("--steps", type=int, default=60, help="control steps per surrogate episode")
    ap.add_argument("--samples", type=int, default=64, help="MPPI samples N in the surrogate")
    ap.add_argument("--horizon", type=int, default=12, help="MPPI horizon H in the surrogate")
    ap.add_argument("--mujoco-steps", type=int, default=200, help="step budget of each MuJoCo episode")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--out", help="folder for tuned.json")
    ap.add_argument("--tiny", action="store_true",
                    help="a smoke run: 2 iterations of 12-step episodes, one 30-step MuJoCo episode")


def train_k_mid(ks: list[float]) -> float:
    """The median training k (the scene whose start pose gives the surrogate's K_c)."""
    return sorted(ks)[len(ks) // 2]


def run(args: argparse.Namespace) -> int:
    if args.iterations < 1 or args.steps < 1 or args.samples < 2 or args.horizon < 1:
        raise ConfigError("--iterations, --steps and --horizon must be >= 1 and --samples >= 2")
    if args.lr <= 0:
        raise ConfigError(f"--lr must be > 0, got {args.lr}")
    if any(k <= 0 for k in [*args.train_k, *args.holdout_k]):
        raise ConfigError("every k must be > 0 N/m")
    import torch

    from forte_torch.control.surrogate import SurrogateConfig
    from forte_torch.tuning import (
        episode_overrides,
        gradient_tune,
        plant_controller_stiffness,
        validate_in_mujoco,
    )

    torch.set_num_threads(args.threads)
    if args.tiny:
        cfg = SurrogateConfig(steps=12, num_samples=8, horizon=4, start_height=0.006, success_consecutive=3)
        train_k, seeds, iters = args.train_k[:2], args.seeds[:1], 2
        hold_k, hold_seeds, mj_steps = args.holdout_k[:1], args.holdout_seeds[:1], 30
    else:
        cfg = SurrogateConfig(steps=args.steps, num_samples=args.samples, horizon=args.horizon,
                              k_c=plant_controller_stiffness("spring_button", k=float(train_k_mid(args.train_k))))
        train_k, seeds, iters = args.train_k, args.seeds, args.iterations
        hold_k, hold_seeds, mj_steps = args.holdout_k, args.holdout_seeds, args.mujoco_steps
    res = gradient_tune(train_k, seeds, cfg, iterations=iters, lr=args.lr)
    print(f"surrogate: {len(train_k)} k x {len(seeds)} seeds, {cfg.steps} steps, N={cfg.num_samples}, "
          f"H={cfg.horizon}; {iters} iterations, {res.episodes} episodes, {res.wall_s:.1f} s")
    print("loss per iteration: " + ", ".join(f"{v:.4f}" for v in res.history))
    print("tuned: " + ", ".join(f"{k}={v:.4g}" for k, v in res.params.items()))
    print(f"surrogate loss at the tuned values {res.loss:.4f}; MPPI ESS {res.ess_fraction:.1%} of N")
    rows = []
    if hold_k:
        rows = validate_in_mujoco(res.params, hold_k, hold_seeds, steps=mj_steps)
        print(f"{'k':>7} {'seed':>5} {'success':>8} {'steps':>6} {'in-band':>8} {'max F_n':>8}")
        for r in rows:
            print(f"{r['k']:>7g} {r['seed']:>5} {r['success']!s:>8} {r['steps']:>6} "
                  f"{r['in_band_ratio']:>8.2f} {r['max_force_n']:>8.2f}")
    if args.out:
        from forte_torch._safe_io import make_output_dir, write_text_nofollow

        out = make_output_dir(args.out, "--out", use="the tuning output folder")
        write_text_nofollow(out / "tuned.json", json.dumps({
            "params": res.params, "surrogate_loss": res.loss, "history": res.history,
            "ess_fraction": res.ess_fraction, "episodes": res.episodes, "wall_s": res.wall_s,
            "episode_overrides": episode_overrides(res.params), "validation": rows}, indent=2))
        print(f"wrote {out / 'tuned.json'}")
    return 0
