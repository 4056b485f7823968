"""Run-folder I/O: the JSONL step log written as it goes, summary files and plots.

A run folder holds::

    config.json     the resolved EpisodeConfig (every default filled in)
    steps.jsonl     one JSON object per control step, flushed after each line
    summary.json    the EpisodeSummary (written last; a sweep's verify_run checks it)
    sigma_force.png Sigma_hat along the press axis and F_n with the band (needs matplotlib)
    episode.mp4     optional video
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from forte_torch._safe_io import open_text_nofollow, write_bytes_nofollow, write_text_nofollow
from forte_torch.exceptions import ConfigError

__all__ = [
    "CONFIG_FILE",
    "PLOT_FILE",
    "STEPS_FILE",
    "SUMMARY_FILE",
    "VIDEO_FILE",
    "StepLog",
    "jsonable",
    "log_digest",
    "plot_episode",
    "read_config",
    "read_step_records",
    "read_steps",
    "write_json",
]

CONFIG_FILE = "config.json"
STEPS_FILE = "steps.jsonl"
SUMMARY_FILE = "summary.json"
PLOT_FILE = "sigma_force.png"
VIDEO_FILE = "episode.mp4"


def jsonable(value: Any) -> Any:
    """Plain JSON data from nested tensors, arrays, tuples, enums and floats (NaN -> None)."""
    t = type(value)
    if t is float:  # exact built-in types first (what a rounded step record is made of)
        return value if math.isfinite(value) else None
    if t is int or t is bool or t is str or value is None:
        return value
    if t is list:
        return [(v if math.isfinite(v) else None) if type(v) is float else jsonable(v) for v in value]
    if t is dict:
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return jsonable(value.tolist())
    if hasattr(value, "value") and not isinstance(value, (int, float, bool, str)):
        return jsonable(value.value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def read_config(run_dir: str | Path) -> dict[str, Any] | None:
    """A run folder's ``config.json`` as a JSON object, or None (missing, not a regular file,
    bigger than 1 MiB, not UTF-8 JSON, holding NaN, nested too deeply, or not an object;
    see :func:`~forte_torch._safe_io.read_json`)."""
    from forte_torch._safe_io import LIMITS, read_json

    try:
        return read_json(Path(run_dir) / CONFIG_FILE, what="run config", limit=LIMITS["config"],
                         root=run_dir)
    except ConfigError:
        return None


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON atomically (temp file + rename), never through a
    symlink (one at ``path`` raises :class:`~forte_torch._safe_io.UnsafePathError`)."""
    text = json.dumps(jsonable(data), indent=1, sort_keys=False) + "\n"
    return write_text_nofollow(path, text, what=f"run file {Path(path).name}")


class StepLog:
    """Append-only JSONL log; each record is flushed as soon as it is written.

    ``path=None`` keeps nothing on disk (records are still returned by :attr:`records`
    only if ``keep=True``).
    """

    def __init__(self, path: Path | None, *, keep: bool = True) -> None:
        self.path = path
        self._fh: IO[str] | None = None
        self.keep = keep
        self.records: list[dict[str, Any]] = []
        self.lines = 0
        self._digest = hashlib.sha256()
        if path is not None:  # a fresh file, never written through a symlink
            self._fh = open_text_nofollow(path, what=f"step log {path.name}")

    def write(self, record: Mapping[str, Any]) -> None:
        rec = jsonable(record)
        if self.keep:
            self.records.append(rec)
        line = json.dumps(rec, separators=(",", ":")) + "\n"
        self._digest.update(line.encode("utf-8"))
        self.lines += 1
        if self._fh is not None:
            self._fh.write(line)
            self._fh.flush()

    @property
    def digest(self) -> str:
        """sha256 (hex) of every line written so far (what :func:`log_digest` reads back)."""
        return self._digest.hexdigest()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> StepLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def log_digest(path: str | Path) -> tuple[int, str]:
    """``(lines, sha256 hex)`` of a step log as it is on disk (a regular file of at most
    1 GiB, never read through a link: else a one-line
    :class:`~forte_torch._safe_io.UnreadableFileError`)."""
    from forte_torch._safe_io import LIMITS, open_regular

    h = hashlib.sha256()
    n = 0
    with open_regular(path, what="step log", limit=LIMITS["step log"]) as fh:
        for line in fh:
            h.update(line)
            n += 1
    return n, h.hexdigest()


def read_step_records(run_dir: str | Path) -> list[dict[str, Any]]:
    """The step records of a run folder as a list of dicts, one per line of ``steps.jsonl``
    (a truncated last line is ignored). The fields: :data:`forte_torch.runner.fields.STEP_FIELDS`."""
    from forte_torch._safe_io import LIMITS, read_text

    out: list[dict[str, Any]] = []
    path = Path(run_dir) / STEPS_FILE
    if not os.path.lexists(path):
        raise FileNotFoundError(f"no {STEPS_FILE} in {str(run_dir)!r}: pass a run folder "
                                "(one that holds config.json, steps.jsonl and summary.json)")
    text = read_text(path, what="step log", limit=LIMITS["step log"], root=run_dir)
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            break
        if not isinstance(rec, dict):
            raise ConfigError(f"step log {str(path)!r}: line {len(out) + 1} is not a JSON object "
                              "(a step record); every line of a step log is one")
        out.append(rec)
    return out


def read_steps(run_dir: str | Path, *, frame: bool | None = None) -> Any:
    """The step log of a run folder: a pandas DataFrame when pandas is installed
    (``pip install 'forte-torch[data]'``), else a list of dicts (:func:`read_step_records`).

    The DataFrame has one row per control step; nested objects become dotted columns
    (``gt.f_n``, ``cost_terms.energy``, ``gt.contact_forces.hand->cap``) and vectors and
    matrices stay list-valued cells (``force``, ``sigma_hat``). The fields and their units:
    :data:`forte_torch.runner.fields.STEP_FIELDS`.

    Args:
        run_dir: the run folder.
        frame: True: a DataFrame (raises with the install command without pandas);
            False: the list of dicts; None (default): a DataFrame if pandas is installed.
    """
    records = read_step_records(run_dir)
    if frame is False:
        return records
    try:
        import pandas as pd
    except ImportError:
        if frame:
            from forte_torch.exceptions import ForteError

            raise ForteError("read_steps(frame=True) needs pandas: "
                             "pip install 'forte-torch[data]'") from None
        return records
    return pd.json_normalize(records, sep=".", max_level=None)


def plot_episode(path: Path, records: Sequence[Mapping[str, Any]], *, k_true: float | None,
                 band: Sequence[float] | None, title: str) -> Path | None:
    """Two panels: Sigma_hat along the press axis (log y, k dashed) and F_n with the band.

    Returns the PNG path, or None when matplotlib is not installed.
    """
    try:  # a Figure object, not pyplot: no global backend switch (a notebook keeps inline)
        from matplotlib.figure import Figure
    except ImportError:
        return None
    steps = [r["step"] for r in records]
    sig = [r["sigma_press"] for r in records]
    sig_max = [r["sigma_eig"][-1] for r in records]
    fn = [r["f_n"] for r in records]
    fig = Figure(figsize=(7, 5.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(steps, sig, label=r"$n^T\hat\Sigma n$ (press axis)")
    ax1.plot(steps, sig_max, ":", label=r"$\hat\Sigma_{max}$")
    if k_true is not None:
        ax1.axhline(k_true, color="k", ls="--", lw=1, label=f"k = {k_true:g} N/m")
    ax1.set_yscale("log")
    ax1.set_ylabel("stiffness [N/m]")
    ax1.legend(fontsize=8)
    ax1.set_title(title, fontsize=9)
    if band is not None:
        ax2.axhspan(band[0], band[1], color="tab:green", alpha=0.2, label="band")
    ax2.plot(steps, fn, color="tab:red", label=r"$F_n$ (sensed)")
    ax2.set_xlabel("control step")
    ax2.set_ylabel("force [N]")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_nofollow(path, buf.getvalue(), what=f"plot {Path(path).name}")
    return path
