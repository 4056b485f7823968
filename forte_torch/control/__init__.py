"""Control: the eq. (3) cost and named cost terms, the rollout models (task-space contact
model, MuJoCo rollouts, any nn.Module), the Energy-Aware MPPI and the differentiable
surrogate episode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

_EXPORTS = {
    "ControllerConfig": "forte_torch.control.config",
    "MPPIConfig": "forte_torch.control.config",
    "OSCConfig": "forte_torch.control.config",
    "PANDA_TORQUE_LIMITS": "forte_torch.control.config",
    "TemperatureMode": "forte_torch.control.config",
    "ContactReading": "forte_torch.control.controller",
    "ForceController": "forte_torch.control.controller",
    "CostParams": "forte_torch.control.cost",
    "CostTerms": "forte_torch.control.cost",
    "cost_terms": "forte_torch.control.cost",
    "horizon_cost_terms": "forte_torch.control.cost",
    "penetration": "forte_torch.control.cost",
    "predicted_force": "forte_torch.control.cost",
    "EnergyAwareMPPI": "forte_torch.control.mppi",
    "MPPIResult": "forte_torch.control.mppi",
    "adaptive_temperature": "forte_torch.control.mppi",
    "mppi_step": "forte_torch.control.mppi",
    "noise_factor": "forte_torch.control.noise",
    "refine_plan": "forte_torch.control.mppi",
    "sample_cost": "forte_torch.control.contact_cost",
    "OSCOutput": "forte_torch.control.osc",
    "clip_action": "forte_torch.control.osc",
    "orientation_error": "forte_torch.control.osc",
    "orientation_error_numpy": "forte_torch.control.osc",
    "osc_torque": "forte_torch.control.osc",
    "osc_torque_numpy": "forte_torch.control.osc",
    "task_stiffness": "forte_torch.control.osc",
    "ContactState": "forte_torch.control.rollout",
    "contact_step_matrices": "forte_torch.control.rollout",
    "inv3": "forte_torch.control.rollout",
    "osc_settling_fraction": "forte_torch.control.rollout",
    "predict_step": "forte_torch.control.rollout",
    "rollout_positions": "forte_torch.control.rollout",
    "rollout_relative": "forte_torch.control.rollout",
    "RolloutKind": "forte_torch.control.config",
    "make_rollout": "forte_torch.control.models",
    "ContactRollout": "forte_torch.control.models",
    "BatchPlant": "forte_torch.control.plants",
    "ContactSurrogatePlant": "forte_torch.control.plants",
    "DifferentiablePlant": "forte_torch.control.plants",
    "PlantReading": "forte_torch.control.plants",
    "ContactStepModule": "forte_torch.control.models",
    "ModuleRollout": "forte_torch.control.models",
    "MujocoRollout": "forte_torch.control.models",
    "MujocoRolloutConfig": "forte_torch.control.models",
    "Rollout": "forte_torch.control.models",
    "RolloutModel": "forte_torch.control.models",
    "rollout_cost_terms": "forte_torch.control.models",
    "CostSum": "forte_torch.control.terms",
    "CostTerm": "forte_torch.control.terms",
    "EQ3_TERMS": "forte_torch.control.terms",
    "make_cost_fn": "forte_torch.control.terms",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "EQ3_TERMS",
    "PANDA_TORQUE_LIMITS",
    "BatchPlant",
    "ContactReading",
    "ContactRollout",
    "ContactState",
    "ContactStepModule",
    "ContactSurrogatePlant",
    "ControllerConfig",
    "CostParams",
    "CostSum",
    "CostTerm",
    "CostTerms",
    "DifferentiablePlant",
    "EnergyAwareMPPI",
    "ForceController",
    "MPPIConfig",
    "MPPIResult",
    "ModuleRollout",
    "MujocoRollout",
    "MujocoRolloutConfig",
    "OSCConfig",
    "OSCOutput",
    "PlantReading",
    "Rollout",
    "RolloutKind",
    "RolloutModel",
    "TemperatureMode",
    "adaptive_temperature",
    "clip_action",
    "contact_step_matrices",
    "cost_terms",
    "horizon_cost_terms",
    "inv3",
    "make_cost_fn",
    "make_rollout",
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
    "rollout_cost_terms",
    "rollout_positions",
    "rollout_relative",
    "sample_cost",
    "task_stiffness",
]

if TYPE_CHECKING:  # static re-exports for type checkers and IDEs
    from forte_torch.control.config import (
        PANDA_TORQUE_LIMITS,
        ControllerConfig,
        MPPIConfig,
        OSCConfig,
        RolloutKind,
        TemperatureMode,
    )
    from forte_torch.control.contact_cost import sample_cost
    from forte_torch.control.controller import ContactReading, ForceController
    from forte_torch.control.cost import (
        CostParams,
        CostTerms,
        cost_terms,
        horizon_cost_terms,
        penetration,
        predicted_force,
    )
    from forte_torch.control.models import (
        ContactRollout,
        ContactStepModule,
        ModuleRollout,
        MujocoRollout,
        MujocoRolloutConfig,
        Rollout,
        RolloutModel,
        make_rollout,
        rollout_cost_terms,
    )
    from forte_torch.control.mppi import (
        EnergyAwareMPPI,
        MPPIResult,
        adaptive_temperature,
        mppi_step,
        refine_plan,
    )
    from forte_torch.control.noise import noise_factor
    from forte_torch.control.osc import (
        OSCOutput,
        clip_action,
        orientation_error,
        orientation_error_numpy,
        osc_torque,
        osc_torque_numpy,
        task_stiffness,
    )
    from forte_torch.control.plants import (
        BatchPlant,
        ContactSurrogatePlant,
        DifferentiablePlant,
        PlantReading,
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
    from forte_torch.control.terms import EQ3_TERMS, CostSum, CostTerm, make_cost_fn
