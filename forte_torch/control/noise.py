"""The MPPI's exploration noise: the factor ``L`` of its covariance ``Sigma_u = L L^T``.

It lives below both :mod:`forte_torch.control.config` (which checks a configured covariance
with it, importing it only then, since the configuration module loads no torch) and
:mod:`forte_torch.control.mppi` (which samples with it), so neither imports the other for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import torch

from forte_torch.exceptions import ConfigError

__all__ = ["noise_factor"]


class NoiseSpec(Protocol):
    """What the noise factor reads of a configuration (an :class:`~forte_torch.control.MPPIConfig`
    has both): a full covariance, or else per-axis standard deviations."""

    @property
    def noise_covariance(self) -> Sequence[Sequence[float]] | None: ...

    @property
    def noise_std(self) -> float | Sequence[float]: ...


def noise_factor(config: NoiseSpec) -> torch.Tensor:
    """``L`` (3, 3) float64 with ``L L^T = Sigma_u``; raises ConfigError if Sigma_u is not PSD."""
    if config.noise_covariance is not None:
        cov = torch.as_tensor(config.noise_covariance, dtype=torch.float64)
        if cov.shape != (3, 3):
            raise ConfigError(f"noise_covariance must be 3x3, got shape {tuple(cov.shape)}")
        if not bool(torch.isfinite(cov).all()):
            raise ConfigError("noise_covariance must be finite")
        if not torch.allclose(cov, cov.T, atol=1e-12, rtol=1e-9):
            raise ConfigError(f"noise_covariance must be symmetric, got {cov.tolist()}")
        evals, evecs = torch.linalg.eigh(cov)
        if float(evals.min()) < -1e-12 * max(1.0, float(evals.abs().max())):
            raise ConfigError(
                f"noise_covariance must be positive semi-definite; its eigenvalues are {evals.tolist()}")
        if float(evals.max()) <= 0:
            raise ConfigError("noise_covariance is zero: MPPI needs some exploration noise")
        return evecs * evals.clamp_min(0).sqrt()
    std = torch.as_tensor(config.noise_std, dtype=torch.float64).reshape(-1)
    if std.numel() not in (1, 3) or not bool(torch.isfinite(std).all()) or not bool((std >= 0).all()) or not bool((std > 0).any()):
        raise ConfigError(f"noise_std must be one or three finite values >= 0 (not all zero) [m], got {config.noise_std!r}")
    return torch.diag(std.expand(3).clone())
