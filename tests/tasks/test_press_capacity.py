"""Issue 21, item 4: the spring scenes refuse a k whose band floor the arm cannot push to
(:func:`forte_torch.tasks.spring.press_capacity`), and a sweep records such grid points as
refused instead of crashing."""

from __future__ import annotations

import pytest

from forte_torch.exceptions import ConfigError, SceneRefusal
from forte_torch.runner import EpisodeConfig
from forte_torch.runner.sweep import SweepConfig, expand_sweep
from forte_torch.sim.scenes import scene_facts
from forte_torch.tasks.spring import press_capacity


def _capacity(scene: str, max_offset: float = 0.05, **params: float) -> float:
    f = scene_facts(scene, **params)
    return press_capacity(tuple(f.contact_point), tuple(f.press_axis), float(f.target_depth), 150.0, max_offset)


def test_the_press_capacity_is_the_action_box_limit_and_scales_with_it() -> None:
    """Upright: about 35 N (the loop's straight push saturated at about 39 N at k = 3000);
    the box binds long before the motors. Doubling max_offset doubles it. The tilted cap
    leans the push into the arm's soft x axis, so its capacity falls with the tilt."""
    up = _capacity("spring_button")
    assert 30.0 < up < 40.0, up
    assert _capacity("spring_button", max_offset=0.1) == pytest.approx(2 * up, rel=0.01)
    tilts = [_capacity("tilted_spring", tilt_deg=t) for t in (20.0, 30.0, 45.0)]
    assert tilts[0] > tilts[1] > tilts[2] and tilts[2] < 11.2 < tilts[0], tilts


def test_a_spring_beyond_the_arms_push_is_refused_with_both_numbers() -> None:
    with pytest.raises(SceneRefusal, match=r"k=3000 N/m puts the band's floor at 42 N"):
        EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 3000.0}})
    EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 1600.0}})
    # a larger action box serves it; so does a shallower target depth (0.7 k d* = 10.5 N)
    EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 3000.0},
                                  "plant": {"osc": {"max_offset": 0.1}}})
    EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 3000.0, "d_target": 0.005}})
    with pytest.raises(SceneRefusal, match=r"k=800 N/m .* 11.2 N .* use k <= 6\d\d N/m"):
        EpisodeConfig.model_validate({"scene": "tilted_spring", "scene_params": {"k": 800.0, "tilt_deg": 45.0}})
    # a refusal is a ConfigError: callers that catch bad configs catch it
    with pytest.raises(ConfigError):
        EpisodeConfig.model_validate({"scene": "spring_button", "scene_params": {"k": 3000.0}})


def test_a_sweep_records_refused_points_and_runs_the_rest(tmp_path) -> None:
    sweep = SweepConfig(out_dir=str(tmp_path), base={"scene": "spring_button"},
                        grid={"scene_params.k": [1600.0, 3000.0]})
    refused: list = []
    configs = expand_sweep(sweep, refused)
    assert [c.scene_params["k"] for c in configs] == [1600.0]
    assert len(refused) == 1 and refused[0][1]["scene_params"]["k"] == 3000.0 and "42 N" in refused[0][2]
    with pytest.raises(SceneRefusal):
        expand_sweep(sweep)
    # any other invalid point still raises, recorded or not
    bad = SweepConfig(out_dir=str(tmp_path), base={"scene": "spring_button"}, grid={"mppi.num_samples": [0]})
    with pytest.raises(ConfigError):
        expand_sweep(bad, [])
