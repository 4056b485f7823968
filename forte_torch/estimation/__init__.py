"""Online stiffness estimators on SPD(3): one protocol, three implementations.

- :func:`riemannian_update`: the paper's eq. (2), affine-invariant exponential map.
- :func:`euclidean_clipped_update`: Euclidean gradient step + eigenvalue clip (ablation).
- :func:`diagonal_update`: diagonal stiffness, log-parametrised (ablation).

Each is a pure function; :class:`StiffnessEstimator` holds a batch of estimates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

_EXPORTS = {
    "StiffnessUpdate": "forte_torch.estimation.base",
    "UpdateResult": "forte_torch.estimation.base",
    "apply_floor": "forte_torch.estimation.base",
    "loss_gradient": "forte_torch.estimation.base",
    "prediction_loss": "forte_torch.estimation.base",
    "DEFAULT_ETA0_NORMALIZED": "forte_torch.estimation.config",
    "DEFAULT_ETA_DIAGONAL": "forte_torch.estimation.config",
    "DEFAULT_ETA_EUCLIDEAN": "forte_torch.estimation.config",
    "DEFAULT_ETA_RIEMANNIAN": "forte_torch.estimation.config",
    "EstimatorConfig": "forte_torch.estimation.config",
    "EstimatorKind": "forte_torch.estimation.config",
    "PriorLevels": "forte_torch.estimation.config",
    "StepRule": "forte_torch.estimation.config",
    "parse_topology": "forte_torch.estimation.config",
    "diagonal_update": "forte_torch.estimation.diagonal",
    "EstimatorStep": "forte_torch.estimation.estimator",
    "StiffnessEstimator": "forte_torch.estimation.estimator",
    "update_function": "forte_torch.estimation.estimator",
    "euclidean_clipped_update": "forte_torch.estimation.euclidean",
    "FitResult": "forte_torch.estimation.fit",
    "fit_learning_rate": "forte_torch.estimation.fit",
    "prequential_loss": "forte_torch.estimation.fit",
    "unroll": "forte_torch.estimation.fit",
    "prior_matrix": "forte_torch.estimation.priors",
    "normalized_eta": "forte_torch.estimation.riemannian",
    "riemannian_update": "forte_torch.estimation.riemannian",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "DEFAULT_ETA0_NORMALIZED",
    "DEFAULT_ETA_DIAGONAL",
    "DEFAULT_ETA_EUCLIDEAN",
    "DEFAULT_ETA_RIEMANNIAN",
    "EstimatorConfig",
    "EstimatorKind",
    "EstimatorStep",
    "FitResult",
    "PriorLevels",
    "StepRule",
    "StiffnessEstimator",
    "StiffnessUpdate",
    "UpdateResult",
    "apply_floor",
    "diagonal_update",
    "euclidean_clipped_update",
    "fit_learning_rate",
    "loss_gradient",
    "normalized_eta",
    "parse_topology",
    "prediction_loss",
    "prequential_loss",
    "prior_matrix",
    "riemannian_update",
    "unroll",
    "update_function",
]

if TYPE_CHECKING:  # static re-exports for type checkers and IDEs
    from forte_torch.estimation.base import (
        StiffnessUpdate,
        UpdateResult,
        apply_floor,
        loss_gradient,
        prediction_loss,
    )
    from forte_torch.estimation.config import (
        DEFAULT_ETA0_NORMALIZED,
        DEFAULT_ETA_DIAGONAL,
        DEFAULT_ETA_EUCLIDEAN,
        DEFAULT_ETA_RIEMANNIAN,
        EstimatorConfig,
        EstimatorKind,
        PriorLevels,
        StepRule,
        parse_topology,
    )
    from forte_torch.estimation.diagonal import diagonal_update
    from forte_torch.estimation.estimator import EstimatorStep, StiffnessEstimator, update_function
    from forte_torch.estimation.euclidean import euclidean_clipped_update
    from forte_torch.estimation.fit import FitResult, fit_learning_rate, prequential_loss, unroll
    from forte_torch.estimation.priors import prior_matrix
    from forte_torch.estimation.riemannian import normalized_eta, riemannian_update
