"""forte_torch: force-aware, zero-shot contact-rich manipulation in PyTorch.

Implements FORTE (Force Optimization via Riemannian Trajectory Estimation): an online
Riemannian stiffness estimator on SPD(3), an Energy-Aware MPPI whose cost uses that
estimate, and typed, validated phase plans from a local language model.

The names below are what a notebook needs, in groups; each loads its subpackage on first
use (``import forte_torch`` itself imports neither torch nor MuJoCo). Kernels (the pure
update functions, SPD maps, cost terms) stay in their subpackages: ``forte_torch.spd``,
``forte_torch.estimation``, ``forte_torch.control``, ``forte_torch.planning``, ...
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

__version__ = "0.1.0"

#: The public API, by group: name -> module.
API_GROUPS: dict[str, dict[str, str]] = {
    "run an episode": {
        "EpisodeConfig": "forte_torch.runner.config",
        "EpisodeSummary": "forte_torch.runner.summary",
        "run_episode": "forte_torch.runner.loop",
        "read_steps": "forte_torch.runner.records",
        "run_sweep": "forte_torch.runner.sweep",
    },
    "the estimator": {
        "EstimatorConfig": "forte_torch.estimation.config",
        "StiffnessEstimator": "forte_torch.estimation.estimator",
        "prior_matrix": "forte_torch.estimation.priors",
        "fit_learning_rate": "forte_torch.estimation.fit",
    },
    "the MPPI": {
        "ContactState": "forte_torch.control.rollout",
        "CostParams": "forte_torch.control.cost",
        "EnergyAwareMPPI": "forte_torch.control.mppi",
        "MPPIConfig": "forte_torch.control.config",
        "MPPIResult": "forte_torch.control.mppi",
        "ForceController": "forte_torch.control.controller",
        "ControllerConfig": "forte_torch.control.config",
    },
    "planning": {
        "PhasePlan": "forte_torch.planning.schema",
        "PlanContext": "forte_torch.planning.prompts",
        "Metrics": "forte_torch.planning.monitor",
        "MonitorConfig": "forte_torch.planning.monitor",
        "SemanticMonitor": "forte_torch.planning.monitor",
        "PlanManager": "forte_torch.planning.manager",
        "PlannerConfig": "forte_torch.planning.factory",
        "make_planner": "forte_torch.planning.factory",
        "validate_plan": "forte_torch.planning.validators",
    },
    "scenes and tasks": {
        "SceneFacts": "forte_torch.types",
        "StiffnessLevel": "forte_torch.types",
        "TaskFamily": "forte_torch.tasks.base",
        "families": "forte_torch.tasks",
        "register_family": "forte_torch._registry",
        "available_scenes": "forte_torch.sim.scenes",
        "make_scene": "forte_torch.sim.scenes",
        "scene_facts": "forte_torch.sim.scenes",
        "Plant": "forte_torch.sim.plant",
        "PlantConfig": "forte_torch.sim.config",
        "models_path": "forte_torch._paths",
    },
    "errors": {
        "ForteError": "forte_torch.exceptions",
        "ConfigError": "forte_torch.exceptions",
    },
}

_EXPORTS = {name: module for group in API_GROUPS.values() for name, module in group.items()}
__getattr__, __dir__, _ = lazy_exports(__name__, _EXPORTS)

__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:  # static re-exports for type checkers and IDEs
    from forte_torch._paths import models_path
    from forte_torch._registry import register_family
    from forte_torch.control.config import ControllerConfig, MPPIConfig
    from forte_torch.control.controller import ForceController
    from forte_torch.control.cost import CostParams
    from forte_torch.control.mppi import EnergyAwareMPPI, MPPIResult
    from forte_torch.control.rollout import ContactState
    from forte_torch.estimation.config import EstimatorConfig
    from forte_torch.estimation.estimator import StiffnessEstimator
    from forte_torch.estimation.fit import fit_learning_rate
    from forte_torch.estimation.priors import prior_matrix
    from forte_torch.exceptions import ConfigError, ForteError
    from forte_torch.planning.factory import PlannerConfig, make_planner
    from forte_torch.planning.manager import PlanManager
    from forte_torch.planning.monitor import Metrics, MonitorConfig, SemanticMonitor
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.planning.schema import PhasePlan
    from forte_torch.planning.validators import validate_plan
    from forte_torch.runner.config import EpisodeConfig
    from forte_torch.runner.loop import run_episode
    from forte_torch.runner.records import read_steps
    from forte_torch.runner.summary import EpisodeSummary
    from forte_torch.runner.sweep import run_sweep
    from forte_torch.sim.config import PlantConfig
    from forte_torch.sim.plant import Plant
    from forte_torch.sim.scenes import available_scenes, make_scene, scene_facts
    from forte_torch.tasks import families
    from forte_torch.tasks.base import TaskFamily
    from forte_torch.types import SceneFacts, StiffnessLevel
