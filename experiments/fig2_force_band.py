"""Fig. 2: the sensed normal force F_n(t) against the target band, one panel per k.

spring_button, k ∈ {50, 200, 800} N/m, scripted planner, riemannian estimator, validator
on, Σ̂ kept across revisions (the Table I runs). Each panel shades the task band
[0.7 F*, 1.3 F*] (F* = k d*, d* = 2 cm), draws the sensed F_n (from joint torques, what the
controller sees) and the ground-truth hand-button normal force (logged only, thin), and
marks first contact, entry into the press phase and success.

    python experiments/fig2_force_band.py [--out results/fig2_force_band]

Writes fig2_force_band.png and fig2.csv (per k: band, steps, in-band steps, max F_n).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C

from forte_torch.runner import EpisodeSummary

Run = tuple[EpisodeSummary, list[dict[str, Any]]]


def plot_force_band(path: Path, runs: Mapping[float, Run]) -> Path:
    """Draw Fig. 2 from ``{k: (summary, step records)}``: one panel per k."""
    plt = C.pyplot()
    ks = sorted(runs)
    fig, axes = plt.subplots(1, len(ks), figsize=(4.2 * len(ks), 3.3), squeeze=False)
    for j, k in enumerate(ks):
        ax = axes[0][j]
        s, steps = runs[k]
        t = [r["step"] for r in steps]
        if s.band is not None:
            ax.axhspan(s.band[0], s.band[1], color="tab:green", alpha=0.2,
                       label=f"band [{s.band[0]:.2f}, {s.band[1]:.2f}] N")
        if s.target_force is not None:
            ax.axhline(s.target_force, color="tab:green", lw=0.8, ls="--", label=f"F* = {s.target_force:g} N")
        ax.plot(t, [r["f_n"] for r in steps], color="tab:red", label=r"$F_n$ sensed")
        ax.plot(t, [r["gt"]["f_n"] for r in steps], color="k", lw=0.6, alpha=0.6,
                label=r"$F_n$ ground truth")
        if s.first_contact_step is not None:
            ax.axvline(s.first_contact_step, color="tab:gray", lw=0.8, ls=":", label="first contact")
        if s.success_step is not None:
            ax.axvline(s.success_step, color="tab:green", lw=1.2, ls="-.", label="success")
        ax.set_title(f"k = {k:g} N/m: {s.status}, {s.steps_in_band}/{s.steps} in band", fontsize=9)
        ax.set_xlabel("control step (20 Hz)")
        if j == 0:
            ax.set_ylabel("normal force [N]")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("Fig. 2: normal force against the target band (spring_button)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def band_rows(runs: Mapping[float, Run]) -> tuple[list[str], list[list[Any]]]:
    header = ["k", "band [N]", "status", "steps", "steps in band", "in-band ratio",
              "max F_n sensed", "max F_n true", "press step", "success step"]
    rows = []
    for k in sorted(runs):
        s, _ = runs[k]
        band = "-" if s.band is None else f"[{s.band[0]:.2f}, {s.band[1]:.2f}]"
        rows.append([f"{k:g}", band, s.status, s.steps, s.steps_in_band, C.fmt(s.in_band_ratio),
                     C.fmt(s.max_force_n), C.fmt(s.max_force_n_true),
                     C.fmt(s.press_step, "d"), C.fmt(s.success_step, "d")])
    return header, rows


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    C.add_common_args(p, "fig2_force_band")
    p.add_argument("--planner", choices=("scripted", "smollm2", "cache"), default="scripted")
    p.add_argument("--ks", type=float, nargs="+", default=list(C.KS))
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    C.resolve_out(args, "fig2_force_band")
    t0 = time.perf_counter()
    ks = [200.0] if args.tiny else args.ks
    runs = [C.episode(f"{C.k_label(k)}_seed={args.seed}", tiny=args.tiny, scene="spring_button",
                      scene_params={"k": k}, planner=C.planner_options(args.planner, seed=args.seed),
                      seed=args.seed)
            for k in ks]
    summaries = C.run_episodes(runs, args.out / "runs", workers=args.workers, fresh=args.fresh)
    data = {k: (summaries[r["name"]], C.steps_of(summaries[r["name"]])) for k, r in zip(ks, runs, strict=True)}
    png = plot_force_band(args.out / "fig2_force_band.png", data)
    header, rows = band_rows(data)
    C.write_csv(args.out / "fig2.csv", header, rows)
    print(C.markdown_table(header, rows))
    print(f"wrote {png} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
