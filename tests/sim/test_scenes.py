"""Scene registry: names, parameter validation, declared facts, MJCF."""

from __future__ import annotations

import math
import re

import mujoco
import pytest

from forte_torch.exceptions import SceneError
from forte_torch.sim import available_scenes, make_scene, scene_facts
from forte_torch.tasks.spring import BUTTON_BASE, CAP_TOP_HEIGHT


def test_available_scenes() -> None:
    assert available_scenes() == ["foam_wall", "spring_button", "tilted_spring", "wall_lift"]


def test_unknown_scene_lists_the_available_ones() -> None:
    with pytest.raises(SceneError) as info:
        scene_facts("sprng_button")
    msg = str(info.value)
    assert "sprng_button" in msg
    for name in available_scenes():
        assert name in msg
    with pytest.raises(SceneError, match="available"):
        make_scene("nope")


@pytest.mark.parametrize(
    ("name", "params", "pattern"),
    [
        ("spring_button", {"k": 0}, r"k must lie in \(0"),
        ("spring_button", {"k": -5}, r"k must lie in"),
        ("spring_button", {"k": float("nan")}, r"k must be finite"),
        ("spring_button", {"cap_mass": 0}, r"cap_mass must lie in \[0\.001, 1\]"),
        ("spring_button", {"d_target": 0.07}, r"d_target must lie in"),
        ("spring_button", {"stiffness": 3}, r"unknown parameter.*stiffness.*accepted: k="),
        ("tilted_spring", {"tilt_deg": 85}, r"tilt_deg must lie in \[-80, 80\]"),
        ("tilted_spring", {"tilt_deg": -80.5}, r"tilt_deg"),
        ("foam_wall", {"k_eff": 0}, r"k_eff must lie in"),
        ("foam_wall", {"box_mass": -1}, r"box_mass must lie in \[0\.01, 20\]"),
        ("foam_wall", {"force_band": (8, 3)}, r"force_band"),
        ("wall_lift", {"mu": -0.1}, r"mu must lie in"),
        ("wall_lift", {"box_mass": 0.0}, r"box_mass"),
    ],
)
def test_bad_parameters_name_the_parameter_and_range(name, params, pattern) -> None:
    with pytest.raises(SceneError, match=pattern):
        scene_facts(name, **params)
    with pytest.raises(SceneError, match=pattern):
        make_scene(name, **params)


def test_spring_button_facts() -> None:
    f = scene_facts("spring_button", k=800)
    assert f.task_family == "spring" and f.objects == ("button",)
    assert f.press_axis == (0.0, 0.0, -1.0)
    assert f.contact_point == (BUTTON_BASE[0], BUTTON_BASE[1], CAP_TOP_HEIGHT)
    assert f.declared_stiffness == 800 and f.target_depth == 0.02
    assert f.force_budget == 7.5 and f.target_force == pytest.approx(16.0)
    assert "800" not in f.description and not re.search(r"N/m|stiff", f.description)


def test_tilted_spring_axis() -> None:
    f = scene_facts("tilted_spring", k=200, tilt_deg=30)
    t = math.radians(30)
    assert f.press_axis == pytest.approx((-math.sin(t), 0.0, -math.cos(t)))
    assert f.contact_point[0] > BUTTON_BASE[0]
    assert "200" not in f.description


def test_box_scene_facts() -> None:
    f = scene_facts("foam_wall")
    assert f.task_family == "force_hold" and f.force_band == (3.0, 8.0)
    assert f.objects == ("box", "wall") and f.object_mass == pytest.approx(0.573)
    g = scene_facts("wall_lift", box_mass=0.09, mu=0.5)
    assert g.task_family == "wall_lift" and g.object_mass == 0.09 and g.friction == 0.5


@pytest.mark.parametrize("name", ["spring_button", "tilted_spring", "foam_wall", "wall_lift"])
def test_make_scene_compiles(name: str) -> None:
    scene = make_scene(name)
    model = mujoco.MjModel.from_xml_string(scene.xml)
    assert model.nu == 7
    for body in scene.object_bodies.values():
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) >= 0


def test_cap_mass_is_explicit() -> None:
    model = mujoco.MjModel.from_xml_string(make_scene("spring_button", cap_mass=0.03).xml)
    assert float(model.body("button").mass[0]) == pytest.approx(0.03)
    assert float(model.body("button_base").mass[0]) == 0.0


def test_a_foam_whose_travel_cannot_reach_the_band_top_is_refused() -> None:
    """Issue 21: k_eff = 100 N/m gives at most 5 N over the foam's 5 cm travel, below the
    [3, 8] N band; the scene says so before anything runs (it used to run 200 steps against
    the rigid stop)."""
    from forte_torch.exceptions import SceneError
    from forte_torch.runner import EpisodeConfig
    from forte_torch.tasks._box import FOAM_TRAVEL_M

    with pytest.raises(SceneError, match=r"k_eff=100 N/m with force_band top 8 N.*at most 5 N.*k_eff >= 160 N/m"):
        scene_facts("foam_wall", k_eff=100.0)
    with pytest.raises(Exception, match=r"at most 5 N before its rigid stop"):
        EpisodeConfig.model_validate({"scene": "foam_wall", "scene_params": {"k_eff": 100.0}})
    # the edge and the remedies the message names are accepted
    assert scene_facts("foam_wall", k_eff=8.0 / FOAM_TRAVEL_M).declared_stiffness == 160.0
    assert scene_facts("foam_wall", k_eff=100.0, force_band=(2.0, 5.0)).force_band == (2.0, 5.0)
