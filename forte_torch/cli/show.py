"""``forte show SCENE``: render a scene to a PNG (and optionally an MP4).

Examples::

    forte show spring_button --k 800 --out frame.png
    forte show spring_button --k 200 --press 0.02 --out pressed.png
    forte show foam_wall --steps 40 --action 0 0.02 0 --mp4 push.mp4

This is an entry point: it sets ``MUJOCO_GL`` (default ``egl``) before any rendering.
``--press`` servoes the fingertips onto the contact point along the press axis to a depth
(the scene's own joint reports the depth reached).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from forte_torch.exceptions import ConfigError

__all__ = ["HELP", "add_arguments", "main", "run"]

HELP = "render a scene to a PNG (and optionally an MP4)"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scene", help="a registered scene (forte_torch.tasks.available_scenes())")
    ap.add_argument("--k", type=float, help="button stiffness [N/m] (spring scenes)")
    ap.add_argument("--tilt-deg", type=float, help="button tilt [deg] (tilted_spring)")
    ap.add_argument("--k-eff", type=float, help="foam stiffness [N/m] (foam_wall)")
    ap.add_argument("--box-mass", type=float, help="box mass [kg] (box scenes)")
    ap.add_argument("--mu", type=float, help="box-wall friction (box scenes)")
    ap.add_argument("--press", type=float, metavar="DEPTH",
                    help="servo the fingertips onto the contact point to this depth [m] first "
                         "(scenes with one sliding joint, e.g. the spring button)")
    ap.add_argument("--steps", type=int, default=0, help="control steps to run before the frame")
    ap.add_argument("--action", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("DX", "DY", "DZ"),
                    help="constant action (EE target offset [m]) during --steps")
    ap.add_argument("--camera", default="overview", help="camera name (overview, side)")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--out", default="frame.png", help="PNG path of the final frame")
    ap.add_argument("--mp4", help="also write an MP4 with one frame per control step")
    ap.add_argument("--gl", default=None, help="GL backend (egl, osmesa, glfw); default $MUJOCO_GL or egl")


def main(argv: Sequence[str] | None = None) -> int:
    """``forte show`` as a standalone entry point."""
    ap = argparse.ArgumentParser(prog="forte show", description=HELP)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    from forte_torch._safe_io import check_target

    check_target(Path(args.out), "PNG image")  # a link, a FIFO or a folder: refused before any work
    if args.mp4:
        check_target(Path(args.mp4), "MP4 video")
    os.environ["MUJOCO_GL"] = args.gl or os.environ.get("MUJOCO_GL") or "egl"

    import numpy as np

    from forte_torch.sim.plant import Plant
    from forte_torch.sim.render import FrameRenderer, write_mp4, write_png
    from forte_torch.sim.scenes import make_scene

    names = {"k": args.k, "tilt_deg": args.tilt_deg, "k_eff": args.k_eff,
             "box_mass": args.box_mass, "mu": args.mu}
    params = {k: v for k, v in names.items() if v is not None}
    plant = Plant(make_scene(args.scene, **params))
    frames: list[np.ndarray] = []
    with FrameRenderer(plant.model, width=args.width, height=args.height,
                       backend=os.environ["MUJOCO_GL"]) as renderer:
        def grab() -> None:
            if args.mp4:
                frames.append(renderer.render(plant.data, args.camera))

        grab()
        if args.press is not None:
            slides = [k for k in plant.ground_truth().joint_qpos]
            if len(slides) != 1:
                raise ConfigError(f"--press needs a scene with one sliding joint; {args.scene} "
                                  f"has {len(slides)}")
            top = np.asarray(plant.scene.facts.contact_point)
            axis = -np.asarray(plant.scene.facts.press_axis)  # button axis, outwards
            for _ in range(20):
                plant.control_step_to(top + 0.02 * axis)
                grab()
            target = top - args.press * axis
            for _ in range(60):
                plant.control_step_to(target)
                grab()
                depth = -plant.ground_truth().joint_qpos[slides[0]]
                target = target - 0.3 * (args.press - depth) * axis
        for _ in range(args.steps):
            plant.control_step(np.asarray(args.action, dtype=np.float64))
            grab()
        write_png(args.out, renderer.render(plant.data, args.camera))
    gt = plant.ground_truth()
    print(f"wrote {args.out} ({args.width}x{args.height}, {args.scene}, params {params or 'defaults'})")
    if gt.joint_qpos:
        print("scene joints: " + ", ".join(f"{k}={v:+.4f}" for k, v in gt.joint_qpos.items()))
    if args.mp4:
        write_mp4(args.mp4, frames, fps=plant.config.control_hz)
        print(f"wrote {args.mp4} ({len(frames)} frames at {plant.config.control_hz:g} fps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
