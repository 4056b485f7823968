"""Force-loop ablation (issue 21): what each change of the force loop contributes, with it
switched off and everything else as the default.

Variants (each one switch of the episode config):
- ``default``: the loop as it ships;
- ``no pushes in contact``: ``control.push_in_contact=false`` (only contact sets plan pushes);
- ``per-axis clip``: ``control.push_fit=clip`` (a saturated push leans);
- ``no tangent hold``: ``control.tangent_gain=0``;
- ``no tangent ramp``: ``control.tangent_ramp_steps=0`` (the full hold from the first step);
- ``constant estimator gain``: ``estimator.gain_decay=0``;
- ``no face gate``: ``control.face_gate=false``;
- ``sliding face``: ``control.face_stick=0`` (the rollout's contact-set face is frictionless);
- ``fixed exploration noise``: ``control.noise_band_share=0``;
- ``1 mm contact gate``: ``control.contact_depth_m=0.001`` (the authors' gate);
- ``cone step by step``: ``control.push_cone=step``;
- ``before issue 21``: all of the above off together.

Grids: the spring button at k in {25, 100, 400, 800, 1600} x seeds 0-4, N = 128, each
run holding 100 steps after success; the tilted spring (30 degrees, k = 200 and the issue's
k = 400) and the foam wall (k_eff 400, and 1e5: rigid contact) at seeds 0-4. The cap's own contact softness (tasks/spring.py) is part of the
scene in every variant.

Writes ``ablation.md`` / ``.csv`` (per variant and scene: success, Sigma_hat within 10 % at
success, max F_n / F_max, hold >= 90 % in band).

Usage: python experiments/force_loop_ablation.py [--tiny] [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import add_common_args, resolve_out
from robustness_sweep import _err_at_success, _f_max, _write

from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

OFF: dict[str, dict[str, Any]] = {
    "no pushes in contact": {"control": {"push_in_contact": False}},
    "per-axis clip": {"control": {"push_fit": "clip"}},
    "no tangent hold": {"control": {"tangent_gain": 0.0}},
    "no tangent ramp": {"control": {"tangent_ramp_steps": 0}},
    "hold toward the goal line": {"control": {"tangent_target": "goal"}},
    "constant estimator gain": {"estimator": {"gain_decay": 0.0}},
    "no face gate": {"control": {"face_gate": False}},
    "sliding face": {"control": {"face_stick": 0.0}},
    "fixed exploration noise": {"control": {"noise_band_share": 0.0}},
    "1 mm contact gate": {"control": {"contact_depth_m": 1e-3}},
    "cone step by step": {"control": {"push_cone": "step"}},
}
BEFORE = {"control": {"push_in_contact": False, "push_fit": "clip", "tangent_gain": 0.0, "face_gate": False,
                      "face_stick": 0.0, "noise_band_share": 0.0, "contact_depth_m": 1e-3, "push_cone": "step"},
          "estimator": {"gain_decay": 0.0}}
VARIANTS: dict[str, dict[str, Any]] = {"default": {}, **OFF, "before issue 21": BEFORE}
KS = (25.0, 100.0, 400.0, 800.0, 1600.0)
SEEDS = (0, 1, 2, 3, 4)


def _grids(tiny: bool) -> dict[str, tuple[dict[str, Any], dict[str, list[Any]]]]:
    base: dict[str, Any] = {"threads": 1, "plots": False}
    seeds = list(SEEDS if not tiny else (0,))
    spring = ({**base, "scene": "spring_button", "steps": 300 if not tiny else 60,
               "hold_after_success": 100 if not tiny else 10},
              {"scene_params.k": list(KS if not tiny else (200.0,)), "seed": seeds})
    tilted = ({**base, "scene": "tilted_spring", "steps": 200 if not tiny else 40},
              {"scene_params.tilt_deg": [30.0], "scene_params.k": [200.0, 400.0] if not tiny else [200.0],
               "seed": seeds})
    foam = ({**base, "scene": "foam_wall", "steps": 200 if not tiny else 40},
            {"scene_params.k_eff": [400.0], "seed": seeds})
    rigid = ({**base, "scene": "foam_wall", "steps": 200 if not tiny else 40},
             {"scene_params.k_eff": [1e5], "seed": seeds})
    return {"spring": spring, "tilted 30°": tilted, "foam 400": foam, "rigid wall": rigid}


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_common_args(ap, "force_loop_ablation")
    args = ap.parse_args()
    out: Path = resolve_out(args, "force_loop_ablation")
    out.mkdir(parents=True, exist_ok=True)
    cfgs, where = [], {}
    def slug(name: str) -> str:
        return name.replace(" ", "_").replace("°", "deg")

    for vname, switch in VARIANTS.items():
        for gname, (base, grid) in _grids(args.tiny).items():
            sweep = SweepConfig(out_dir=str(out / slug(vname) / slug(gname)), base=_merge(base, switch), grid=grid)
            for c in expand_sweep(sweep):
                c = c.model_copy(update={"name": f"{slug(vname)}_{c.run_name}"})
                cfgs.append(c)
                where[c.out_dir] = (vname, gname)
    t0 = time.perf_counter()
    res = run_sweep(cfgs, workers=args.workers, progress=sys.stderr.isatty())
    print(f"[ablation] {len(res.ran)} run, {len(res.skipped)} resumed in {time.perf_counter() - t0:.0f} s")
    groups: dict[tuple[str, str], list[Any]] = defaultdict(list)
    for s in res.summaries:
        if s.run_dir in where:
            groups[where[s.run_dir]].append(s)
    rows = []
    for vname in VARIANTS:
        for gname in _grids(args.tiny):
            runs = groups.get((vname, gname), [])
            if not runs:
                continue
            ok = [r for r in runs if r.success]
            errs = _err_at_success(runs)
            holds = [r.hold_in_band_ratio for r in ok if r.hold_in_band_ratio is not None]
            rows.append({
                "variant": vname, "scene": gname, "runs": len(runs),
                "success": f"{len(ok)}/{len(runs)}",
                "|Σ̂ err| <= 10 % at success": f"{sum(e <= 0.10 for e in errs)}/{len(ok)}",
                "max |Σ̂ err| at success": f"{100 * max(errs):.1f}%" if errs else "-",
                "max F_n / F_max": round(max(r.max_force_n / _f_max(r) for r in runs), 2),
                "holds >= 90 %": f"{sum(h >= 0.9 for h in holds)}/{len(holds)}" if holds else "-",
            })
    _write(rows, out / "ablation")
    return 0


if __name__ == "__main__":
    sys.exit(main())
