"""Stiffness priors: one discrete level per task-frame axis (paper §II-C)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from forte_torch.estimation.config import PriorLevels, PriorTopology, parse_topology
from forte_torch.types import StiffnessLevel

__all__ = ["PriorLevels", "PriorTopology", "parse_topology", "prior_matrix"]

def prior_matrix(
    topology: Sequence[StiffnessLevel | str] | StiffnessLevel | str = StiffnessLevel.MEDIUM,
    levels: PriorLevels | None = None,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Diagonal prior stiffness (3, 3) [N/m] in the task frame."""
    levels = levels or PriorLevels()
    diag = [levels[t] for t in parse_topology(topology)]
    return torch.diag(torch.tensor(diag, dtype=dtype, device=device))
