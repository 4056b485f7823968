"""Benchmark: one whole closed-loop spring episode, against the paper's rollout scheme.

Runs ``run_episode`` on one thread (``torch.set_num_threads(1)``), no rendering, no files,
for the full 200-step budget (``stop_on_success=False``, so every episode does the same
work), k = 200 by default. Reports the wall time, the per-step time split (MPPI, plant,
estimator, planner, the rest), the real-time factor (simulated 200 x 0.05 s = 10 s over wall
time), and, in the same run, the median time of one control step of the paper's scheme
(argmin random shooting, N = 128, H = 12, 3 iterations through per-sample MuJoCo copies)
from ``experiments/benchmarks/bench_mppi.py``. The ratio is (paper's scheme per control step
x 200) / our episode wall time: the paper's MPPI alone, for one episode, against our whole
loop (MPPI + OSC + plant physics + estimator + monitor + logging).

    python experiments/benchmarks/bench_loop.py [--k 200] [--repeats 3] [--paper-steps 3]
    python experiments/benchmarks/bench_loop.py --quick   # smoke run (short, N=16 paper rows)
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import torch

from forte_torch.runner import EpisodeConfig, run_episode

SIM_DT = 0.05


def _paper_scheme():
    """``paper_scheme_row`` from the MPPI benchmark next to this file."""
    path = Path(__file__).with_name("bench_mppi.py")
    spec = importlib.util.spec_from_file_location("_forte_bench_mppi", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.paper_scheme_row


def episode(k: float, steps: int, seed: int = 0):
    cfg = EpisodeConfig(scene_params={"k": k}, steps=steps, seed=seed, stop_on_success=False,
                        plots=False, threads=1)
    t0 = time.perf_counter()
    summary = run_episode(cfg)
    return time.perf_counter() - t0, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=float, default=200.0)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3, help="timed episodes (median reported)")
    ap.add_argument("--paper-steps", type=int, default=3, help="paper-scheme control steps timed")
    ap.add_argument("--quick", action="store_true", help="smoke run: 20 steps, N=16 paper scheme")
    args = ap.parse_args()
    torch.set_num_threads(1)
    steps = 20 if args.quick else args.steps
    repeats = 1 if args.quick else max(1, args.repeats)

    episode(args.k, min(steps, 10))  # warm-up (imports, first compile of the MuJoCo model)
    walls, summaries = [], []
    for r in range(repeats):
        wall, s = episode(args.k, steps, seed=r)
        walls.append(wall)
        summaries.append(s)
    wall = statistics.median(walls)
    s = summaries[walls.index(wall)]
    sim = steps * SIM_DT
    parts = {k: v for k, v in s.timing.items()
             if k.endswith("_s") and k not in ("wall_s", "loop_s", "steps_per_s")}
    other = s.timing.get("wall_s", wall) - sum(parts.values())
    print(f"closed-loop episode: spring_button k={args.k:g}, {steps} steps, 1 thread, no rendering")
    print(f"  wall {wall:.3f} s (median of {repeats}; all: {', '.join(f'{w:.3f}' for w in walls)})")
    print(f"  per step {1e3 * wall / steps:.2f} ms; real-time factor {sim / wall:.1f}x "
          f"({sim:g} s simulated)")
    print("  split: " + ", ".join(f"{k[:-2]} {1e3 * v / steps:.2f} ms" for k, v in parts.items())
          + f", other (monitor, logging, ground truth) {1e3 * other / steps:.2f} ms per step")
    print(f"  episode: {s.status}, success step {s.success_step}, in band {s.steps_in_band}")

    paper_row = _paper_scheme()
    n = 16 if args.quick else 128
    paper_ms, _ = paper_row(1 if args.quick else args.paper_steps, n=n)
    label = "paper's scheme (MuJoCo copies, argmin, N=128 H=12 x3 it)" if not args.quick else \
        "paper's scheme, QUICK: N=16 only"
    per_episode = paper_ms * 1e-3 * steps
    print(f"{label}: {paper_ms:.1f} ms per control step (median of "
          f"{1 if args.quick else args.paper_steps}) -> {per_episode:.1f} s of MPPI for {steps} steps")
    print(f"ratio: paper's scheme / our whole loop = {per_episode / wall:.0f}x "
          f"(goals: episode <= 4 s, >= 100x)")
    # The same scheme on our full Panda + button scene: physics steps only (a lower bound,
    # without the OSC the copies would also compute), extrapolated from timed mj_step calls.
    mj_ms, _ = full_scene_step_ms(args.k, 500 if args.quick else 5000)
    per_step = mj_ms * 128 * 12 * 3 * 25
    print(f"paper's scheme on the full Panda scene (physics only, lower bound): "
          f"{mj_ms * 1e3:.1f} us per mj_step x 128 x 12 x 3 x 25 = {per_step / 1e3:.2f} s per control "
          f"step -> ratio {per_step * 1e-3 * steps / wall:.0f}x")


def full_scene_step_ms(k: float, calls: int) -> tuple[float, int]:
    """Median-of-5 time [ms] of one ``mj_step`` of the plant's compiled Panda + button model."""
    import mujoco

    from forte_torch.sim import Plant, make_scene

    plant = Plant(make_scene("spring_button", k=k))
    m, d = plant.model, mujoco.MjData(plant.model)
    mujoco.mj_copyData(d, m, plant.data)
    d.ctrl[:] = plant.gravity().numpy()
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls):
            mujoco.mj_step(m, d)
        runs.append((time.perf_counter() - t0) / calls * 1e3)
        mujoco.mj_copyData(d, m, plant.data)
    return statistics.median(runs), calls


if __name__ == "__main__":
    main()
