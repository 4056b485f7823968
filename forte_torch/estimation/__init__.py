"""Online stiffness estimators on SPD(3): one protocol, three implementations.

- :func:`riemannian_update`: the paper's eq. (2), affine-invariant exponential map.
- :func:`euclidean_clipped_update`: Euclidean gradient step + eigenvalue clip (ablation).
- :func:`diagonal_update`: diagonal stiffness, log-parametrised (ablation).

Each is a pure function; :class:`StiffnessEstimator` holds a batch of estimates.
"""

from forte_torch.estimation.base import (
    EstimatorKind,
    StiffnessUpdate,
    UpdateResult,
    apply_floor,
    loss_gradient,
    prediction_loss,
)
from forte_torch.estimation.diagonal import DEFAULT_ETA_DIAGONAL, diagonal_update
from forte_torch.estimation.estimator import (
    EstimatorConfig,
    EstimatorStep,
    StiffnessEstimator,
    update_function,
)
from forte_torch.estimation.euclidean import DEFAULT_ETA_EUCLIDEAN, euclidean_clipped_update
from forte_torch.estimation.fit import FitResult, fit_learning_rate, prequential_loss, unroll
from forte_torch.estimation.priors import PriorLevels, parse_topology, prior_matrix
from forte_torch.estimation.riemannian import (
    DEFAULT_ETA_RIEMANNIAN,
    normalized_eta,
    riemannian_update,
)

__all__ = [
    "DEFAULT_ETA_DIAGONAL",
    "DEFAULT_ETA_EUCLIDEAN",
    "DEFAULT_ETA_RIEMANNIAN",
    "EstimatorConfig",
    "EstimatorKind",
    "EstimatorStep",
    "FitResult",
    "PriorLevels",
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
