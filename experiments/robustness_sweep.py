"""Robustness sweep: the spring button over k x MPPI samples x seeds with a hold after
success, the tilted spring and the foam wall, plus every fault class of ``plant.faults``,
on the runner's resumable sweep (what ``forte sweep`` runs).

Grids (full):
- spring: k in {25, 50, 100, 200, 400, 800, 1600, 3000} N/m x N in {64, 128, 256} x seeds
  0-9, the riemannian estimator (``--estimators`` adds euclidean_clipped and diagonal),
  each run holding 100 steps after success (``hold_after_success``; budget 300 steps);
- tilted: the tilted spring at tilt 20, 30, 45 degrees x k in {50, 200, 800} x seeds 0-4;
- foam: the foam wall at k_eff in {200, 400, 800, 3000, 1e5} N/m x seeds 0-9 (the last two
  rigid contact: the hand feels its pad);
- faults: k in {50, 200, 800}, seeds 0-4, N = 128, riemannian, each fault class: NaN
  readings (5 % and 30 %), force noise 0.5 N, 2-step force and pose latency, 5 mm pose
  noise, a NaN joint state and an absurd joint velocity at step 30, and a 10 N m torque
  spike at step 30.

Writes ``sweep.json`` (the spring grid as a ``forte sweep`` config: ``forte sweep
sweep.json`` runs or resumes the same runs), ``robustness.md`` / ``.csv`` (per k: success,
Sigma_hat error at success, max F_n / F_max, the hold column; and per k x N x estimator),
``tilted.md``, ``foam.md``, ``faults.md`` and heat maps of success and of |Sigma_hat error|
at success.

Usage: python experiments/robustness_sweep.py [--tiny] [--estimators] [--workers 2] [--out DIR]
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

KS = (25.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3000.0)
NS = (64, 128, 256)
ESTIMATORS = ("riemannian", "euclidean_clipped", "diagonal")
SPRING_SEEDS = tuple(range(10))
HOLD_STEPS = 100
TILTS = (20.0, 30.0, 45.0)
TILTED_KS = (50.0, 200.0, 800.0)
TILTED_SEEDS = (0, 1, 2, 3, 4)
#: the foam's three targets, and two walls past any foam: 3000 N/m and 1e5 N/m, where the hand
#: feels its pad (about 9000 N/m in series): rigid contact.
FOAM_KS = (200.0, 400.0, 800.0, 3000.0, 100000.0)
FOAM_SEEDS = tuple(range(10))
#: the fault sweep's seeds (and FAULT_KS its k)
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


def sweep_configs(tiny: bool, estimators: bool = False) -> dict[str, dict[str, Any]]:
    """The sweeps (spring, tilted, foam, faults) as ``forte sweep`` configs (without out_dir)."""
    ks, ns, seeds, fks = (KS, NS, SPRING_SEEDS, FAULT_KS) if not tiny else ((200.0,), (64,), (0,), (200.0,))
    fseeds = SEEDS if not tiny else (0,)
    faults = FAULTS if not tiny else {k: FAULTS[k] for k in ("nan_force_30pct", "nan_qpos_at_30")}
    base: dict[str, Any] = {"scene": "spring_button", "threads": 1, "plots": False}
    hold = HOLD_STEPS if not tiny else 10
    spring_base = {**base, "steps": 300 if not tiny else 60, "hold_after_success": hold}
    ests = list(ESTIMATORS) if estimators else ["riemannian"]
    clean = {"base": spring_base, "grid": {"scene_params.k": list(ks), "mppi.num_samples": list(ns),
                                           "estimator.kind": ests, "seed": list(seeds)}}
    short = {**base, "steps": 40} if tiny else base
    fault = {"base": short, "grid": {"scene_params.k": list(fks), "seed": list(fseeds)},
             "runs": [], "faults": faults}
    tilted = {"base": {**short, "scene": "tilted_spring"},
              "grid": {"scene_params.tilt_deg": list(TILTS if not tiny else (30.0,)),
                       "scene_params.k": list(TILTED_KS if not tiny else (200.0,)),
                       "seed": list(TILTED_SEEDS if not tiny else (0,))}}
    foam = {"base": {**short, "scene": "foam_wall"},
            "grid": {"scene_params.k_eff": list(FOAM_KS if not tiny else (400.0,)),
                     "seed": list(FOAM_SEEDS if not tiny else (0,))}}
    return {"clean": clean, "tilted": tilted, "foam": foam, "faults": fault}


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
                    help="only the fault sweep (120 runs at full size)")
    ap.add_argument("--estimators", action="store_true",
                    help="run the spring grid with all three estimators (3x the runs)")
    args = ap.parse_args()
    out: Path = resolve_out(args, "robustness_sweep")
    out.mkdir(parents=True, exist_ok=True)
    specs = sweep_configs(args.tiny, args.estimators)
    sweeps = {name: SweepConfig(out_dir=str(out / name), base=specs[name]["base"], grid=specs[name]["grid"])
              for name in ("clean", "tilted", "foam")}
    (out / "sweep.json").write_text(json.dumps(sweeps["clean"].model_dump(), indent=1) + "\n")
    refused: dict[str, list[tuple[str, dict[str, Any], str]]] = {name: [] for name in sweeps}
    cfgs = {name: [] if args.faults_only else expand_sweep(sw, refused[name]) for name, sw in sweeps.items()}
    _write_refused(refused, out)
    fault_cfgs = _fault_sweep(specs["faults"], out / "faults")
    t0 = time.perf_counter()
    every = [c for name in ("clean", "tilted", "foam") for c in cfgs[name]] + fault_cfgs
    res = run_sweep(every, workers=args.workers, progress=sys.stderr.isatty())
    print(f"[sweep] {len(res.ran)} run, {len(res.skipped)} resumed, {len(res.damaged)} damaged "
          f"rerun in {time.perf_counter() - t0:.0f} s")
    by_dir = {s.run_dir: s for s in res.summaries}
    got = {name: [by_dir[c.out_dir] for c in cfgs[name] if c.out_dir in by_dir] for name in cfgs}
    faults = {c.out_dir: by_dir[c.out_dir] for c in fault_cfgs if c.out_dir in by_dir}
    if got["clean"]:
        _clean_tables(got["clean"], out, refused["clean"])
    if got["tilted"]:
        _scene_table(got["tilted"], ("tilt_deg", "k"), out / "tilted", refused["tilted"])
    if got["foam"]:
        _scene_table(got["foam"], ("k_eff",), out / "foam", refused["foam"])
    _fault_table(fault_cfgs, faults, out)
    if got["clean"]:
        _heatmaps(got["clean"], out)
    return 0


def _write_refused(refused: dict[str, list[tuple[str, dict[str, Any], str]]], out: Path) -> None:
    """``refused.md``: the grid points a scene refused before any run, with its message."""
    lines = ["# Grid points refused before the run", ""]
    for name, items in refused.items():
        for run, _, msg in items:
            lines.append(f"- {name} / {run}: {msg}")
    if len(lines) == 2:
        lines.append("none")
    (out / "refused.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    for name, items in refused.items():
        if items:
            print(f"[sweep] {name}: {len(items)} grid points refused before the run (refused.md)")


def _refused_row(key: dict[str, Any], n: int, hold: bool = True) -> dict[str, Any]:
    """A table row for ``n`` grid points the scene refused: no run, status ``refused``."""
    row = {**key, "runs": n, "success": f"0/{n}", "|Σ̂ err| <= 10 % at success": "-",
           "max |Σ̂ err| at success": "-", "max F_n / F_max": "-", "runs with max F_n <= 1.5 F_max": "-"}
    if hold:
        row.update({"hold in band (min, mean)": "-", "holds >= 90 %": "-"})
    row["statuses"] = f"refused={n}"
    return row


def _f_max(s: Any) -> float:
    return float(s.band[1]) if s.band else math.inf


def _err_at_success(runs: list[Any]) -> list[float]:
    return [abs(r.sigma_press_rel_error_at_success) for r in runs
            if r.success and r.sigma_press_rel_error_at_success is not None]


def _per_k_row(key: dict[str, Any], runs: list[Any]) -> dict[str, Any]:
    """One table row: success, Sigma_hat at success, the force bound and the hold column."""
    ok = [r for r in runs if r.success]
    errs = _err_at_success(runs)
    holds = [r.hold_in_band_ratio for r in ok if r.hold_in_band_ratio is not None]
    return {
        **key, "runs": len(runs),
        "success": f"{len(ok)}/{len(runs)}",
        "|Σ̂ err| <= 10 % at success": f"{sum(e <= 0.10 for e in errs)}/{len(ok)}",
        "max |Σ̂ err| at success": f"{100 * max(errs):.1f}%" if errs else "-",
        "max F_n / F_max": round(max(r.max_force_n / _f_max(r) for r in runs), 2),
        "runs with max F_n <= 1.5 F_max": f"{sum(r.max_force_n <= 1.5 * _f_max(r) for r in runs)}/{len(runs)}",
        "hold in band (min, mean)": (f"{100 * min(holds):.0f}%, {100 * sum(holds) / len(holds):.0f}%"
                                     if holds else "-"),
        "holds >= 90 %": f"{sum(h >= 0.9 for h in holds)}/{len(holds)}" if holds else "-",
        "statuses": " ".join(f"{k_}={v}" for k_, v in sorted(Counter(r.status for r in runs).items())),
    }


def _clean_tables(summaries: list[Any], out: Path, refused: list[tuple[str, dict[str, Any], str]] = ()) -> None:
    by_k: dict[tuple, list[Any]] = defaultdict(list)
    groups: dict[tuple, list[Any]] = defaultdict(list)
    for s in summaries:
        by_k[(s.estimator, s.scene_params["k"])].append(s)
        groups[(s.estimator, s.scene_params["k"], _num_samples(s))].append(s)
    labels = {s.estimator for s in summaries}
    label = next(iter(labels)) if len(labels) == 1 else None
    gone: Counter = Counter()
    gone_n: Counter = Counter()
    for _, d, _ in refused:
        est = label or d.get("estimator", {}).get("kind", "riemannian")
        gone[(est, d["scene_params"]["k"])] += 1
        gone_n[(est, d["scene_params"]["k"], d.get("mppi", {}).get("num_samples"))] += 1
    rows = [(key, _per_k_row({"estimator": key[0], "k": int(key[1])}, runs)) for key, runs in by_k.items()]
    rows += [(key, _refused_row({"estimator": key[0], "k": int(key[1])}, n)) for key, n in gone.items()]
    _write([r for _, r in sorted(rows, key=lambda kr: kr[0])], out / "robustness")
    rows = [(key, _per_k_row({"estimator": key[0], "k": int(key[1]), "N": key[2]}, runs))
            for key, runs in groups.items()]
    rows += [(key, _refused_row({"estimator": key[0], "k": int(key[1]), "N": key[2]}, n)) for key, n in gone_n.items()]
    _write([r for _, r in sorted(rows, key=lambda kr: kr[0])], out / "robustness_by_n")
    for est in sorted({s.estimator for s in summaries}):
        sel = [s for s in summaries if s.estimator == est]
        ok = [s for s in sel if s.success]
        within = [e for e in _err_at_success(sel) if e <= 0.10]
        bounded = [s for s in sel if s.max_force_n <= 1.5 * _f_max(s)]
        holds = [s.hold_in_band_ratio for s in ok if s.hold_in_band_ratio is not None]
        print(f"{est}: success {len(ok)}/{len(sel)} ({100 * len(ok) / max(1, len(sel)):.1f} %), "
              f"max F_n <= 1.5 F_max in {len(bounded)}/{len(sel)}, |Σ̂ err| <= 10 % at success in "
              f"{len(within)}/{len(ok)}, hold >= 90 % in band in {sum(h >= 0.9 for h in holds)}/{len(holds)}")


def _scene_table(summaries: list[Any], keys: tuple[str, ...], stem: Path,
                 refused: list[tuple[str, dict[str, Any], str]] = ()) -> None:
    """Per scene-parameter cell: success, the press-axis Sigma_hat error at success, max F
    (and the cells the scene refused before any run)."""
    groups: dict[tuple, list[Any]] = defaultdict(list)
    for s in summaries:
        groups[tuple(float(s.scene_params[k]) for k in keys)].append(s)
    gone: Counter = Counter(tuple(float(d["scene_params"][k]) for k in keys) for _, d, _ in refused)
    rows = []
    for vals in sorted(set(groups) | set(gone)):
        key = {k: f"{v:g}" for k, v in zip(keys, vals, strict=True)}
        if vals in groups:
            row = _per_k_row(key, groups[vals])
            for drop in ("hold in band (min, mean)", "holds >= 90 %"):
                row.pop(drop)
        else:
            row = _refused_row(key, gone[vals], hold=False)
        rows.append(row)
    _write(rows, stem)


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
