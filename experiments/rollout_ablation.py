"""Rollout-model ablation: the MPPI planning through the task-space contact model (default)
against simulator rollouts (``mppi.rollout=mujoco``: ``MujocoRollout``, a reduced scene with
the controller's Sigma_hat and K_c rolled out through ``mujoco.rollout``), in the MuJoCo loop.

Spring button k in {50, 200, 800} N/m x seeds (scripted planner, validator on, 200-step
budget), and optionally the force-hold box task (``--tasks spring foam_wall``). Per task,
k and rollout model: successes, mean steps, mean in-band ratio, largest sensed F_n, and the
median over runs of the MPPI's wall time per control step and of the whole loop's.

Run: ``python experiments/rollout_ablation.py [--seeds 0 1 2] [--out results/rollout_ablation] [--tiny]``.
Writes ``rollout_ablation.json`` and ``rollout_ablation.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
from pathlib import Path

import torch

from forte_torch.runner import run_episode

TASKS = {
    "spring": [("spring_button", {"k": 50.0}), ("spring_button", {"k": 200.0}), ("spring_button", {"k": 800.0})],
    "foam_wall": [("foam_wall", {})],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--tasks", nargs="+", default=["spring"], choices=sorted(TASKS))
    ap.add_argument("--rollouts", nargs="+", default=["contact", "mujoco"], choices=["contact", "mujoco"])
    ap.add_argument("--sim-timestep", type=float, default=0.01, help="physics step of the simulator rollouts [s]")
    ap.add_argument("--tiny", action="store_true", help="smoke test: one k, one seed, 15 steps, N = 32")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = args.out or Path("results") / ("rollout_ablation_tiny" if args.tiny else "rollout_ablation")
    out.mkdir(parents=True, exist_ok=True)
    cells = [c for t in args.tasks for c in TASKS[t]]
    seeds = args.seeds
    extra: dict = {}
    if args.tiny:
        cells, seeds = cells[1:2], seeds[:1]
        extra = {"steps": 15, "mppi": {"num_samples": 32, "horizon": 8}}
    runs = []
    for (scene, sp), rollout, seed in itertools.product(cells, args.rollouts, seeds):
        mppi = {"rollout": rollout, "sim_timestep": args.sim_timestep, **extra.get("mppi", {})}
        cfg = {"scene": scene, "scene_params": sp, "seed": seed, "plots": False, "mppi": mppi,
               **{k: v for k, v in extra.items() if k != "mppi"}}
        s = run_episode(cfg)
        steps = max(int(s.steps), 1)
        row = {"scene": scene, "scene_params": sp, "rollout": rollout, "seed": seed, "status": s.status,
               "success": bool(s.success), "steps": int(s.steps), "in_band_ratio": float(s.in_band_ratio),
               "max_force_n": float(s.max_force_n),
               "mppi_ms_per_step": 1e3 * float(s.timing.get("mppi_s", 0.0)) / steps,
               "loop_ms_per_step": 1e3 * float(s.timing.get("loop_s", 0.0)) / steps}
        runs.append(row)
        print(json.dumps(row))
    header = ["task", "rollout model", "success", "steps (mean)", "in-band ratio (mean)", "max F_n [N]",
              "MPPI ms / step (median)", "loop ms / step (median)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (scene, sp), rollout in itertools.product(cells, args.rollouts):
        rs = [r for r in runs if r["scene"] == scene and r["scene_params"] == sp and r["rollout"] == rollout]
        task = scene + "".join(f" {k}={v:g}" for k, v in sp.items())
        lines.append("| " + " | ".join([
            task, rollout, f"{sum(r['success'] for r in rs)}/{len(rs)}",
            f"{statistics.mean(r['steps'] for r in rs):.1f}",
            f"{statistics.mean(r['in_band_ratio'] for r in rs):.3f}",
            f"{max(r['max_force_n'] for r in rs):.2f}",
            f"{statistics.median(r['mppi_ms_per_step'] for r in rs):.1f}",
            f"{statistics.median(r['loop_ms_per_step'] for r in rs):.1f}"]) + " |")
    note = (f"seeds {seeds}; N = {extra.get('mppi', {}).get('num_samples', 128)}, "
            f"H = {extra.get('mppi', {}).get('horizon', 24)}; simulator rollouts at {args.sim_timestep * 1e3:g} ms "
            "physics steps; one torch thread, mujoco.rollout on all cores")
    table = "\n".join(lines)
    print(table)
    print(note)
    (out / "rollout_ablation.md").write_text(table + "\n\n" + note + "\n")
    (out / "rollout_ablation.json").write_text(json.dumps({"runs": runs, "note": note}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
