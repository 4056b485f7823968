"""Issue 39, item 1: replay that never strands a run. A cache planner replays the exact
entry where one holds the key, else the entry of the same scene whose declared facts lie
nearest (named, with the distance, in the summary's ``plan_source``); a scene with no entry
is refused before the run in one line; a revision (never cached) falls to the rule edit and
is counted as ``revision_cache_miss``, not as a planner failure."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError
from forte_torch.planning import PlanManager, PlannerConfig
from forte_torch.planning.cache import CachedPlanner, facts_distance, load_cache_entries
from forte_torch.planning.prompts import PlanContext
from forte_torch.runner import run_episode
from forte_torch.tasks import planner_facts

SHIPPED = Path(__file__).resolve().parents[2] / "experiments" / "plans"
FAST = {"mppi": {"num_samples": 16, "horizon": 6}, "plots": False}


def test_facts_distance_is_relative_symmetric_and_zero_on_itself():
    a = planner_facts("spring_button", {"k": 200.0})
    b = planner_facts("spring_button", {"k": 400.0})
    c = planner_facts("spring_button", {"k": 800.0})
    assert facts_distance(a, a) == 0.0
    assert facts_distance(a, b) == pytest.approx(facts_distance(b, a))
    assert facts_distance(a, b) == pytest.approx(0.5, abs=0.05)  # 2x the stiffness, the band with it
    assert facts_distance(a, b) < facts_distance(a, c)
    lift = planner_facts("wall_lift", {"box_mass": 0.09})
    assert facts_distance(lift, planner_facts("wall_lift", {"box_mass": 0.1})) < facts_distance(
        lift, planner_facts("wall_lift", {"box_mass": 0.3}))


def test_an_exact_key_replays_its_entry_and_a_new_point_the_nearest():
    cache = CachedPlanner(SHIPPED, prompt_style="compact")
    exact = cache.generate(PlanContext(facts=planner_facts("wall_lift", {"box_mass": 0.09})))
    assert exact.error is None and exact.meta["cache_match"] == "exact" and exact.meta["cache_distance"] == 0
    near = cache.generate(PlanContext(facts=planner_facts("wall_lift", {"box_mass": 0.1, "mu": 0.45})))
    assert near.error is None and near.meta["cache_match"] == "nearest" and near.meta["cache_distance"] > 0
    entries = {e.path.name: e for e in load_cache_entries(SHIPPED)}
    assert entries[near.meta["cache_file"]].data["scene"] == "wall_lift"
    # the rule: the nearest facts, then the planner's seed (else the lowest seed)
    e0 = entries[near.meta["cache_file"]]
    seeded = CachedPlanner(SHIPPED, prompt_style="compact", seed=3).generate(
        PlanContext(facts=planner_facts("wall_lift", {"box_mass": 0.1, "mu": 0.45})))
    assert entries[seeded.meta["cache_file"]].seed == 3
    assert e0.seed == min(e.seed for e in entries.values() if e.data["scene"] == "wall_lift"
                          and e.data["facts"] == e0.data["facts"] and e.data.get("meta", {}).get("example") is None
                          and e.data.get("meta", {}).get("prompt_style") == "compact")


def test_a_scene_without_plans_is_refused_before_the_run(tmp_path, capsys):
    plans = tmp_path / "plans"
    plans.mkdir()
    for e in load_cache_entries(SHIPPED):
        if e.data["scene"] == "foam_wall":
            shutil.copy(e.path, plans / e.path.name)
    with pytest.raises(ConfigError, match=r"no plan for scene 'spring_button'.*scenes with plans: foam_wall"):
        PlanManager(PlannerConfig(name="cache", cache_dir=str(plans)), planner_facts("spring_button", {}))
    assert main(["run", "spring_button", "--planner", "cache", "--plans", str(plans), "--no-out"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "forte plan --task spring_button" in err, err


def test_a_revision_with_the_cache_is_a_counted_miss_and_a_rule_edit_never_a_failure():
    s = run_episode({"scene": "spring_button", "scene_params": {"k": 200.0}, "steps": 45,
                     "stop_on_success": False, "planner": {"name": "cache", "cache_dir": str(SHIPPED)},
                     **FAST})
    assert s.status in ("success", "budget"), s.error
    assert s.events.get("revision_cache_miss", 0) >= 1
    assert s.events.get("planner_failure", 0) == 0 and s.planner_failures == 0
    assert s.plan_source is not None and s.plan_source["cache_match"] == "exact"


@pytest.mark.parametrize("scene", ["spring_button", "tilted_spring", "foam_wall", "wall_lift"])
def test_forte_run_planner_cache_works_at_every_scenes_defaults(scene):
    s = run_episode({"scene": scene, "steps": 3, "planner": {"name": "cache", "cache_dir": str(SHIPPED)},
                     **FAST})
    assert s.status != "plan_error", s.error
    assert s.plan_source is not None and s.plan_source["cache_file"]
    if scene == "wall_lift":  # the 573 g box: the replayed plan is refused by the force check
        assert s.status == "infeasible" and s.plan_source["cache_match"] == "nearest"
