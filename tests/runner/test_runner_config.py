"""EpisodeConfig validation: bad input is refused before anything runs, with the field named."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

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
        ({"plant": {"force_noise_std": -1.0}}, "force_noise_std"),
        ({"control": {"band_margin": 0.7}}, "band_margin"),
        ({"scene": "sprng_button"}, "scene"),
        ({"scene_params": {"k": -5.0}}, "k must lie in"),
        ({"scene_params": {"kk": 5.0}}, "unknown parameter"),
        ({"estimator": {"kind": "diagonal", "normalized": True}}, "normalized"),
        ({"planner": {"name": "cache"}}, "cache_dir"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_config_is_rejected_with_the_field_named(data, field, tmp_path):
    data = {**data, "out_dir": str(tmp_path / "run")}
    with pytest.raises(ValidationError) as info:
        run_episode(data)
    assert field in str(info.value)
    assert not (tmp_path / "run").exists(), "nothing may run (or be written) on a bad config"


def test_defaults_are_the_paper_settings():
    cfg = EpisodeConfig()
    assert cfg.steps == 200 and cfg.success_consecutive == 20
    assert cfg.mppi.num_samples == 128 and cfg.mppi.horizon == 24
    assert cfg.planner.name == "scripted" and cfg.use_validator and cfg.keep_matrix
    assert cfg.estimator.kind == "riemannian" and cfg.estimator.normalized is True
    assert EpisodeConfig(estimator={"kind": "diagonal"}).estimator.normalized is False


def test_resolved_config_round_trips():
    cfg = EpisodeConfig(scene_params={"k": 50}, seed=3, mppi={"num_samples": 64})
    again = EpisodeConfig.model_validate(json.loads(json.dumps(cfg.resolved())))
    assert again == cfg
    assert cfg.run_name == "spring_button_k=50_scripted_riemannian_seed=3"
