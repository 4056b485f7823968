"""Stateful estimator wrapper: holds a batch of estimates and counters, calls the pure update.

    est = StiffnessEstimator(EstimatorConfig(kind="riemannian"), batch_shape=(4,))
    step = est.update(force, delta, mask=in_contact)   # force, delta: (4, 3)
    est.stiffness                                       # (4, 3, 3)

State lives in ``nn.Module`` buffers, so ``.to(device, dtype)`` moves it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import nn

from forte_torch.estimation._small import small_eligible, small_riemannian_update
from forte_torch.estimation.base import UpdateResult
from forte_torch.estimation.config import EstimatorConfig, EstimatorKind
from forte_torch.estimation.diagonal import diagonal_update
from forte_torch.estimation.euclidean import euclidean_clipped_update
from forte_torch.estimation.priors import PriorTopology, parse_topology, prior_matrix
from forte_torch.estimation.riemannian import normalized_eta, riemannian_update
from forte_torch.exceptions import ShapeError
from forte_torch.spd.functional import check_spd
from forte_torch.types import StiffnessLevel

__all__ = ["EstimatorConfig", "EstimatorStep", "StiffnessEstimator", "update_function"]


class EstimatorStep(NamedTuple):
    """Result of :meth:`StiffnessEstimator.update`: the new estimate and what happened."""

    stiffness: torch.Tensor  # (..., 3, 3)
    updated: torch.Tensor  # (...,) bool
    nonfinite: torch.Tensor  # (...,) bool
    floored: torch.Tensor  # (...,) bool


def update_function(config: EstimatorConfig) -> Callable[..., UpdateResult]:
    """The pure update of ``config`` with its options bound (resolved once).

    The returned ``fn(stiffness, force, delta, *, eta=None, mask=None)`` uses the rate of
    the step rule in force (``config.rate``: η₀ or η) unless ``eta`` overrides it (a tensor
    with ``requires_grad`` to differentiate in it).
    """
    kind = EstimatorKind.parse(config.kind)
    rate = config.rate
    if kind is EstimatorKind.RIEMANNIAN and config.normalized:
        def fn(s, f, d, *, eta=None, mask=None):
            eta0 = rate if eta is None else eta
            if (config.step_clip is None and not isinstance(eta0, torch.Tensor)
                    and small_eligible(s, f, d, None, mask)):
                small = small_riemannian_update(s, f, d, eta=None, eta0=float(eta0), mask=mask,
                                                floor=config.floor)
                if small is not None:
                    return small
            return riemannian_update(
                s, f, d, eta=normalized_eta(s, f, d, eta0), mask=mask, floor=config.floor, step_clip=config.step_clip
            )
    elif kind is EstimatorKind.RIEMANNIAN:
        def fn(s, f, d, *, eta=None, mask=None):
            return riemannian_update(s, f, d, eta=rate if eta is None else eta, mask=mask, floor=config.floor,
                                     step_clip=config.step_clip)
    elif kind is EstimatorKind.EUCLIDEAN_CLIPPED:
        def fn(s, f, d, *, eta=None, mask=None):
            return euclidean_clipped_update(s, f, d, eta=rate if eta is None else eta, mask=mask, floor=config.floor,
                                            eig_max=config.eig_max)
    else:
        def fn(s, f, d, *, eta=None, mask=None):
            return diagonal_update(s, f, d, eta=rate if eta is None else eta, mask=mask, floor=config.floor)
    return fn


class StiffnessEstimator(nn.Module):
    """A batch of stiffness estimators of one kind.

    Args:
        config: the estimator configuration.
        batch_shape: leading dims of the batch, e.g. ``()`` for one estimator, ``(B,)``.
        initial: optional (…, 3, 3) SPD start (default: the prior matrix). Checked.
        dtype, device: of the state.

    Buffers: ``stiffness`` (*batch, 3, 3), ``prior_stiffness`` (3, 3), the counters
    ``n_updates``, ``n_nonfinite``, ``n_floored`` (*batch) int64, and ``n_since_set``
    (*batch) int64: the updates since the estimate was last set, which the normalised
    step's gain schedule reads (:meth:`EstimatorConfig.gain`).
    """

    stiffness: torch.Tensor
    prior_stiffness: torch.Tensor
    n_updates: torch.Tensor
    n_nonfinite: torch.Tensor
    n_floored: torch.Tensor
    n_since_set: torch.Tensor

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
        self.topology: PriorTopology = self.config.topology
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
        self.register_buffer("n_since_set", zeros.clone())

    @property
    def eta(self) -> float:
        """The rate of the step rule in force (η₀ for the normalised step, else η)."""
        return self.config.rate

    def update(
        self, force: torch.Tensor, delta: torch.Tensor, mask: torch.Tensor | None = None
    ) -> EstimatorStep:
        """Update from one reading: force (*batch, 3) [N], delta (*batch, 3) [m]."""
        eta = None
        if self.config.gain_decay:
            n = self.n_since_set.to(self.stiffness.dtype)
            eta = torch.clamp(self.config.eta0 / (1.0 + n / self.config.gain_decay), min=self.config.eta0_min)
        res = self._update(self.stiffness, force, delta, mask=mask, eta=eta)
        self.stiffness = res.stiffness.detach()
        self.n_updates += res.updated.long()
        self.n_since_set += res.updated.long()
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
            self.n_since_set.zero_()

    def eigenvalues(self) -> torch.Tensor:
        """Eigenvalues of the current estimates, ascending: (*batch, 3)."""
        return torch.linalg.eigvalsh(self.stiffness)

    def extra_repr(self) -> str:
        return f"kind={self.config.kind.value}, step={self.config.step.value}, rate={self.config.rate:g}, batch_shape={self.batch_shape}"  # type: ignore[union-attr]
