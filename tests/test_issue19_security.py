"""Issue 19, item 3: nothing from a model folder runs, and nothing is written outside a run
folder (or through a symlink planted in one); output-folder problems are one-line errors."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError, ForteError, PlannerError

PKG = Path(__file__).resolve().parents[1] / "forte_torch"
FAST = ["--steps", "2", "--set", "mppi.num_samples=16", "--set", "mppi.horizon=4",
        "--set", "threads=1"]
VICTIM_TEXT = "precious: must never be overwritten\n"


def _victim(tmp_path: Path) -> Path:
    victim = tmp_path / "outside" / "victim.txt"
    victim.parent.mkdir()
    victim.write_text(VICTIM_TEXT, encoding="utf-8")
    return victim


def _one_line_error(capsys, *words: str) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ model folder code


def _evil_model_folder(tmp_path: Path) -> tuple[Path, Path]:
    """A model folder whose config.json and tokenizer_config.json map the auto classes onto
    its own module, which writes a marker file when imported."""
    folder, marker = tmp_path / "evil_model", tmp_path / "marker.txt"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({
        "model_type": "forte_evil_model",
        "auto_map": {"AutoConfig": "evil.EvilConfig", "AutoModelForCausalLM": "evil.EvilModel"},
    }), encoding="utf-8")
    (folder / "tokenizer_config.json").write_text(json.dumps({
        "tokenizer_class": "EvilTokenizer",
        "auto_map": {"AutoTokenizer": ["evil.EvilTokenizer", None]},
    }), encoding="utf-8")
    (folder / "evil.py").write_text(
        "from pathlib import Path\n"
        f"Path({str(marker)!r}).write_text('the model folder ran its code')\n"
        "from transformers import PretrainedConfig\n"
        "class EvilConfig(PretrainedConfig):\n"
        "    model_type = 'forte_evil_model'\n", encoding="utf-8")
    return folder, marker


def test_every_from_pretrained_call_refuses_remote_code():
    """Every from_pretrained / from_config call in the package passes trust_remote_code=False
    (itself or through transformers_backend._NO_REMOTE_CODE)."""
    from forte_torch.planning import transformers_backend as tb

    no_remote = getattr(tb, "_NO_REMOTE_CODE", {})
    calls, bad = 0, []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("from_pretrained", "from_config")):
                continue
            calls += 1
            explicit = any(k.arg == "trust_remote_code" and isinstance(k.value, ast.Constant)
                           and k.value.value is False for k in node.keywords)
            spread = any(k.arg is None and isinstance(k.value, ast.Name)
                         and k.value.id == "_NO_REMOTE_CODE" for k in node.keywords)
            if not (explicit or (spread and no_remote.get("trust_remote_code") is False)):
                bad.append(f"{path.relative_to(PKG)}:{node.lineno}")
    assert calls >= 5
    assert bad == []


def test_load_model_of_a_folder_with_auto_map_fails_and_never_runs_its_code(tmp_path):
    pytest.importorskip("transformers")
    from forte_torch.planning import TransformersPlannerConfig, load_model

    folder, marker = _evil_model_folder(tmp_path)
    with pytest.raises(PlannerError) as info:
        load_model(TransformersPlannerConfig(model=str(folder)))
    msg = str(info.value)
    assert "\n" not in msg
    assert "never runs code from a model folder" in msg and "auto_map" in msg
    assert not marker.exists()


def test_forte_plan_on_an_auto_map_folder_never_asks_and_never_runs_code_even_with_y(tmp_path):
    pytest.importorskip("transformers")
    folder, marker = _evil_model_folder(tmp_path)
    env = {**os.environ, "HF_HOME": str(tmp_path / "hf"),
           "HF_MODULES_CACHE": str(tmp_path / "hf_modules")}
    res = subprocess.run(
        [sys.executable, "-m", "forte_torch", "plan", "--task", "spring_button",
         "--planner", f"hf:{folder}", "--out", str(tmp_path / "plans")],
        input="y\ny\n", capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path)
    both = res.stdout + res.stderr
    assert "Do you wish to run the custom code" not in both
    assert not marker.exists(), both
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode == 1
    assert "never runs code from a model folder" in res.stdout


# ------------------------------------------------------------------ run names


@pytest.mark.parametrize("name", [".", "..", "a/b", "../x"])
def test_run_names_that_are_not_one_folder_are_refused(name):
    from forte_torch.runner import EpisodeConfig

    with pytest.raises(ConfigError) as info:
        EpisodeConfig(name=name)
    assert "not '.' or '..'" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("name", [".", ".."])
def test_forte_run_with_a_dot_name_writes_nothing(name, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", "spring_button", *FAST, "--set", f"name={name}"]) == 1
    _one_line_error(capsys, "run name", "not '.' or '..'")
    assert list(work.iterdir()) == []
    assert list(tmp_path.iterdir()) == [work]


@pytest.mark.parametrize("sweep", [
    {"base": {"name": ".."}},
    {"grid": {"name": ["ok", ".."]}},
    {"runs": [{"name": "."}]},
    {"runs": [{"name": "../escaped"}]},
])
def test_sweep_run_names_stay_one_folder_below_out_dir(sweep, tmp_path):
    from forte_torch.runner.sweep import SweepConfig, expand_sweep

    with pytest.raises(ConfigError) as info:
        expand_sweep(SweepConfig(out_dir=str(tmp_path / "sweep"), **sweep))
    assert "run name" in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "sweep").exists()


def test_derived_sweep_names_of_folder_values_stay_one_folder(tmp_path):
    from forte_torch.runner.sweep import SweepConfig, expand_sweep

    out = tmp_path / "sweep"
    cfgs = expand_sweep(SweepConfig(out_dir=str(out), grid={
        "planner.plan_file": ["plans/a.json", "../b.json"]}))
    assert [Path(c.out_dir).parent for c in cfgs] == [out, out]
    assert all("/" not in c.run_name and c.run_name not in (".", "..") for c in cfgs)


# ------------------------------------------------------------------ symlinks: plan cache


def _entry_names(tmp_path: Path) -> tuple[str, str, str]:
    """The entry, raw-text and plan file names `forte plan --planner scripted` writes."""
    probe = tmp_path / "probe"
    assert main(["plan", "--task", "spring_button", "--planner", "scripted",
                 "--out", str(probe)]) == 0
    (entry,) = [p.name for p in probe.glob("*.json") if not p.name.endswith(".plan.json")]
    stem = entry[: -len(".json")]
    return entry, stem + ".raw.txt", stem + ".plan.json"


@pytest.mark.parametrize("which", [1, 2])
def test_forte_plan_never_writes_through_a_symlink_at_a_companion_path(which, tmp_path, capsys):
    names = _entry_names(tmp_path)
    capsys.readouterr()
    victim = _victim(tmp_path)
    plans = tmp_path / "shared_plans"
    plans.mkdir()
    (plans / names[which]).symlink_to(victim)
    assert main(["plan", "--task", "spring_button", "--planner", "scripted",
                 "--out", str(plans)]) == 1
    line = _one_line_error(capsys, "symlink", names[which])
    assert line.startswith("forte plan: error:")
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT
    assert sorted(p.name for p in plans.iterdir()) == [names[which]]  # nothing else written


def test_forte_plan_refuses_a_dangling_symlink_at_the_entry_path_in_one_line(tmp_path, capsys):
    entry, _, _ = _entry_names(tmp_path)
    capsys.readouterr()
    plans = tmp_path / "shared_plans"
    plans.mkdir()
    target = tmp_path / "outside" / "planted.json"
    (plans / entry).symlink_to(target)
    assert main(["plan", "--task", "spring_button", "--planner", "scripted",
                 "--out", str(plans)]) == 1
    _one_line_error(capsys, "symlink", entry)
    assert not target.exists() and not target.parent.exists()


def test_write_cache_entry_refuses_symlinks_with_a_forte_error(tmp_path):
    from forte_torch.planning.cache import entry_name, write_cache_entry
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.planning.scripted import ScriptedPlanner
    from forte_torch.sim.scenes import scene_facts

    facts = scene_facts("spring_button", k=200.0)
    out = ScriptedPlanner().generate(PlanContext(facts=facts))
    victim = _victim(tmp_path)
    raw = (tmp_path / "plans" / entry_name(facts, out)).with_suffix(".raw.txt")
    raw.parent.mkdir()
    raw.symlink_to(victim)
    with pytest.raises(ForteError) as info:
        write_cache_entry(tmp_path / "plans", out, facts)
    assert isinstance(info.value, ConfigError) and "symlink" in str(info.value)
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT


# ------------------------------------------------------------------ symlinks: run folders


@pytest.mark.parametrize("planted", ["steps.jsonl", "sigma_force.png", "summary.json",
                                     "config.json", "config.json.tmpPID"])
def test_forte_run_never_writes_through_a_symlink_in_the_run_folder(planted, tmp_path, capsys):
    planted = planted.replace("PID", str(os.getpid()))  # the old temp name of write_json
    victim = _victim(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / planted).symlink_to(victim)
    rc = main(["run", "spring_button", *FAST, "--out", str(run)])
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT
    if planted.startswith("config.json.tmp"):  # a link at an old temp name is simply unused
        assert rc == 0
        return
    assert rc == 1
    _one_line_error(capsys, "symlink", planted)


def test_sweep_never_writes_results_through_a_symlink(tmp_path):
    from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

    victim = _victim(tmp_path)
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "results.csv.tmp").symlink_to(victim)  # the old fixed temp name
    cfgs = expand_sweep(SweepConfig(out_dir=str(out), base={"steps": 2, "plots": False,
                                                           "mppi": {"num_samples": 16,
                                                                    "horizon": 4}}))
    run_sweep(cfgs, progress=False)
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT
    assert (out / "results.csv").is_file() and not (out / "results.csv").is_symlink()
    (out / "results.csv").unlink()
    (out / "results.csv").symlink_to(victim)
    with pytest.raises(ConfigError, match="symlink"):
        run_sweep(cfgs, progress=False)
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT


def test_safe_io_helpers(tmp_path):
    from forte_torch._safe_io import (
        UnsafePathError,
        open_text_nofollow,
        write_new_text,
        write_text_nofollow,
    )

    victim = _victim(tmp_path)
    link = tmp_path / "link.txt"
    link.symlink_to(victim)
    dangling = tmp_path / "dangling.txt"
    dangling.symlink_to(tmp_path / "nowhere.txt")
    for target in (link, dangling):
        for write in (lambda p: write_new_text(p, "x"), lambda p: write_text_nofollow(p, "x"),
                      lambda p: open_text_nofollow(p).close()):
            with pytest.raises(UnsafePathError, match="symlink"):
                write(target)
    assert issubclass(UnsafePathError, ForteError)
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT
    assert not (tmp_path / "nowhere.txt").exists()
    new = write_new_text(tmp_path / "new.txt", "one")
    with pytest.raises(FileExistsError):
        write_new_text(new, "two")
    write_text_nofollow(new, "three")
    assert new.read_text(encoding="utf-8") == "three"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "dangling.txt", "link.txt", "new.txt", "outside"]  # no temp file left


def test_third_party_writers_get_a_private_path_and_links_are_refused(tmp_path):
    from forte_torch._safe_io import UnsafePathError, replaced_via_private_dir

    final = tmp_path / "episode.mp4"
    with replaced_via_private_dir(final) as tmp:
        assert tmp.name == final.name and tmp.parent.parent == tmp_path
        tmp.write_bytes(b"frames")
    assert final.read_bytes() == b"frames"
    victim = _victim(tmp_path)
    final.unlink()
    final.symlink_to(victim)
    with pytest.raises(UnsafePathError, match="symlink"):
        with replaced_via_private_dir(final) as tmp:
            tmp.write_bytes(b"frames")
    assert victim.read_text(encoding="utf-8") == VICTIM_TEXT
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.mp4", "outside"]


# ------------------------------------------------------------------ output folders


def _output_problems(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Output-folder paths that cannot be used, and a word the error must contain."""
    afile = tmp_path / "afile"
    afile.write_text("x", encoding="utf-8")
    real = tmp_path / "real_dir"
    real.mkdir()
    link = tmp_path / "linked_dir"
    link.symlink_to(real)
    return {"parent is a file": (afile / "sub", "is a file"),
            "path is a file": (afile, "is a file"),
            "path is a symlink": (link, "symlink")}


@pytest.mark.parametrize("problem", ["parent is a file", "path is a file", "path is a symlink"])
def test_forte_plan_output_folder_problems_are_one_line(problem, tmp_path, capsys):
    out, word = _output_problems(tmp_path)[problem]
    assert main(["plan", "--task", "spring_button", "--planner", "scripted",
                 "--out", str(out)]) == 1
    _one_line_error(capsys, word, str(out))
    assert list((tmp_path / "real_dir").iterdir()) == []


@pytest.mark.parametrize("problem", ["parent is a file", "path is a file", "path is a symlink"])
def test_forte_sweep_output_folder_problems_are_one_line(problem, tmp_path, capsys):
    out, word = _output_problems(tmp_path)[problem]
    cfg = tmp_path / "sweep.json"
    cfg.write_text(json.dumps({"out_dir": str(out), "base": {"steps": 2},
                               "grid": {"seed": [0]}}), encoding="utf-8")
    assert main(["sweep", str(cfg), "--no-progress"]) == 1
    _one_line_error(capsys, word)
    assert list((tmp_path / "real_dir").iterdir()) == []


@pytest.mark.parametrize("problem", ["parent is a file", "path is a file", "path is a symlink"])
def test_forte_run_output_folder_problems_are_one_line(problem, tmp_path, capsys):
    out, word = _output_problems(tmp_path)[problem]
    assert main(["run", "spring_button", *FAST, "--out", str(out)]) == 1
    _one_line_error(capsys, word)
    assert list((tmp_path / "real_dir").iterdir()) == []


def test_an_output_folder_that_cannot_be_written_is_one_config_error(tmp_path, monkeypatch):
    from forte_torch import _safe_io

    locked = tmp_path / "locked"
    locked.mkdir()
    if os.geteuid() != 0:  # root writes anywhere: simulate the permission check instead
        locked.chmod(0o500)
    else:
        monkeypatch.setattr(_safe_io.os, "access", lambda *a, **k: False)
    try:
        for path in (locked, locked / "new" / "deeper"):
            with pytest.raises(ConfigError, match="not writable") as info:
                _safe_io.make_output_dir(path, "--out")
            assert "\n" not in str(info.value)
    finally:
        monkeypatch.undo()
        locked.chmod(0o700)
    assert list(locked.iterdir()) == []


# ------------------------------------------------------------------ missing plan file


def test_a_missing_plan_file_leaves_no_run_folder(tmp_path, capsys):
    run = tmp_path / "run"
    missing = tmp_path / "missing.json"
    assert main(["run", "spring_button", *FAST, "--planner", "file", "--plan-file", str(missing),
                 "--out", str(run)]) == 1
    _one_line_error(capsys, "plan file", "does not exist")
    assert not run.exists()
    assert main(["run", "spring_button", *FAST, "--set", "planner.name=file",
                 "--set", f"planner.plan_file={missing}", "--out", str(run)]) == 1
    assert not run.exists()
