"""Estimator configuration: the one source of the estimators' defaults (no torch import).

The closed loop nests :class:`EstimatorConfig` itself, so ``EstimatorConfig()`` is exactly
what ``forte run`` runs: the riemannian estimator with the normalised step. The paper's
fixed-η eq. (2) is the named option ``step="paper"``; the two step rules have separately
named rates, ``eta`` (η, fixed) and ``eta0`` (η₀, the normalised gain).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from forte_torch.exceptions import ConfigError
from forte_torch.types import DEFAULT_PRIOR_LEVELS, OptionEnum, StiffnessLevel

__all__ = [
    "DEFAULT_ETA0_NORMALIZED",
    "DEFAULT_ETA_DIAGONAL",
    "DEFAULT_ETA_EUCLIDEAN",
    "DEFAULT_ETA_RIEMANNIAN",
    "EstimatorConfig",
    "EstimatorKind",
    "PriorLevels",
    "PriorTopology",
    "StepRule",
    "parse_topology",
]

#: The paper's learning rate η of eq. (2).
DEFAULT_ETA_RIEMANNIAN = 5e-3
#: Learning rate of the Euclidean ablation (gradient step on Σ, then an eigenvalue clip).
DEFAULT_ETA_EUCLIDEAN = 250.0
#: Learning rate of the diagonal ablation (log-parametrised).
DEFAULT_ETA_DIAGONAL = DEFAULT_ETA_RIEMANNIAN
#: Default η₀ of the normalised (scale-invariant) riemannian step.
DEFAULT_ETA0_NORMALIZED = 0.5

PriorTopology = tuple[StiffnessLevel, StiffnessLevel, StiffnessLevel]


class EstimatorKind(OptionEnum):
    """The three estimators of the ablation."""

    RIEMANNIAN = "riemannian"
    EUCLIDEAN_CLIPPED = "euclidean_clipped"
    DIAGONAL = "diagonal"

    @classmethod
    def option_name(cls) -> str:
        return "estimator"


class StepRule(OptionEnum):
    """How the learning rate of an update is chosen.

    ``normalized``: riemannian only, η = η₀ / max(‖Σ̂δ‖², ‖Σ̂^½e‖‖Σ̂^½δ‖)
    (:func:`forte_torch.estimation.normalized_eta`): scale-invariant, every log-eigen step
    bounded by η₀. ``paper``: the fixed η of the paper's eq. (2) (and the fixed rates of the
    two ablations).
    """

    NORMALIZED = "normalized"
    PAPER = "paper"

    @classmethod
    def option_name(cls) -> str:
        return "estimator step"


_DEFAULT_ETA = {
    EstimatorKind.RIEMANNIAN: DEFAULT_ETA_RIEMANNIAN,
    EstimatorKind.EUCLIDEAN_CLIPPED: DEFAULT_ETA_EUCLIDEAN,
    EstimatorKind.DIAGONAL: DEFAULT_ETA_DIAGONAL,
}


@dataclass(frozen=True, kw_only=True)
class PriorLevels:
    """Stiffness [N/m] of each prior level. Defaults: LOW 50, MEDIUM 200, HIGH 800."""

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    values: Mapping[StiffnessLevel, float] = field(default_factory=lambda: dict(DEFAULT_PRIOR_LEVELS))

    def __post_init__(self) -> None:
        vals = {StiffnessLevel.parse(k): float(v) for k, v in self.values.items()}
        missing = [lvl.value for lvl in StiffnessLevel if lvl not in vals]
        if missing:
            raise ConfigError(f"prior levels missing {', '.join(missing)}; give LOW, MEDIUM and HIGH")
        bad = {k.value: v for k, v in vals.items() if not (math.isfinite(v) and v > 0)}
        if bad:
            raise ConfigError(f"prior levels must be finite and > 0 N/m, got {bad}")
        object.__setattr__(self, "values", vals)

    def __getitem__(self, level: StiffnessLevel | str) -> float:
        return self.values[StiffnessLevel.parse(level)]


def parse_topology(topology: Sequence[StiffnessLevel | str] | StiffnessLevel | str) -> PriorTopology:
    """Three per-axis levels; a single level means all three axes."""
    if isinstance(topology, str | StiffnessLevel):
        topology = (topology,) * 3
    levels = tuple(StiffnessLevel.parse(t) for t in topology)
    if len(levels) != 3:
        raise ConfigError(f"a prior topology has one level per axis (3), got {len(levels)}")
    return levels  # type: ignore[return-value]


def _rate(name: str, value: Any) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    v = float(value) if ok else math.nan
    if not (math.isfinite(v) and 0 < v <= 1e6):
        raise ConfigError(f"estimator.{name} must be a finite number in (0, 1e6], got {value!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """Configuration of a stiffness estimator (standalone and in the loop).

    Attributes:
        kind: ``riemannian`` (eq. 2), ``euclidean_clipped`` or ``diagonal``.
        step: ``normalized`` or ``paper`` (see :class:`StepRule`); None picks
            ``normalized`` for riemannian (the fixed η = 5e-3 diverges at k = 800 in the
            loop and needs hundreds of contact steps at k = 50) and ``paper`` for the
            ablations, which have no normalised step.
        eta: the fixed learning rate η of ``step="paper"``; None picks the kind's default
            (riemannian 5e-3 as the paper, euclidean_clipped 250, diagonal 5e-3).
        eta0: the gain η₀ of ``step="normalized"`` (0.5): every step moves a log-eigenvalue
            by at most η₀.
        floor: eigenvalue floor [N/m] (floating-point safety only for eq. 2), in (0, 1e3].
        step_clip: riemannian only: optional per-step relative clip in (0, 1) (authors': 0.025).
        eig_max: euclidean_clipped only: upper eigenvalue clip [N/m].
        gain_decay: the normalised step's gain schedule: the n-th update since the estimate
            was set (the prior, or a revision that resets it) uses
            ``max(eta0_min, eta0 / (1 + n / gain_decay))``. With a constant η₀ = 0.5 every
            reading moves the estimate by half its own error, so per-reading noise (the
            cap's damping at k = 25 spreads F/δ by ±20 %) stays on the estimate at about
            ±11 %. None: 20 under ``step="normalized"``, 0 (off) under ``step="paper"``;
            0: a constant rate (the estimator before issue 21).
        eta0_min: the schedule's floor in (0, eta0] (0.05), so the estimate still follows
            a stiffness that changes.
        prior: per-axis prior levels. None: the first plan's ``stiffness_prior`` in the loop;
            MEDIUM on every axis (the paper's start) for a standalone estimator.
        levels: stiffness of each prior level.
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    kind: EstimatorKind | str = EstimatorKind.RIEMANNIAN
    step: StepRule | str | None = None
    eta: float | None = None
    eta0: float = DEFAULT_ETA0_NORMALIZED
    floor: float = 0.1
    step_clip: float | None = None
    eig_max: float = 1e5
    gain_decay: float | None = None
    eta0_min: float = 0.05
    prior: tuple[StiffnessLevel | str, ...] | StiffnessLevel | str | None = None
    levels: PriorLevels = field(default_factory=PriorLevels)

    def __post_init__(self) -> None:
        try:
            kind = EstimatorKind.parse(self.kind)
        except ConfigError as exc:
            raise ConfigError(f"estimator.kind: {exc}") from None
        object.__setattr__(self, "kind", kind)
        if self.step is None:
            step = StepRule.NORMALIZED if kind is EstimatorKind.RIEMANNIAN else StepRule.PAPER
        else:
            try:
                step = StepRule.parse(self.step)
            except ConfigError as exc:
                raise ConfigError(f"estimator.step: {exc}") from None
        if step is StepRule.NORMALIZED and kind is not EstimatorKind.RIEMANNIAN:
            raise ConfigError(f"estimator.step 'normalized' applies to kind 'riemannian' only; "
                              f"kind {kind.value!r} accepts step 'paper' (its fixed rate eta)")
        object.__setattr__(self, "step", step)
        object.__setattr__(self, "eta", _rate("eta", _DEFAULT_ETA[kind] if self.eta is None else self.eta))
        object.__setattr__(self, "eta0", _rate("eta0", self.eta0))
        if not (isinstance(self.floor, int | float) and 0 < self.floor <= 1e3):
            raise ConfigError(f"estimator.floor must lie in (0, 1e3] N/m, got {self.floor!r}")
        if self.step_clip is not None:
            if kind is not EstimatorKind.RIEMANNIAN:
                raise ConfigError("estimator.step_clip applies to kind 'riemannian' only")
            if not 0 < self.step_clip < 1:
                raise ConfigError(f"estimator.step_clip must lie in (0, 1), got {self.step_clip!r}")
        decay = (20.0 if step is StepRule.NORMALIZED else 0.0) if self.gain_decay is None else self.gain_decay
        if not (isinstance(decay, int | float) and not isinstance(decay, bool) and math.isfinite(decay)
                and 0 <= decay <= 1e6):
            raise ConfigError(f"estimator.gain_decay must be a number of updates in [0, 1e6] (0: off), "
                              f"got {self.gain_decay!r}")
        if decay > 0 and step is not StepRule.NORMALIZED:
            raise ConfigError("estimator.gain_decay applies to step 'normalized' only; "
                              f"step {step.value!r} accepts gain_decay 0 (its fixed rate eta)")
        object.__setattr__(self, "gain_decay", float(decay))
        if not (isinstance(self.eta0_min, int | float) and 0 < self.eta0_min <= self.eta0):
            raise ConfigError(f"estimator.eta0_min must lie in (0, eta0={self.eta0:g}], got {self.eta0_min!r}")
        if not self.eig_max > self.floor:
            raise ConfigError(f"estimator.eig_max ({self.eig_max}) must exceed floor ({self.floor})")
        if self.prior is not None:
            object.__setattr__(self, "prior", parse_topology(self.prior))
        if isinstance(self.levels, Mapping):
            object.__setattr__(self, "levels", PriorLevels(values=self.levels))

    @property
    def normalized(self) -> bool:
        """Whether the normalised step is in force."""
        return self.step is StepRule.NORMALIZED

    @property
    def rate(self) -> float:
        """The rate of the step rule in force: η₀ (normalized) or η (paper)."""
        return float(self.eta0 if self.normalized else self.eta)  # type: ignore[arg-type]

    def gain(self, n_updates: int) -> float:
        """The rate of the ``n_updates``-th update since the estimate was set: η₀ under the
        normalised step's schedule (:attr:`gain_decay`), else :attr:`rate`."""
        if not self.gain_decay:
            return self.rate
        return max(float(self.eta0_min), float(self.eta0) / (1.0 + n_updates / float(self.gain_decay)))

    @property
    def topology(self) -> PriorTopology:
        """``prior``, or MEDIUM on every axis when None."""
        return self.prior if self.prior is not None else parse_topology(StiffnessLevel.MEDIUM)  # type: ignore[return-value]

    @property
    def label(self) -> str:
        """``kind`` plus ``+normalized`` under the normalised step (run summaries)."""
        return self.kind.value + ("+normalized" if self.normalized else "")  # type: ignore[union-attr]
