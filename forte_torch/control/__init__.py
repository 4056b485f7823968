"""Control: the eq. (3) cost, the task-space contact rollout and the Energy-Aware MPPI."""

from __future__ import annotations

from forte_torch.control.cost import CostParams, CostTerms, cost_terms, penetration, predicted_force
from forte_torch.control.mppi import (
    EnergyAwareMPPI,
    MPPIConfig,
    MPPIResult,
    mppi_step,
    noise_factor,
    refine_plan,
    sample_cost,
)
from forte_torch.control.rollout import (
    ContactState,
    contact_step_matrices,
    osc_settling_fraction,
    predict_step,
    rollout_positions,
)

__all__ = [
    "ContactState",
    "CostParams",
    "CostTerms",
    "EnergyAwareMPPI",
    "MPPIConfig",
    "MPPIResult",
    "contact_step_matrices",
    "cost_terms",
    "mppi_step",
    "noise_factor",
    "osc_settling_fraction",
    "penetration",
    "predict_step",
    "predicted_force",
    "refine_plan",
    "rollout_positions",
    "sample_cost",
]
