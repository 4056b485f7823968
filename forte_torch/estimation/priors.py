"""Stiffness priors: one discrete level per task-frame axis (paper §II-C)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch

from forte_torch.exceptions import ConfigError
from forte_torch.types import DEFAULT_PRIOR_LEVELS, StiffnessLevel

__all__ = ["PriorLevels", "PriorTopology", "parse_topology", "prior_matrix"]

PriorTopology = tuple[StiffnessLevel, StiffnessLevel, StiffnessLevel]


@dataclass(frozen=True, kw_only=True)
class PriorLevels:
    """Stiffness [N/m] of each prior level. Defaults: LOW 50, MEDIUM 200, HIGH 800."""

    values: Mapping[StiffnessLevel, float] = field(default_factory=lambda: dict(DEFAULT_PRIOR_LEVELS))

    def __post_init__(self) -> None:
        vals = {StiffnessLevel.parse(k): float(v) for k, v in self.values.items()}
        missing = [lvl.value for lvl in StiffnessLevel if lvl not in vals]
        if missing:
            raise ConfigError(f"prior levels missing {', '.join(missing)}; give LOW, MEDIUM and HIGH")
        bad = {k.value: v for k, v in vals.items() if not v > 0}
        if bad:
            raise ConfigError(f"prior levels must be > 0 N/m, got {bad}")
        object.__setattr__(self, "values", vals)

    def __getitem__(self, level: StiffnessLevel | str) -> float:
        return self.values[StiffnessLevel.parse(level)]


def parse_topology(topology: Sequence[StiffnessLevel | str] | StiffnessLevel | str) -> PriorTopology:
    """Three per-axis levels; a single level means all three axes."""
    if isinstance(topology, (str, StiffnessLevel)):
        topology = (topology,) * 3
    levels = tuple(StiffnessLevel.parse(t) for t in topology)
    if len(levels) != 3:
        raise ConfigError(f"a prior topology has one level per axis (3), got {len(levels)}")
    return levels  # type: ignore[return-value]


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
