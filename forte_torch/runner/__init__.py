"""The closed loop: episode configs, :func:`run_episode`, run folders, sweeps and reports.

    from forte_torch.runner import EpisodeConfig, run_episode
    summary = run_episode(EpisodeConfig(scene_params={"k": 200}, out_dir="runs/k200"))
    summary.success, summary.steps, summary.sigma_press_rel_error_at_success
"""

from __future__ import annotations

from forte_torch.runner.config import (
    ControlOptions,
    EpisodeConfig,
    EstimatorOptions,
    MonitorOptions,
    MPPIOptions,
    PlannerOptions,
    PlantOptions,
)
from forte_torch.runner.loop import EpisodeSummary, evaluation_band, run_episode
from forte_torch.runner.planning import FilePlanner, PlanCall, build_planner, call_planner
from forte_torch.runner.records import read_steps

__all__ = [
    "ControlOptions",
    "EpisodeConfig",
    "EpisodeSummary",
    "EstimatorOptions",
    "FilePlanner",
    "MPPIOptions",
    "MonitorOptions",
    "PlanCall",
    "PlannerOptions",
    "PlantOptions",
    "build_planner",
    "call_planner",
    "evaluation_band",
    "read_steps",
    "run_episode",
]
