"""The closed loop: episode configs, :func:`run_episode`, run folders, sweeps and reports.

    from forte_torch.runner import EpisodeConfig, run_episode
    summary = run_episode(EpisodeConfig(scene_params={"k": 200}, out_dir="runs/k200"))
    summary.success, summary.steps, summary.sigma_press_rel_error_at_success
    summaries = run_episodes([{"scene_params": {"k": k}} for k in (50, 200, 800)])  # lockstep
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

_EXPORTS = {
    "EpisodeConfig": "forte_torch.runner.config",
    "explain_validation_error": "forte_torch.runner.config",
    "Episode": "forte_torch.runner.episode",
    "run_episode": "forte_torch.runner.loop",
    "run_episodes": "forte_torch.runner.loop",
    "read_step_records": "forte_torch.runner.records",
    "read_steps": "forte_torch.runner.records",
    "STEP_FIELDS": "forte_torch.runner.fields",
    "results_frame": "forte_torch.runner.results",
    "results_rows": "forte_torch.runner.results",
    "write_results": "forte_torch.runner.results",
    "EpisodeStats": "forte_torch.runner.summary",
    "EpisodeSummary": "forte_torch.runner.summary",
    "SweepConfig": "forte_torch.runner.sweep",
    "SweepResult": "forte_torch.runner.sweep",
    "expand_sweep": "forte_torch.runner.sweep",
    "load_sweep_config": "forte_torch.runner.sweep",
    "run_sweep": "forte_torch.runner.sweep",
    "summaries_in": "forte_torch.runner.sweep",
    "PlanScore": "forte_torch.runner.verify",
    "SurrogateStart": "forte_torch.runner.verify",
    "VerifyConfig": "forte_torch.runner.verify",
    "score_plans": "forte_torch.runner.verify",
    "select_plan": "forte_torch.runner.verify",
    "surrogate_start": "forte_torch.runner.verify",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # static re-exports for type checkers and IDEs
    from forte_torch.runner.config import EpisodeConfig, explain_validation_error
    from forte_torch.runner.episode import Episode
    from forte_torch.runner.fields import STEP_FIELDS
    from forte_torch.runner.loop import run_episode, run_episodes
    from forte_torch.runner.records import read_step_records, read_steps
    from forte_torch.runner.results import results_frame, results_rows, write_results
    from forte_torch.runner.summary import EpisodeStats, EpisodeSummary
    from forte_torch.runner.sweep import (
        SweepConfig,
        SweepResult,
        expand_sweep,
        load_sweep_config,
        run_sweep,
        summaries_in,
    )
    from forte_torch.runner.verify import (
        PlanScore,
        SurrogateStart,
        VerifyConfig,
        score_plans,
        select_plan,
        surrogate_start,
    )
