"""Cache keys are the same on every machine (issue 19, item 1).

The facts part of a key hashes the declared facts only: the numbers a family derives from the
robot model (IK, Jacobian, K_c, force capacity) are left out, the declared floats are rounded
to 12 significant digits. ``forte cache verify`` recomputes the derived facts on this machine
and fails where a lookup would miss or where the robot model moved.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from forte_torch.cli import main
from forte_torch.control.config import OSCConfig
from forte_torch.planning.cache import (
    declared_facts,
    facts_from_dict,
    facts_hash,
    load_cache_entries,
    machine_facts,
    verify_cache,
)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "experiments" / "plans"
BOX_SCENES = ("foam_wall", "wall_lift")


def _perturb(value, rel: float):
    """Every float of a JSON-like record scaled by (1 + rel); zeros moved by 1e-3 rel (a
    zero computed on another CPU: cos 90 degrees is 6e-17)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, float):
        return value * (1.0 + rel) if value != 0.0 else 1e-3 * rel
    if isinstance(value, dict):
        return {k: _perturb(v, rel) for k, v in value.items()}
    if isinstance(value, list):
        return [_perturb(v, rel) for v in value]
    return value


def _box_entries():
    return [e for e in load_cache_entries(SHIPPED) if e.data["scene"] in BOX_SCENES]


def test_the_shipped_cache_has_box_entries_with_derived_facts():
    entries = _box_entries()
    assert len(entries) >= 9
    for e in entries:
        assert "robot" in e.data["facts"]["extra"]  # the IK pose, J^T, K_c of the contact pose


@pytest.mark.parametrize("rel", [1e-12, -1e-12, 1e-9])
def test_derived_floats_perturbed_leave_the_key_unchanged(rel):
    for e in _box_entries():
        data = copy.deepcopy(e.data["facts"])
        data["extra"]["robot"] = _perturb(data["extra"]["robot"], rel)
        data["force_budget"] = data["force_budget"] * (1.0 + rel)
        assert facts_hash(facts_from_dict(data)) == e.facts_hash


@pytest.mark.parametrize("rel", [1e-15, -1e-15, 4e-16])
def test_declared_floats_perturbed_in_the_last_bits_leave_the_key_unchanged(rel):
    for e in load_cache_entries(SHIPPED):
        data = _perturb(copy.deepcopy(e.data["facts"]), rel)
        assert facts_hash(data) == e.facts_hash, e.path.name


def test_a_declared_change_changes_the_key():
    e = _box_entries()[0]
    data = copy.deepcopy(e.data["facts"])
    data["object_mass"] = data["object_mass"] * 1.01
    assert facts_hash(data) != e.facts_hash
    data = copy.deepcopy(e.data["facts"])
    data["extra"]["gap"] = data["extra"]["gap"] + 1e-3
    assert facts_hash(data) != e.facts_hash


def test_declared_facts_drop_only_the_derived_fields():
    e = _box_entries()[0]
    full = e.data["facts"]
    dec = declared_facts(full)
    assert "force_budget" not in dec and "robot" not in dec["extra"]
    assert set(full) - set(dec) == {"force_budget"}
    assert set(full["extra"]) - set(dec["extra"]) == {"robot"}


def test_machine_facts_rederive_the_stored_reach_numbers():
    e = _box_entries()[0]
    live = machine_facts(e.facts(), OSCConfig())
    assert facts_hash(live) == e.facts_hash
    stored = e.data["facts"]["extra"]["robot"]["poses"][0]["k_c"]
    import torch

    torch.testing.assert_close(torch.tensor(live.extra["robot"]["poses"][0]["k_c"]),
                               torch.tensor(stored), rtol=1e-4, atol=1e-5)


_LOOKUP = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from _common import cached_entries
found = {s: sorted(e.path.name for st in ("compact", "full") for e in cached_entries(s, {}, prompt_style=st))
         for s in ("foam_wall", "wall_lift")}
print(json.dumps(found))
"""


def test_box_cache_lookups_from_a_fresh_process_find_every_shipped_entry():
    """The lookup an episode makes (facts computed afresh, in a new process, on this
    machine) finds every shipped box entry written for the default scenes' first plan, in
    either prompt style."""
    from forte_torch.planning.cache import prompt_style_of
    from forte_torch.planning.compact import build_messages_for
    from forte_torch.planning.prompts import PlanContext, prompt_hash
    from forte_torch.sim.scenes import scene_facts

    out = subprocess.run([sys.executable, "-c", _LOOKUP, str(ROOT / "experiments")], check=True,
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    found = json.loads(out.stdout.strip().splitlines()[-1])
    for scene in BOX_SCENES:
        key = facts_hash(scene_facts(scene))
        want = sorted(e.path.name for e in _box_entries()
                      if e.data["scene"] == scene and e.facts_hash == key and e.seed is not None
                      and e.prompt_hash == prompt_hash(build_messages_for(
                          PlanContext(facts=machine_facts(e.facts(), OSCConfig()), n_phases=3),
                          prompt_style_of(e.data["meta"]))))
        assert want, f"the shipped cache holds {scene} entries of the default scene"
        assert found[scene] == want


def _copy_cache(tmp_path: Path) -> Path:
    dst = tmp_path / "plans"
    shutil.copytree(SHIPPED, dst)
    return dst


def _old_rule_key(facts: dict) -> str:
    """The key as today's main hashed it: every field, raw floats included."""
    payload = json.dumps(dataclasses.asdict(facts_from_dict(facts)), sort_keys=True, default=repr)
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def test_verify_passes_on_the_shipped_cache():
    n, problems = verify_cache(SHIPPED, osc=OSCConfig())
    assert n == len(load_cache_entries(SHIPPED)) and problems == [], "\n".join(map(str, problems))


def test_verify_fails_where_another_machine_wrote_the_box_keys(tmp_path, capsys):
    """Box keys computed (by the old rule) from reach numbers perturbed as another CPU's are:
    a lookup on this machine would miss, and verify says so."""
    plans = _copy_cache(tmp_path)
    for e in load_cache_entries(plans):
        if e.data["scene"] not in BOX_SCENES:
            continue
        data = dict(e.data)
        facts = copy.deepcopy(data["facts"])
        facts["extra"]["robot"] = _perturb(facts["extra"]["robot"], 1e-12)
        data["facts"] = facts
        data["facts_hash"] = _old_rule_key(facts)
        e.path.write_text(json.dumps(data, indent=1) + "\n")
    _, problems = verify_cache(plans, osc=OSCConfig())
    misses = {p.file for p in problems if "a lookup on this machine misses" in p.what}
    assert misses == {e.path.name for e in load_cache_entries(plans) if e.data["scene"] in BOX_SCENES}
    assert main(["cache", "verify", str(plans)]) == 1
    assert "a lookup on this machine misses" in capsys.readouterr().out


def test_verify_fails_when_the_robot_model_moved(tmp_path):
    """Stored reach numbers 1e-3 away from this machine's (a changed robot model, not a
    CPU's last bits): the key still matches, but verify reports the drift."""
    plans = _copy_cache(tmp_path)
    e = next(e for e in load_cache_entries(plans) if e.data["scene"] == "foam_wall")
    data = copy.deepcopy(dict(e.data))
    data["facts"]["extra"]["robot"] = _perturb(data["facts"]["extra"]["robot"], 1e-3)
    e.path.write_text(json.dumps(data, indent=1) + "\n")
    problems = [p for p in verify_cache(plans, osc=OSCConfig())[1] if p.file == e.path.name]
    assert [p.what.split(":")[0] for p in problems] == ["the robot model changed"]


def test_verify_allows_last_bit_differences_in_the_reach_numbers(tmp_path):
    plans = _copy_cache(tmp_path)
    for e in load_cache_entries(plans):
        if e.data["scene"] in BOX_SCENES:
            data = copy.deepcopy(dict(e.data))
            data["facts"]["extra"]["robot"] = _perturb(data["facts"]["extra"]["robot"], 1e-12)
            e.path.write_text(json.dumps(data, indent=1) + "\n")
    assert verify_cache(plans, osc=OSCConfig())[1] == []


@pytest.mark.parametrize("edit", [
    lambda d: d.pop("facts_hash"),
    lambda d: d.pop("prompt_hash"),
    lambda d: d.update(meta=[]),
    lambda d: d["meta"].update(n_phases="x"),
    lambda d: d["meta"].update(seed=True),
    lambda d: d.update(facts=[1, 2]),
    lambda d: d.update(validator_version="v3"),
    lambda d: d.update(raw_text=17),
], ids=["no-facts-hash", "no-prompt-hash", "meta-list", "n-phases-str", "seed-bool", "facts-list",
        "version-str", "raw-int"])
def test_verify_reports_a_malformed_entry_in_one_line(tmp_path, capsys, edit):
    plans = tmp_path / "plans"
    plans.mkdir()
    src = sorted(SHIPPED.glob("spring-button-*-s0.json"))[0]
    data = json.loads(src.read_text())
    edit(data)
    (plans / src.name).write_text(json.dumps(data))
    n, problems = verify_cache(plans, osc=OSCConfig())
    assert n == 1 and problems and all("malformed entry" in p.what for p in problems)
    assert main(["cache", "verify", str(plans)]) == 1
    out = capsys.readouterr().out
    assert "malformed entry" in out and "Traceback" not in out
    assert main(["cache", "list", str(plans)]) == 0
    # a lookup skips it instead of crashing
    from forte_torch.planning import CachedPlanner, propose
    from forte_torch.planning.prompts import PlanContext

    good = load_cache_entries(SHIPPED)[0].facts()
    assert not propose(CachedPlanner(plans), PlanContext(facts=good)).ok


def test_rekey_gives_old_rule_entries_the_current_key_and_keeps_the_raw_text(tmp_path, capsys):
    plans = tmp_path / "plans"
    plans.mkdir()
    src = next(e for e in load_cache_entries(SHIPPED) if e.data["scene"] == "foam_wall")
    data = json.loads(src.path.read_text())
    old_key = _old_rule_key(data["facts"])
    data["facts_hash"] = old_key
    old_name = src.path.name.replace(f"-{src.facts_hash[:8]}-", f"-{old_key[:8]}-")
    (plans / old_name).write_text(json.dumps(data, indent=1) + "\n")
    raw = src.path.with_suffix(".raw.txt").read_text()
    (plans / old_name).with_suffix(".raw.txt").write_text(raw)
    (plans / old_name).with_suffix(".plan.json").write_text(src.path.with_suffix(".plan.json").read_text())
    assert any("a lookup on this machine misses" in p.what for p in verify_cache(plans, osc=OSCConfig())[1])
    assert main(["cache", "rekey", str(plans)]) == 0
    assert f"-> {src.path.name}" in capsys.readouterr().out
    assert sorted(p.name for p in plans.iterdir()) == sorted(
        [src.path.name, src.path.with_suffix(".raw.txt").name, src.path.with_suffix(".plan.json").name])
    assert verify_cache(plans, osc=OSCConfig())[1] == []
    assert (plans / src.path.name).with_suffix(".raw.txt").read_text() == raw
    assert json.loads((plans / src.path.name).read_text())["raw_text"] == data["raw_text"]
