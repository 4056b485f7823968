"""The rollout model's one-step force prediction against the MuJoCo plant (issue 4, item 2).

At every control step the MPPI's contact model (:func:`forte_torch.control.rollout.predict_step`
followed by eq. (3)'s ``F_pred = |n^T Sigma_hat delta|``) predicts the normal force at the end
of the step for the action actually applied, from what the controller knows at its start: the
measured EE position, the contact point, ``Sigma_hat``, the controller stiffness
``Lambda Kp`` (:meth:`Plant.controller_stiffness`) and ``alpha``
(:func:`osc_settling_fraction`). That prediction is compared with

* ``meas``: the normal force the plant then reports, from joint torques (``n^T obs.force``,
  averaged over the 25 physics substeps of the control step, as the runner reads it);
* ``gt``: the ground-truth hand->button contact force at the end of the step
  (``n^T GroundTruth.contact_forces``, what the prediction is meant to be).

Two ``Sigma_hat`` choices: ``true`` = k n n^T (isolates the model's error) and ``est`` = the
estimate the controller would hold (scripted regime: the runner's estimator, riemannian with
the normalised step from the MEDIUM prior, updated online on the sensed force exactly as the
runner does; closed-loop regime: the ``sigma_hat`` the runner logged and the MPPI used).

Regimes, for k in {50, 200, 800} N/m on ``spring_button``:

* ``scripted``: approach above the cap (2 cm steps), press in with a 1 cm offset, hold with
  the offset that balances ``k d* = K_c u`` at the target depth, release upwards, press again;
* ``closed``: one episode of :func:`forte_torch.runner.run_episode` (scripted planner, seed 0);
  its ``steps.jsonl`` gives the actions and the ``Sigma_hat`` used, but not the controller
  stiffness, so the logged actions are replayed through a fresh plant (the episode is
  deterministic; the replayed EE path is checked against the log) to read ``K_c`` at each step.

Steps are classed by the ground-truth contact at the start and end of the step (force >
0.05 N): ``contact`` (both), ``transition`` (exactly one), free steps (neither) are left out;
``contact`` steps are split into ``steady`` (|EE normal velocity| < 2 cm/s at the start of the
step) and ``moving``.
Relative error = |F_pred - F_ref| / max(F_ref, 0.5 N).

The error is split into three parts (true Sigma):
``kin`` = k (d_pred - d_end), the model's position error (first-order settling, velocity not
carried over); ``law`` = k d_end - F_gt, what a linear spring through x_c misses (the button's
damping, the cap's dynamics); ``lag`` = F_gt - F_meas, what the step-averaged force sensing
lags behind the end-of-step force.

Run: ``python experiments/rollout_check.py [--out results/rollout_check] [--quick]``.
Writes ``rollout_check.json`` and ``rollout_check.png`` (predicted vs measured F_n over time).
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from forte_torch.control import osc_settling_fraction
from forte_torch.control.cost import penetration, predicted_force
from forte_torch.control.rollout import ContactState, predict_step
from forte_torch.estimation import EstimatorConfig, prior_matrix, update_function
from forte_torch.sim import Plant, make_scene

F64 = torch.float64
KS = (50.0, 200.0, 800.0)
CONTACT_N = 0.05          # ground-truth force [N] above which a step end counts as in contact
REL_FLOOR_N = 0.5         # denominator floor of the relative error [N]
D_TARGET = 0.02           # hold depth of the scripted press [m]
STEADY_V = 0.02           # |v_n| [m/s] at the start of a contact step below which it is "steady"
CLASSES = ("contact", "transition", "steady", "moving")


def one_step_force(x_ee, x_c, sigma, k_c, alpha, normal, u) -> tuple[float, float]:
    """The model's ``(F_pred [N], predicted depth n^T e [m])`` at the end of one step."""
    st = ContactState.create(x_ee=x_ee, x_contact=x_c, sigma_hat=sigma, k_c=k_c, alpha=alpha, dtype=F64)
    nrm = normal.reshape(1, 3)
    x1 = predict_step(st, nrm, u.reshape(1, 3))                            # (1, 3)
    delta = penetration(x1, st.x_contact, nrm)
    f = predicted_force(delta, st.sigma_hat, nrm)
    return float(f[0]), float(nrm[0] @ (x1[0] - st.x_contact[0]))


def _gt_force(plant: Plant, normal: np.ndarray) -> float:
    gt = plant.ground_truth()
    return float(sum(normal @ v for key, v in gt.contact_forces.items() if key.startswith("hand->")))


class _Estimator:
    """The runner's default estimator: riemannian, normalised step, MEDIUM prior, updated
    while depth > 1 mm and F_n > 0.5 N on the sensed force."""

    def __init__(self) -> None:
        self.cfg = EstimatorConfig(kind="riemannian", step="normalized")
        self.update = update_function(self.cfg)
        self.sigma = prior_matrix("MEDIUM", dtype=F64)

    def observe(self, force: torch.Tensor, delta: torch.Tensor, normal: torch.Tensor) -> None:
        if float(normal @ delta) > 1e-3 and float(normal @ force) > 0.5:
            self.sigma = self.update(self.sigma, force, delta, eta=self.cfg.eta).stiffness


def _record(plant, obs0, x_c, normal, u, k, sigma_est, alpha, f_gt0) -> tuple[dict, Any]:
    """Predict, step the plant, measure."""
    x0 = obs0.ee_pos
    kc = plant.controller_stiffness()
    true_sigma = k * torch.outer(normal, normal)
    f_true, d_pred = one_step_force(x0, x_c, true_sigma, kc, alpha, normal, u)
    f_est, _ = one_step_force(x0, x_c, sigma_est, kc, alpha, normal, u)
    obs1 = plant.control_step(u)
    f_gt1 = _gt_force(plant, normal.numpy())
    d_end = float(normal @ (obs1.ee_pos - x_c))
    rec = {
        "u_n": float(normal @ u), "depth0": float(normal @ (x0 - x_c)), "depth_pred": d_pred,
        "depth_end": d_end, "f_pred_true": f_true, "f_pred_est": f_est,
        "f_meas": float(normal @ obs1.force), "f_gt": f_gt1,
        "f_law": k * max(d_end, 0.0), "sigma_est_n": float(normal @ sigma_est @ normal),
        "kc_n": float(normal @ kc @ normal), "v_n": float(normal @ obs1.ee_vel[:3]),
        "v0_n": float(normal @ obs0.ee_vel[:3]), "contact0": f_gt0 > CONTACT_N, "contact1": f_gt1 > CONTACT_N,
    }
    return rec, obs1


def scripted_actions(k: float, kc_n: float, x_ee: torch.Tensor, x_c: torch.Tensor,
                     normal: torch.Tensor, phase_step: int, phase: str) -> torch.Tensor:
    """The scripted approach-and-press sequence (offsets [m], clipped to 5 cm)."""
    if phase == "approach":                      # to 5 mm above the cap, 2 cm per step at most
        u = (x_c - 0.005 * normal) - x_ee
        return u.clamp(-0.02, 0.02)
    if phase == "press":
        return 0.01 * normal
    if phase == "hold":                          # K_c u = k d*: equilibrium at the target depth
        return min(k * D_TARGET / kc_n, 0.05) * normal
    if phase == "release":
        return -0.01 * normal
    raise ValueError(phase)


SCRIPT = (("approach", 30), ("press", 12), ("hold", 30), ("release", 10), ("press", 10), ("hold", 20))


def run_scripted(k: float, alpha: float, script=SCRIPT) -> list[dict]:
    plant = Plant(make_scene("spring_button", k=k))
    facts = plant.scene.facts
    x_c = torch.tensor(facts.contact_point, dtype=F64)
    normal = torch.tensor(facts.press_axis, dtype=F64)
    est = _Estimator()
    obs = plant.observe()
    f_gt = _gt_force(plant, normal.numpy())
    out = []
    t = 0
    for phase, n_steps in script:
        for i in range(n_steps):
            est.observe(obs.force, obs.ee_pos - x_c, normal)
            kc_n = float(normal @ plant.controller_stiffness() @ normal)
            u = scripted_actions(k, kc_n, obs.ee_pos, x_c, normal, i, phase)
            rec, obs = _record(plant, obs, x_c, normal, u, k, est.sigma, alpha, f_gt)
            f_gt = rec["f_gt"]
            rec.update(step=t, phase=phase)
            out.append(rec)
            t += 1
    return out


def run_closed(k: float, alpha: float, steps: int, workdir: Path) -> tuple[list[dict], dict]:
    from forte_torch.runner import read_step_records, run_episode

    run_dir = workdir / f"k{k:g}"
    summary = run_episode({"scene_params": {"k": k}, "seed": 0, "steps": steps,
                           "out_dir": str(run_dir), "plots": False})
    logs = [r for r in read_step_records(run_dir) if "action" in r]
    plant = Plant(make_scene("spring_button", k=k))
    normal_fact = torch.tensor(plant.scene.facts.press_axis, dtype=F64)
    obs = plant.observe()
    f_gt = _gt_force(plant, normal_fact.numpy())
    out, drift = [], 0.0
    for r, nxt in itertools.pairwise(logs):
        drift = max(drift, float((obs.ee_pos - torch.tensor(r["ee_pos"], dtype=F64)).abs().max()))
        x_c = torch.tensor(r["x_contact"], dtype=F64)
        sigma = torch.tensor(r["sigma_hat"], dtype=F64)
        u = torch.tensor(r["action"], dtype=F64)
        rec, obs = _record(plant, obs, x_c, normal_fact, u, k, sigma, alpha, f_gt)
        f_gt = rec["f_gt"]
        rec.update(step=r["step"], phase=r["phase"], f_meas_log=nxt["f_n"])
        out.append(rec)
    meta = {"status": summary.status, "steps": summary.steps, "replay_max_ee_dev_m": drift}
    return out, meta


def _stats(errs: list[float]) -> dict[str, float | None]:
    if not errs:
        return {"median": None, "p90": None, "n": 0}
    a = np.abs(np.asarray(errs))
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "n": int(a.size)}


def summarise(recs: list[dict]) -> dict[str, Any]:
    """Median / p90 of |error| [N] and relative error per class, Sigma choice and reference."""
    out: dict[str, Any] = {}
    classes = {
        "contact": [r for r in recs if r["contact0"] and r["contact1"]],
        "transition": [r for r in recs if r["contact0"] != r["contact1"]],
        "steady": [r for r in recs if r["contact0"] and r["contact1"] and abs(r["v0_n"]) < STEADY_V],
        "moving": [r for r in recs if r["contact0"] and r["contact1"] and abs(r["v0_n"]) >= STEADY_V],
    }
    for cname, rs in classes.items():
        for sig in ("true", "est"):
            for ref in ("meas", "gt"):
                err = [r[f"f_pred_{sig}"] - r[f"f_{ref}"] for r in rs]
                rel = [e / max(abs(r[f"f_{ref}"]), REL_FLOOR_N) for e, r in zip(err, rs, strict=True)]
                out[f"{cname}/{sig}/{ref}"] = {"abs": _stats(err), "rel": _stats(rel),
                                               "bias": float(np.mean(err)) if err else None}
        out[f"{cname}/parts"] = {
            "kin": _stats([r["f_pred_true"] - r["f_law"] for r in rs]),
            "law": _stats([r["f_law"] - r["f_gt"] for r in rs]),
            "lag": _stats([r["f_gt"] - r["f_meas"] for r in rs]),
            "kin_bias": float(np.mean([r["f_pred_true"] - r["f_law"] for r in rs])) if rs else None,
            "law_bias": float(np.mean([r["f_law"] - r["f_gt"] for r in rs])) if rs else None,
            "lag_bias": float(np.mean([r["f_gt"] - r["f_meas"] for r in rs])) if rs else None,
        }
    return out


def _fmt(s: dict, key: str = "abs") -> str:
    v = s[key]
    if v["median"] is None:
        return f"{'-':>15}"
    if key == "rel":
        return f"{100 * v['median']:6.1f}%/{100 * v['p90']:6.1f}%"
    return f"{v['median']:6.3f}/{v['p90']:6.3f}"


def print_table(k: float, regime: str, summ: dict, alpha: float) -> None:
    print(f"\nk = {k:g} N/m, {regime}, alpha = {alpha:.4f}: |F_pred - F_ref| median/p90 [N] and relative")
    print(f"{'class':<11}{'Sigma':<6}{'ref':<5}{'n':>4} {'abs [N]':>15} {'rel':>15} {'bias [N]':>9}")
    for cname in CLASSES:
        for sig in ("true", "est"):
            for ref in ("meas", "gt"):
                s = summ[f"{cname}/{sig}/{ref}"]
                bias = f"{s['bias']:+9.3f}" if s["bias"] is not None else f"{'-':>9}"
                print(f"{cname:<11}{sig:<6}{ref:<5}{s['abs']['n']:>4} {_fmt(s):>15} {_fmt(s, 'rel'):>15} {bias}")
        p = summ[f"{cname}/parts"]
        if p["kin"]["n"]:
            print(f"{'':<11}parts (true Sigma, bias / median|.|): kin {p['kin_bias']:+.3f}/{p['kin']['median']:.3f}"
                  f"  law {p['law_bias']:+.3f}/{p['law']['median']:.3f}  lag {p['lag_bias']:+.3f}/{p['lag']['median']:.3f}")


def plot(path: Path, results: dict) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    regimes = [r for r in ("scripted", "closed") if any(r in v for v in results.values())]
    fig, axes = plt.subplots(len(results), len(regimes), figsize=(6 * len(regimes), 2.8 * len(results)),
                             squeeze=False)
    for i, (k, per) in enumerate(results.items()):
        for j, reg in enumerate(regimes):
            ax = axes[i][j]
            recs = per.get(reg, {}).get("records", [])
            t = [r["step"] for r in recs]
            ax.plot(t, [r["f_gt"] for r in recs], "k-", lw=1.2, label="ground truth (end of step)")
            ax.plot(t, [r["f_meas"] for r in recs], "-", color="tab:blue", lw=1, label="measured (joint torques)")
            ax.plot(t, [r["f_pred_true"] for r in recs], "--", color="tab:red", lw=1,
                    label=r"predicted, $\hat\Sigma = k\,nn^T$")
            ax.plot(t, [r["f_pred_est"] for r in recs], ":", color="tab:orange", lw=1.3,
                    label=r"predicted, $\hat\Sigma$ = estimate")
            ax.set_title(f"k = {k} N/m, {reg}", fontsize=9)
            ax.set_ylabel(r"$F_n$ [N]")
            if i == len(results) - 1:
                ax.set_xlabel("control step")
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def alpha_scan(ks, alphas=(0.20, 0.23, 0.25, 0.2638, 0.28, 0.30, 0.33)) -> dict:
    """Scripted regime, true Sigma: median |F_pred - F_gt| in contact and median free-space
    position error for several settling fractions (is alpha the lever?)."""
    print("\nalpha scan (scripted, true Sigma): contact median|F err| [N] (kin bias [N]) / free median|x err| [mm]")
    out: dict[str, Any] = {}
    for a in alphas:
        cells = []
        for k in ks:
            recs = run_scripted(k, a)
            con = [r for r in recs if r["contact0"] and r["contact1"]]
            free = [r for r in recs if not r["contact0"] and not r["contact1"]]
            fe = float(np.median(np.abs([r["f_pred_true"] - r["f_gt"] for r in con])))
            kin = float(np.mean([r["f_pred_true"] - r["f_law"] for r in con]))
            xe = 1e3 * float(np.median(np.abs([r["depth_pred"] - r["depth_end"] for r in free])))
            out[f"{a:g}/{k:g}"] = {"contact_median_N": fe, "kin_bias_N": kin, "free_median_mm": xe}
            cells.append(f"k={k:g}: {fe:.3f} ({kin:+.3f}) / {xe:.2f}")
        print(f"  alpha {a:.4f}  " + "  |  ".join(cells))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results") / "rollout_check")
    ap.add_argument("--quick", action="store_true", help="k = 200 only, no closed-loop episode")
    ap.add_argument("--closed-steps", type=int, default=120, help="step budget of each closed-loop episode")
    ap.add_argument("--alpha", type=float, default=None,
                    help="override the settling fraction (default: osc_settling_fraction(0.05))")
    ap.add_argument("--alpha-scan", action="store_true",
                    help="also print the in-contact error and the free-space position error for a few alphas")
    args = ap.parse_args()
    torch.set_num_threads(1)
    alpha = args.alpha if args.alpha is not None else osc_settling_fraction(0.05)
    ks = (200.0,) if args.quick else KS
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp, torch.no_grad():
        for k in ks:
            per: dict[str, Any] = {}
            recs = run_scripted(k, alpha)
            per["scripted"] = {"summary": summarise(recs), "records": recs}
            print_table(k, "scripted approach-and-press", per["scripted"]["summary"], alpha)
            if not args.quick:
                recs_c, meta = run_closed(k, alpha, args.closed_steps, Path(tmp))
                per["closed"] = {"summary": summarise(recs_c), "records": recs_c, "meta": meta}
                print_table(k, f"closed loop ({meta['status']}, {meta['steps']} steps, replay max "
                               f"|dx| {meta['replay_max_ee_dev_m'] * 1e3:.3f} mm)", per["closed"]["summary"], alpha)
            results[f"{k:g}"] = per
    if args.alpha_scan:
        results["alpha_scan"] = alpha_scan(ks)
    meta = {"alpha": alpha, "contact_threshold_N": CONTACT_N, "rel_floor_N": REL_FLOOR_N,
            "script": SCRIPT, "d_target_m": D_TARGET}
    (args.out / "rollout_check.json").write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    png = plot(args.out / "rollout_check.png", {k: v for k, v in results.items() if k != "alpha_scan"})
    print(f"\nwrote {args.out / 'rollout_check.json'}" + (f" and {png}" if png else ""))


if __name__ == "__main__":
    main()
