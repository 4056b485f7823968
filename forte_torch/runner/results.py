"""Results a notebook can load: one flat row per run, written as ``results.csv`` (and
``results.parquet`` when pandas and pyarrow are installed: ``pip install 'forte-torch[data]'``).

A row holds the run's summary metrics under their :class:`~forte_torch.runner.EpisodeSummary`
names (``success``, ``steps``, ``in_band_ratio``, ``max_force_n``, ...; ``band`` as
``band_lo``/``band_hi``, ``sigma_hat`` as ``sigma_hat_00`` ... ``sigma_hat_22``,
``sigma_eig`` as ``sigma_eig_0`` ... ``sigma_eig_2``, ``events`` as ``events.<name>``,
``timing`` as ``timing.<name>``) and the resolved episode config flattened to dotted paths
under ``config.`` (``config.scene_params.k``, ``config.mppi.num_samples``,
``config.estimator.kind``, ...). Numbers stay numbers; a list-valued config field is one
JSON string; a missing value is empty in the CSV and NaN in pandas.

    import pandas as pd
    df = pd.read_csv("runs/spring_sweep/results.csv")
    df.groupby("config.scene_params.k")["success"].mean()
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from forte_torch._safe_io import make_output_dir, replaced_via_private_dir, write_text_nofollow
from forte_torch.runner.records import read_config
from forte_torch.runner.summary import EpisodeSummary

__all__ = [
    "RESULTS_CSV",
    "RESULTS_PARQUET",
    "flatten",
    "results_columns",
    "results_frame",
    "results_rows",
    "summary_row",
    "write_csv",
    "write_results",
]

RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"

# Summary fields that are not scalars and get their own flat columns.
_MATRIX = ("sigma_hat",)
_VECTORS = ("sigma_eig",)
_MAPPINGS = ("events", "timing")
_DROP = ("scene_params",)  # in the config columns (config.scene_params.*) already


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one level of dotted keys; lists and tuples of scalars become one
    JSON string (a CSV cell), scalars stay as they are."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            if value:
                out.update(flatten(value, name + "."))
            else:
                out[name] = None
        elif isinstance(value, (list, tuple)):
            out[name] = json.dumps(list(value), separators=(",", ":"))
        else:
            out[name] = value
    return out


def summary_row(summary: EpisodeSummary, config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One flat row for ``summary``; ``config`` (the resolved episode config, as in the run
    folder's ``config.json``) adds the ``config.*`` columns."""
    d = summary.to_dict()
    row: dict[str, Any] = {}
    for key, value in d.items():
        if key in _DROP:
            continue
        if key == "band":
            lo, hi = value if value else (None, None)
            row["band_lo"], row["band_hi"] = lo, hi
        elif key in _MATRIX:
            for i in range(3):
                for j in range(3):
                    row[f"{key}_{i}{j}"] = value[i][j] if value else None
        elif key in _VECTORS:
            for i in range(3):
                row[f"{key}_{i}"] = value[i] if value else None
        elif key in _MAPPINGS:
            row.update({f"{key}.{k}": v for k, v in (value or {}).items()})
        elif key == "required_force_n" and value == "inf":
            row[key] = math.inf  # a number column: the CSV writes inf, parquet an IEEE infinity
        else:
            row[key] = value
    if config is not None:
        row.update(flatten(config, "config."))
    return row


def _config_of(summary: EpisodeSummary) -> dict[str, Any] | None:
    return None if summary.run_dir is None else read_config(summary.run_dir)


def results_rows(summaries: Iterable[EpisodeSummary],
                 configs: Mapping[str, Mapping[str, Any]] | None = None) -> list[dict[str, Any]]:
    """One row per summary; the config of each comes from ``configs[name]`` when given,
    else from the run folder's ``config.json`` (no ``config.*`` columns when neither)."""
    rows = []
    for s in summaries:
        cfg = (configs or {}).get(s.name)
        rows.append(summary_row(s, cfg if cfg is not None else _config_of(s)))
    return rows


def results_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Union of the rows' keys: summary columns first (in order), then ``config.*`` sorted."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    main = [k for k in seen if not k.startswith(("config.", "events.", "timing."))]
    return (main + sorted(k for k in seen if k.startswith("events."))
            + sorted(k for k in seen if k.startswith("timing."))
            + sorted(k for k in seen if k.startswith("config.")))


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def results_frame(rows: Sequence[Mapping[str, Any]]) -> Any:
    """The rows as a pandas DataFrame (columns as in ``results.csv``); needs pandas."""
    try:
        import pandas as pd
    except ImportError:
        from forte_torch.exceptions import ForteError

        raise ForteError("results_frame needs pandas: pip install 'forte-torch[data]'") from None
    cols = results_columns(rows)
    frame = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    # events.* counters: a run without an event counted none of it
    ev = [c for c in cols if c.startswith("events.")]
    if ev:
        frame[ev] = frame[ev].fillna(0).astype("int64")
    return frame


def write_csv(fh: IO[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """``rows`` as CSV into ``fh`` (the columns of :func:`results_columns`; a missing
    ``events.*`` count is 0, any other missing value empty)."""
    cols = results_columns(rows)
    events = {c for c in cols if c.startswith("events.")}
    w = csv.writer(fh, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c, 0 if c in events else None)) for c in cols])


def write_results(out_dir: str | Path, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write ``results.csv`` (always) and ``results.parquet`` (with pandas and pyarrow)
    under ``out_dir``; returns the paths written."""
    out = make_output_dir(out_dir, "out_dir", use="a results folder")
    path = out / RESULTS_CSV
    buf = io.StringIO(newline="")
    write_csv(buf, rows)
    write_text_nofollow(path, buf.getvalue(), what=RESULTS_CSV)  # never through a symlink
    written = [path]
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    pq = out / RESULTS_PARQUET
    with replaced_via_private_dir(pq, what=RESULTS_PARQUET) as tmp_pq:
        results_frame(rows).to_parquet(tmp_pq, index=False)
    written.append(pq)
    return written
