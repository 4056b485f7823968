"""Tables of episode summaries: one row per run, and one row per group of runs.

Each table comes as Markdown (:func:`run_table`, :func:`group_table`) or as CSV with the
numbers as numbers (:func:`group_csv`; the per-run CSV is ``results.csv``'s, from
:mod:`forte_torch.runner.results`).
"""

from __future__ import annotations

import csv
import io
import statistics
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from forte_torch.runner.summary import EpisodeSummary

__all__ = ["group_csv", "group_rows", "group_table", "rows_csv", "run_table"]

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


_GROUP_HEADER = ("scene", "k", "estimator", "planner", "validator", "keep Σ̂", "success",
                 "steps", "in-band ratio", "max F_n", "revisions", "|Σ̂ err| mean")
_GROUP_CSV_HEADER = ("scene", "k", "estimator", "planner", "use_validator", "keep_matrix",
                     "successes", "runs", "steps_mean", "in_band_ratio_mean", "max_force_n_mean",
                     "revisions_mean", "abs_sigma_err_mean")


def group_rows(summaries: Sequence[EpisodeSummary]) -> list[dict[str, Any]]:
    """One row (numbers as numbers) per (scene, k, estimator, planner, validator,
    keep_matrix), sorted with numbers as numbers; the keys are :data:`_GROUP_CSV_HEADER`."""
    groups: dict[tuple, list[EpisodeSummary]] = defaultdict(list)
    for s in summaries:
        key = (s.scene, s.k_true, s.estimator, s.planner, s.use_validator, s.keep_matrix)
        groups[key].append(s)
    out = []
    for key in sorted(groups, key=_sort_key):
        g = groups[key]
        errs = [abs(e) for e in (_err(s) for s in g) if e is not None]
        out.append(dict(zip(_GROUP_CSV_HEADER, (
            *key, sum(s.success for s in g), len(g), statistics.mean(s.steps for s in g),
            statistics.mean(s.in_band_ratio for s in g), statistics.mean(s.max_force_n for s in g),
            statistics.mean(s.revisions_model + s.revisions_rule for s in g),
            statistics.mean(errs) if errs else None), strict=True)))
    return out


def group_table(summaries: Sequence[EpisodeSummary]) -> str:
    """Markdown table aggregated over seeds: one row per (scene, k, estimator, planner,
    validator, keep_matrix)."""
    rows = []
    for r in group_rows(summaries):
        err = r["abs_sigma_err_mean"]
        rows.append([
            r["scene"], _fmt(r["k"], "g"), r["estimator"], r["planner"],
            "yes" if r["use_validator"] else "no", "yes" if r["keep_matrix"] else "no",
            f"{r['successes']}/{r['runs']}", _fmt(r["steps_mean"], ".1f"),
            _fmt(r["in_band_ratio_mean"], ".2f"), _fmt(r["max_force_n_mean"]),
            _fmt(r["revisions_mean"], ".1f"), "-" if err is None else f"{100 * err:.1f}%",
        ])
    return _markdown(_GROUP_HEADER, rows)


def rows_csv(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text of ``rows`` (missing values empty, floats at full precision)."""
    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else repr(r[c]) if isinstance(r[c], float) else r[c]
                    for c in cols])
    return buf.getvalue()


def group_csv(summaries: Sequence[EpisodeSummary]) -> str:
    """:func:`group_table` as CSV, numbers as numbers (``abs_sigma_err_mean`` a fraction)."""
    return rows_csv(group_rows(summaries), _GROUP_CSV_HEADER)


def _sort_key(key: tuple) -> tuple:
    """Numbers sort as numbers (k = 50, 200, 800), everything else as text."""
    return tuple((0, float(x), "") if isinstance(x, int | float) and not isinstance(x, bool)
                 else (1, 0.0, str(x)) for x in key)
