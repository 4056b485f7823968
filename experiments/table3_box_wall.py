"""Table III: the paper's RQ3 (the box-and-wall tasks) and the tilted spring, point target
against contact set, scripted plans against cached SmolLM2 plans.

Rows:
  * force-hold: ``foam_wall`` (573 g box, k_eff = 200 N/m foam, band [3, 8] N on the
    wall-normal force);
  * wall-lift 90 g: ``wall_lift`` with ``box_mass=0.09`` (mu = 0.5 box-wall, 1.0 pad), and
    five variants of it (the contact-set arm, scripted): the rollout without the object
    model (``control.object_model=false``), the MuJoCo rollouts (``mppi.rollout=mujoco``,
    whose reduced scene has no box: the object model scores their predicted force), the
    MuJoCo rollouts with the free box (``mppi.rollout=mujoco_body``: the simulated box's
    rise and tilt are scored), and the friction estimated online from a prior half and
    twice the true mu_wall;
  * wall-lift 573 g: the force-budget verdict (both forces), and what a forced run does
    (``check_feasibility: false``);
  * tilted spring: ``tilted_spring`` at 30 degrees, k = 200 N/m.

Arms: ``set`` (``control.contact_set: true``: the plan's contact set, moving with the sensed
pose, its push cone and pushes through K_c) and ``point`` (``false``: the paper's point
target, placed by the pose at the start and fixed there). Planners: ``scripted`` (the
family's template) and ``cache`` (SmolLM2-135M plans replayed from experiments/plans; the
episode seed picks plan ``seed mod n`` of the n cached for the scene, so the row says how
many distinct plans there are; revisions miss the cache and fall to the rule edits).

Columns: success, steps in band (wall-normal force for the box tasks, F_n for the spring),
max wall-normal force, centre-of-mass lift, max tilt, the step of success, the estimated
mu_wall at the end (the friction rows), Sigma_hat along the face normal
against k_eff (where one is declared), the tilted spring's press-column error
||Sigma_hat n - k n|| / k, and the medians over seeds. The paper's numbers are beside ours.

Writes under --out: table3.md, table3.csv (one row per row x arm x planner), table3.json
(every run's summary fields), fig3_box_wall.png (lift, tilt and force against time, one seed
per task and arm) and videos/<task>.mp4 (the contact-set arm, scripted, seed 0; with
--video).

    python experiments/table3_box_wall.py [--seeds 10] [--planners scripted cache] [--video]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C
import numpy as np

from forte_torch.runner import EpisodeSummary

#: (row key, scene, scene params, label)
ROWS: tuple[tuple[str, str, dict[str, Any], str], ...] = (
    ("force_hold", "foam_wall", {}, "force-hold (573 g, foam k_eff 200 N/m, [3, 8] N)"),
    ("lift_90g", "wall_lift", {"box_mass": 0.09}, "wall-lift 90 g (mu 0.5)"),
    ("lift_90g_contact", "wall_lift", {"box_mass": 0.09},
     "wall-lift 90 g, rollout: contact model only (control.object_model=false)"),
    ("lift_90g_mujoco", "wall_lift", {"box_mass": 0.09},
     "wall-lift 90 g, rollout: MuJoCo (no box) + object model on its force"),
    ("lift_90g_mujoco_body", "wall_lift", {"box_mass": 0.09},
     "wall-lift 90 g, rollout: MuJoCo with the free box (mppi.rollout=mujoco_body)"),
    ("lift_90g_est", "wall_lift", {"box_mass": 0.09},
     "wall-lift 90 g, friction estimated from mu_wall 0.25 (2x low)"),
    ("lift_90g_est_hi", "wall_lift", {"box_mass": 0.09},
     "wall-lift 90 g, friction estimated from mu_wall 1.0 (2x high)"),
    ("lift_573g", "wall_lift", {}, "wall-lift 573 g (mu 0.5), forced run"),
    ("tilted_spring", "tilted_spring", {"tilt_deg": 30.0}, "tilted spring 30 deg (k 200 N/m)"),
)
#: The rows that vary the lift's rollout model or friction: what they set, beside the row's
#: scene; they run the contact-set arm with the scripted plan only.
VARIANTS: dict[str, dict[str, Any]] = {
    "lift_90g_contact": {"control": {"object_model": False}},
    "lift_90g_mujoco": {"mppi": {"rollout": "mujoco"}},
    "lift_90g_mujoco_body": {"mppi": {"rollout": "mujoco_body"}},
    "lift_90g_est": {"control": {"friction": "estimated", "friction_prior": [0.25, 1.0]}},
    "lift_90g_est_hi": {"control": {"friction": "estimated", "friction_prior": [1.0, 1.0]}},
}
ARMS = ("set", "point")


def arms_of(row: str, planner: str) -> tuple[str, ...]:
    """The arms a row runs under a planner (the variants: the contact set, scripted)."""
    if row in VARIANTS:
        return ("set",) if planner == "scripted" else ()
    return ARMS
#: The paper's §III-C numbers (RQ3) beside ours.
PAPER: dict[str, str] = {
    "force_hold": "no success; 2 of 200 steps in band",
    "lift_90g": "no success; plateau at 2.6 cm (5.7 cm with a post-contact heuristic); tilt 21 deg (16 deg)",
    "lift_90g_contact": "-", "lift_90g_mujoco": "(the paper's MPPI rolls out in MuJoCo)",
    "lift_90g_mujoco_body": "(the paper's MPPI rolls out in MuJoCo)",
    "lift_90g_est": "(friction declared in the paper)", "lift_90g_est_hi": "(friction declared in the paper)",
    "lift_573g": "infeasible: N >= m g / mu = 11.2 N > 7.5 N budget",
    "tilted_spring": "(not in the paper)",
}
HEADER = [
    "task", "arm", "planner", "success", "steps in band (median)", "max wall F [N] (median)",
    "COM lift [cm] (median / max)", "max tilt [deg] (median)", "success step (median)",
    "mu_wall at the end (range)", "Σ̂_n vs k_eff (median err)", "press-column err (median)", "plans", "paper",
]


def run_name(row: str, arm: str, planner: str, seed: int, forced: bool = False) -> str:
    return f"{row}_{arm}_{planner}{'_forced' if forced else ''}_seed={seed}"


def cached_seeds(scene: str, params: dict[str, Any]) -> list[int]:
    """The SmolLM2 sample seeds cached for the scene's prompt (as an episode sees it)."""
    return sorted({e.seed for e in C.cached_entries(scene, params)})


def build_runs(seeds: int, planners: Sequence[str], *, tiny: bool, video: bool) -> list[dict[str, Any]]:
    runs = []
    for row, scene, params, _ in ROWS:
        plan_seeds = cached_seeds(scene, params) if "cache" in planners else []
        for planner in planners:
            if planner == "cache" and not plan_seeds:
                continue
            for arm in arms_of(row, planner):
                for seed in range(seeds):
                    forced = row == "lift_573g"
                    if planner == "cache":
                        popts = {"name": "cache", "cache_dir": str(C.PLANS_DIR),
                                 "seed": plan_seeds[seed % len(plan_seeds)]}
                    else:
                        popts = C.planner_options(planner)
                    variant = VARIANTS.get(row, {})
                    fields: dict[str, Any] = {
                        "scene": scene, "scene_params": params, "seed": seed, "planner": popts,
                        **variant, "control": {"contact_set": arm == "set", **variant.get("control", {})},
                    }
                    if forced:
                        fields["check_feasibility"] = False
                    if video and seed == 0 and arm == "set" and planner == "scripted":
                        fields.update(video=True, video_every=2)
                    runs.append(C.episode(run_name(row, arm, planner, seed, forced), tiny=tiny, **fields))
    return runs


def column_error(s: EpisodeSummary) -> float | None:
    """||Sigma_hat n - k n|| / k along the scene's press axis (declared k only)."""
    from forte_torch.sim.scenes import scene_facts

    if s.k_true is None or not s.sigma_hat:
        return None
    n = np.asarray(scene_facts(s.scene, **s.scene_params).press_axis)
    sig = np.asarray(s.sigma_hat)
    return float(np.linalg.norm(sig @ n - s.k_true * n) / s.k_true)


def mu_range(runs: list[EpisodeSummary]) -> str:
    """The estimated box-wall friction at the end over the runs (min-max), beside the declared."""
    est = [r.friction["mu_wall_est"] for r in runs if r.friction and "mu_wall_est" in r.friction]
    if not est:
        return "-"
    return f"{min(est):.3f}-{max(est):.3f} (declared {runs[0].friction['mu_wall']:g})"


def _median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def rows_of(summaries: dict[str, EpisodeSummary], seeds: int, planners: Sequence[str]) -> list[list[Any]]:
    out = []
    for row, scene, params, label in ROWS:
        for planner in planners:
            for arm in arms_of(row, planner):
                runs = [summaries.get(run_name(row, arm, planner, s, row == "lift_573g")) for s in range(seeds)]
                runs = [r for r in runs if r is not None]
                if not runs:
                    continue
                box = scene != "tilted_spring"
                lifts = [r.lift_m for r in runs if r.lift_m is not None]
                plans = "-" if planner == "scripted" else str(len(cached_seeds(scene, params)))
                out.append([
                    label, arm, planner, f"{sum(r.success for r in runs)}/{len(runs)}",
                    C.fmt(_median([float(r.steps_in_band) for r in runs]), ".0f"),
                    C.fmt(_median([r.max_wall_force_n for r in runs]) if box else
                          _median([r.max_force_n_true for r in runs])),
                    (f"{C.fmt(100 * statistics.median(lifts), '.1f')} / {C.fmt(100 * max(lifts), '.1f')}"
                     if lifts else "-"),
                    C.fmt(_median([r.max_tilt_deg for r in runs]), ".1f"),
                    C.fmt(_median([float(r.success_step) for r in runs if r.success_step is not None]), ".0f"),
                    mu_range(runs),
                    C.pct(_median([C.press_error(r) for r in runs])) if runs[0].k_true else "-",
                    C.pct(_median([column_error(r) for r in runs])) if not box else "-",
                    plans, PAPER[row],
                ])
    return out


def verdict_line(summaries: dict[str, EpisodeSummary], seeds: int) -> str:
    """The 573 g verdict with both forces, from its forced runs' summaries."""
    runs = [summaries.get(run_name("lift_573g", "set", "scripted", s, True)) for s in range(seeds)]
    runs = [r for r in runs if r is not None]
    if not runs:
        return ""
    r = runs[0]
    lifted = sum((x.lift_m or 0.0) >= 0.01 for x in runs)
    return (f"wall-lift 573 g, mu 0.5: required {C.fmt(r.required_force_n)} N, available "
            f"{C.fmt(r.available_force_n)} N ({r.feasibility}); forced runs that raised the centre of "
            f"mass by >= 1 cm: {lifted}/{len(runs)} (largest lift {C.fmt(100 * max(x.lift_m or 0 for x in runs), '.1f')} cm)")


def plot_time_series(path: Path, summaries: dict[str, EpisodeSummary]) -> Path | None:
    """Lift, tilt and force against time: one column per task, the two arms overlaid."""
    try:
        plt = C.pyplot()
    except ImportError:
        return None
    tasks = [r for r in ROWS if r[0] != "lift_573g" and r[0] not in VARIANTS]
    fig, axes = plt.subplots(3, len(tasks), figsize=(4.2 * len(tasks), 8), squeeze=False)
    for j, (row, scene, _, label) in enumerate(tasks):
        for arm, color in (("set", "tab:blue"), ("point", "tab:red")):
            s = summaries.get(run_name(row, arm, "scripted", 0))
            if s is None or s.run_dir is None:
                continue
            steps = [r for r in C.steps_of(s) if "gt" in r]
            t = [r["time"] for r in steps]
            task = [r["gt"].get("task", {}) for r in steps]
            if scene != "tilted_spring":
                axes[0][j].plot(t, [100 * x.get("lift_m", 0.0) for x in task], color=color, label=arm)
                axes[1][j].plot(t, [x.get("tilt_deg", 0.0) for x in task], color=color)
                axes[2][j].plot(t, [x.get("wall_force_n", 0.0) for x in task], color=color)
            else:
                axes[2][j].plot(t, [r["gt"]["f_n"] for r in steps], color=color, label=arm)
        if s is not None and s.band is not None:
            axes[2][j].axhspan(*s.band, color="0.85")
        axes[0][j].set_title(label, fontsize=9)
        axes[0][j].set_ylabel("COM lift [cm]")
        axes[1][j].set_ylabel("tilt [deg]")
        axes[2][j].set_ylabel("wall-normal / press force [N]")
        axes[2][j].set_xlabel("time [s]")
        axes[0][j].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "table3_box_wall")
    p.add_argument("--seeds", type=int, default=10, help="seeds per row x arm x planner (default 10)")
    p.add_argument("--planners", nargs="+", choices=("scripted", "cache"), default=["scripted", "cache"])
    p.add_argument("--video", action="store_true", help="one MP4 per task (contact-set arm, scripted, seed 0)")
    args = p.parse_args(argv)
    C.resolve_out(args, "table3_box_wall")
    if args.video:
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")
    seeds = 1 if args.tiny else args.seeds
    runs = build_runs(seeds, args.planners, tiny=args.tiny, video=args.video)
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    rows = rows_of(summaries, seeds, args.planners)
    verdict = verdict_line(summaries, seeds)
    C.write_csv(args.out / "table3.csv", HEADER, rows)
    md = ["# Table III: box-and-wall tasks and the tilted spring", "",
          C.markdown_table(HEADER, rows), "", verdict, ""]
    (args.out / "table3.md").write_text("\n".join(md), encoding="utf-8")
    C.write_json(args.out / "table3.json", {n: s.deterministic() for n, s in sorted(summaries.items())})
    fig = plot_time_series(args.out / "fig3_box_wall.png", summaries)
    if args.video:
        for row, *_ in ROWS:
            if row in VARIANTS:
                continue
            s = summaries.get(run_name(row, "set", "scripted", 0, row == "lift_573g"))
            if s is not None and s.run_dir is not None and (Path(s.run_dir) / "episode.mp4").is_file():
                (args.out / "videos").mkdir(parents=True, exist_ok=True)
                shutil.copy(Path(s.run_dir) / "episode.mp4", args.out / "videos" / f"{row}.mp4")
    print("\n".join(md))
    print(f"wrote {args.out / 'table3.md'}, table3.csv, table3.json"
          + (f", {fig.name}" if fig else "") + (", videos/" if args.video else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
