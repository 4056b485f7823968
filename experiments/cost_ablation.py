"""The paper's claim about gamma (section II-B), shown numerically.

For each button stiffness k in {50, 200, 800} N/m the Energy-Aware MPPI (defaults: N=128,
H=24, dt=0.05 s) runs in closed loop against its own task-space model, with Sigma_hat = k I
(the estimator's job is elsewhere) and K_c = 450 I N/m. The press phase tracks only the
lateral position (Q = (100, 100, 0)), so the press depth is set by the force terms alone,
and its action prior pushes down 1 cm per step, as the spring validator does. The band is
the validator's [max(0.5, 0.7F*), max(lo + 0.5, 1.3F*)] with F* = k * 0.02 m.

With gamma = 0 the optimum avoids contact (the energy term is minimised by not touching);
with gamma > 0 the predicted force sits inside the band. The script prints the predicted
force F_pred = |n^T Sigma_hat delta| over the last 10 of 40 control steps for both.

Run: ``python experiments/cost_ablation.py`` (``--quick`` for a smoke run);
``--out results/cost_ablation.json`` also writes the numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from forte_torch.control import (
    ContactState,
    CostParams,
    EnergyAwareMPPI,
    MPPIConfig,
    osc_settling_fraction,
    penetration,
    predict_step,
    predicted_force,
)


def band_for(k: float, depth: float = 0.02) -> tuple[float, float]:
    f = k * depth
    lo = max(0.5, 0.7 * f)
    return lo, max(lo + 0.5, 1.3 * f)


def closed_loop(k: float, gamma: float, steps: int, num_samples: int, seed: int) -> list[float]:
    lo, hi = band_for(k)
    state = ContactState.create(x_ee=[0.0, 0.0, 0.01], x_contact=[0.0, 0.0, 0.0],
                                sigma_hat=k * torch.eye(3), k_c=450.0,
                                alpha=osc_settling_fraction(0.05))
    params = CostParams.create(q=[100.0, 100.0, 0.0], lambda_e=1.0, rho=10.0, gamma=gamma,
                               f_min=lo, f_max=hi, normal=[0.0, 0.0, -1.0], goal=[0.0, 0.0, 0.0])
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=num_samples, seed=seed))
    prior = torch.tensor([0.0, 0.0, -0.01])
    forces = []
    with torch.no_grad():
        for _ in range(steps):
            r = mppi.step(state, params, prior)
            x = predict_step(state, params.normal, r.action)
            state = ContactState(x_ee=x, x_contact=state.x_contact, sigma_hat=state.sigma_hat,
                                 k_c=state.k_c, alpha=state.alpha)
            d = penetration(x.unsqueeze(1), state.x_contact, params.normal)
            forces.append(float(predicted_force(d, state.sigma_hat, params.normal)[0, 0]))
    return forces


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="k = 200 only, 20 steps")
    ap.add_argument("--gamma", type=float, default=10.0, help="the gamma > 0 case [1/N^2]")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ks = (200.0,) if args.quick else (50.0, 200.0, 800.0)
    steps = 20 if args.quick else args.steps
    results = []
    print(f"predicted force F_pred [N] over the last 10 of {steps} closed-loop steps (model as plant)")
    print(f"{'k N/m':>7} {'band N':>14} {'gamma':>6} {'min':>7} {'median':>7} {'max':>7} {'in band':>8} {'in contact':>10}")
    for k in ks:
        lo, hi = band_for(k)
        for gamma in (0.0, args.gamma):
            f = torch.tensor(closed_loop(k, gamma, steps, 128, args.seed)[-10:])
            in_band = int(((f >= lo) & (f <= hi)).sum())
            contact = int((f > 0).sum())
            print(f"{k:7.0f} [{lo:5.2f}, {hi:5.2f}] {gamma:6.1f} {float(f.min()):7.3f} "
                  f"{float(f.median()):7.3f} {float(f.max()):7.3f} {in_band:>5}/10 {contact:>7}/10")
            results.append(dict(k=k, band=[lo, hi], gamma=gamma, forces=f.tolist(),
                                in_band=in_band, in_contact=contact))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
