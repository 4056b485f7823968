"""Control: the eq. (3) cost, the task-space contact rollout and the Energy-Aware MPPI."""

from __future__ import annotations

from forte_torch.control.cost import (
    CostParams,
    CostTerms,
    cost_terms,
    horizon_cost_terms,
    penetration,
    predicted_force,
)
from forte_torch.control.mppi import (
    EnergyAwareMPPI,
    MPPIConfig,
    MPPIResult,
    mppi_step,
    noise_factor,
    refine_plan,
    sample_cost,
)
from forte_torch.control.osc import (
    PANDA_TORQUE_LIMITS,
    OSCConfig,
    OSCOutput,
    clip_action,
    orientation_error,
    orientation_error_numpy,
    osc_torque,
    osc_torque_numpy,
    task_stiffness,
)
from forte_torch.control.rollout import (
    ContactState,
    contact_step_matrices,
    inv3,
    osc_settling_fraction,
    predict_step,
    rollout_positions,
    rollout_relative,
)

__all__ = [
    "PANDA_TORQUE_LIMITS",
    "ContactState",
    "CostParams",
    "CostTerms",
    "EnergyAwareMPPI",
    "MPPIConfig",
    "MPPIResult",
    "OSCConfig",
    "OSCOutput",
    "clip_action",
    "contact_step_matrices",
    "cost_terms",
    "horizon_cost_terms",
    "inv3",
    "mppi_step",
    "noise_factor",
    "orientation_error",
    "orientation_error_numpy",
    "osc_settling_fraction",
    "osc_torque",
    "osc_torque_numpy",
    "penetration",
    "predict_step",
    "predicted_force",
    "refine_plan",
    "rollout_positions",
    "rollout_relative",
    "sample_cost",
    "task_stiffness",
]
