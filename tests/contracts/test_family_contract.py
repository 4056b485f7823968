"""One contract suite over every registered task family (geoopt runs one per manifold).

Each family must: name itself as registered; declare scenes whose facts carry its name and
whose MJCF compiles; keep scene parameters such as k out of its prompt; write a scripted
template that parses, that its own validator accepts under both rule sets and that
validation leaves unchanged a second time (idempotence); report its feasibility, evaluation
band and watchers in range; place contact faces with unit normals; read finite metrics; and
run a short closed-loop episode deterministically.
"""

from __future__ import annotations

import math

import mujoco
import pytest

from forte_torch.planning import Metrics, MonitorEvent, PhasePlan, process_raw_text
from forte_torch.planning.prompts import PlanContext, build_messages
from forte_torch.planning.validators import VALIDATOR_RULES, Feasibility
from forte_torch.sim import Plant
from forte_torch.tasks import TaskMetrics, families, family_of_scene, make_scene, scene_facts
from forte_torch.tasks.base import StepReading
from forte_torch.types import StiffnessLevel

FAMILIES = families()
SCENES = [(fam, scene) for fam, family in FAMILIES.items() for scene in sorted(family.scenes)]


def _feasible_params(family, scene):
    """Parameters at which the scene's task is feasible (the 573 g wall lift is not: the
    friction squeeze needs more force than the robot has at the contact pose)."""
    facts = scene_facts(scene)
    if family.feasibility(facts).feasible:
        return {}
    return {"box_mass": 0.09}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_family_identity_and_declarations(name):
    family = FAMILIES[name]
    assert family.name == name and name.isidentifier()
    assert family.scenes and family.task_prompt.strip()
    assert set(family.watchers) <= {e.value for e in MonitorEvent}


@pytest.mark.parametrize(("name", "scene"), SCENES)
def test_scene_facts_name_the_family_and_the_mjcf_compiles(name, scene):
    family = FAMILIES[name]
    assert family_of_scene(scene) is family
    built = make_scene(scene)
    assert built.facts.task_family == name and built.facts.scene == scene
    model = mujoco.MjModel.from_xml_string(built.xml)
    for body in built.object_bodies.values():
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) >= 0
    band = family.evaluation_band(built.facts)
    assert band is None or 0 <= band[0] < band[1]
    feas = family.feasibility(built.facts)
    assert isinstance(feas, Feasibility) and feas.required_N >= 0 and feas.message


@pytest.mark.parametrize(("name", "scene"), SCENES)
def test_prompt_never_sees_the_declared_stiffness(name, scene):
    defaults = FAMILIES[name].scenes[scene].defaults
    key = next((k for k in ("k", "k_eff") if k in defaults), None)
    if key is None:
        pytest.skip("no stiffness parameter")
    value = 137.0 if key == "k" else 1370.0  # a foam must reach its band within its travel
    facts = scene_facts(scene, **{key: value})
    text = "\n".join(m["content"] for m in build_messages(PlanContext(facts=facts)))
    assert f"{value:g}" not in text


@pytest.mark.parametrize(("name", "scene"), SCENES)
@pytest.mark.parametrize("rules", sorted(VALIDATOR_RULES))
@pytest.mark.parametrize("level", list(StiffnessLevel))
def test_template_validates_and_validation_is_idempotent(name, scene, rules, level):
    import json

    family = FAMILIES[name]
    facts = scene_facts(scene, **_feasible_params(family, scene))
    raw = json.dumps(family.template(facts, level))
    parsed = process_raw_text(raw, facts, checks=False)
    assert parsed.ok and parsed.plan is not None and parsed.plan.task_family == name
    validator = family.validator(VALIDATOR_RULES[rules])
    once = validator(parsed.plan, facts)
    twice = validator(once.plan, facts)
    assert isinstance(once.plan, PhasePlan)
    assert twice.repairs == (), [r.to_dict() for r in twice.repairs]
    assert twice.plan == once.plan


@pytest.mark.parametrize(("name", "scene"), SCENES)
def test_geometry_and_metrics_on_a_real_observation(name, scene):
    import json

    import torch

    family = FAMILIES[name]
    params = _feasible_params(family, scene)
    built = make_scene(scene, **params)
    plant = Plant(built)
    obs = plant.observe()
    plan = PhasePlan.model_validate(json.loads(json.dumps(family.template(built.facts, StiffnessLevel.MEDIUM))))
    geometry = family.contact_geometry(built.facts, obs, contact_set=True)
    for i, phase in enumerate(plan.phases):
        face = geometry.of(phase)
        torch.testing.assert_close(face.normal.norm(), torch.tensor(1.0, dtype=torch.float64))
        x_c = geometry.contact_point(face, obs.ee_pos)
        assert torch.isfinite(x_c).all()
        reading = StepReading(step=0, x_ee=obs.ee_pos, f_n=float(face.normal @ obs.force),
                              depth=float(face.normal @ (obs.ee_pos - x_c)), in_contact=False)
        metrics = family.metrics(reading, obs, geometry, face, plan, i)
        assert isinstance(metrics, TaskMetrics) and isinstance(metrics.monitor, Metrics)
        assert metrics.monitor.force_n >= 0 and metrics.monitor.ee_to_contact_m >= 0
        assert all(math.isfinite(v) for v in metrics.extra.values())
    nan = StepReading(step=0, x_ee=obs.ee_pos, f_n=float("nan"), depth=0.0, in_contact=False)
    assert family.metrics(nan, obs, geometry, geometry.of(plan.phases[0]), plan, 0).monitor.force_n == 0.0


@pytest.mark.parametrize(("name", "scene"), SCENES)
def test_short_episode_runs_and_is_deterministic(name, scene):
    from forte_torch.runner import run_episode

    family = FAMILIES[name]
    cfg = {"scene": scene, "scene_params": _feasible_params(family, scene), "steps": 6,
           "threads": 1, "mppi": {"num_samples": 16, "horizon": 8}}
    first = run_episode(cfg)
    second = run_episode(cfg)
    assert first.status in ("success", "budget"), first.error
    assert first.deterministic() == second.deterministic()
    assert first.band == family.evaluation_band(scene_facts(scene, **cfg["scene_params"]))
