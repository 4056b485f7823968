"""Time one 20 Hz control step of the plant: 25 physics substeps + the OSC inner loop + sensing.

Prints medians (after warm-up) in microseconds per control step, on one thread, with ratios
against anchors measured side by side in the same run:

* ``physics only``: 25 bare ``mj_step`` calls with a constant torque (the floor set by MuJoCo);
* ``torch OSC``: the same control step with the torch reference OSC in the inner loop.

Usage: python experiments/benchmarks/bench_plant.py [--repeats 300] [--scene spring_button]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch

from forte_torch.sim.plant import Plant, PlantConfig
from forte_torch.sim.scenes import make_scene

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=300)
    ap.add_argument("--torch-repeats", type=int, default=20)
    ap.add_argument("--scene", default="spring_button")
    args = ap.parse_args()
    torch.set_num_threads(1)

    scene = make_scene(args.scene, k=800) if "spring" in args.scene else make_scene(args.scene)
    plant = Plant(scene)
    n_sub = plant.config.substeps

    # anchor: bare physics, constant gravity-compensating torque
    m, d = plant.model, plant.data
    tau0 = plant.gravity().numpy()

    def physics_only() -> None:
        d.ctrl[:] = tau0
        for _ in range(n_sub):
            mujoco.mj_step(m, d)

    plant.reset()
    t_phys = 1e6 * median_seconds(physics_only, args.repeats, 20)

    # free-space control steps: small back-and-forth moves
    plant.reset()
    sign = [1.0]

    def free_step() -> None:
        sign[0] = -sign[0]
        plant.control_step(np.array([0.01 * sign[0], 0.0, 0.0]))

    before = plant.physics_steps
    t_free = 1e6 * median_seconds(free_step, args.repeats, 20)
    steps_per_control = (plant.physics_steps - before) / (args.repeats + 20)

    # in contact: holding the k=800 button pressed (spring scenes)
    t_contact = None
    if plant.scene.facts.task_family == "spring":
        plant.reset()
        top = np.asarray(plant.scene.facts.contact_point)
        for _ in range(20):
            plant.control_step_to(top + np.array([0.0, 0.0, 0.02]))
        target = top - np.array([0.0, 0.0, 0.035])
        for _ in range(20):
            plant.control_step_to(target)
        t_contact = 1e6 * median_seconds(lambda: plant.control_step_to(target), args.repeats, 10)
        contact_force = float(plant.observe().force[2])

    # anchor: torch reference OSC backend
    tplant = Plant(scene, PlantConfig(backend="torch"))
    t_torch = 1e6 * median_seconds(lambda: tplant.control_step(np.zeros(3)), args.torch_repeats, 3)

    print(f"scene {args.scene}, {n_sub} substeps of {plant.config.timestep * 1e3:g} ms per "
          f"{plant.config.control_hz:g} Hz control step, torch threads = {torch.get_num_threads()}")
    print(f"mj_step calls per control step: {steps_per_control:.0f}")
    print(f"{'case':<44}{'median us/step':>16}{'x physics':>12}")
    rows = [("physics only (25 x mj_step, anchor)", t_phys),
            ("control step, free space (numpy OSC)", t_free)]
    if t_contact is not None:
        rows.append((f"control step, pressing ({contact_force:+.1f} N)", t_contact))
    rows.append(("control step, torch reference OSC (anchor)", t_torch))
    for name, t in rows:
        print(f"{name:<44}{t:>16.0f}{t / t_phys:>12.2f}")
    print(f"numpy inner loop vs torch reference: {t_torch / t_free:.1f}x faster")
    print(f"goal <= 2000 us per control step: {'met' if t_free <= 2000 else 'NOT met'} "
          f"(free space {t_free:.0f} us)")


if __name__ == "__main__":
    main()
