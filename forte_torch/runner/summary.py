"""What an episode did: the running statistics of the evaluation and the typed summary.

Evaluation (the paper's): a step is in band when, in a phase after the first, the EE is in
contact and F_n lies in the task band (the family's evaluation band, else the active phase's
band) and F_n >= ``monitor.in_band_min_force_N``. Success is ``success_consecutive`` such
steps in a row.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from pydantic import ValidationError

from forte_torch.exceptions import SummaryError
from forte_torch.runner.records import jsonable

__all__ = [
    "STATUSES",
    "EpisodeStats",
    "EpisodeSummary",
    "finish_episode",
    "load_summary",
    "rel_error",
    "round_record",
    "round_value",
    "summary_digest",
]

#: Every ``status`` an episode ends with (see :class:`EpisodeSummary`).
STATUSES = ("success", "budget", "plan_error", "infeasible", "plant_error", "error")


@dataclass(frozen=True, kw_only=True)
class EpisodeSummary:
    """What one episode did (``summary.json``).

    Attributes:
        name, scene, scene_params, seed, planner, estimator, keep_matrix, use_validator:
            what ran.
        status: ``success`` | ``budget`` (ran out of steps) | ``plan_error`` (no first
            plan) | ``infeasible`` (the first plan's contact mode needs more force than the
            robot can exert) | ``plant_error`` (the physics blew up; ``error`` says how) | ``error``
            (the run raised; a sweep records it and goes on).
        success: 20 (``success_consecutive``) consecutive in-band steps reached.
        steps: control steps applied. success_step: the step index of success (None).
        steps_in_band: in-band steps before the end; in_band_ratio = steps_in_band / steps.
        max_consecutive_in_band: the longest in-band streak.
        max_force_n: the largest sensed F_n [N]; max_force_n_true: the largest ground-truth
            hand-object normal force [N].
        first_contact_step: first step in contact (None: never).
        hold_steps, hold_in_band_steps, hold_in_band_ratio: with ``stop_on_success`` false
            or ``hold_after_success`` > 0, the steps run after the success step, how many of them were in band, and their
            ratio (None: no step after success).
        press_step: first step in a phase after the first (None: never).
        band: the task band [N] used for evaluation; target_force: F* [N].
        k_true: the declared stiffness along the press axis [N/m] (None: none declared).
        revisions_model, revisions_rule, planner_calls, planner_failures, events: revision
            bookkeeping (``events`` counts monitor events and planner failures by name).
        sigma_hat: final estimate (3, 3) [N/m]; sigma_eig: its eigenvalues, ascending.
        sigma_press: final n^T Sigma_hat n [N/m]; sigma_press_rel_error: (sigma_press - k)/k.
        sigma_press_at_success, sigma_press_rel_error_at_success: the same at success.
        estimator_updates: contact steps that updated Sigma_hat.
        error: the error message (plant_error / plan_error / error).
        required_force_n, available_force_n: the family's force-budget check of the first
            plan: the least force its contact mode needs and what the robot can exert in
            that direction at the contact pose [N] (None where the family does not judge;
            a need no force meets, a box that tips at any normal force, is ``"inf"``);
            feasibility: that verdict in words. ``status: "infeasible"`` when the check
            rejected the plan (``check_feasibility``).
        plan_source: where the first plan came from (the planner's record of it: a cache
            planner's entry ``cache_file``, ``cache_match`` ``exact`` or ``nearest`` and the
            facts distance ``cache_distance``; a plan file; a sample's seed), or None.
        lift_m, final_lift_m, max_tilt_deg, max_wall_force_n, final_wall_gap_m: the box
            families' ground truth over the episode (the largest and the final
            centre-of-mass rise [m], the largest tilt [deg], the largest wall-normal force
            [N], the final wall gap [m]); None for other families.
        friction: the box-wall and hand-box friction where the episode lifts a body: the
            declared ``mu_wall`` and ``mu_hand``, and with ``control.friction=estimated`` the
            prior, the final estimates (``mu_wall_est``, ``mu_hand_est``) and the estimator's
            reading counts; None elsewhere.
        log_lines, log_digest: the number of lines and the sha256 of ``steps.jsonl`` as
            written; a sweep counts a run as finished only when the log on disk matches.
        summary_digest: the sha256 of this summary's content (every field but ``run_dir``
            and itself, so the log digest too) and of the run's config (``config.json`` less
            its ``out_dir``): :func:`summary_digest`. A sweep counts a run as finished only
            when it matches the files on disk, so an edited summary, or a log and summary
            copied from another run, is run again. None: an ``error`` run, or a summary
            written before summary digests.
        run_dir: the run folder (None without ``out_dir``).
        timing: wall-clock numbers (not part of the deterministic summary).

    Read back with :meth:`from_dict` or :func:`load_summary`: every field is type-checked
    (strictly: ``"5"`` is not an int), so a bad summary is one :class:`SummaryError`.
    """

    # the typed schema from_dict checks: strict types, no unknown fields, finite numbers
    __pydantic_config__: ClassVar[dict[str, Any]] = {
        "strict": True, "extra": "forbid", "allow_inf_nan": False}

    name: str
    scene: str
    scene_params: dict[str, Any]
    seed: int
    planner: str
    estimator: str
    keep_matrix: bool
    use_validator: bool
    status: str
    success: bool
    steps: int
    success_step: int | None
    steps_in_band: int
    in_band_ratio: float
    max_consecutive_in_band: int
    max_force_n: float
    max_force_n_true: float
    first_contact_step: int | None
    press_step: int | None
    band: tuple[float, float] | None
    target_force: float | None
    k_true: float | None
    revisions_model: int
    revisions_rule: int
    planner_calls: int
    planner_failures: int
    events: dict[str, int]
    sigma_hat: list[list[float]]
    sigma_eig: list[float]
    sigma_press: float
    sigma_press_rel_error: float | None
    sigma_press_at_success: float | None
    sigma_press_rel_error_at_success: float | None
    estimator_updates: int
    error: str | None = None
    required_force_n: float | Literal["inf"] | None = None
    available_force_n: float | None = None
    feasibility: str | None = None
    lift_m: float | None = None
    final_lift_m: float | None = None
    max_tilt_deg: float | None = None
    max_wall_force_n: float | None = None
    final_wall_gap_m: float | None = None
    friction: dict[str, Any] | None = None
    plan_source: dict[str, Any] | None = None
    hold_steps: int = 0
    hold_in_band_steps: int = 0
    hold_in_band_ratio: float | None = None
    log_lines: int | None = None
    log_digest: str | None = None
    summary_digest: str | None = None
    run_dir: str | None = None
    timing: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return jsonable(asdict(self))

    def deterministic(self) -> dict[str, Any]:
        """:meth:`to_dict` without the wall-clock numbers, the folder and the summary digest
        (which covers both; for comparisons)."""
        d = self.to_dict()
        d.pop("timing")
        d.pop("run_dir")
        d.pop("summary_digest")
        return d

    @classmethod
    def failed(cls, cfg: Any, error: str) -> EpisodeSummary:
        """The summary of a run that raised (``status="error"``): what ran, and why not."""
        return cls(
            name=cfg.run_name, scene=cfg.scene, scene_params=dict(cfg.scene_params), seed=cfg.seed,
            planner=cfg.planner.name, estimator=cfg.estimator.label, keep_matrix=cfg.keep_matrix,
            use_validator=cfg.use_validator, status="error", success=False, steps=0,
            success_step=None, steps_in_band=0, in_band_ratio=0.0, max_consecutive_in_band=0,
            max_force_n=0.0, max_force_n_true=0.0, first_contact_step=None, press_step=None,
            band=None, target_force=None, k_true=None, revisions_model=0, revisions_rule=0,
            planner_calls=0, planner_failures=0, events={}, sigma_hat=[], sigma_eig=[],
            sigma_press=0.0, sigma_press_rel_error=None, sigma_press_at_success=None,
            sigma_press_rel_error_at_success=None, estimator_updates=0, error=error,
            run_dir=cfg.out_dir)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeSummary:
        """The summary in ``data`` (as :meth:`to_dict` gives it), every field type-checked;
        raises :class:`SummaryError` naming the first bad field and what it accepts."""
        if not isinstance(data, Mapping):
            raise SummaryError(f"a summary is a JSON object of fields, got {_kind(data)}")
        try:  # JSON mode: an object is the dataclass, an array a tuple (strict otherwise)
            text = json.dumps(dict(data), allow_nan=True)
        except (TypeError, ValueError) as exc:
            raise SummaryError(f"a summary holds JSON data only: {exc}") from None
        try:
            summary = _adapter().validate_json(text)
        except ValidationError as exc:
            raise SummaryError(_explain(exc)) from None
        if summary.status not in STATUSES:
            raise SummaryError(f"field 'status': {summary.status!r} is not a status; "
                               f"accepted: {', '.join(STATUSES)}")
        if summary.sigma_hat and not (len(summary.sigma_hat) == 3
                                      and all(len(row) == 3 for row in summary.sigma_hat)):
            raise SummaryError("field 'sigma_hat': a 3x3 matrix (or [] for a failed run) is "
                               f"accepted, got {_short(summary.sigma_hat)}")
        if summary.sigma_eig and len(summary.sigma_eig) != 3:
            raise SummaryError("field 'sigma_eig': 3 eigenvalues (or [] for a failed run) are "
                               f"accepted, got {_short(summary.sigma_eig)}")
        return summary


_ADAPTER: Any = None


def _adapter() -> Any:
    global _ADAPTER
    if _ADAPTER is None:
        from pydantic import TypeAdapter

        _ADAPTER = TypeAdapter(EpisodeSummary)
    return _ADAPTER


def _kind(value: Any) -> str:
    return {list: "a list", str: "a string", type(None): "null", bool: "a boolean",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)


def _short(value: Any, n: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= n else text[:n - 3] + "..."


def _explain(exc: ValidationError) -> str:
    """The first problem of a summary's validation error, in one line."""
    errors = exc.errors(include_url=False)
    err = errors[0]
    where = ".".join(str(p) for p in err.get("loc", ())) or "summary"
    kind = err.get("type", "")
    if kind in ("unexpected_keyword_argument", "extra_forbidden"):
        line = f"unknown field {where!r}; accepted: the fields of EpisodeSummary"
    elif kind in ("missing", "missing_argument"):
        line = f"field {where!r} is missing"
    else:
        msg = str(err.get("msg", "invalid"))
        line = f"field {where!r}: {msg[0].lower() + msg[1:]}, got {_short(err.get('input'))}"
    more = len(errors) - 1
    return line + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")


def summary_digest(summary: Mapping[str, Any], config: Mapping[str, Any]) -> str:
    """sha256 (hex) of a summary's content and its run's config, as JSON data: every field
    of ``summary`` but ``run_dir`` and ``summary_digest``, every field of ``config`` but
    ``out_dir`` (the two paths that change when a sweep folder is moved)."""
    body = {k: v for k, v in summary.items() if k not in ("run_dir", "summary_digest")}
    cfg = {k: v for k, v in config.items() if k != "out_dir"}
    text = json.dumps(jsonable({"summary": body, "config": cfg}), sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load_summary(path: str | Path, *, root: str | Path | None = None) -> tuple[EpisodeSummary, dict[str, Any]]:
    """``(summary, the JSON object as read)`` of a ``summary.json``; raises
    :class:`SummaryError` in one line for a file that is not there or not a regular file (a
    symlink, a FIFO, a device, a folder: none is followed or opened), bigger than 4 MiB, not
    UTF-8, not JSON, holding NaN or an infinity, not a JSON object, or with a field of the
    wrong type. ``root``: the folder the search started from; a link above the file that
    leads out of it is refused too."""
    from forte_torch._safe_io import LIMITS, UnreadableFileError, UnsafePathError, read_json

    path = Path(path)
    try:
        data = read_json(path, what="summary", limit=LIMITS["summary"], root=root)
    except (UnreadableFileError, UnsafePathError) as exc:
        raise SummaryError(_after_name(str(exc), path)) from None
    return EpisodeSummary.from_dict(data), data


def _after_name(text: str, path: Path) -> str:
    """A reader's error about ``path`` as ``summary.json <why>`` (the file's name, not its
    whole path: the caller names the folder)."""
    head = f"{str(path)!r} "
    return f"{path.name} {text.split(head, 1)[1]}" if head in text else text


def _need(required_n: float) -> float | str:
    """A force-budget check's need [N] as a summary writes it: rounded, and ``"inf"`` where
    no force meets it (JSON has no infinity, and null would read as 'not computed')."""
    value = float(required_n)
    return "inf" if value == math.inf else round_value(value)


def round_value(x: Any, nd: int = 6) -> Any:
    """``x`` as JSON-ready data, floats rounded to ``nd`` places (non-finite -> None)."""
    t = type(x)
    if t is float:  # the common leaves first: a step record holds hundreds of floats
        return round(x, nd) if math.isfinite(x) else None
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().tolist()
    elif isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, list):
        return [(round(v, nd) if math.isfinite(v) else None) if type(v) is float else round_value(v, nd)
                for v in x]
    if isinstance(x, float):
        return round(x, nd) if math.isfinite(x) else None
    return x


def round_record(rec: Mapping[str, Any]) -> dict[str, Any]:
    """A step record with every float rounded (nested mappings too)."""
    return {k: round_record(v) if isinstance(v, Mapping) else round_value(v) for k, v in rec.items()}


def rel_error(value: float | None, k: float | None) -> float | None:
    """(value - k) / k, or None when either is missing."""
    if value is None or k is None:
        return None
    return (value - k) / k


@dataclass
class EpisodeStats:
    """Running statistics of the evaluation (see the module docstring)."""

    consecutive: int = 0
    best_streak: int = 0
    in_band_steps: int = 0
    max_force: float = 0.0
    max_force_true: float = 0.0
    first_contact: int | None = None
    press_step: int | None = None
    success_step: int | None = None
    sigma_at_success: float | None = None
    hold_steps: int = 0
    hold_in_band_steps: int = 0

    def observe(self, t: int, f_n: float, in_contact: bool, phase_idx: int, in_band: bool,
                success: Callable[[int], bool], *, valid: bool = True) -> None:
        """Count one step; ``success(streak)`` is the family's verdict on the in-band streak.
        A step without a valid reading (NaN) neither extends nor breaks the streak."""
        if f_n == f_n:  # a NaN reading never becomes the maximum
            self.max_force = max(self.max_force, f_n)
        if in_contact and self.first_contact is None:
            self.first_contact = t
        if phase_idx > 0 and self.press_step is None:
            self.press_step = t
        if self.success_step is not None and t > self.success_step:  # holding after success
            self.hold_steps += 1
            self.hold_in_band_steps += int(valid and in_band)
            return
        if self.success_step is not None or not valid:
            return
        self.consecutive = self.consecutive + 1 if in_band else 0
        self.in_band_steps += int(in_band)
        self.best_streak = max(self.best_streak, self.consecutive)
        if success(self.consecutive):
            self.success_step = t


def finish_episode(ep: Any, *, status: str, error: str | None, steps: int,
                   sigma: torch.Tensor) -> EpisodeSummary:
    """Build the summary of a finished :class:`~forte_torch.runner.episode.Episode` and write
    its plots, video and ``summary.json`` into the run folder (if any)."""
    from forte_torch.runner.records import (
        PLOT_FILE,
        SUMMARY_FILE,
        VIDEO_FILE,
        plot_episode,
        write_json,
    )

    cfg, run_dir, stats, counts, timing = ep.cfg, ep.run_dir, ep.stats, ep.counts, ep.timing
    facts, band, k_true, records = ep.facts, ep.band, ep.facts.declared_stiffness, ep.log.records
    if ep.video is not None and run_dir is not None:
        ep.video.write(run_dir / VIDEO_FILE)
    n = torch.tensor(facts.press_axis, dtype=torch.float64)
    sig_press = float(n @ sigma @ n)
    wall = time.perf_counter() - ep.t_start
    tdict = {k: round(v, 4) for k, v in timing.items()}
    tdict["wall_s"] = round(wall, 4)
    tdict["steps_per_s"] = round(steps / wall, 2) if wall > 0 else 0.0
    est_updates = sum(1 for r in records if r.get("est_updated"))
    feas = ep.feasibility
    task_fields = ep.family.summary_fields(ep.task_steps, facts)
    summary = EpisodeSummary(
        name=cfg.run_name, scene=cfg.scene, scene_params=dict(cfg.scene_params), seed=cfg.seed,
        planner=cfg.planner.name, estimator=cfg.estimator.label,
        keep_matrix=cfg.keep_matrix, use_validator=cfg.use_validator, status=status,
        success=stats.success_step is not None, steps=steps, success_step=stats.success_step,
        steps_in_band=stats.in_band_steps,
        in_band_ratio=round(stats.in_band_steps / steps, 6) if steps else 0.0,
        max_consecutive_in_band=stats.best_streak, max_force_n=round(stats.max_force, 6),
        max_force_n_true=round(stats.max_force_true, 6),
        first_contact_step=stats.first_contact, press_step=stats.press_step,
        band=band, target_force=facts.target_force, k_true=k_true,
        revisions_model=ep.plans.revisions_model, revisions_rule=ep.plans.revisions_rule,
        planner_calls=ep.plans.planner_calls,
        planner_failures=counts.get("planner_failure", 0), events=dict(sorted(counts.items())),
        sigma_hat=round_value(sigma.tolist()), sigma_eig=round_value(torch.linalg.eigvalsh(sigma).tolist()),
        sigma_press=round(sig_press, 6), sigma_press_rel_error=round_value(rel_error(sig_press, k_true)),
        sigma_press_at_success=round_value(stats.sigma_at_success),
        sigma_press_rel_error_at_success=round_value(rel_error(stats.sigma_at_success, k_true)),
        estimator_updates=est_updates, error=error,
        required_force_n=_need(feas.required_N) if feas is not None else None,
        available_force_n=round_value(float(feas.budget_N)) if feas is not None else None,
        feasibility=feas.message if feas is not None else None, **task_fields,
        friction=ep.friction_summary(), plan_source=getattr(ep, "plan_source", None),
        hold_steps=stats.hold_steps, hold_in_band_steps=stats.hold_in_band_steps,
        hold_in_band_ratio=round(stats.hold_in_band_steps / stats.hold_steps, 6) if stats.hold_steps else None,
        log_lines=ep.log.lines,
        log_digest=ep.log.digest, run_dir=str(run_dir) if run_dir is not None else None, timing=tdict,
    )
    summary = replace(summary, summary_digest=summary_digest(summary.to_dict(), cfg.resolved()))
    if run_dir is not None:
        if cfg.plots and records:
            steps_only = [r for r in records if "sigma_press" in r]
            if steps_only:
                plot_episode(run_dir / PLOT_FILE, steps_only, k_true=k_true, band=band,
                             title=f"{summary.name}: {status}")
        write_json(run_dir / SUMMARY_FILE, summary.to_dict())
    return summary
