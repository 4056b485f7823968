"""Region sweep: points drawn from each family's declared region, each run once.

A family declares the scene parameters it claims to serve (``SceneSpec.region``:
``forte_torch.sim.scenes.scene_region(scene)``). For each scene this draws P points from its
region with ``--draw-seed`` (log-uniform in stiffness, uniform elsewhere; each value rounded
to 4 significant digits), runs each once with the default episode config and ``--planner``
(scripted by default; ``cache`` replays the shipped SmolLM2 plans), on the runner's
resumable sweep (``--workers``, ``--engine local|ray``), and judges every point:

* refused before motion: the scene refused the point when its config was checked
  (``SceneRefusal``: the force it needs and the force the limit allows, and which limit), or
  the run ended ``infeasible`` at step 0 (the family's force-budget check of the plan);
* served: success, or a failure of the controller; a served point that fails is listed with
  its cause (the status, the best in-band streak, the lift and tilt).

Per scene it writes (``--out``, default ``results/region_sweep/draw=S``): ``points.json``
(every point: its parameters, verdict and numbers), and one Markdown table per scene with
the served and refused counts, success among the served, false "feasible" (served, then
failed), refusals with both forces, max F_n / F_max, the Σ̂ error along the press axis at
success, the tilted spring's press-column error, the lift's rise and tilt, and the share of
the hold after success in band (the spring scenes hold 100 steps). ``region.md`` joins them.

    python experiments/region_sweep.py --points 60 --draw-seed 1 [--workers 2]
    python experiments/region_sweep.py --tiny          # smoke run (2 points a scene, short)
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

from forte_torch.exceptions import ConfigError, SceneRefusal
from forte_torch.runner import EpisodeConfig, EpisodeSummary
from forte_torch.runner.config import set_path
from forte_torch.runner.inputs import parse_json_or_text
from forte_torch.runner.sweep import run_sweep
from forte_torch.sim.scenes import scene_facts, scene_region

SCENES = ("spring_button", "tilted_spring", "foam_wall", "wall_lift")
#: Steps held after success on the spring scenes (the hold the targets judge), and the budget.
HOLD_STEPS = 100
SPRING_STEPS = 300
#: Targets of the zero-shot issue, for the tables' verdict column.
SIGMA_TOL = {"spring_button": 0.10, "tilted_spring": 0.10, "foam_wall": 0.15}
COLUMN_TOL = 0.15
FORCE_RATIO_MAX = 1.5
HOLD_MIN = 0.90


def draw_points(scene: str, n: int, draw_seed: int) -> list[dict[str, Any]]:
    """``n`` points of ``scene``'s region, the same for the same seed on any machine."""
    region = scene_region(scene)
    if region is None:
        raise ConfigError(f"scene {scene!r} declares no region")
    rng = random.Random(f"region:{draw_seed}:{scene}")
    return [region.draw(rng) for _ in range(n)]


def _config(scene: str, i: int, params: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    spring = scene in ("spring_button", "tilted_spring")
    fields: dict[str, Any] = {"scene": scene, "scene_params": params, "seed": args.seed,
                              "planner": C.planner_options(args.planner), "plots": False}
    if spring:
        fields.update(steps=SPRING_STEPS if not args.tiny else 60,
                      hold_after_success=HOLD_STEPS if not args.tiny else 10)
    data = C.episode(f"{scene}_p{i:02d}", tiny=args.tiny, **fields)
    for key, raw in args.set:  # an ablation: the same points with one setting changed
        set_path(data, key, parse_json_or_text(raw, what=f"--set {key}"), what="--set")
    return data


def _kv(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set wants path=value, got {text!r}")
    key, raw = text.split("=", 1)
    return key, raw


#: Refusals by a limit of the arm or the object (the rest are limits of our controller or
#: schema: the OSC's action box, the plan schema's force bound).
PHYSICAL_LIMITS = ("the foam's travel", "the arm's joint torques", "the simulation's stability")


def _refusal(exc: SceneRefusal) -> dict[str, Any]:
    return {"verdict": "refused", "when": "config", "reason": str(exc),
            "required_n": exc.required_n, "available_n": exc.available_n, "limit": exc.limit}


def _infeasible_limit(s: EpisodeSummary) -> str:
    """Which limit the family's force-budget check met on a point refused at step 0."""
    from forte_torch.tasks import family_of_scene, planner_facts

    feas = family_of_scene(s.scene).feasibility(planner_facts(s.scene, s.scene_params), None)
    osc, torque = feas.details.get("osc_n"), feas.details.get("torque_n")
    if osc is None or torque is None:
        return "the force budget"
    return ("the arm's joint torques at the contact pose" if torque <= osc
            else "the OSC's action box (plant.osc.max_offset)")


def column_error(s: EpisodeSummary) -> float | None:
    """||Σ̂ n - k n|| / k along the scene's press axis (declared k only)."""
    if s.k_true is None or not s.sigma_hat:
        return None
    n = np.asarray(scene_facts(s.scene, **s.scene_params).press_axis)
    return float(np.linalg.norm(np.asarray(s.sigma_hat) @ n - s.k_true * n) / s.k_true)


def _cause(s: EpisodeSummary) -> str:
    """Why a served point failed, in a few words."""
    if s.status in ("plan_error", "plant_error", "error"):
        return f"{s.status}: {(s.error or '')[:120]}"
    bits = [f"{s.status} at step {s.steps}", f"best streak {s.max_consecutive_in_band}",
            f"max F_n {s.max_force_n:.1f} N"]
    if s.lift_m is not None:
        bits += [f"lift {100 * s.lift_m:.1f} cm", f"max tilt {s.max_tilt_deg:.1f} deg"]
    return ", ".join(bits)


def judge(scene: str, s: EpisodeSummary) -> dict[str, Any]:
    """One run's verdict and the numbers the tables read."""
    band = s.band
    row: dict[str, Any] = {"status": s.status, "steps": s.steps, "success": s.success,
                           "max_force_n": s.max_force_n,
                           "f_max": band[1] if band is not None else None,
                           "sigma_err": s.sigma_press_rel_error_at_success,
                           "column_err": column_error(s) if s.success else None,
                           "lift_m": s.lift_m, "max_tilt_deg": s.max_tilt_deg,
                           "hold": s.hold_in_band_ratio if s.hold_steps else None,
                           "required_n": s.required_force_n, "available_n": s.available_force_n,
                           "feasibility": s.feasibility}
    if s.status == "infeasible" and s.steps == 0:
        row.update(verdict="refused", when="before motion", reason=s.error or s.feasibility,
                   limit=_infeasible_limit(s))
    elif s.success:
        row["verdict"] = "success"
    else:
        row.update(verdict="failed", cause=_cause(s))
    return row


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:+.1f} %"


def _num(x: Any, spec: str = ".2f") -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    return "inf" if x == math.inf else format(x, spec)


def scene_table(scene: str, points: list[dict[str, Any]]) -> str:
    """The Markdown summary of one scene's points."""
    served = [p for p in points if p["verdict"] != "refused"]
    ok = [p for p in served if p["verdict"] == "success"]
    refused = [p for p in points if p["verdict"] == "refused"]
    ratios = [p["max_force_n"] / p["f_max"] for p in served if p.get("f_max")]
    sig = [abs(p["sigma_err"]) for p in ok if p.get("sigma_err") is not None]
    tol = SIGMA_TOL.get(scene)
    lines = [f"### {scene}", "",
             f"region: {scene_region(scene)}", "",
             "| points | served | refused before motion | success / served | false feasible | "
             "max F_n / F_max (max) | runs over 1.5 F_max | |Σ̂ err| at success (median / max) | "
             "within tolerance |",
             "|---|---|---|---|---|---|---|---|---|",
             f"| {len(points)} | {len(served)} | {len(refused)} | {len(ok)}/{len(served)}"
             + (f" ({100 * len(ok) / len(served):.0f} %)" if served else "")
             + f" | {len(served) - len(ok)} | {_num(max(ratios) if ratios else None)} | "
             f"{sum(r > FORCE_RATIO_MAX for r in ratios)} | "
             + (f"{_pct(statistics.median(sig))} / {_pct(max(sig))}" if sig else "-") + " | "
             + (f"{sum(x <= tol for x in sig)}/{len(sig)} (±{100 * tol:.0f} %)" if sig and tol else "-")
             + " |", ""]
    cols = [p["column_err"] for p in ok if p.get("column_err") is not None]
    if scene == "tilted_spring" and cols:
        lines += [f"press-column error at success: median {100 * statistics.median(cols):.1f} %, "
                  f"max {100 * max(cols):.1f} %, within {100 * COLUMN_TOL:.0f} %: "
                  f"{sum(c <= COLUMN_TOL for c in cols)}/{len(cols)}", ""]
    holds = [p["hold"] for p in ok if p.get("hold") is not None]
    if holds:
        lines += [f"hold after success in band: median {100 * statistics.median(holds):.0f} %, "
                  f"min {100 * min(holds):.0f} %, runs >= {100 * HOLD_MIN:.0f} %: "
                  f"{sum(h >= HOLD_MIN for h in holds)}/{len(holds)}", ""]
    if scene == "wall_lift" and ok:
        lifts = [p["lift_m"] for p in ok]
        tilts = [p["max_tilt_deg"] for p in ok]
        lines += [f"successful lifts: rise {100 * min(lifts):.1f}-{100 * max(lifts):.1f} cm, max tilt "
                  f"{min(tilts):.1f}-{max(tilts):.1f} deg (over 10 deg: {sum(t > 10 for t in tilts)})", ""]
    if refused:
        own = [p for p in refused if not str(p.get("limit") or "").startswith(PHYSICAL_LIMITS)]
        lines += [f"Refused before motion ({len(refused) - len(own)} by a limit of the arm or the "
                  f"object, {len(own)} by a limit of our own):", ""]
        lines += [f"- p{p['index']:02d} {_params(p['params'])}: needs {_num(p.get('required_n'))} N, "
                  f"available {_num(p.get('available_n'))} N; limit: {p.get('limit') or '?'} "
                  f"({p['when']})" for p in refused]
        lines.append("")
    failed = [p for p in served if p["verdict"] == "failed"]
    if failed:
        lines += ["Served and failed:", ""]
        lines += [f"- p{p['index']:02d} {_params(p['params'])}: {p['cause']}" for p in failed]
        lines.append("")
    return "\n".join(lines)


def _params(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={_short(v)}" for k, v in params.items())


def _short(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_short(x) for x in v) + ")"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=60, help="points per scene (default 60)")
    ap.add_argument("--draw-seed", type=int, default=1, help="which points are drawn")
    ap.add_argument("--seed", type=int, default=0, help="the episodes' seed (default 0)")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    ap.add_argument("--planner", default="scripted", choices=("scripted", "cache"))
    ap.add_argument("--engine", default="local", choices=("local", "ray"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--tiny", action="store_true", help="smoke run: 2 points a scene, short episodes")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--set", type=_kv, action="append", default=[], metavar="PATH=VALUE",
                    help="override an episode field on every point, as `forte run --set` (an "
                         "ablation; give it its own --out)")
    ap.add_argument("--only", type=int, nargs="+", default=None, metavar="INDEX",
                    help="run only these point indices (the others are drawn but not run)")
    args = ap.parse_args(argv)
    if args.tiny:
        args.points = min(args.points, 2)
    suffix = ("" if args.planner == "scripted" else f"_{args.planner}") + ("_tiny" if args.tiny else "")
    out = args.out or Path("results") / f"region_sweep{suffix}" / f"draw={args.draw_seed}"
    out.mkdir(parents=True, exist_ok=True)

    points: dict[str, list[dict[str, Any]]] = {}
    configs: list[EpisodeConfig] = []
    by_dir: dict[str, tuple[str, int]] = {}
    for scene in args.scenes:
        points[scene] = []
        for i, params in enumerate(draw_points(scene, args.points, args.draw_seed)):
            if args.only is not None and i not in args.only:
                continue
            entry: dict[str, Any] = {"index": i, "params": params}
            data = _config(scene, i, params, args)
            data["out_dir"] = str(out / scene / data["name"])
            try:
                cfg = EpisodeConfig.model_validate(data)
            except SceneRefusal as exc:
                entry.update(_refusal(exc))
            else:
                configs.append(cfg)
                by_dir[str(cfg.out_dir)] = (scene, i)
            points[scene].append(entry)
    t0 = time.perf_counter()
    res = run_sweep(configs, workers=args.workers, engine=args.engine, progress=sys.stderr.isatty(),
                    results_dir=out)
    print(f"[region] {len(res.ran)} run, {len(res.skipped)} resumed in {time.perf_counter() - t0:.0f} s; "
          f"{sum(len(v) for v in points.values()) - len(configs)} refused when checked")
    for s in res.summaries:
        scene, i = by_dir[str(s.run_dir)] if str(s.run_dir) in by_dir else by_dir[str(Path(s.run_dir))]
        next(p for p in points[scene] if p["index"] == i).update(judge(scene, s))
    tables = [f"# Region sweep, draw seed {args.draw_seed}, episode seed {args.seed}, planner "
              f"{args.planner}, {args.points} points a scene", ""]
    for scene in args.scenes:
        text = scene_table(scene, points[scene])
        C.write_text(out / f"{scene}.md", text + "\n")
        tables.append(text)
        print(text)
    C.write_text(out / "region.md", "\n".join(tables) + "\n")
    C.write_json(out / "points.json", points)
    return 0


if __name__ == "__main__":
    sys.exit(main())
