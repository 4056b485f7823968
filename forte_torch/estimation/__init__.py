"""Online stiffness estimators on SPD(3): one protocol, three implementations.

- :func:`riemannian_update`: the paper's eq. (2), affine-invariant exponential map.
- :func:`euclidean_clipped_update`: Euclidean gradient step + eigenvalue clip (ablation).
- :func:`diagonal_update`: diagonal stiffness, log-parametrised (ablation).

Each is a pure function; :class:`StiffnessEstimator` holds a batch of estimates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

# each exported name is spelled once, in the block below: lazy_exports reads it from this file
__getattr__, __dir__, __all__ = lazy_exports(__name__, __file__)

if TYPE_CHECKING:  # the public names, for type checkers and IDEs; loaded lazily at run time
    from forte_torch.estimation.base import (
        StiffnessUpdate,
        UpdateResult,
        apply_floor,
        loss_gradient,
        prediction_loss,
    )
    from forte_torch.estimation.config import EstimatorConfig, EstimatorKind, PriorLevels, StepRule
    from forte_torch.estimation.diagonal import diagonal_update
    from forte_torch.estimation.estimator import EstimatorStep, StiffnessEstimator, update_function
    from forte_torch.estimation.euclidean import euclidean_clipped_update
    from forte_torch.estimation.fit import FitResult, fit_learning_rate, prequential_loss, unroll
    from forte_torch.estimation.priors import prior_matrix
    from forte_torch.estimation.riemannian import normalized_eta, riemannian_update
