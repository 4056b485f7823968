"""Benchmark: what abandoned planner calls cost the episodes after them, and how far past its
deadline a call that holds the GIL gets (issue 33, item 4).

In one run, on one thread (``torch.set_num_threads(1)``):

1. the anchor: a clean 60-step scripted spring episode (k = 200, N = 16, H = 4), the median
   of ``--repeats`` runs;
2. ``--calls`` planner calls that spin past a 0.3 s deadline and are abandoned, in each
   isolation: ``thread`` (a planner object called in a thread: at its deadline the thread is
   told to stop, ``PyThreadState_SetAsyncExc``) and ``process`` (a worker process, killed at
   the deadline); after each, the clean episode again and its ratio to the anchor;
3. a call that holds the GIL (a regular expression that backtracks inside one C call) with a
   0.5 s deadline, in a worker process on a ready worker (the default for such a planner),
   ``--repeats`` times, and once in a thread: how long past the deadline the caller gets
   its answer.

The hostile planners are the test suite's (``tests/planning/_hostile_planners.py``).

    python experiments/benchmarks/bench_abandoned_calls.py [--calls 10] [--repeats 5]
    python experiments/benchmarks/bench_abandoned_calls.py --quick   # smoke run
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import torch

TESTS = Path(__file__).resolve().parents[2] / "tests" / "planning"


def _episode_s() -> float:
    from forte_torch.runner import run_episode

    t0 = time.perf_counter()
    s = run_episode({"scene": "spring_button", "scene_params": {"k": 200}, "seed": 0, "steps": 60,
                     "stop_on_success": False, "plots": False, "threads": 1, "mppi": {"num_samples": 16, "horizon": 4}})
    assert s.status in ("success", "budget"), s.error
    return time.perf_counter() - t0


def _median_episode(repeats: int) -> tuple[float, float]:
    xs = [_episode_s() for _ in range(repeats)]
    return statistics.median(xs), (max(xs) - min(xs)) / statistics.median(xs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    if args.quick:
        args.calls, args.repeats = 2, 2
    torch.set_num_threads(1)
    os.environ["FORTE_TORCH_ALLOW_PY_PLANNERS"] = "1"
    sys.path.insert(0, str(TESTS))
    import _hostile_planners as hostile  # the test suite's planners

    from forte_torch.planning import PlannerConfig
    from forte_torch.planning.calls import call_planner
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.planning.worker import PlannerWorker
    from forte_torch.tasks import planner_facts

    ctx = PlanContext(facts=planner_facts("spring_button", {"k": 200}))
    print(f"load average {os.getloadavg()[0]:.2f} (1 min); one torch thread")
    for _ in range(3):
        _episode_s()  # warm up imports and caches
    anchor, spread = _median_episode(args.repeats)
    rows = [("clean episode (anchor)", anchor, 1.0, spread, "")]

    for _ in range(args.calls):
        a = call_planner(hostile.Spinning(), ctx, checks="full", timeout_s=0.3)
        assert not a.ok
    time.sleep(0.1)
    alive = sum(1 for t in threading.enumerate() if t.name == "forte-planner-call")
    t, spread = _median_episode(args.repeats)
    rows.append((f"after {args.calls} abandoned spinning calls, thread", t, t / anchor, spread,
                 f"{alive} call threads still alive"))

    with PlannerWorker(PlannerConfig(name="py:_hostile_planners:spinning")) as worker:
        for _ in range(args.calls):
            a = call_planner(worker, ctx, checks="full", timeout_s=0.3)
            assert not a.ok
        kills = worker.kills
    t, spread = _median_episode(args.repeats)
    rows.append((f"after {args.calls} killed spinning calls, process", t, t / anchor, spread,
                 f"{kills} workers killed"))

    t, spread = _median_episode(args.repeats)
    rows.append(("clean episode again (the anchor's drift)", t, t / anchor, spread, ""))
    print()
    print("| what | median episode [s] | ratio to the anchor | spread (max-min)/median | note |")
    print("| --- | --- | --- | --- | --- |")
    for name, t, ratio, spread, note in rows:
        print(f"| {name} | {t:.3f} | {ratio:.2f}x | {100 * spread:.0f} % | {note} |")

    over = []
    with PlannerWorker(PlannerConfig(name="py:_hostile_planners:holds_gil")) as worker:
        for _ in range(args.repeats):
            worker.start()
            worker.info()  # a ready worker: the deadline counts from the call
            t0 = time.perf_counter()
            a = call_planner(worker, ctx, checks="full", timeout_s=0.5)
            over.append(time.perf_counter() - t0 - 0.5)
            assert not a.ok
    t0 = time.perf_counter()
    call_planner(hostile.HoldsGil(), ctx, checks="full", timeout_s=0.5)
    thread_over = time.perf_counter() - t0 - 0.5
    print()
    print("| a call that holds the GIL, 0.5 s deadline | overrun median [s] | max [s] |")
    print("| --- | --- | --- |")
    print(f"| worker process (default for such a planner), {args.repeats} calls | "
          f"{statistics.median(over):.3f} | {max(over):.3f} |")
    print(f"| thread (isolation='thread'), 1 call | {thread_over:.3f} | {thread_over:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
