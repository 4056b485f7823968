"""Control: the eq. (3) cost and named cost terms, the rollout models (task-space contact
model, MuJoCo rollouts, any nn.Module), the Energy-Aware MPPI and the differentiable
surrogate episode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

# each exported name is spelled once, in the block below: lazy_exports reads it from this file
__getattr__, __dir__, __all__ = lazy_exports(__name__, __file__)

if TYPE_CHECKING:  # the public names, for type checkers and IDEs; loaded lazily at run time
    from forte_torch.control.config import (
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
        penetration,
        predicted_force,
    )
    from forte_torch.control.models import (
        ContactRollout,
        ContactStepModule,
        ModuleRollout,
        MujocoBodyRollout,
        MujocoRollout,
        MujocoRolloutConfig,
        Rollout,
        RolloutModel,
        make_rollout,
        rollout_cost_terms,
    )
    from forte_torch.control.mppi import EnergyAwareMPPI, MPPIResult, MPPIRows, mppi_step
    from forte_torch.control.osc import OSCOutput, osc_torque, task_stiffness
    from forte_torch.control.plants import (
        BatchPlant,
        ContactSurrogatePlant,
        DifferentiablePlant,
        PlantReading,
    )
    from forte_torch.control.rollout import (
        ContactState,
        contact_step_matrices,
        osc_settling_fraction,
        predict_step,
        rollout_positions,
    )
    from forte_torch.control.terms import EQ3_TERMS, CostSum, CostTerm, make_cost_fn
