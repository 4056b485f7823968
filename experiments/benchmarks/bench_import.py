"""Benchmark: import and command-line start-up times, as ratios to ``import torch``.

Each case runs in a fresh interpreter (``--runs`` times, interleaved, medians reported):

* library imports are timed inside the process around the import statement itself;
* ``forte --help`` and a config error are timed from outside, minus the median start of an
  empty interpreter (``python -c pass``), i.e. "beyond the interpreter's start".

It also reports whether MuJoCo, matplotlib, transformers or pytorch_kinematics were loaded.
The anchor, ``import torch``, is measured in the same run.

Usage: python experiments/benchmarks/bench_import.py [--runs 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HEAVY = ("torch", "mujoco", "matplotlib", "transformers", "pytorch_kinematics")

IMPORTS = {
    "import torch (anchor)": "import torch",
    "import forte_torch": "import forte_torch",
    "import forte_torch.estimation": "import forte_torch.estimation",
    "from forte_torch.estimation import StiffnessEstimator, riemannian_update":
        "from forte_torch.estimation import StiffnessEstimator, riemannian_update",
    "import forte_torch.control": "import forte_torch.control",
    "from forte_torch.control import EnergyAwareMPPI": "from forte_torch.control import EnergyAwareMPPI",
    "from forte_torch import run_episode (everything)": "from forte_torch import run_episode",
}

COMMANDS = {
    "forte --help": ["-m", "forte_torch", "--help"],
    "forte run --set mppi.num_sample=3 (config error)": ["-m", "forte_torch", "run", "--set", "mppi.num_sample=3"],
}

PROBE = """
import json, sys, time
t0 = time.perf_counter()
{stmt}
dt = time.perf_counter() - t0
heavy = sorted({{m.split('.')[0] for m in sys.modules}} & set({heavy!r}))
print(json.dumps({{"s": dt, "heavy": heavy}}))
"""


def _import_once(stmt: str) -> tuple[float, list[str]]:
    code = PROBE.format(stmt=stmt, heavy=HEAVY)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    data = json.loads(out.stdout.strip().splitlines()[-1])
    return float(data["s"]), list(data["heavy"])


def _wall_once(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], capture_output=True, text=True,
                   env={**os.environ, "OMP_NUM_THREADS": "1"})
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    times: dict[str, list[float]] = {k: [] for k in (*IMPORTS, *COMMANDS, "python -c pass")}
    heavy: dict[str, list[str]] = {}
    for _ in range(args.runs):  # interleaved, so drift in machine load hits every case alike
        for name, stmt in IMPORTS.items():
            dt, loaded = _import_once(stmt)
            times[name].append(dt)
            heavy[name] = loaded
        times["python -c pass"].append(_wall_once(["-c", "pass"]))
        for name, argv in COMMANDS.items():
            times[name].append(_wall_once(argv))
    med = {k: statistics.median(v) for k, v in times.items()}
    anchor = med["import torch (anchor)"]
    start = med["python -c pass"]
    print(f"medians of {args.runs} fresh interpreters; anchor: import torch = {anchor * 1e3:.0f} ms; "
          f"empty interpreter start = {start * 1e3:.0f} ms\n")
    print(f"{'case':<66} {'median':>9} {'vs torch':>9}  heavy modules loaded")
    for name in IMPORTS:
        print(f"{name:<66} {med[name] * 1e3:7.0f} ms {med[name] / anchor:8.2f}x  "
              f"{', '.join(heavy[name]) or '-'}")
    for name in COMMANDS:
        beyond = med[name] - start
        print(f"{name:<66} {beyond * 1e3:7.0f} ms {beyond / anchor:8.2f}x  (wall minus interpreter start)")
    est = "from forte_torch.estimation import StiffnessEstimator, riemannian_update"
    ratio = med[est] / anchor
    bad = [m for m in heavy[est] if m in ("mujoco", "matplotlib")]
    verdict = "met" if ratio <= 1.3 and not bad else "NOT met"
    print(f"\ntarget: estimator import <= 1.3x import torch with no mujoco/matplotlib: {ratio:.2f}x, "
          f"{'none loaded' if not bad else 'loaded ' + ', '.join(bad)} ({verdict})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
