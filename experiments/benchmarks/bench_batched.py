"""Benchmark: batched lockstep episodes (forte_torch.runner.run_episodes) against sequential
run_episode calls, in episodes per core-second, at B = 1, 8, 32 and 128, in one run.

Every episode is a spring_button run (k cycling over 50/200/800 N/m, its own seed) of
exactly --steps control steps (stop_on_success off, so every episode costs the same), with
the loop's default MPPI (N = 128, H = 24). One torch thread. Core-seconds are the process's
CPU time (time.process_time), so another process on the machine slows the wall clock but
not the measure; the wall time is printed too. Each cell is the median of --repeats runs.

The sequential reference runs the first min(B, --seq-max) of the same configs one at a
time; the script also checks that their summaries equal the batched ones (status, steps,
in-band counts exactly; Σ̂ to 1e-6) and exits non-zero if not.

A second table splits the time per episode-step into the loop's stages, from the
summaries' ``timing`` (the median repeat): the plant (MuJoCo and the 500 Hz OSC), the MPPI
(with the safety layer), the estimator, the planner calls, and the rest (sense, monitor,
evaluate, record: the CPU time not in the others).

    python experiments/benchmarks/bench_batched.py [--steps 50] [--repeats 3] [--tiny]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from forte_torch.runner import run_episode, run_episodes

EXACT = ("status", "success", "steps", "success_step", "steps_in_band", "revisions_model",
         "revisions_rule", "estimator_updates")


def configs(batch: int, steps: int, mppi: dict) -> list[dict]:
    ks = (50.0, 200.0, 800.0)
    return [{"scene_params": {"k": ks[i % 3]}, "seed": i, "steps": steps, "stop_on_success": False,
             "plots": False, "threads": 1, **({"mppi": mppi} if mppi else {})} for i in range(batch)]


def timed(fn) -> tuple[float, float, object]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.process_time() - c0, time.perf_counter() - w0, out


def same(a, b) -> bool:
    if any(getattr(a, k) != getattr(b, k) for k in EXACT):
        return False
    try:
        torch.testing.assert_close(torch.tensor(b.sigma_hat), torch.tensor(a.sigma_hat), rtol=1e-6, atol=1e-9)
    except AssertionError:
        return False
    return True


STAGES = ("plant_s", "mppi_s", "estimator_s", "planner_s")


def split(summaries, cpu_s: float, steps: int) -> list[float]:
    """ms per episode-step in each of :data:`STAGES`, then the rest of ``cpu_s``."""
    n = len(summaries) * steps
    parts = [1e3 * sum(s.timing.get(k, 0.0) for s in summaries) / n for k in STAGES]
    return [*parts, 1e3 * cpu_s / n - sum(parts)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="batched lockstep episodes vs sequential run_episode")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32, 128])
    p.add_argument("--steps", type=int, default=50, help="control steps per episode")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seq-max", type=int, default=16, help="sequential reference: at most this many episodes")
    p.add_argument("--tiny", action="store_true", help="B = 1, 2; 5 steps, N = 16, H = 4 (smoke test)")
    args = p.parse_args(argv)
    mppi: dict = {}
    if args.tiny:
        args.batches, args.steps, args.repeats, args.seq_max = [1, 2], 5, 1, 2
        mppi = {"num_samples": 16, "horizon": 4}
    torch.set_num_threads(1)
    run_episodes(configs(2, 3, mppi))  # warm-up: imports, first-call costs
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, steps/episode={args.steps}, "
          f"repeats={args.repeats}, MPPI N={mppi.get('num_samples', 128)} H={mppi.get('horizon', 24)}")
    print(f"{'B':>4} {'seq ep/core-s':>14} {'batched ep/core-s':>18} {'ratio':>6} "
          f"{'seq ms/step':>12} {'batched ms/step/ep':>19} {'batched wall s':>15} {'summaries':>10}")
    ok = True
    splits = []
    for b in args.batches:
        cfgs = configs(b, args.steps, mppi)
        ref = cfgs[:min(b, args.seq_max)]
        seq_rates, bat_rates, walls = [], [], []
        seq_out = bat_out = None
        seq_runs, bat_runs = [], []
        for _ in range(args.repeats):
            cpu, _, seq_out = timed(lambda: [run_episode(c) for c in ref])
            seq_rates.append(len(ref) / cpu)
            seq_runs.append((cpu, seq_out))
            cpu, wall, bat_out = timed(lambda: run_episodes(cfgs))
            bat_rates.append(b / cpu)
            bat_runs.append((cpu, bat_out))
            walls.append(wall)
        for kind, runs in (("sequential", seq_runs), ("batched", bat_runs)):
            cpu, outs = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
            splits.append((b, kind, split(outs, cpu, args.steps)))
        equal = all(same(a, s) for a, s in zip(seq_out, bat_out, strict=False))
        ok &= equal
        seq, bat = statistics.median(seq_rates), statistics.median(bat_rates)
        print(f"{b:>4} {seq:>14.2f} {bat:>18.2f} {bat / seq:>6.2f} {1e3 / (seq * args.steps):>12.2f} "
              f"{1e3 / (bat * args.steps):>19.2f} {statistics.median(walls):>15.2f} "
              f"{'equal' if equal else 'DIFFER':>10}")
    print("target: >= 5x episodes per core-second at B = 32, with the same summaries")
    print("\nms per episode-step, by stage (the median repeat)")
    print(f"{'B':>4} {'run':>10} " + " ".join(f"{k[:-2]:>9}" for k in STAGES) + f" {'rest':>9} {'total':>9}")
    for b, kind, parts in splits:
        print(f"{b:>4} {kind:>10} " + " ".join(f"{v:>9.2f}" for v in parts) + f" {sum(parts):>9.2f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
