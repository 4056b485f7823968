"""Benchmark: sweep throughput on the local engine and on Ray, with 1 and 2 workers, and the
Ray engine's overhead per run against a 200-step episode.

Every run is a spring_button episode of exactly --steps control steps (stop_on_success off),
k cycling over 50/200/800 N/m, one torch thread per worker. Each sweep starts from empty
folders; its wall time covers dispatch, the runs and the results table. Ray's own start-up
(ray.init, and the first task on each worker, which imports torch, MuJoCo and forte_torch;
paid once per sweep command) is timed apart and left out of the Ray rows; the local 2-worker
row includes its process pool's start (a fresh pool per sweep command).

Overhead per run = (wall of the 1-CPU Ray sweep - wall of the same runs in this process) /
runs; throughput = runs / wall; scaling = throughput with 2 workers / with 1.

    python experiments/benchmarks/bench_sweep_engines.py [--runs 6] [--steps 200] [--tiny]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch

from forte_torch.runner import EpisodeConfig
from forte_torch.runner.sweep import run_sweep


def sweep(out: Path, runs: int, steps: int, mppi: dict) -> list[EpisodeConfig]:
    base = {"steps": steps, "stop_on_success": False, "plots": False, "threads": 1,
            **({"mppi": mppi} if mppi else {})}
    ks = [50.0, 200.0, 800.0]
    return [EpisodeConfig.model_validate({**base, "name": f"run{i}", "scene_params": {"k": ks[i % 3]},
                                          "seed": i, "out_dir": str(out / f"run{i}")})
            for i in range(runs)]


def timed_sweep(root: Path, tag: str, runs: int, steps: int, mppi: dict, **kw) -> float:
    out = root / tag
    shutil.rmtree(out, ignore_errors=True)
    cfgs = sweep(out, runs, steps, mppi)
    t0 = time.perf_counter()
    res = run_sweep(cfgs, progress=False, **kw)
    wall = time.perf_counter() - t0
    assert len(res.ran) == runs and not res.errors, (res.ran, [s.error for s in res.errors])
    return wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="sweep engines: throughput and Ray overhead")
    p.add_argument("--runs", type=int, default=6)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--tiny", action="store_true", help="2 runs of 5 steps, N = 16 (smoke test)")
    p.add_argument("--no-ray", action="store_true", help="local engine only")
    args = p.parse_args(argv)
    mppi: dict = {}
    if args.tiny:
        args.runs, args.steps, mppi = 2, 5, {"num_samples": 16, "horizon": 4}
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        timed_sweep(root, "warmup", 1, 3, mppi)
        rows = []
        local1 = timed_sweep(root, "local1", args.runs, args.steps, mppi, workers=1)
        local2 = timed_sweep(root, "local2", args.runs, args.steps, mppi, workers=2)
        rows.append(("local", local1, local2))
        ray_init = {}
        if not args.no_ray:
            try:
                import ray
            except ImportError:
                print("ray is not installed (pip install 'forte-torch[ray]'): local engine only")
                ray = None
            if ray is not None:
                walls, warm = {}, {}
                for cpus in (1, 2):
                    t0 = time.perf_counter()
                    ray.init(num_cpus=cpus, include_dashboard=False, logging_level="warning")
                    ray_init[cpus] = time.perf_counter() - t0
                    try:
                        # the first task on each worker imports torch, MuJoCo and forte_torch:
                        # timed apart (once per worker per sweep command)
                        warm[cpus] = timed_sweep(root, f"raywarm{cpus}", cpus, 3, mppi,
                                                 engine="ray", workers=cpus)
                        walls[cpus] = timed_sweep(root, f"ray{cpus}", args.runs, args.steps, mppi,
                                                  engine="ray", workers=cpus)
                    finally:
                        ray.shutdown()
                rows.append(("ray", walls[1], walls[2]))
        print(f"torch {torch.__version__}, {args.runs} runs of {args.steps} steps each, "
              f"MPPI N={mppi.get('num_samples', 128)}, one torch thread per worker")
        print(f"{'engine':>7} {'1 worker s':>11} {'2 workers s':>12} {'runs/s 1w':>10} "
              f"{'runs/s 2w':>10} {'2w / 1w':>8}")
        for name, w1, w2 in rows:
            print(f"{name:>7} {w1:>11.2f} {w2:>12.2f} {args.runs / w1:>10.3f} {args.runs / w2:>10.3f} "
                  f"{w1 / w2:>8.2f}")
        episode = local1 / args.runs
        print(f"one episode in this process: {episode:.3f} s")
        if len(rows) > 1:
            over = (rows[1][1] - local1) / args.runs
            print(f"ray start-up (ray.init, once per sweep): {ray_init[1]:.2f} s with 1 CPU, "
                  f"{ray_init[2]:.2f} s with 2; first tasks (worker imports): {warm[1]:.2f} s, "
                  f"{warm[2]:.2f} s")
            print(f"ray overhead per run (1 CPU, against this process): {1e3 * over:.1f} ms = "
                  f"{100 * over / episode:.1f} % of a {args.steps}-step episode (target < 10 %)")
        print("target: 2 workers >= 1.8x the throughput of 1 worker, on both engines")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
