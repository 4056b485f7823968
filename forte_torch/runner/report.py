"""Tables of episode summaries: one row per run, and one row per group of runs."""

from __future__ import annotations

import statistics
from collections import defaultdict
from collections.abc import Sequence

from forte_torch.runner.summary import EpisodeSummary

__all__ = ["group_table", "run_table"]

_RUN_COLS = ("run", "status", "ok", "steps", "in-band", "max F_n", "rev m+r", "k",
             "Σ̂ press", "Σ̂ err")


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def _err(s: EpisodeSummary) -> float | None:
    e = s.sigma_press_rel_error_at_success
    return e if e is not None else s.sigma_press_rel_error


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
            for r in rows]
    return "\n".join([line, sep, *body])


def run_table(summaries: Sequence[EpisodeSummary]) -> str:
    """Markdown table, one row per run. Σ̂ err is (n^T Σ̂ n - k) / k at success (else final)."""
    rows = []
    for s in summaries:
        err = _err(s)
        rows.append([
            s.name, s.status, "yes" if s.success else "no", str(s.steps), str(s.steps_in_band),
            _fmt(s.max_force_n), f"{s.revisions_model}+{s.revisions_rule}",
            _fmt(s.k_true, "g"), _fmt(s.sigma_press_at_success or s.sigma_press, ".1f"),
            "-" if err is None else f"{100 * err:+.1f}%",
        ])
    return _markdown(_RUN_COLS, rows)


def group_table(summaries: Sequence[EpisodeSummary]) -> str:
    """Markdown table aggregated over seeds: one row per (scene, k, estimator, planner,
    validator, keep_matrix)."""
    groups: dict[tuple, list[EpisodeSummary]] = defaultdict(list)
    for s in summaries:
        key = (s.scene, s.k_true, s.estimator, s.planner, s.use_validator, s.keep_matrix)
        groups[key].append(s)
    header = ("scene", "k", "estimator", "planner", "validator", "keep Σ̂", "success",
              "steps", "in-band ratio", "max F_n", "revisions", "|Σ̂ err| mean")
    rows = []
    for key in sorted(groups, key=_sort_key):
        g = groups[key]
        errs = [abs(e) for e in (_err(s) for s in g) if e is not None]
        rows.append([
            key[0], _fmt(key[1], "g"), key[2], key[3], "yes" if key[4] else "no",
            "yes" if key[5] else "no", f"{sum(s.success for s in g)}/{len(g)}",
            _fmt(statistics.mean(s.steps for s in g), ".1f"),
            _fmt(statistics.mean(s.in_band_ratio for s in g), ".2f"),
            _fmt(statistics.mean(s.max_force_n for s in g)),
            _fmt(statistics.mean(s.revisions_model + s.revisions_rule for s in g), ".1f"),
            "-" if not errs else f"{100 * statistics.mean(errs):.1f}%",
        ])
    return _markdown(header, rows)


def _sort_key(key: tuple) -> tuple:
    """Numbers sort as numbers (k = 50, 200, 800), everything else as text."""
    return tuple((0, float(x), "") if isinstance(x, int | float) and not isinstance(x, bool)
                 else (1, 0.0, str(x)) for x in key)
