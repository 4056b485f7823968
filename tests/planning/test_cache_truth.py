"""The plan cache tells the truth: keys, `forte cache verify`, and no overwrites (issue 11)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from planning_helpers import spring_facts

from forte_torch.cli import main
from forte_torch.control.config import OSCConfig
from forte_torch.planning import CachedPlanner, ScriptedPlanner, propose
from forte_torch.planning.cache import (
    CacheEntryExistsError,
    load_cache_entries,
    refresh_cache,
    verify_cache,
    write_cache_entry,
)
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.validators import VALIDATOR_VERSION

SHIPPED = Path(__file__).resolve().parents[2] / "experiments" / "plans"


def test_the_shipped_cache_verifies():
    n, problems = verify_cache(SHIPPED, osc=OSCConfig())
    assert n >= 12
    assert problems == [], "\n".join(map(str, problems))


def test_forte_cache_verify_cli(capsys):
    assert main(["cache", "verify", str(SHIPPED)]) == 0
    assert "every one re-derives identically" in capsys.readouterr().out


def _copy_one(tmp_path: Path) -> Path:
    src = sorted(SHIPPED.glob("spring-button-*-s0.json"))[0]
    for suffix in (".json", ".plan.json", ".raw.txt"):
        shutil.copy(src.with_suffix(suffix) if suffix != ".json" else src,
                    tmp_path / (src.stem + suffix))
    return tmp_path / src.name


def test_verify_fails_on_a_stale_validated_plan_and_refresh_fixes_it(tmp_path, capsys):
    entry = _copy_one(tmp_path)
    assert verify_cache(tmp_path, osc=OSCConfig())[1] == []
    data = json.loads(entry.read_text())
    data["validated_plan"]["phases"][1]["force_band"] = [9.0, 9.5]  # what another rule set wrote
    entry.write_text(json.dumps(data, indent=1) + "\n")
    _, problems = verify_cache(tmp_path, osc=OSCConfig())
    assert any("stale validated_plan" in p.what for p in problems)
    assert main(["cache", "verify", str(tmp_path)]) == 1
    assert "stale validated_plan" in capsys.readouterr().out
    raw_before = data["raw_text"]
    assert refresh_cache(tmp_path, osc=OSCConfig()) == [entry.name]
    assert verify_cache(tmp_path, osc=OSCConfig())[1] == []
    assert json.loads(entry.read_text())["raw_text"] == raw_before  # the model's text is untouched


def test_verify_fails_on_a_tampered_plan_file_and_an_old_validator_version(tmp_path):
    entry = _copy_one(tmp_path)
    plan_file = entry.with_suffix(".plan.json")
    plan = json.loads(plan_file.read_text())
    plan["phases"][0]["Q"] = [1.0, 1.0, 1.0]
    plan_file.write_text(json.dumps(plan))
    data = json.loads(entry.read_text())
    data["validator_version"] = VALIDATOR_VERSION - 1
    entry.write_text(json.dumps(data))
    whats = [p.what for p in verify_cache(tmp_path, osc=OSCConfig())[1]]
    assert "is not the validated plan" in whats
    assert any("validator_version" in w for w in whats)
    # an entry of another validator version is not a cache hit
    facts = load_cache_entries(tmp_path)[0].facts()
    miss = propose(CachedPlanner(tmp_path), PlanContext(facts=facts))
    assert not miss.ok and "no cached plan" in miss.failure


def test_cache_key_has_model_decoding_and_validator_version(tmp_path):
    facts = spring_facts(200.0)
    out = ScriptedPlanner().generate(PlanContext(facts=facts))
    path = write_cache_entry(tmp_path, out, facts)
    data = json.loads(path.read_text())
    assert data["validator_version"] == VALIDATOR_VERSION and data["validator_rules"] == "full"
    assert data["decoding"] == {} and data["model_id"] == "scripted"
    # a different decoding configuration does not hit
    e = load_cache_entries(tmp_path)[0]
    hit = CachedPlanner(tmp_path, decoding={})
    assert hit.lookup(PlanContext(facts=facts)) is not None
    miss = CachedPlanner(tmp_path, decoding={"temperature": 0.3, "do_sample": True})
    assert miss.lookup(PlanContext(facts=facts)) is None
    assert e.path == path


def test_an_entry_is_never_overwritten(tmp_path):
    facts = spring_facts(200.0)
    out = ScriptedPlanner().generate(PlanContext(facts=facts))
    path = write_cache_entry(tmp_path, out, facts)
    before = path.read_bytes()
    with pytest.raises(CacheEntryExistsError, match="never overwritten"):
        write_cache_entry(tmp_path, out, facts, rules="paper")
    assert path.read_bytes() == before


def test_forte_plan_refuses_to_overwrite_and_cache_replay_writes_nothing(tmp_path, capsys):
    args = ["plan", "--task", "spring_button", "--k", "200", "--planner", "scripted", "--out", str(tmp_path)]
    assert main(args) == 0
    snapshot = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    capsys.readouterr()
    assert main(args) == 1
    assert "never overwritten" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == snapshot
    # replaying from the cache prints and writes nothing (it used to rewrite .plan.json)
    assert main(["plan", "--task", "spring_button", "--k", "200", "--planner", "cache",
                 "--out", str(tmp_path)]) == 0
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == snapshot
    assert verify_cache(tmp_path, osc=OSCConfig())[1] == []
