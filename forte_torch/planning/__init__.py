"""Phase plans: schema, validator machinery, semantic monitor, planners and prompts (paper §II-C).

The task families' own rules and templates live in :mod:`forte_torch.tasks`; plan
verification (the surrogate episode that scores candidate plans on the contact model) lives
in :mod:`forte_torch.runner.verify`, since it builds the plant and the MPPI, which this
package does not import.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forte_torch._lazy import lazy_exports

# each exported name is spelled once, in the block below: lazy_exports reads it from this file
__getattr__, __dir__, __all__ = lazy_exports(__name__, __file__)

if TYPE_CHECKING:  # the public names, for type checkers and IDEs; loaded lazily at run time
    from forte_torch.planning.cache import (
        CachedPlanner,
        CacheEntry,
        CacheEntryExistsError,
        FilePlanner,
        cache_root,
        facts_hash,
        load_cache_entries,
        refresh_cache,
        verify_cache,
        write_cache_entry,
    )
    from forte_torch.planning.calls import call_planner, start_call
    from forte_torch.planning.compact import PROMPT_STYLES
    from forte_torch.planning.factory import PLANNERS, PlannerConfig, RevisionPolicy, make_planner
    from forte_torch.planning.manager import PlanManager
    from forte_torch.planning.memory import MemoryRecord, PlanMemory, visible_facts
    from forte_torch.planning.monitor import (
        Metrics,
        MonitorConfig,
        MonitorEvent,
        MonitorState,
        MonitorStepResult,
        RevisionDecision,
        RevisionMode,
        SemanticMonitor,
    )
    from forte_torch.planning.outcome import (
        OutcomeStage,
        PlanAttempt,
        parse_plan_text,
        process_raw_text,
    )
    from forte_torch.planning.prompts import (
        PlanContext,
        describe_scene,
        prompt_hash,
        render_messages,
    )
    from forte_torch.planning.results import Planner, PlannerOutput, TextPlanner, propose
    from forte_torch.planning.schema import (
        MAX_PHASES,
        ContactStrategy,
        ForceThresholdTrigger,
        InitialTrigger,
        Phase,
        PhasePlan,
        ProximityTrigger,
        TaskFrame,
        Trigger,
        plan_json_schema,
        plan_json_schema_text,
    )
    from forte_torch.planning.scripted import ScriptedPlanner
    from forte_torch.planning.share import ShareReport, model_share
    from forte_torch.planning.transformers_backend import (
        SMOLLM2_GGUF,
        SMOLLM2_MODEL_ID,
        TransformersPlanner,
        TransformersPlannerConfig,
        load_model,
    )
    from forte_torch.planning.validators import (
        VALIDATOR_RULES,
        Feasibility,
        InfeasibleTaskError,
        PlanChecks,
        PlanValidator,
        Repair,
        ValidationResult,
        ValidatorConfig,
        get_validator,
        judge_feasibility,
        validate_plan,
    )
    from forte_torch.planning.worker import PlannerWorker
