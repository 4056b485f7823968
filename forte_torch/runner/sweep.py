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
whose folder verifies (:func:`verify_run`: a summary that passes its typed schema, matches
its step log and, by its summary digest, its own content and ``config.json``) is skipped,
so Ctrl-C and the same command again resumes; any other run is run again. Each worker
gets its whole config and nothing else (no global state).
"""

from __future__ import annotations

import copy
import itertools
import json
import logging
import os
import re
import sys
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from forte_torch._safe_io import check_output_dir
from forte_torch.exceptions import ConfigError, Interrupted, SceneRefusal, SummaryError
from forte_torch.runner.config import EpisodeConfig, check_run_name, set_path
from forte_torch.runner.loop import run_episode, run_episodes
from forte_torch.runner.records import (
    STEPS_FILE,
    SUMMARY_FILE,
    log_digest,
    read_config,
    write_json,
)
from forte_torch.runner.summary import EpisodeSummary, load_summary, summary_digest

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
    from forte_torch._safe_io import LIMITS, read_text
    from forte_torch.runner.inputs import parse_json, parse_toml

    path = Path(path)
    text = read_text(path, what="sweep config", limit=LIMITS["config"])
    what = f"sweep config {str(path)!r}"
    if path.suffix == ".toml":
        if sys.version_info < (3, 11):
            raise ConfigError("TOML sweep configs need Python >= 3.11; use JSON")
        data = parse_toml(text, what=what)  # depth-limited; a syntax error names the line
    else:
        data = parse_json(text, what=what)
    return SweepConfig.model_validate(data)


def _label(key: str, value: Any) -> str:
    short = key.split(".")[-1]
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    text = json.dumps(value) if not isinstance(value, str) else value
    label = f"{short}={text}".replace(" ", "").replace('"', "").replace("[", "").replace(
        "]", "").replace(",", "-").replace("{", "").replace("}", "").replace(":", "-")
    # anything else a run name does not accept (a '/' of a folder value...) becomes '-'
    return re.sub(r"[^A-Za-z0-9_.=+-]", "-", label)


def expand_sweep(sweep: SweepConfig, refused: list[tuple[str, dict[str, Any], str]] | None = None,
                 ) -> list[EpisodeConfig]:
    """Every run of the sweep as a validated :class:`EpisodeConfig` with its ``out_dir``.

    ``refused``: where given, a grid point the scene refuses
    (:class:`~forte_torch.exceptions.SceneRefusal`: a foam too soft for its band, a spring
    too stiff for the arm's push) is appended to it as ``(name, config dict, message)`` and
    left out, instead of raising; any other invalid point still raises."""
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
        check_run_name(name, "sweep run name")  # one folder under out_dir, never '..'
        if name in seen:
            raise ConfigError(f"two sweep runs share the name {name!r}; give them distinct names")
        seen.add(name)
        d["name"] = name
        d["out_dir"] = str(Path(sweep.out_dir) / name)
        try:
            out.append(EpisodeConfig.model_validate(d))
        except SceneRefusal as exc:
            if refused is None:
                raise
            refused.append((name, d, str(exc)))
    return out


_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did: every run's summary, and which were run now or skipped.

    ``damaged``: the runs rerun because their folder held a summary that did not verify
    (:func:`verify_run`); ``reasons``: why, per run (the line the sweep logged).
    """

    summaries: list[EpisodeSummary]
    ran: list[str]
    skipped: list[str]
    damaged: list[str] = field(default_factory=list)
    reasons: dict[str, str] = field(default_factory=dict)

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
        return _failed(cfg, f"{type(exc).__name__}: {exc}")


def _failed(cfg: EpisodeConfig, error: str) -> EpisodeSummary:
    """The ``error`` summary of a run, also written to its folder where that works."""
    summary = EpisodeSummary.failed(cfg, error)
    if cfg.out_dir is not None:
        try:
            Path(cfg.out_dir).mkdir(parents=True, exist_ok=True)
            write_json(Path(cfg.out_dir) / SUMMARY_FILE, summary.to_dict())
        except (OSError, ConfigError):
            pass  # the folder itself is the problem: the summary still reaches the caller
    return summary


def _lost(config_jsons: list[dict[str, Any]], why: str) -> list[dict[str, Any]]:
    """The summaries of a job whose worker process died (the local engine's ``lost``):
    each run is an ``error`` run, so the sweep goes on and a resume runs it again."""
    out = []
    for c in config_jsons:
        cfg = EpisodeConfig.model_validate(c)
        _log.warning("sweep: run %s: %s; recorded as status error", cfg.run_name, why)
        out.append(_failed(cfg, f"WorkerDied: {why}").to_dict())
    return out


def _worker(config_json: dict[str, Any]) -> dict[str, Any]:
    return _run_safely(EpisodeConfig.model_validate(config_json)).to_dict()


def _job(config_jsons: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One engine job: a single run, or a batch stepped in lockstep (summaries as dicts)."""
    if len(config_jsons) == 1:
        return [_worker(config_jsons[0])]
    cfgs = [EpisodeConfig.model_validate(c) for c in config_jsons]
    return [s.to_dict() for s in run_episodes_safely(cfgs)]


def run_episodes_safely(cfgs: Sequence[EpisodeConfig]) -> list[EpisodeSummary]:
    """:func:`~forte_torch.runner.loop.run_episodes` for a sweep: if the batch raises,
    each run is retried alone so that only a run that itself raises becomes an ``error``
    summary."""
    try:
        return run_episodes(cfgs)
    except Exception:  # the batch as a whole failed: find out which run, one at a time
        return [_run_safely(c) for c in cfgs]


_NO_MATCH = ("summary does not match its config.json and step log "
             "(edited, or copied from another run)")


def _check_folder(run_dir: Path, summary: EpisodeSummary, raw: dict[str, Any]) -> str | None:
    """Why a parsed, non-error summary does not belong to its folder (None: it does): its
    step log must have the line count and digest it records, and its summary digest must
    cover its own content and the folder's ``config.json``."""
    if summary.log_digest is None or summary.log_lines is None:
        return "no log digest"
    log = run_dir / STEPS_FILE
    if not os.path.lexists(log):
        return "missing log"
    try:
        digest = log_digest(log)
    except ConfigError as exc:  # a link, a FIFO, a folder, an unreadable or huge file
        return f"step log not read ({exc})"
    if digest != (summary.log_lines, summary.log_digest):
        return "log does not match"
    if summary.summary_digest is None:
        return "no summary digest (written by an older forte_torch): run again to check it"
    config = read_config(run_dir)
    if config is None:
        return "config.json is missing or not a JSON object"
    if summary_digest(raw, config) != summary.summary_digest:
        return _NO_MATCH
    return None


def verify_run(run_dir: str | Path) -> tuple[EpisodeSummary | None, str]:
    """Check a run folder: ``(summary, "finished")`` only when ``summary.json`` parses
    through the typed schema (:meth:`EpisodeSummary.from_dict`), ``steps.jsonl`` has the
    line count and digest the summary recorded, and the summary digest covers the
    summary's content and ``config.json`` (:func:`~forte_torch.runner.summary.summary_digest`);
    the summary's ``run_dir`` is then this folder (it may have been moved). Else
    ``(None, reason)`` with reason ``missing``, ``corrupt summary: <field and why>``,
    ``error run``, ``no log digest``, ``missing log``, ``log does not match``, ``no summary
    digest ...``, ``config.json is missing ...`` or ``summary does not match ...``."""
    run_dir = Path(run_dir)
    path = run_dir / SUMMARY_FILE
    if not path.exists() and not path.is_symlink():
        return None, "missing"
    try:
        summary, raw = load_summary(path)
    except SummaryError as exc:
        return None, f"corrupt summary: {exc}"
    if summary.status == "error":
        return None, "error run"
    why = _check_folder(run_dir, summary, raw)
    if why is not None:
        return None, why
    return replace(summary, run_dir=str(run_dir)), "finished"


def _done(cfg: EpisodeConfig) -> tuple[EpisodeSummary | None, str]:
    """:func:`verify_run`, and the run folder's ``config.json`` must be this config (a
    folder a different config finished, e.g. another planner with the same run names, is
    run again: ``config changed``). ``threads``, ``out_dir`` and ``planner.isolation`` are
    not part of the comparison (a moved sweep folder resumes as it is)."""
    assert cfg.out_dir is not None
    summary, why = verify_run(cfg.out_dir)
    if summary is None:
        return summary, why
    on_disk = read_config(Path(cfg.out_dir))
    if on_disk is None:
        return None, "config changed (config.json unreadable)"
    want = json.loads(json.dumps(cfg.resolved()))
    for d in (on_disk, want):
        d.pop("threads", None)
        d.pop("out_dir", None)
        if isinstance(d.get("planner"), dict):  # where the planner ran, not what it answered
            d["planner"].pop("isolation", None)
    if on_disk != want:
        return None, f"config changed ({_first_difference(on_disk, want)} differs)"
    return summary, why


def _first_difference(a: Any, b: Any, where: str = "") -> str:
    """The dotted path of the first place two JSON values differ (for messages)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key, _MISSING) != b.get(key, _MISSING):
                return _first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
    return where or "the config"


_MISSING = object()


def results_dir_of(configs: Sequence[EpisodeConfig]) -> Path | None:
    """The folder a sweep's ``results.csv`` goes to: the deepest folder holding every run
    folder (None when no run has an ``out_dir``)."""
    dirs = [str(Path(c.out_dir).resolve().parent) for c in configs if c.out_dir is not None]
    if not dirs:
        return None
    return Path(os.path.commonpath(dirs))


def _check_address(engine: str, address: str | None) -> None:
    """``address`` only with Ray: checked up front, since the in-process path never reaches
    :func:`~forte_torch.runner.engines.run_jobs` (which would refuse it too)."""
    if address is not None and engine != "ray":
        raise ConfigError(f"--address joins a Ray cluster; it needs --engine ray (got engine {engine!r})")


def _check_configs(configs: Sequence[EpisodeConfig]) -> None:
    """Before anything runs: every config validates as the workers will read it (one edited
    past validation, e.g. by ``model_copy``, would otherwise fail inside a worker mid-sweep),
    and the run names are unique."""
    for c in configs:
        try:
            EpisodeConfig.model_validate(c.resolved())
        except ConfigError as exc:
            raise ConfigError(f"sweep run {c.run_name!r} is not a valid episode config (nothing was run): "
                              f"{exc}") from None
    seen = Counter(c.run_name for c in configs)
    dupes = sorted(name for name, n in seen.items() if n > 1)
    if dupes:
        raise ConfigError(f"run names must be unique within a sweep; repeated: {', '.join(dupes[:5])}"
                          + (" ..." if len(dupes) > 5 else ""))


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
            process (:func:`~forte_torch.runner.loop.run_episodes`: batched estimator
            and MPPI calls, the same summaries as running each alone).
        progress, on_result: a tqdm bar (when tqdm is installed) and a per-run callback.
        results_dir, write_table: where ``results.csv`` goes (below).

    Resume is the engine's business nowhere: runs whose folders verify (:func:`verify_run`)
    are skipped before anything is submitted, so Ctrl-C and the same call again resumes on
    every engine; it raises :class:`~forte_torch.exceptions.Interrupted` with the runs
    finished (see :func:`_interrupted`). At the end (also after Ctrl-C or an error) the sweep writes
    ``results.csv`` (and ``results.parquet`` with pandas and pyarrow), one row per finished
    run, to ``results_dir`` (default: the folder that holds every run folder; see
    :mod:`forte_torch.runner.results`); ``write_table=False`` writes none.
    """
    from forte_torch.runner.engines import ENGINES, run_jobs

    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if engine not in ENGINES:
        list(run_jobs(_job, [], engine=engine))  # raises the unknown-engine error (a generator)
    _check_address(engine, address)
    if not isinstance(batch, int) or batch < 1:
        raise ConfigError(f"batch must be an integer >= 1 (runs stepped together), got {batch!r}")
    _check_configs(configs)
    _check_folders(configs, results_dir if write_table else None)
    summaries, todo, skipped, reasons = _split_finished(configs)
    damaged = list(reasons)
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
            results = run_jobs(_job, payload, engine=engine, workers=workers, address=address,
                               lost=_lost)
            try:
                for i, out in results:
                    for cfg, d in zip(jobs[i], out, strict=True):
                        record(cfg.run_name, _from_worker(cfg, d))
            finally:
                results.close()
    except KeyboardInterrupt:
        raise _interrupted(configs, todo, summaries, ran) from None
    finally:
        if bar is not None:
            bar.close()
        if write_table:
            _write_table(configs, summaries, results_dir)
    order = [c.run_name for c in configs]
    return SweepResult([summaries[n] for n in order if n in summaries], ran, skipped, damaged,
                       reasons)


def _interrupted(configs: Sequence[EpisodeConfig], todo: Sequence[EpisodeConfig],
                 summaries: dict[str, EpisodeSummary], ran: list[str]) -> Interrupted:
    """What a Ctrl-C of a sweep says. A worker may have finished runs whose summaries never
    reached this process: their folders verify, so they are counted (added to
    ``summaries`` and ``ran``), and ``results.csv`` holds them."""
    for cfg in todo:
        if cfg.run_name not in summaries and cfg.out_dir is not None:
            s, _ = _done(cfg)
            if s is not None:
                summaries[cfg.run_name] = s
                ran.append(cfg.run_name)
    done = sum(1 for c in configs if c.run_name in summaries)
    return Interrupted(f"{done} of {len(configs)} runs finished", finished=done, total=len(configs))


def _from_worker(cfg: EpisodeConfig, data: dict[str, Any]) -> EpisodeSummary:
    """A worker's summary dict, type-checked (one that does not check is an error run)."""
    try:
        return EpisodeSummary.from_dict(data)
    except SummaryError as exc:
        return _failed(cfg, f"SummaryError: the worker returned a bad summary: {exc}")


def _check_folders(configs: Sequence[EpisodeConfig], results_dir: str | Path | None) -> None:
    """Every run folder, the folders holding them and the results folder are usable
    (:func:`~forte_torch._safe_io.check_output_dir`), before any run starts."""
    dirs = {Path(c.out_dir) for c in configs if c.out_dir is not None}
    for d in sorted({d.parent for d in dirs}):
        check_output_dir(d, "out_dir", use="a sweep folder")
    for d in sorted(dirs):
        check_output_dir(d, "sweep run", use="a run folder")
    if results_dir is not None:
        check_output_dir(results_dir, "results_dir", use="a results folder")


def _split_finished(configs: Sequence[EpisodeConfig]) -> tuple[
        dict[str, EpisodeSummary], list[EpisodeConfig], list[str], dict[str, str]]:
    """``(summaries of finished runs, runs to do, skipped names, damaged name -> reason)``;
    each damaged run is logged as one warning line."""
    summaries: dict[str, EpisodeSummary] = {}
    todo: list[EpisodeConfig] = []
    skipped: list[str] = []
    damaged: dict[str, str] = {}
    for cfg in configs:
        s, why = _done(cfg)
        if s is not None:
            summaries[cfg.run_name] = s
            skipped.append(cfg.run_name)
        else:
            todo.append(cfg)
            if why not in ("missing", "error run"):  # a half-written or edited run: rerun it
                damaged[cfg.run_name] = why
                _log.warning("sweep: run %s is run again: %s", cfg.run_name, why)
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


def _summary_paths(root: Path) -> list[Path]:
    """Every path named ``summary.json`` under ``root``, whatever it is (a file, a link, a
    FIFO, a folder: its reader says what is wrong), sorted; linked folders are not entered."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        if SUMMARY_FILE in dirnames or SUMMARY_FILE in filenames:
            out.append(Path(dirpath) / SUMMARY_FILE)
        dirnames[:] = sorted(d for d in dirnames if d != SUMMARY_FILE)
    return sorted(out)


def summaries_in(paths: Sequence[str | Path], *,
                 skipped: list[tuple[str, str]] | None = None) -> list[EpisodeSummary]:
    """Every valid ``summary.json`` under the given run or sweep folders (sorted by path),
    each with ``run_dir`` set to the folder it is in.

    A summary that does not parse through the typed schema is left out, and so is one with
    a summary digest that does not match its folder (its step log or ``config.json``: an
    edited summary, or one copied from another run); with ``skipped`` given,
    ``(path, reason)`` is appended there for each one. A summary without a digest (an
    ``error`` run, or one written before summary digests) is read as it is.
    """
    found: list[tuple[Path, Path | None]] = []  # (summary path, the folder it was found under)
    for p in paths:
        p = Path(p)
        if p.name == SUMMARY_FILE and os.path.lexists(p) and not p.is_dir():
            found.append((p, None))  # named by the user: load_summary says what it is
        elif p.is_dir() and not os.path.lexists(p / SUMMARY_FILE):
            found.extend((f, p) for f in _summary_paths(p))
        elif p.is_dir():
            found.append((p / SUMMARY_FILE, p))
        else:
            raise ConfigError(f"{str(p)!r} is neither a run folder nor a sweep folder")
    out = []
    for f, root in found:
        try:
            summary, raw = load_summary(f, root=root)
        except SummaryError as exc:
            why: str | None = str(exc)
        else:
            why = (_check_folder(f.parent, summary, raw)
                   if summary.summary_digest is not None else None)
        if why is None:
            out.append(replace(summary, run_dir=str(f.parent)))
        elif skipped is not None:
            skipped.append((str(f), why))
    return out
