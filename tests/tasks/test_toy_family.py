"""A fourth task family, defined entirely in this file, runs a closed-loop episode.

Nothing in the library is edited: the family declares its scene (a compliant pad on a slide
joint), facts, prompt sentence, scripted template and validator here, and
:func:`forte_torch.tasks.register_family` makes it available to the runner, the planners,
the prompts and ``make_scene``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import pytest

from forte_torch.planning import PhasePlan, ValidatorConfig
from forte_torch.planning.prompts import PlanContext, build_messages
from forte_torch.planning.validators import (
    PlanEditor,
    ValidationResult,
    clip_band,
    common_rules,
    face_for,
)
from forte_torch.sim.scenes import (
    GRAVITY,
    HAND_BODIES,
    NOMINAL_FORCE_BUDGET,
    SceneSpec,
    floor_xml,
    fmt,
    merge_robot_xml,
    num_param,
    resolve_params,
)
from forte_torch.tasks import (
    TaskFamily,
    families,
    plan_dict,
    plan_phase,
    register_family,
    unregister_family,
)
from forte_torch.types import SceneFacts, StiffnessLevel

PAD_XY = (0.55, 0.0)
PAD_HALF = (0.05, 0.05, 0.02)
PAD_TOP = 0.10  # [m] above the floor at rest


def _params(name: str, defaults: dict[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    p = resolve_params(name, defaults, params)
    p["k"] = num_param("k", p["k"], lo=50.0, hi=2000.0, what=" [N/m]")
    return p


def _facts(name: str, p: dict[str, Any]) -> SceneFacts:
    return SceneFacts(
        scene=name, task_family="pad_press", objects=("pad",), press_axis=(0.0, 0.0, -1.0),
        contact_point=(PAD_XY[0], PAD_XY[1], PAD_TOP), declared_stiffness=p["k"],
        target_depth=0.015, force_band=(2.0, 5.0), force_budget=NOMINAL_FORCE_BUDGET,
        description="A square compliant pad lies on the floor in front of the robot; press its top.")


def _xml(name: str, p: dict[str, Any]) -> str:
    mass = 0.05
    z = PAD_TOP - PAD_HALF[2]
    pad = (
        f'<body name="pad" pos="{fmt(PAD_XY[0], PAD_XY[1], z)}">'
        f'<inertial pos="0 0 0" mass="{mass}" diaginertia="1e-4 1e-4 1e-4"/>'
        f'<joint name="pad_slide" type="slide" axis="0 0 1" range="-0.04 0" limited="true" '
        f'stiffness="{p["k"]:.9g}" springref="{mass * GRAVITY / p["k"]:.9g}" damping="5"/>'
        f'<geom name="pad_geom" type="box" size="{fmt(*PAD_HALF)}" mass="0" rgba="0.2 0.5 0.8 1" '
        'contype="0" conaffinity="1" friction="1 0.005 0.0001" solref="0.004 1"/></body>'
    )
    return merge_robot_xml(name, floor_xml() + pad)


@dataclass(frozen=True, kw_only=True)
class PadValidator:
    config: ValidatorConfig = field(default_factory=ValidatorConfig)
    family: str = "pad_press"

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        ed = PlanEditor(plan)
        common_rules(ed, facts)
        assert facts.force_band is not None
        for i in range(1, len(ed.data["phases"])):
            clip_band(ed, i, facts.force_band[0], facts.force_band[1], "the declared band")
        return ed.result()


class PadPressFamily(TaskFamily):
    name = "pad_press"
    scenes: ClassVar[Mapping[str, SceneSpec]] = {
        "pad_press_scene": SceneSpec(
            defaults={"k": 300.0}, validate=_params, facts=_facts, xml=_xml,
            object_bodies={"pad": "pad"},
            contact_groups={"hand": HAND_BODIES, "pad": ("pad",)},
            contact_pairs=(("hand", "pad"),)),
    }
    task_prompt = "Press the pad straight down and hold the force in the band."

    def validator(self, config: ValidatorConfig) -> PadValidator:
        return PadValidator(config=config)

    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        axis, sign = face_for(facts.press_axis)
        depth = -0.015
        phases = [
            plan_phase("approach", [400.0, 400.0, 200.0], 0.0, 0.0, 0.0, [0.0, 6.0], axis, sign,
                       0.0, [0.0, 0.0, -0.01], {"kind": "initial"}, offset=depth),
            plan_phase("press", [400.0, 400.0, 50.0], 1.0, 30.0, 30.0, [2.0, 5.0], axis, sign,
                       0.0, [0.0, 0.0, -0.004], {"kind": "force_threshold", "target_N": 0.5},
                       offset=depth),
        ]
        return plan_dict(self.name, [StiffnessLevel.HIGH, StiffnessLevel.HIGH, level], phases, [])


@pytest.fixture
def pad_family():
    family = register_family(PadPressFamily())
    try:
        yield family
    finally:
        unregister_family("pad_press")


def test_toy_family_runs_a_closed_loop_episode(pad_family, tmp_path):
    from forte_torch.runner import read_step_records, run_episode

    assert "pad_press" in families()
    summary = run_episode({"scene": "pad_press_scene", "scene_params": {"k": 300.0}, "steps": 120,
                           "out_dir": str(tmp_path / "run"), "plots": False, "threads": 1})
    assert summary.status in ("success", "budget"), summary.error
    assert summary.first_contact_step is not None, "the hand never reached the pad"
    assert summary.band == (2.0, 5.0)  # the family's evaluation band (the declared one)
    assert summary.success, (summary.steps_in_band, summary.max_force_n)
    steps = read_step_records(tmp_path / "run")
    assert steps[0]["phase"] == "approach" and steps[-1]["phase"] == "press"


def test_toy_family_reaches_prompts_and_schema_and_goes_away(pad_family):
    from forte_torch.planning.schema import plan_json_schema
    from forte_torch.sim.scenes import available_scenes, scene_facts

    facts = scene_facts("pad_press_scene")
    user = build_messages(PlanContext(facts=facts))[1]["content"]
    assert "Press the pad straight down" in user and "300" not in user  # no k in the prompt
    assert "pad_press" in plan_json_schema()["properties"]["task_family"]["enum"]
    unregister_family("pad_press")
    assert "pad_press_scene" not in available_scenes()
    assert plan_json_schema()["properties"]["task_family"]["enum"] == ["spring", "force_hold", "wall_lift"]
    register_family(pad_family)  # for the fixture's teardown
