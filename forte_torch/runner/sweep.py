"""Sweeps: a grid of episodes from one config file, run on an engine (local processes by
default, or Ray), resumable.

A sweep config (JSON, or TOML on Python >= 3.11) holds::

    {
      "out_dir": "runs/table1",                 # one sub-folder per run
      "base": {"scene": "spring_button", "steps": 200},   # EpisodeConfig fields
      "grid": {                                 # dotted EpisodeConfig paths -> values
        "scene_params.k": [50, 200, 800],
        "seed": [0, 1, 2],
        "estimator.kind": ["riemannian", "diagonal"]
      },
      "runs": [ {...}, ... ]                    # optional extra runs (overrides of base)
    }

Every grid point is validated as an :class:`EpisodeConfig` before any run starts. A run
whose folder already holds ``summary.json`` is skipped, so Ctrl-C and the same command
again resumes. Each worker gets its whole config and nothing else (no global state).
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import sys
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from forte_torch.exceptions import ConfigError
from forte_torch.runner.config import EpisodeConfig, set_path
from forte_torch.runner.episode import run_episode
from forte_torch.runner.records import CONFIG_FILE, STEPS_FILE, SUMMARY_FILE, log_digest, write_json
from forte_torch.runner.summary import EpisodeSummary

__all__ = [
    "SweepConfig",
    "SweepResult",
    "expand_sweep",
    "load_sweep_config",
    "results_dir_of",
    "run_sweep",
    "summaries_in",
    "verify_run",
]


class SweepConfig(BaseModel):
    """A grid of episodes (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    out_dir: str
    base: dict[str, Any] = Field(default_factory=dict)
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(default_factory=dict)
    runs: list[dict[str, Any]] = Field(default_factory=list)


def load_sweep_config(path: str | Path) -> SweepConfig:
    """Read a sweep config from ``.json`` or ``.toml``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep config {str(path)!r} does not exist")
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".toml":
        if sys.version_info < (3, 11):
            raise ConfigError("TOML sweep configs need Python >= 3.11; use JSON")
        import tomllib

        data = tomllib.loads(text)
    else:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"sweep config {path.name} is not valid JSON: {exc}") from exc
    return SweepConfig.model_validate(data)


def _label(key: str, value: Any) -> str:
    short = key.split(".")[-1]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    text = json.dumps(value) if not isinstance(value, str) else value
    return f"{short}={text}".replace(" ", "").replace('"', "").replace("[", "").replace(
        "]", "").replace(",", "-").replace("{", "").replace("}", "").replace(":", "-")


def expand_sweep(sweep: SweepConfig) -> list[EpisodeConfig]:
    """Every run of the sweep as a validated :class:`EpisodeConfig` with its ``out_dir``."""
    out: list[EpisodeConfig] = []
    keys = list(sweep.grid)
    combos = list(itertools.product(*(sweep.grid[k] for k in keys))) if keys else [()]
    specs: list[tuple[dict[str, Any], str]] = []
    for combo in combos:
        d = copy.deepcopy(sweep.base)
        for k, v in zip(keys, combo, strict=True):
            set_path(d, k, v, what="grid key")
        name = d.get("name") or "_".join(_label(k, v) for k, v in zip(keys, combo, strict=True))
        specs.append((d, name or "run"))
    for i, extra in enumerate(sweep.runs):
        d = copy.deepcopy(sweep.base)
        for k, v in extra.items():
            set_path(d, k, v, what="grid key")
        specs.append((d, str(d.get("name") or f"run{i}")))
    seen: set[str] = set()
    for d, name in specs:
        if name in seen:
            raise ConfigError(f"two sweep runs share the name {name!r}; give them distinct names")
        seen.add(name)
        d["name"] = name
        d["out_dir"] = str(Path(sweep.out_dir) / name)
        out.append(EpisodeConfig.model_validate(d))
    return out


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did: every run's summary, and which were run now or skipped."""

    summaries: list[EpisodeSummary]
    ran: list[str]
    skipped: list[str]
    damaged: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[EpisodeSummary]:
        """Runs that raised (``status == "error"``)."""
        return [s for s in self.summaries if s.status == "error"]


def _run_safely(cfg: EpisodeConfig) -> EpisodeSummary:
    """Run one episode; an exception becomes the run's ``error`` status (written to its
    folder), so one bad run never aborts a sweep."""
    try:
        return run_episode(cfg)
    except Exception as exc:  # recorded as the run's status, reported at the end
        summary = EpisodeSummary.failed(cfg, f"{type(exc).__name__}: {exc}")
        if cfg.out_dir is not None:
            try:
                Path(cfg.out_dir).mkdir(parents=True, exist_ok=True)
                write_json(Path(cfg.out_dir) / SUMMARY_FILE, summary.to_dict())
            except OSError:
                pass  # the folder itself is the problem: the summary still reaches the caller
        return summary


def _worker(config_json: dict[str, Any]) -> dict[str, Any]:
    return _run_safely(EpisodeConfig.model_validate(config_json)).to_dict()


def _job(config_jsons: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One engine job: a single run, or a batch stepped in lockstep (summaries as dicts)."""
    if len(config_jsons) == 1:
        return [_worker(config_jsons[0])]
    from forte_torch.runner.batched import run_episodes_safely

    cfgs = [EpisodeConfig.model_validate(c) for c in config_jsons]
    return [s.to_dict() for s in run_episodes_safely(cfgs)]


def verify_run(run_dir: str | Path) -> tuple[EpisodeSummary | None, str]:
    """Check a run folder: ``(summary, "finished")`` only when ``summary.json`` parses and
    ``steps.jsonl`` has the line count and digest the summary recorded; else
    ``(None, reason)`` with reason ``missing``, ``corrupt summary``, ``error run``,
    ``no log digest``, ``missing log`` or ``log does not match``."""
    run_dir = Path(run_dir)
    path = run_dir / SUMMARY_FILE
    if not path.is_file():
        return None, "missing"
    try:
        summary = EpisodeSummary.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError):
        return None, "corrupt summary"
    if summary.status == "error":
        return None, "error run"
    if summary.log_digest is None or summary.log_lines is None:
        return None, "no log digest"
    log = run_dir / STEPS_FILE
    if not log.is_file():
        return None, "missing log"
    if log_digest(log) != (summary.log_lines, summary.log_digest):
        return None, "log does not match"
    return summary, "finished"


def _done(cfg: EpisodeConfig) -> tuple[EpisodeSummary | None, str]:
    """:func:`verify_run`, and the run folder's ``config.json`` must be this config (a
    folder a different config finished, e.g. another planner with the same run names, is
    run again: ``config changed``). ``threads`` is not part of the comparison."""
    assert cfg.out_dir is not None
    summary, why = verify_run(cfg.out_dir)
    if summary is None:
        return summary, why
    try:
        on_disk = json.loads((Path(cfg.out_dir) / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, "config changed"
    want = cfg.resolved()
    if not isinstance(on_disk, dict):
        return None, "config changed"
    on_disk.pop("threads", None)
    want.pop("threads", None)
    if on_disk != json.loads(json.dumps(want)):
        return None, "config changed"
    return summary, why


def results_dir_of(configs: Sequence[EpisodeConfig]) -> Path | None:
    """The folder a sweep's ``results.csv`` goes to: the deepest folder holding every run
    folder (None when no run has an ``out_dir``)."""
    dirs = [str(Path(c.out_dir).resolve().parent) for c in configs if c.out_dir is not None]
    if not dirs:
        return None
    return Path(os.path.commonpath(dirs))


def run_sweep(configs: Sequence[EpisodeConfig], *, workers: int | None = 1, progress: bool = True,
              on_result: Callable[[EpisodeSummary], None] | None = None,
              results_dir: str | Path | None = None, write_table: bool = True,
              engine: str = "local", address: str | None = None, batch: int = 1) -> SweepResult:
    """Run the episodes not yet finished, on an engine (see :mod:`forte_torch.runner.engines`).

    Args:
        configs: the runs (unique names; each with its ``out_dir`` for resume).
        workers: ``local``: worker processes (1: this process; > 1: a spawn pool, one torch
            thread each). ``ray``: CPUs of the local Ray runtime, or with ``address`` the
            tasks in flight (None: the cluster's CPUs).
        engine: ``local`` (default) or ``ray`` (``pip install 'forte-torch[ray]'``).
        address: a Ray cluster to join (``ray`` only); None starts Ray locally.
        batch: runs per job; B > 1 steps up to B runs of one scene in lockstep in one
            process (:func:`~forte_torch.runner.batched.run_episodes`: batched estimator
            and MPPI calls, the same summaries as running each alone).
        progress, on_result: a tqdm bar (when tqdm is installed) and a per-run callback.
        results_dir, write_table: where ``results.csv`` goes (below).

    Resume is the engine's business nowhere: runs whose folders verify (:func:`verify_run`)
    are skipped before anything is submitted, so Ctrl-C and the same call again resumes on
    every engine. At the end (also after Ctrl-C or an error) the sweep writes
    ``results.csv`` (and ``results.parquet`` with pandas and pyarrow), one row per finished
    run, to ``results_dir`` (default: the folder that holds every run folder; see
    :mod:`forte_torch.runner.results`); ``write_table=False`` writes none.
    """
    from forte_torch.runner.engines import ENGINES, run_jobs

    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if engine not in ENGINES:
        run_jobs(_job, [], engine=engine)  # raises the unknown-engine error
    if not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"batch must be an integer >= 1 (runs stepped together), got {batch!r}")
    seen = Counter(c.run_name for c in configs)
    dupes = sorted(name for name, n in seen.items() if n > 1)
    if dupes:
        raise ConfigError(f"run names must be unique within a sweep; repeated: {', '.join(dupes[:5])}"
                          + (" ..." if len(dupes) > 5 else ""))
    summaries, todo, skipped, damaged = _split_finished(configs)
    bar = _progress(len(configs), len(skipped), progress)
    ran: list[str] = []

    def record(name: str, s: EpisodeSummary) -> None:
        summaries[name] = s
        ran.append(name)
        if bar is not None:
            bar.set_postfix_str(f"{name}: {s.status}", refresh=False)
            bar.update(1)
        if on_result is not None:
            on_result(s)

    in_process = engine == "local" and (workers or 1) == 1
    jobs: list[list[EpisodeConfig]] = _batches(todo, batch)
    payload = [[(c if in_process else c.model_copy(update={"threads": c.threads or 1})).resolved()
                for c in job] for job in jobs]
    try:
        if in_process and batch == 1:  # no round trip through dicts: exceptions stay local
            for cfg in todo:
                record(cfg.run_name, _run_safely(cfg))
        else:
            results = run_jobs(_job, payload, engine=engine, workers=workers, address=address)
            try:
                for i, out in results:
                    for cfg, d in zip(jobs[i], out, strict=True):
                        record(cfg.run_name, EpisodeSummary.from_dict(d))
            finally:
                results.close()
    finally:
        if bar is not None:
            bar.close()
        if write_table:
            _write_table(configs, summaries, results_dir)
    order = [c.run_name for c in configs]
    return SweepResult([summaries[n] for n in order if n in summaries], ran, skipped, damaged)


def _split_finished(configs: Sequence[EpisodeConfig]) -> tuple[
        dict[str, EpisodeSummary], list[EpisodeConfig], list[str], list[str]]:
    """``(summaries of finished runs, runs to do, skipped names, damaged names)``."""
    summaries: dict[str, EpisodeSummary] = {}
    todo: list[EpisodeConfig] = []
    skipped: list[str] = []
    damaged: list[str] = []
    for cfg in configs:
        s, why = _done(cfg)
        if s is not None:
            summaries[cfg.run_name] = s
            skipped.append(cfg.run_name)
        else:
            todo.append(cfg)
            if why not in ("missing", "error run"):
                damaged.append(cfg.run_name)  # a half-written or edited run: rerun it
    return summaries, todo, skipped, damaged


def _batches(todo: Sequence[EpisodeConfig], batch: int) -> list[list[EpisodeConfig]]:
    """Jobs of up to ``batch`` runs each, a job holding runs of one scene only (in order)."""
    if batch == 1:
        return [[c] for c in todo]
    by_scene: dict[str, list[EpisodeConfig]] = {}
    for c in todo:
        by_scene.setdefault(c.scene, []).append(c)
    return [group[i:i + batch] for group in by_scene.values() for i in range(0, len(group), batch)]


def _write_table(configs: Sequence[EpisodeConfig], summaries: dict[str, EpisodeSummary],
                 results_dir: str | Path | None) -> None:
    from forte_torch.runner.results import summary_row, write_results

    where = Path(results_dir) if results_dir is not None else results_dir_of(configs)
    if where is None:
        return
    rows = [summary_row(summaries[c.run_name], c.resolved()) for c in configs
            if c.run_name in summaries]
    write_results(where, rows)


def _progress(total: int, done: int, enabled: bool) -> Any:
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=done, desc="sweep", unit="run", dynamic_ncols=True)


def summaries_in(paths: Sequence[str | Path], *,
                 skipped: list[tuple[str, str]] | None = None) -> list[EpisodeSummary]:
    """Every readable ``summary.json`` under the given run or sweep folders (sorted by path).

    A summary that does not parse is left out; with ``skipped`` given, ``(path, reason)``
    is appended there for each one.
    """
    found: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_file() and p.name == SUMMARY_FILE:
            found.append(p)
        elif (p / SUMMARY_FILE).is_file():
            found.append(p / SUMMARY_FILE)
        elif p.is_dir():
            found.extend(sorted(p.rglob(SUMMARY_FILE)))
        else:
            raise ConfigError(f"{str(p)!r} is neither a run folder nor a sweep folder")
    out = []
    for f in found:
        try:
            out.append(EpisodeSummary.from_dict(json.loads(f.read_text(encoding="utf-8"))))
        except (ValueError, TypeError, UnicodeDecodeError) as exc:
            if skipped is not None:
                skipped.append((str(f), f"{type(exc).__name__}: {str(exc)[:120]}"))
    return out
