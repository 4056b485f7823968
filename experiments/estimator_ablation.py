"""Estimator ablation on synthetic contact sequences (no MuJoCo).

A point presses into a linear elastic environment with a true stiffness K ∈ SPD(3):
the penetration δ is mostly along the press axis (-z, a press to ~2 cm held with a slow
±10 % breathing), with small lateral jitter, and F = K δ + noise. Every estimator starts
at the MEDIUM prior (200 N/m on each axis), as in the paper.

Cases:
  (a) k ∈ {50, 200, 800} (isotropic material, k on every axis): the paper's Fig. 1 setting;
  (b) a 64x range, k ∈ {25, 50, ..., 1600};
  (c) a coupled K: eigenvalues 800/50/50, the stiff axis tilted 30° from the press axis;
  (d) force noise σ ∈ {0, 0.1, 0.5} N at k ∈ {50, 200, 800}, several seeds.

Estimators: riemannian (eq. 2, η = 5e-3), riemannian with the authors' ±2.5 % step clip,
riemannian with a normalised step η = η₀/‖Σδ‖² (scale-invariant by construction),
euclidean_clipped and diagonal. Each estimator runs every case in one batched call.

Writes table.csv, table.json, traces.pt, fig1_press_axis.png and distance.png under --out.

    python experiments/estimator_ablation.py [--out results/estimator_ablation] [--steps 150]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from forte_torch.estimation import (
    EstimatorConfig,
    prior_matrix,
    update_function,
)
from forte_torch.spd import spd_dist


@dataclass(frozen=True)
class Case:
    group: str
    name: str
    stiffness: torch.Tensor  # (3, 3) true K [N/m]
    noise: float  # force noise std [N]
    seed: int

    @property
    def k_press(self) -> float:
        return float(self.stiffness[2, 2])


def tilted_stiffness(stiff: float, soft: float, tilt_deg: float) -> torch.Tensor:
    """K with eigenvalue ``stiff`` along an axis tilted ``tilt_deg`` from z (in the x-z plane)."""
    t = math.radians(tilt_deg)
    axis = torch.tensor([math.sin(t), 0.0, math.cos(t)], dtype=torch.float64)
    return soft * torch.eye(3, dtype=torch.float64) + (stiff - soft) * torch.outer(axis, axis)


def build_cases(seeds: int) -> list[Case]:
    eye = torch.eye(3, dtype=torch.float64)
    cases = [Case("a", f"k={k:g}", k * eye, 0.0, 0) for k in (50.0, 200.0, 800.0)]
    cases += [Case("b", f"k={k:g}", k * eye, 0.0, 0) for k in (25.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0)]
    cases.append(Case("c", "800/50/50 tilted 30deg", tilted_stiffness(800.0, 50.0, 30.0), 0.0, 0))
    for sigma in (0.0, 0.1, 0.5):
        for k in (50.0, 200.0, 800.0):
            for s in range(seeds):
                cases.append(Case("d", f"k={k:g} noise={sigma:g}N seed={s}", k * eye, sigma, s))
    return cases


def press_sequence(cases: list[Case], steps: int, depth: float = 0.02, jitter: float = 1e-3):
    """Readings for every case: forces, deltas (T, C, 3) and the contact mask (T, C)."""
    t = torch.arange(steps, dtype=torch.float64)
    ramp = torch.clamp((t + 1) / 5.0, max=1.0)  # 5 steps to reach the press depth
    breathe = 1.0 + 0.1 * torch.sin(2 * math.pi * t / 23.0)
    d_press = depth * ramp * breathe  # (T,)
    forces, deltas = [], []
    for c in cases:
        g = torch.Generator().manual_seed(1000 + c.seed)
        lateral = jitter * torch.randn(steps, 2, dtype=torch.float64, generator=g)
        d = torch.cat([lateral, -d_press.unsqueeze(-1)], dim=-1)  # pressing along -z
        f = d @ c.stiffness.T + c.noise * torch.randn(steps, 3, dtype=torch.float64, generator=g)
        forces.append(f)
        deltas.append(d)
    forces_t = torch.stack(forces, dim=1)
    deltas_t = torch.stack(deltas, dim=1)
    mask = (-deltas_t[..., 2]) > 1e-3  # in contact: depth > 1 mm
    return forces_t, deltas_t, mask


ESTIMATORS = {
    "riemannian": EstimatorConfig(kind="riemannian", step="paper"),
    "riemannian_clip2.5%": EstimatorConfig(kind="riemannian", step="paper", step_clip=0.025),
    "riemannian_normalized": EstimatorConfig(kind="riemannian", step="normalized"),
    "euclidean_clipped": EstimatorConfig(kind="euclidean_clipped"),
    "diagonal": EstimatorConfig(kind="diagonal"),
}


def run(cases: list[Case], steps: int) -> dict[str, dict[str, torch.Tensor]]:
    forces, deltas, mask = press_sequence(cases, steps)
    k_true = torch.stack([c.stiffness for c in cases])
    out = {}
    for name, cfg in ESTIMATORS.items():
        fn = update_function(cfg)
        s = prior_matrix("MEDIUM", dtype=torch.float64).expand(len(cases), 3, 3).clone()
        traj, nonfinite, floored = [s], torch.zeros(len(cases), dtype=torch.long), torch.zeros(len(cases), dtype=torch.long)
        t0 = time.perf_counter()
        with torch.no_grad():
            for t in range(steps):
                res = fn(s, forces[t], deltas[t], eta=cfg.eta, mask=mask[t])
                s = res.stiffness
                nonfinite += res.nonfinite.long()
                floored += res.floored.long()
                traj.append(s)
        elapsed = time.perf_counter() - t0
        traj_t = torch.stack(traj)  # (T+1, C, 3, 3)
        eig = torch.linalg.eigvalsh(traj_t)
        spd_violations = (~(eig[..., 0] > 0) | ~torch.isfinite(traj_t).flatten(-2).all(-1)).sum(0)
        out[name] = {
            "trajectory": traj_t,
            "distance": spd_dist(k_true.expand_as(traj_t), traj_t),
            "nonfinite": nonfinite,
            "floored": floored,
            "spd_violations": spd_violations,
            "nan": torch.isnan(traj_t).flatten(-3).any(-1).sum(0) if traj_t.ndim > 3 else torch.isnan(traj_t).sum(),
            "seconds": torch.tensor(elapsed),
            "mask": mask,
        }
    return out


def steps_to_band(trace: torch.Tensor, target: float, mask: torch.Tensor, tol: float = 0.1) -> tuple[int | None, int | None]:
    """(first, settled) contact-step counts at which the press-axis entry is within ±tol of
    target: first entry, and the step after which it stays inside until the end."""
    contact_steps = torch.cumsum(mask.long(), 0)  # contact steps seen after each update
    inside = ((trace[1:] - target).abs() <= tol * target).tolist()
    first = next((int(contact_steps[i]) for i, ok in enumerate(inside) if ok), None)
    settled = None
    for i in range(len(inside) - 1, -1, -1):
        if not inside[i]:
            settled = int(contact_steps[i + 1]) if i + 1 < len(inside) else None
            break
    else:
        settled = int(contact_steps[0])
    return first, settled


def summarise(cases: list[Case], results: dict) -> list[dict]:
    rows = []
    for name, r in results.items():
        traj = r["trajectory"]
        for j, c in enumerate(cases):
            press = traj[:, j, 2, 2]
            first, settled = steps_to_band(press, c.k_press, r["mask"][:, j])
            rows.append({
                "group": c.group,
                "case": c.name,
                "estimator": name,
                "k_press": c.k_press,
                "noise_N": c.noise,
                "seed": c.seed,
                "steps_first_within_10pct": first,
                "steps_settled_within_10pct": settled,
                "final_press_entry": round(float(press[-1]), 3),
                "final_press_rel_err": round(float((press[-1] - c.k_press).abs() / c.k_press), 4),
                # the press-axis column Σ̂ e_z is what a press identifies (the cross-coupling
                # force of a tilted K lives there); lateral entries see only the jitter
                "press_column_rel_err": round(float((traj[-1, j, :, 2] - c.stiffness[:, 2]).norm() / c.stiffness[:, 2].norm()), 4),
                "d_ai_final": round(float(r["distance"][-1, j]), 4),
                "d_ai_at_20": round(float(r["distance"][min(20, traj.shape[0] - 1), j]), 4),
                "spd_violations": int(r["spd_violations"][j]),
                "nan_steps": int(r["nan"][j]) if r["nan"].ndim else int(r["nan"]),
                "nonfinite_skips": int(r["nonfinite"][j]),
                "floor_hits": int(r["floored"][j]),
            })
    return rows


def plot(cases: list[Case], results: dict, out: Path) -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        print(f"matplotlib not installed ({exc}); skipping plots. pip install 'forte-torch[viz]'")
        return []
    paths = []
    idx = {c.name: i for i, c in enumerate(cases) if c.group == "a"}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    colors = {"k=50": "tab:blue", "k=200": "tab:green", "k=800": "tab:red"}
    for ax, what in zip(axes, ("press-axis entry Σ̂_zz", "Σ̂_max (largest eigenvalue)"), strict=True):
        for name, style in (("riemannian", "-"), ("riemannian_clip2.5%", ":"), ("riemannian_normalized", (0, (1, 1))), ("euclidean_clipped", "--"), ("diagonal", "-.")):
            traj = results[name]["trajectory"]
            for cname, j in idx.items():
                y = traj[:, j, 2, 2] if what.startswith("press") else torch.linalg.eigvalsh(traj[:, j])[:, -1]
                ax.plot(y.numpy(), ls=style, color=colors[cname], lw=1.4, label=f"{name} {cname}" if ax is axes[0] else None)
        for cname, j in idx.items():
            ax.axhline(cases[j].k_press, color=colors[cname], ls=(0, (4, 4)), lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("contact step")
        ax.set_title(what)
    axes[0].set_ylabel("stiffness [N/m]")
    axes[0].legend(fontsize=6, ncol=2)
    fig.suptitle("Case (a): estimate vs k (dashed), all starting at MEDIUM = 200 N/m")
    fig.tight_layout()
    p = out / "fig1_press_axis.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    groups = [("a", "case (a) k ∈ {50, 200, 800}"), ("b", "case (b) 64x range"), ("c", "case (c) tilted 800/50/50")]
    for ax, (grp, title) in zip(axes, groups, strict=True):
        js = [i for i, c in enumerate(cases) if c.group == grp]
        for name in ESTIMATORS:
            d = results[name]["distance"][:, js]
            ax.plot(d.median(dim=1).values.numpy() if len(js) > 1 else d[:, 0].numpy(), label=name)
        ax.set_yscale("log")
        ax.set_title(title + (" (median)" if len(js) > 1 else ""))
        ax.set_xlabel("contact step")
    axes[0].set_ylabel("affine-invariant distance d_AI(Σ̂, K)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    p = out / "distance.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/estimator_ablation", help="output folder")
    parser.add_argument("--steps", type=int, default=150, help="contact steps per sequence")
    parser.add_argument("--seeds", type=int, default=4, help="seeds per noise case (d)")
    args = parser.parse_args(argv)
    if args.steps < 2 or args.seeds < 1:
        parser.error("--steps must be >= 2 and --seeds >= 1")
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = build_cases(args.seeds)
    results = run(cases, args.steps)
    rows = summarise(cases, results)
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "table.json").write_text(json.dumps(rows, indent=1))
    torch.save({n: {"trajectory": r["trajectory"], "distance": r["distance"]} for n, r in results.items()}, out / "traces.pt")
    plots = plot(cases, results, out)

    def show(group: str, estimators=tuple(ESTIMATORS)) -> None:
        sel = [r for r in rows if r["group"] == group and r["estimator"] in estimators]
        print(f"\n{'case':<28} {'estimator':<22} {'first':>6} {'settled':>8} {'final Σzz':>10} {'col err':>8} {'d_AI@20':>8} {'d_AI end':>9} {'SPD viol':>8} {'NaN':>4}")
        for r in sel:
            print(f"{r['case']:<28} {r['estimator']:<22} {r['steps_first_within_10pct']!s:>6} {r['steps_settled_within_10pct']!s:>8} "
                  f"{r['final_press_entry']:>10.1f} {r['press_column_rel_err']:>8.3f} {r['d_ai_at_20']:>8.3f} {r['d_ai_final']:>9.3f} {r['spd_violations']:>8} {r['nan_steps']:>4}")

    print("steps = contact steps until the press-axis entry is within ±10 % of k (first entry / stays inside)")
    print("col err = ‖Σ̂e_z - Ke_z‖/‖Ke_z‖ at the end (the press column, which a press identifies)")
    for g in ("a", "b", "c"):
        show(g)
    print("\ncase (d): force noise; median over seeds of settled steps and final relative press-axis error")
    print(f"{'k':>6} {'noise':>6} {'estimator':<22} {'settled (median)':>17} {'final rel err (median)':>23}")
    for k in (50.0, 200.0, 800.0):
        for sigma in (0.0, 0.1, 0.5):
            for name in ESTIMATORS:
                sel = [r for r in rows if r["group"] == "d" and r["k_press"] == k and r["noise_N"] == sigma and r["estimator"] == name]
                settled = [r["steps_settled_within_10pct"] for r in sel]
                ok = sorted(s for s in settled if s is not None)
                med = ok[len(ok) // 2] if len(ok) == len(settled) else f"{len(ok)}/{len(settled)} settle"
                err = sorted(r["final_press_rel_err"] for r in sel)[len(sel) // 2]
                print(f"{k:>6.0f} {sigma:>6.1f} {name:<22} {med!s:>17} {err:>23.4f}")
    total = sum(r["spd_violations"] for r in rows), sum(r["nan_steps"] for r in rows)
    print(f"\nSPD violations: {total[0]}, NaN steps: {total[1]} over {len(rows)} (case, estimator) runs")
    print(f"wrote {out / 'table.csv'}, {out / 'table.json'}" + "".join(f", {p}" for p in plots))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
