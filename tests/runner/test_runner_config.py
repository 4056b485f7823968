"""EpisodeConfig validation: bad input is refused before anything runs, with the field named."""

from __future__ import annotations

import json

import pytest

from forte_torch.exceptions import ConfigError
from forte_torch.runner import EpisodeConfig, run_episode


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"setps": 200}, "setps"),
        ({"steps": 0}, "steps"),
        ({"steps": 10**6}, "steps"),
        ({"mppi": {"num_samples": 1}}, "num_samples"),
        ({"mppi": {"horizon": 24, "bogus": 1}}, "bogus"),
        ({"estimator": {"kind": "kalman"}}, "kind"),
        ({"planner": {"name": "gpt"}}, "name"),
        ({"plant": {"faults": {"force_noise_std": -1.0}}}, "force_noise_std"),
        ({"control": {"band_margin": 0.7}}, "band_margin"),
        ({"scene": "sprng_button"}, "scene"),
        ({"scene_params": {"k": -5.0}}, "k must lie in"),
        ({"scene_params": {"kk": 5.0}}, "unknown parameter"),
        ({"estimator": {"kind": "diagonal", "step": "normalized"}}, "normalized"),
        ({"mppi": {"dt": 0.01}}, "mppi.dt is set by the episode"),
        ({"plant": {"seed": 3}}, "plant.seed is set by the episode"),
        ({"monitor": {"watchers": ["stal"]}}, "unknown event"),
        ({"planner": {"name": "cache"}}, "cache_dir"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_config_is_rejected_with_the_field_named(data, field, tmp_path):
    data = {**data, "out_dir": str(tmp_path / "run")}
    with pytest.raises(ConfigError) as info:
        run_episode(data)
    msg = str(info.value)
    assert field in msg
    assert "[type=" not in msg and "input_value" not in msg and "http" not in msg, msg
    assert not (tmp_path / "run").exists(), "nothing may run (or be written) on a bad config"


def test_defaults_are_the_paper_settings():
    cfg = EpisodeConfig()
    assert cfg.steps == 200 and cfg.success_consecutive == 20
    assert cfg.mppi.num_samples == 128 and cfg.mppi.horizon == 24
    assert cfg.planner.name == "scripted" and cfg.use_validator and cfg.keep_matrix
    assert cfg.estimator.kind == "riemannian" and cfg.estimator.normalized is True
    assert EpisodeConfig(estimator={"kind": "diagonal"}).estimator.normalized is False


def test_sections_are_the_component_configs_with_their_defaults():
    from forte_torch.control import ControllerConfig, MPPIConfig
    from forte_torch.estimation import EstimatorConfig
    from forte_torch.planning import MonitorConfig, PlannerConfig
    from forte_torch.sim import PlantConfig

    cfg = EpisodeConfig()
    assert cfg.estimator == EstimatorConfig() and cfg.mppi == MPPIConfig()
    assert cfg.control == ControllerConfig() and cfg.plant == PlantConfig()
    assert cfg.monitor == MonitorConfig() and cfg.planner == PlannerConfig()


@pytest.mark.parametrize(("data", "expected"), [
    ({"mppi": {"num_sample": 64}}, "unknown key 'mppi.num_sample' (did you mean 'mppi.num_samples'?)"),
    ({"setps": 3}, "unknown key 'setps' (did you mean 'steps'?)"),
    ({"plant": {"osc": {"kpp": 3}}}, "unknown key 'plant.osc.kpp' (did you mean 'plant.osc.kp'?)"),
    ({"estimator": {"eta": -1}}, "estimator.eta must be a finite number in (0, 1e6], got -1"),
])
def test_errors_name_the_field_and_suggest_the_nearest_key(data, expected):
    with pytest.raises(ConfigError) as info:
        EpisodeConfig.model_validate(data)
    assert expected in str(info.value)
    assert str(info.value).count("invalid episode config") == 1


def test_a_config_that_is_not_an_object_is_refused():
    with pytest.raises(ConfigError, match="JSON object"):
        EpisodeConfig.model_validate([1, 2])


def test_resolved_config_round_trips():
    cfg = EpisodeConfig(scene_params={"k": 50}, seed=3, mppi={"num_samples": 64})
    again = EpisodeConfig.model_validate(json.loads(json.dumps(cfg.resolved())))
    assert again == cfg
    assert cfg.run_name == "spring_button_k=50_scripted_riemannian_seed=3"
