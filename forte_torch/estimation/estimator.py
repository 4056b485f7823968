"""Stateful estimator wrapper: holds a batch of estimates and counters, calls the pure update.

    est = StiffnessEstimator(EstimatorConfig(kind="riemannian"), batch_shape=(4,))
    step = est.update(force, delta, mask=in_contact)   # force, delta: (4, 3)
    est.stiffness                                       # (4, 3, 3)

State lives in ``nn.Module`` buffers, so ``.to(device, dtype)`` moves it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from forte_torch.estimation.base import EstimatorKind, UpdateResult
from forte_torch.estimation.diagonal import DEFAULT_ETA_DIAGONAL, diagonal_update
from forte_torch.estimation.euclidean import DEFAULT_ETA_EUCLIDEAN, euclidean_clipped_update
from forte_torch.estimation.priors import PriorLevels, PriorTopology, parse_topology, prior_matrix
from forte_torch.estimation.riemannian import (
    DEFAULT_ETA_RIEMANNIAN,
    normalized_eta,
    riemannian_update,
)
from forte_torch.exceptions import ConfigError, ShapeError
from forte_torch.spd.functional import check_spd
from forte_torch.types import StiffnessLevel

__all__ = ["DEFAULT_ETA0_NORMALIZED", "EstimatorConfig", "EstimatorStep", "StiffnessEstimator", "update_function"]

#: Default η₀ of the normalised (scale-invariant) riemannian step.
DEFAULT_ETA0_NORMALIZED = 0.5

_DEFAULT_ETA = {
    EstimatorKind.RIEMANNIAN: DEFAULT_ETA_RIEMANNIAN,
    EstimatorKind.EUCLIDEAN_CLIPPED: DEFAULT_ETA_EUCLIDEAN,
    EstimatorKind.DIAGONAL: DEFAULT_ETA_DIAGONAL,
}


@dataclass(frozen=True, kw_only=True)
class EstimatorConfig:
    """Configuration of a stiffness estimator.

    Attributes:
        kind: ``riemannian`` (eq. 2), ``euclidean_clipped`` or ``diagonal``.
        eta: learning rate; ``None`` picks the kind's default (5e-3, 250, 5e-3).
        floor: eigenvalue floor [N/m] (floating-point safety only for eq. 2).
        step_clip: riemannian only: optional per-step relative clip (authors': 0.025).
        normalized: riemannian only: use the scale-invariant, bounded step
            ``η = eta / max(‖Σ̂δ‖², ‖Σ̂^½e‖‖Σ̂^½δ‖)`` (see
            :func:`forte_torch.estimation.normalized_eta`); ``eta`` is then η₀
            (default 0.5). Off by default: the paper's eq. (2) uses a fixed η.
        eig_max: euclidean_clipped only: upper eigenvalue clip [N/m].
        prior: per-axis prior topology (the paper starts at MEDIUM on every axis).
        levels: stiffness of each prior level.
    """

    kind: EstimatorKind | str = EstimatorKind.RIEMANNIAN
    eta: float | None = None
    floor: float = 0.1
    step_clip: float | None = None
    normalized: bool = False
    eig_max: float = 1e5
    prior: tuple[StiffnessLevel | str, ...] | StiffnessLevel | str = StiffnessLevel.MEDIUM
    levels: PriorLevels = field(default_factory=PriorLevels)

    def __post_init__(self) -> None:
        kind = EstimatorKind.parse(self.kind)
        object.__setattr__(self, "kind", kind)
        if self.normalized and kind is not EstimatorKind.RIEMANNIAN:
            raise ConfigError("normalized applies to the riemannian estimator only")
        default = DEFAULT_ETA0_NORMALIZED if self.normalized else _DEFAULT_ETA[kind]
        eta = default if self.eta is None else float(self.eta)
        if not (math.isfinite(eta) and eta > 0):
            raise ConfigError(f"eta must be a finite number > 0, got {self.eta}")
        object.__setattr__(self, "eta", eta)
        if not self.floor > 0:
            raise ConfigError(f"floor must be > 0 N/m, got {self.floor}")
        if self.step_clip is not None:
            if kind is not EstimatorKind.RIEMANNIAN:
                raise ConfigError("step_clip applies to the riemannian estimator only")
            if not 0 < self.step_clip < 1:
                raise ConfigError(f"step_clip must be in (0, 1), got {self.step_clip}")
        if not self.eig_max > self.floor:
            raise ConfigError(f"eig_max ({self.eig_max}) must exceed floor ({self.floor})")
        object.__setattr__(self, "prior", parse_topology(self.prior))


class EstimatorStep(NamedTuple):
    """Result of :meth:`StiffnessEstimator.update`: the new estimate and what happened."""

    stiffness: torch.Tensor  # (..., 3, 3)
    updated: torch.Tensor  # (...,) bool
    nonfinite: torch.Tensor  # (...,) bool
    floored: torch.Tensor  # (...,) bool


def update_function(config: EstimatorConfig) -> Callable[..., UpdateResult]:
    """The pure update of ``config.kind`` with its options bound (resolved once)."""
    kind = EstimatorKind.parse(config.kind)
    if kind is EstimatorKind.RIEMANNIAN and config.normalized:
        def fn(s, f, d, *, eta, mask=None):
            return riemannian_update(
                s, f, d, eta=normalized_eta(s, f, d, eta), mask=mask, floor=config.floor, step_clip=config.step_clip
            )
    elif kind is EstimatorKind.RIEMANNIAN:
        def fn(s, f, d, *, eta, mask=None):
            return riemannian_update(s, f, d, eta=eta, mask=mask, floor=config.floor, step_clip=config.step_clip)
    elif kind is EstimatorKind.EUCLIDEAN_CLIPPED:
        def fn(s, f, d, *, eta, mask=None):
            return euclidean_clipped_update(s, f, d, eta=eta, mask=mask, floor=config.floor, eig_max=config.eig_max)
    else:
        def fn(s, f, d, *, eta, mask=None):
            return diagonal_update(s, f, d, eta=eta, mask=mask, floor=config.floor)
    return fn


class StiffnessEstimator(nn.Module):
    """A batch of stiffness estimators of one kind.

    Args:
        config: the estimator configuration.
        batch_shape: leading dims of the batch, e.g. ``()`` for one estimator, ``(B,)``.
        initial: optional (…, 3, 3) SPD start (default: the prior matrix). Checked.
        dtype, device: of the state.

    Buffers: ``stiffness`` (*batch, 3, 3), ``prior_stiffness`` (3, 3), and the counters
    ``n_updates``, ``n_nonfinite``, ``n_floored`` (*batch) int64.
    """

    stiffness: torch.Tensor
    prior_stiffness: torch.Tensor
    n_updates: torch.Tensor
    n_nonfinite: torch.Tensor
    n_floored: torch.Tensor

    def __init__(
        self,
        config: EstimatorConfig | None = None,
        *,
        batch_shape: Sequence[int] = (),
        initial: torch.Tensor | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.config = config or EstimatorConfig()
        self._update = update_function(self.config)
        self.batch_shape = tuple(int(b) for b in batch_shape)
        self.topology: PriorTopology = self.config.prior  # type: ignore[assignment]
        prior = prior_matrix(self.topology, self.config.levels, dtype=dtype, device=device)
        self.register_buffer("prior_stiffness", prior)
        if initial is None:
            start = prior.expand(*self.batch_shape, 3, 3).clone()
        else:
            start = torch.as_tensor(initial, dtype=dtype, device=device)
            if start.shape[-2:] != (3, 3):
                raise ShapeError(f"initial must have shape (..., 3, 3), got {tuple(start.shape)}")
            start = start.expand(*self.batch_shape, 3, 3).clone()
            check_spd(start, name="initial stiffness Σ₀")
            if self.config.kind is EstimatorKind.DIAGONAL:
                start = torch.diag_embed(torch.diagonal(start, dim1=-2, dim2=-1))
        self.register_buffer("stiffness", start)
        zeros = torch.zeros(self.batch_shape, dtype=torch.long, device=start.device)
        self.register_buffer("n_updates", zeros.clone())
        self.register_buffer("n_nonfinite", zeros.clone())
        self.register_buffer("n_floored", zeros.clone())

    @property
    def eta(self) -> float:
        return float(self.config.eta)  # type: ignore[arg-type]

    def update(
        self, force: torch.Tensor, delta: torch.Tensor, mask: torch.Tensor | None = None
    ) -> EstimatorStep:
        """Update from one reading: force (*batch, 3) [N], delta (*batch, 3) [m]."""
        res = self._update(self.stiffness, force, delta, eta=self.config.eta, mask=mask)
        self.stiffness = res.stiffness.detach()
        self.n_updates += res.updated.long()
        self.n_nonfinite += res.nonfinite.long()
        self.n_floored += res.floored.long()
        return EstimatorStep(res.stiffness.detach(), res.updated, res.nonfinite, res.floored)

    def reset_prior(
        self, topology: Sequence[StiffnessLevel | str] | StiffnessLevel | str, *, keep_matrix: bool = True
    ) -> None:
        """Adopt a new prior topology (e.g. after a plan revision).

        With ``keep_matrix=True`` (default) the learned matrix is kept and only the prior
        changes, which removes the jumps of the paper's Fig. 1. ``keep_matrix=False``
        re-initialises the estimate to the new prior, as the authors' code did.
        """
        self.topology = parse_topology(topology)
        prior = prior_matrix(self.topology, self.config.levels, dtype=self.stiffness.dtype, device=self.stiffness.device)
        self.prior_stiffness = prior
        if not keep_matrix:
            self.stiffness = prior.expand_as(self.stiffness).clone()

    def eigenvalues(self) -> torch.Tensor:
        """Eigenvalues of the current estimates, ascending: (*batch, 3)."""
        return torch.linalg.eigvalsh(self.stiffness)

    def extra_repr(self) -> str:
        return f"kind={self.config.kind.value}, eta={self.config.eta:g}, batch_shape={self.batch_shape}"  # type: ignore[union-attr]
