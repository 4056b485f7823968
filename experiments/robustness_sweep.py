"""Robustness sweep: the spring button over k x MPPI samples x estimator x seeds, plus every
fault class of ``plant.faults``, on the runner's resumable sweep (what ``forte sweep`` runs).

Grid (full): k in {25, 50, 100, 200, 400, 800, 1600} N/m, N in {64, 128, 256, 512, 1024},
estimators riemannian (normalised step), euclidean_clipped, diagonal, seeds 0-4; and at
k in {50, 200, 800}, seeds 0-4, N = 128, riemannian, each fault class: NaN readings (5 %
and 30 %), force noise 0.5 N, 2-step force and pose latency, 5 mm pose noise, a NaN joint
state and an absurd joint velocity at step 30, and a 10 N m torque spike at step 30.

Writes ``sweep.json`` (the grid as a ``forte sweep`` config: ``forte sweep sweep.json``
runs or resumes the same runs), ``robustness.md`` / ``.csv`` (success and Sigma_hat error
per k x N x estimator), ``faults.md`` (runs, crashes, statuses, successes per fault class)
and heat maps of success and of |Sigma_hat error| at success.

Usage: python experiments/robustness_sweep.py [--tiny] [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import add_common_args, markdown_table, resolve_out, write_csv

from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

KS = (25.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0)
NS = (64, 128, 256, 512, 1024)
ESTIMATORS = ("riemannian", "euclidean_clipped", "diagonal")
SEEDS = (0, 1, 2, 3, 4)
FAULT_KS = (50.0, 200.0, 800.0)
FAULTS: dict[str, dict[str, Any]] = {
    "nan_force_5pct": {"nan_force_prob": 0.05},
    "nan_force_30pct": {"nan_force_prob": 0.3},
    "force_noise_0.5N": {"force_noise_std": 0.5},
    "latency_2steps": {"force_latency_steps": 2, "pose_latency_steps": 2},
    "pose_noise_5mm": {"pose_noise_m": 0.005},
    "nan_qpos_at_30": {"corrupt_state_at_step": 30, "corrupt_kind": "nan_qpos"},
    "huge_qvel_at_30": {"corrupt_state_at_step": 30, "corrupt_kind": "huge_qvel"},
    "torque_spike_at_30": {"torque_spike_at_step": 30, "torque_spike_Nm": 10.0},
}


def sweep_configs(tiny: bool) -> dict[str, dict[str, Any]]:
    """The two sweeps (clean grid, faults) as ``forte sweep`` configs (without out_dir)."""
    ks, ns, seeds, fks = (KS, NS, SEEDS, FAULT_KS) if not tiny else ((200.0,), (64,), (0,), (200.0,))
    faults = FAULTS if not tiny else {k: FAULTS[k] for k in ("nan_force_30pct", "nan_qpos_at_30")}
    base: dict[str, Any] = {"scene": "spring_button", "threads": 1, "plots": False}
    if tiny:
        base["steps"] = 40
    clean = {"base": base, "grid": {"scene_params.k": list(ks), "mppi.num_samples": list(ns),
                                    "estimator.kind": list(ESTIMATORS), "seed": list(seeds)}}
    fault = {"base": base, "grid": {"scene_params.k": list(fks), "seed": list(seeds)},
             "runs": [], "faults": faults}
    return {"clean": clean, "faults": fault}


def _fault_sweep(spec: dict[str, Any], out: Path) -> list[Any]:
    configs = []
    for name, fault in spec["faults"].items():
        sweep = SweepConfig(out_dir=str(out / name), base={**spec["base"], "plant": {"faults": fault}},
                            grid=spec["grid"])
        configs += [c.model_copy(update={"name": f"{name}_{c.run_name}"}) for c in expand_sweep(sweep)]
    return configs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common_args(ap, "robustness_sweep")
    ap.add_argument("--faults-only", action="store_true",
                    help="only the fault sweep (120 runs at full size), not the clean grid")
    args = ap.parse_args()
    out: Path = resolve_out(args, "robustness_sweep")
    out.mkdir(parents=True, exist_ok=True)
    specs = sweep_configs(args.tiny)
    clean_sweep = SweepConfig(out_dir=str(out / "clean"), base=specs["clean"]["base"],
                              grid=specs["clean"]["grid"])
    (out / "sweep.json").write_text(json.dumps(clean_sweep.model_dump(), indent=1) + "\n")
    clean_cfgs = [] if args.faults_only else expand_sweep(clean_sweep)
    fault_cfgs = _fault_sweep(specs["faults"], out / "faults")
    t0 = time.perf_counter()
    res = run_sweep([*clean_cfgs, *fault_cfgs], workers=args.workers, progress=sys.stderr.isatty())
    print(f"[sweep] {len(res.ran)} run, {len(res.skipped)} resumed, {len(res.damaged)} damaged "
          f"rerun in {time.perf_counter() - t0:.0f} s")
    by_dir = {s.run_dir: s for s in res.summaries}
    clean = [by_dir[c.out_dir] for c in clean_cfgs if c.out_dir in by_dir]
    faults = {c.out_dir: by_dir[c.out_dir] for c in fault_cfgs if c.out_dir in by_dir}
    if clean:
        _clean_tables(clean, out)
    _fault_table(fault_cfgs, faults, out)
    if clean:
        _heatmaps(clean, out)
    return 0


def _f_max(s: Any) -> float:
    return float(s.band[1]) if s.band else math.inf


def _clean_tables(summaries: list[Any], out: Path) -> None:
    groups: dict[tuple, list[Any]] = defaultdict(list)
    for s in summaries:
        groups[(s.estimator, s.scene_params["k"], _num_samples(s))].append(s)
    rows = []
    for (est, k, n), runs in sorted(groups.items()):
        ok = [r for r in runs if r.success]
        errs = [abs(r.sigma_press_rel_error_at_success) for r in ok
                if r.sigma_press_rel_error_at_success is not None]
        rows.append({
            "estimator": est, "k": int(k), "N": n, "runs": len(runs),
            "success": f"{len(ok)}/{len(runs)}",
            "max F_n / F_max": round(max(r.max_force_n / _f_max(r) for r in runs), 2),
            "max |Σ̂ err| at success": f"{100 * max(errs):.1f}%" if errs else "-",
            "statuses": " ".join(f"{k_}={v}" for k_, v in sorted(Counter(r.status for r in runs).items())),
        })
    _write(rows, out / "robustness")
    for est in sorted({r["estimator"] for r in rows}):
        sel = [s for s in summaries if s.estimator == est]
        ok = [s for s in sel if s.success]
        within = [s for s in ok if s.sigma_press_rel_error_at_success is not None
                  and abs(s.sigma_press_rel_error_at_success) <= 0.10]
        bounded = [s for s in sel if s.max_force_n <= 1.5 * _f_max(s)]
        print(f"{est}: success {len(ok)}/{len(sel)} ({100 * len(ok) / max(1, len(sel)):.1f} %), "
              f"max F_n <= 1.5 F_max in {len(bounded)}/{len(sel)}, |Σ̂ err| <= 10 % at success in "
              f"{len(within)}/{len(ok)}")


def _num_samples(s: Any) -> int:
    cfg = json.loads((Path(s.run_dir) / "config.json").read_text(encoding="utf-8"))
    return int(cfg["mppi"]["num_samples"])


def _fault_table(configs: list[Any], summaries: dict[str, Any], out: Path) -> None:
    by_class: dict[str, list[Any]] = defaultdict(list)
    for c in configs:
        by_class[Path(c.out_dir).parent.name].append(c)
    rows = []
    for name, cfgs in by_class.items():
        got = [summaries.get(c.out_dir) for c in cfgs]
        written = [s for s in got if s is not None and (Path(s.run_dir) / "summary.json").is_file()]
        statuses = Counter(s.status for s in got if s is not None)
        rows.append({
            "fault": name, "runs": len(cfgs), "crashes": statuses.get("error", 0),
            "summary.json written": f"{len(written)}/{len(cfgs)}",
            "statuses": " ".join(f"{k}={v}" for k, v in sorted(statuses.items())),
            "successes": sum(1 for s in got if s is not None and s.success),
        })
    _write(rows, out / "faults")


def _write(rows: list[dict[str, Any]], stem: Path) -> None:
    if not rows:
        return
    header = list(rows[0])
    body = [[r[h] for h in header] for r in rows]
    write_csv(stem.with_suffix(".csv"), header, body)
    text = markdown_table(header, body)
    stem.with_suffix(".md").write_text(text + "\n", encoding="utf-8")
    print(text)


def _heatmaps(summaries: list[Any], out: Path) -> None:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        print("matplotlib not installed: no heat maps")
        return
    ests = sorted({s.estimator for s in summaries})
    ks = sorted({s.scene_params["k"] for s in summaries})
    ns = sorted({_num_samples(s) for s in summaries})
    fig = Figure(figsize=(4.2 * len(ests), 7.0))
    for col, est in enumerate(ests):
        for row, what in enumerate(("success rate", "max |Σ̂ err| at success")):
            ax = fig.add_subplot(2, len(ests), row * len(ests) + col + 1)
            grid = [[math.nan] * len(ks) for _ in ns]
            for (i, n), (j, k) in itertools.product(enumerate(ns), enumerate(ks)):
                runs = [s for s in summaries if s.estimator == est and s.scene_params["k"] == k
                        and _num_samples(s) == n]
                if not runs:
                    continue
                if row == 0:
                    grid[i][j] = sum(r.success for r in runs) / len(runs)
                else:
                    errs = [abs(r.sigma_press_rel_error_at_success) for r in runs
                            if r.success and r.sigma_press_rel_error_at_success is not None]
                    grid[i][j] = max(errs) if errs else math.nan
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis" if row == 0 else "magma_r",
                           vmin=0.0, vmax=1.0 if row == 0 else 0.3)
            ax.set_xticks(range(len(ks)), [f"{k:g}" for k in ks])
            ax.set_yticks(range(len(ns)), [str(n) for n in ns])
            ax.set_xlabel("k [N/m]")
            ax.set_ylabel("MPPI samples N")
            ax.set_title(f"{est}: {what}", fontsize=9)
            fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(out / "robustness_heatmap.png", dpi=110)
    print(f"wrote {out / 'robustness_heatmap.png'}")


if __name__ == "__main__":
    sys.exit(main())
