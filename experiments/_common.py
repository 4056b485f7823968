"""Shared helpers for the closed-loop experiment scripts (Table I/II, Fig. 1/2, loop ablation).

Thin on purpose: every episode goes through the runner's public API
(:class:`forte_torch.runner.EpisodeConfig`, :func:`forte_torch.runner.sweep.run_sweep`,
:func:`forte_torch.runner.read_step_records`). What lives here is bookkeeping: the paper's numbers,
the tiny smoke-test budget, resumable run folders, and CSV / Markdown / JSON writers.

Resuming: a run folder that already holds ``summary.json`` is skipped by the runner's sweep
(Ctrl-C and the same command again resumes). A folder whose ``config.json`` differs from
the config asked for now (another budget, planner or seed) is rerun, so a ``--tiny`` smoke
run never passes for a full one.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from forte_torch.runner import EpisodeConfig, EpisodeSummary, read_step_records
from forte_torch.runner.records import CONFIG_FILE, SUMMARY_FILE
from forte_torch.runner.sweep import run_sweep

REPO = Path(__file__).resolve().parents[1]
PLANS_DIR = REPO / "experiments" / "plans"
KS: tuple[float, ...] = (50.0, 200.0, 800.0)

# The paper's Table I (one run per k, 200-step budget) and Table II (see REFERENCE.md).
PAPER_TABLE1: dict[float, dict[str, float]] = {
    50.0: {"steps": 89, "steps_in_band": 51, "max_force_n": 1.63, "revisions": 7},
    200.0: {"steps": 43, "steps_in_band": 24, "max_force_n": 6.22, "revisions": 2},
    800.0: {"steps": 56, "steps_in_band": 33, "max_force_n": 21.33, "revisions": 10},
}
PAPER_TABLE2: dict[str, dict[str, Any]] = {
    "validator": {"success": "3/3", "in_band_ratio": 0.46},
    "no validator": {"success": "0/3", "in_band_ratio": 0.00},
}

# The smoke-test budget: one short episode per run, small MPPI (seconds per script).
TINY_EPISODE: dict[str, Any] = {"steps": 30, "mppi": {"num_samples": 32, "horizon": 8}}


def add_common_args(parser: argparse.ArgumentParser, name: str) -> None:
    """--out, --tiny, --workers, --fresh. Without --out, call :func:`resolve_out` after
    parsing: the default folder names the planner and the tiny budget, so a cache or tiny
    run never overwrites (or reuses the run folders of) the scripted results."""
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default results/{name}, with _<planner> for a "
                             "planner other than scripted and _tiny under --tiny)")
    parser.add_argument("--tiny", action="store_true",
                        help="smoke-test budget: one k, 30 steps, 32 MPPI samples (seconds)")
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes for the episodes (default 1)")
    parser.add_argument("--fresh", action="store_true",
                        help="rerun every episode even if its summary.json exists")


def resolve_out(args: argparse.Namespace, name: str) -> Path:
    """``args.out``, or the default ``results/<name>[_<planner>][_tiny]``; sets ``args.out``."""
    if args.out is None:
        planner = getattr(args, "planner", "scripted")
        suffix = ("" if planner in (None, "scripted") else f"_{planner}") + ("_tiny" if args.tiny else "")
        args.out = Path("results") / f"{name}{suffix}"
    return args.out


def planner_options(name: str, *, seed: int | None = None,
                    plan_file: str | Path | None = None) -> dict[str, Any]:
    """PlannerConfig data: ``scripted``, ``smollm2`` (the real local model), ``cache``
    (the shipped SmolLM2 cache in experiments/plans) or ``file`` (one cache entry)."""
    if name == "scripted":
        return {"name": "scripted"}
    if name == "smollm2":
        return {"name": "smollm2", "seed": seed or 0}
    if name == "cache":
        # the first cached sample for the scene (cache seeds differ per k: 0-3, 10-13, 20-23)
        return {"name": "cache", "cache_dir": str(PLANS_DIR), "seed": None}
    if name == "file":
        if plan_file is None:
            raise ValueError("planner 'file' needs plan_file")
        return {"name": "file", "plan_file": str(plan_file)}
    raise ValueError(f"unknown planner {name!r}; available: scripted, smollm2, cache, file")


def episode(name: str, *, tiny: bool, **fields: Any) -> dict[str, Any]:
    """EpisodeConfig data for one named run (one torch thread; tiny budget if asked)."""
    d: dict[str, Any] = {"name": name, "threads": 1, **fields}
    if tiny:
        for key, val in TINY_EPISODE.items():
            if isinstance(val, dict):
                d[key] = {**val, **d.get(key, {})}
            elif key not in fields:
                d[key] = val
    return d


def run_episodes(runs: Sequence[Mapping[str, Any]], out: Path, *, workers: int = 1,
                 fresh: bool = False) -> dict[str, EpisodeSummary]:
    """Run (or reuse) each episode in ``out/<name>``; returns summaries by run name."""
    configs = []
    for r in runs:
        cfg = EpisodeConfig.model_validate({**r, "out_dir": str(out / r["name"])})
        _invalidate_stale(cfg, fresh)
        configs.append(cfg)
    t0 = time.perf_counter()
    res = run_sweep(configs, workers=workers, progress=sys.stderr.isatty())
    print(f"[episodes] {len(res.ran)} run, {len(res.skipped)} reused from {out} "
          f"({time.perf_counter() - t0:.1f} s)")
    return {s.name: s for s in res.summaries}


def _invalidate_stale(cfg: EpisodeConfig, fresh: bool) -> None:
    assert cfg.out_dir is not None
    run_dir = Path(cfg.out_dir)
    summary = run_dir / SUMMARY_FILE
    if not summary.is_file():
        return
    stale = fresh
    try:
        stale = stale or json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8")) != cfg.resolved()
    except (OSError, ValueError):
        stale = True
    if stale:
        summary.unlink()


def steps_of(summary: EpisodeSummary) -> list[dict[str, Any]]:
    """The step log of a finished run."""
    if summary.run_dir is None:
        raise ValueError(f"run {summary.name} has no run folder")
    return read_step_records(summary.run_dir)


def press_error(s: EpisodeSummary) -> float | None:
    """(n^T Σ̂ n - k) / k at the success step, else at the end (None without a declared k)."""
    e = s.sigma_press_rel_error_at_success
    return e if e is not None else s.sigma_press_rel_error


def revision_steps(steps: Iterable[Mapping[str, Any]]) -> list[int]:
    """Steps where a plan revision was accepted (model revision or rule edit)."""
    return [r["step"] for r in steps
            if r.get("revision") and r["revision"].get("outcome") in ("accepted", "rule_edit")]


def fmt(v: Any, spec: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return format(v, spec)
    return str(v)


def pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:+.1f}%"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[str(c) for c in r] for r in rows]
    widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
            for r in cells]
    return "\n".join([line, sep, *body])


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` (its folder made), atomically and never through a link."""
    from forte_torch._safe_io import write_text_nofollow

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text_nofollow(path, text, what="result file")


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    import io

    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return write_text(path, buf.getvalue())


def write_json(path: Path, data: Any) -> Path:
    from forte_torch.runner.records import jsonable

    return write_text(path, json.dumps(jsonable(data), indent=1) + "\n")


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def k_label(k: float) -> str:
    return f"k={k:g}"


def robot_facts(scene: str, params: Mapping[str, Any]) -> Any:
    """The facts an episode's planner and validator see: the scene's declared facts with the
    robot's (its controller, hand support) added, under the default plant."""
    from forte_torch.tasks import planner_facts

    return planner_facts(scene, params)


def cached_entries(scene: str, params: Mapping[str, Any], plans_dir: Path = PLANS_DIR,
                   prompt_style: str | None = None) -> list[Any]:
    """The cache entries (with a seed) for the scene's first-plan prompt as an episode asks
    it (in ``prompt_style``, by default the model planners' default), sorted by sampling
    seed."""
    from forte_torch.planning.cache import facts_hash, load_cache_entries
    from forte_torch.planning.compact import DEFAULT_PROMPT_STYLE, build_messages_for
    from forte_torch.planning.prompts import PlanContext, prompt_hash

    facts = robot_facts(scene, params)
    ph = prompt_hash(build_messages_for(PlanContext(facts=facts, n_phases=3),
                                        prompt_style or DEFAULT_PROMPT_STYLE))
    fh = facts_hash(facts)
    found = [e for e in load_cache_entries(plans_dir)
             if e.prompt_hash == ph and e.facts_hash == fh and e.seed is not None]
    return sorted(found, key=lambda e: e.seed)
