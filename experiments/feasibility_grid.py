"""The wall-lift force-budget check against the physics: its verdict over a grid of box
mass x box-wall friction, beside forced runs (the check off, the episode run anyway).

Each cell: the verdict of ``WallLiftFamily.feasibility`` for the scripted plan, from the
object model (:mod:`forte_torch.control.object_model`): the least normal force at which the
hand's friction (``mu_hand = 1``) carries the wall's resistance, N >= m g / (mu_hand -
mu_wall), raised where the box would tip about the wall's upper edge at the plan's contact
height (the template's v = -0.6: N >= m g / (1 - 2 mu_wall - v), and no force where
1 - 2 mu_wall <= v), with the upward push m g + mu_wall N, against the robot's capacity
along that push at the contact pose; and one forced closed-loop run (scripted plan,
contact set, seed 0, ``check_feasibility: false``). A forced run "lifts" when the box's
centre of mass rises at least ``--lift-m`` (default 1 cm) with the box on the wall; the
table also says whether it reached the scene's 10 cm target (success). The check agrees
with the physics in a cell when feasible == lifts.

Writes under --out: feasibility_grid.md, feasibility_grid.csv.

    python experiments/feasibility_grid.py [--masses 0.05 0.09 0.2 0.35 0.573] [--mus 0.2 0.5 0.8]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

HEADER = ["box mass [kg]", "mu (box-wall)", "required [N]", "available [N]", "verdict",
          "forced run: max lift [cm]", "max tilt [deg]", "lifts", "10 cm (success)", "agrees"]


def run_name(mass: float, mu: float) -> str:
    return f"m={mass:g}_mu={mu:g}"


def main(argv: Sequence[str] | None = None) -> int:
    from forte_torch.tasks import family_of_scene, planner_facts

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "feasibility_grid")
    p.add_argument("--masses", type=float, nargs="+", default=[0.05, 0.09, 0.2, 0.35, 0.573])
    p.add_argument("--mus", type=float, nargs="+", default=[0.2, 0.5, 0.8])
    p.add_argument("--lift-m", type=float, default=0.01, help="least COM rise that counts as a lift [m]")
    args = p.parse_args(argv)
    C.resolve_out(args, "feasibility_grid")
    masses, mus = (args.masses[:2], args.mus[:1]) if args.tiny else (args.masses, args.mus)
    family = family_of_scene("wall_lift")
    cells, runs = [], []
    for mass in masses:
        for mu in mus:
            facts = planner_facts("wall_lift", {"box_mass": mass, "mu": mu})
            feas = family.feasibility(facts, None)
            cells.append((mass, mu, feas))
            runs.append(C.episode(run_name(mass, mu), tiny=args.tiny, scene="wall_lift",
                                  scene_params={"box_mass": mass, "mu": mu}, seed=0,
                                  planner={"name": "scripted"}, check_feasibility=False))
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    rows, agree, confirmed, infeasible = [], 0, 0, 0
    for mass, mu, feas in cells:
        s = summaries[run_name(mass, mu)]
        lift = s.lift_m or 0.0
        on_wall = s.final_wall_gap_m is None or s.final_wall_gap_m <= 0.005
        lifts = lift >= args.lift_m and on_wall
        ok = lifts == feas.feasible
        agree += ok
        infeasible += not feas.feasible
        confirmed += (not feas.feasible) and not lifts
        rows.append([f"{mass:g}", f"{mu:g}", C.fmt(feas.required_N), C.fmt(feas.budget_N),
                     "feasible" if feas.feasible else "infeasible", C.fmt(100 * lift, ".1f"),
                     C.fmt(s.max_tilt_deg, ".1f"), C.fmt(lifts), C.fmt(s.success), C.fmt(ok)])
    C.write_csv(args.out / "feasibility_grid.csv", HEADER, rows)
    md = ["# Wall-lift feasibility check against forced runs", "", C.markdown_table(HEADER, rows), "",
          f"agreement: {agree}/{len(cells)} cells (a lift is a centre-of-mass rise >= "
          f"{100 * args.lift_m:g} cm with the box on the wall); infeasible verdicts confirmed by "
          f"the forced run: {confirmed}/{infeasible}", ""]
    (args.out / "feasibility_grid.md").write_text("\n".join(md), encoding="utf-8")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
