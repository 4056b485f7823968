"""``hf:<folder or model id>`` planners: factory, config, CLI and offline model-id lookup."""

from __future__ import annotations

import json
import shutil

import pytest

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError
from forte_torch.planning import PlannerConfig, TransformersPlanner, make_planner, propose
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan

pytest.importorskip("transformers")
pytest.importorskip("xgrammar")


def test_hf_names_build_the_transformers_planner(tiny_llama_dir):
    spec = f"hf:{tiny_llama_dir}"
    by_name = make_planner(spec, seed=3, prompt_style="compact")
    assert isinstance(by_name, TransformersPlanner)
    assert by_name.config.model == str(tiny_llama_dir)
    assert by_name.config.seed == 3 and by_name.config.prompt_style == "compact"
    by_config = make_planner(PlannerConfig(name=spec, seed=2, n_phases=1, timeout_s=60.0,
                                           prompt_style="compact", decoder="jump_forward"))
    assert isinstance(by_config, TransformersPlanner)
    assert by_config.config.model == str(tiny_llama_dir)
    assert (by_config.config.seed, by_config.config.n_phases, by_config.config.timeout_s) == (2, 1, 60.0)
    assert (by_config.config.prompt_style, by_config.config.decoder) == ("compact", "jump_forward")
    assert make_planner(PlannerConfig(name=spec)).config.prompt_style == "compact"
    assert by_config.model_id == tiny_llama_dir.name


def test_bad_hf_names_say_what_is_accepted(tiny_llama_dir):
    with pytest.raises(ConfigError, match=r"names no model; write hf:<local folder>"):
        PlannerConfig(name="hf:")
    with pytest.raises(ConfigError, match="names no model"):
        make_planner("hf:  ")
    with pytest.raises(ConfigError, match="names its model; drop model="):
        make_planner(f"hf:{tiny_llama_dir}", model="smollm2")
    with pytest.raises(ConfigError, match="unexpected keyword"):
        make_planner(f"hf:{tiny_llama_dir}", temprature=0.5)
    with pytest.raises(ConfigError, match=r"hf:<local folder or model id>"):
        PlannerConfig(name="hugging")
    with pytest.raises(ConfigError, match="unknown prompt_style 'short'; accepted: compact, full"):
        PlannerConfig(name="smollm2", prompt_style="short")
    with pytest.raises(ConfigError, match=r"planner\.decoder must be one of generate, jump_forward"):
        PlannerConfig(name="smollm2", decoder="greedy")


def test_hf_run_names_stay_one_folder():
    from forte_torch.runner.config import EpisodeConfig

    for name in ("hf:org/name", "hf:/models/tiny", "hf:C:\\models\\tiny"):
        run_name = EpisodeConfig.model_validate({"planner": {"name": name}}).run_name
        assert "/" not in run_name and ":" not in run_name and "\\" not in run_name, run_name
        assert "org-name" in run_name or "models-tiny" in run_name, run_name
    # the shipped planners' run names are unchanged
    assert EpisodeConfig().run_name == EpisodeConfig.model_validate(
        {"planner": {"name": "scripted"}}).run_name
    assert "_scripted_" in EpisodeConfig().run_name


def _fake_hub_cache(root, model_id: str, folder) -> None:
    """The layout huggingface_hub keeps: models--org--name/{refs/main, snapshots/<rev>/}."""
    repo = root / ("models--" + model_id.replace("/", "--"))
    rev = "0123456789abcdef0123456789abcdef01234567"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(rev)
    shutil.copytree(folder, repo / "snapshots" / rev)


def test_model_ids_resolve_from_the_local_hub_cache_only(tiny_llama_dir, tmp_path, monkeypatch,
                                                         spring200):
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(tmp_path))
    _fake_hub_cache(tmp_path, "tiny-org/tiny-llama", tiny_llama_dir)
    planner = make_planner("hf:tiny-org/tiny-llama", max_new_tokens=1500, n_phases=1,
                           decoder="jump_forward")
    assert planner.model_id == "tiny-org/tiny-llama" and not planner.needs_image
    prop = propose(planner, PlanContext(facts=spring200, n_phases=1), checks=False)
    assert prop.ok, prop.failure
    assert prop.output.model_id == "tiny-org/tiny-llama"
    assert planner.loaded.source == "safetensors"
    missing = propose(make_planner("hf:tiny-org/not-here"), PlanContext(facts=spring200))
    assert not missing.ok
    assert "not in the local Hugging Face cache" in missing.failure
    assert "never downloads" in missing.failure


def test_forte_plan_with_an_hf_folder_and_the_compact_style(tiny_llama_dir, tmp_path, capsys):
    rc = main(["plan", "--task", "spring_button", "--k", "200", "--planner", f"hf:{tiny_llama_dir}",
               "--n-phases", "1", "--max-new-tokens", "1500", "--prompt-style", "compact",
               "--decoder", "jump_forward", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    (entry_path,) = [p for p in tmp_path.glob("*.json") if not p.name.endswith(".plan.json")]
    entry = json.loads(entry_path.read_text())
    assert entry["schema"]["stage"] == "ok", out
    assert entry["meta"]["prompt_style"] == "compact"
    assert PhasePlan.model_validate_json(entry["raw_text"])  # stored expanded
    assert rc in (0, 1)  # a random model's plan may fail the validator; that is reported
    assert ("validated plan:" in out) == (rc == 0)


def test_forte_run_accepts_hf_planner_names(capsys):
    from forte_torch.cli.run import _planner_name

    assert _planner_name("hf:org/name") == "hf:org/name"
    assert _planner_name("cache") == "cache"
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match="hf:<local folder or model id>"):
        _planner_name("hf:")
    with pytest.raises(argparse.ArgumentTypeError, match="accepted: scripted, smollm2"):
        _planner_name("gpt4")
