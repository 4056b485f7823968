"""forte_torch: force-aware, zero-shot contact-rich manipulation in PyTorch.

Implements FORTE (Force Optimization via Riemannian Trajectory Estimation): an online
Riemannian stiffness estimator on SPD(3), an Energy-Aware MPPI whose cost uses that
estimate, and typed, validated phase plans from a local language model.
"""

from __future__ import annotations

from forte_torch._paths import models_path
from forte_torch.exceptions import (
    ConfigError,
    EstimatorError,
    ForteError,
    MissingDependencyError,
    NotSPDError,
    PlanError,
    PlannerError,
    PlannerTimeoutError,
    PlanParseError,
    PlantError,
    SceneError,
    ShapeError,
)
from forte_torch.types import DEFAULT_PRIOR_LEVELS, SceneFacts, StiffnessLevel

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_PRIOR_LEVELS",
    "ConfigError",
    "EstimatorError",
    "ForteError",
    "MissingDependencyError",
    "NotSPDError",
    "PlanError",
    "PlanParseError",
    "PlannerError",
    "PlannerTimeoutError",
    "PlantError",
    "SceneError",
    "SceneFacts",
    "ShapeError",
    "StiffnessLevel",
    "__version__",
    "models_path",
]
