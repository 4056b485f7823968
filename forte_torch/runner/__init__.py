"""The closed loop: episode configs, :func:`run_episode`, run folders, sweeps and reports.

    from forte_torch.runner import EpisodeConfig, run_episode
    summary = run_episode(EpisodeConfig(scene_params={"k": 200}, out_dir="runs/k200"))
    summary.success, summary.steps, summary.sigma_press_rel_error_at_success
    summaries = run_episodes([{"scene_params": {"k": k}} for k in (50, 200, 800)])  # lockstep
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

# each exported name is spelled once, in the block below: lazy_exports reads it from this file
__getattr__, __dir__, __all__ = lazy_exports(__name__, __file__)

if TYPE_CHECKING:  # the public names, for type checkers and IDEs; loaded lazily at run time
    from forte_torch.runner.config import EpisodeConfig, explain_validation_error
    from forte_torch.runner.episode import Episode
    from forte_torch.runner.fields import STEP_FIELDS
    from forte_torch.runner.loop import run_episode, run_episodes, run_loop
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
