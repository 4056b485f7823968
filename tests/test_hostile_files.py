"""Issue 33: nothing a user points forte_torch at crashes it, hangs it, or is written through.

Table-driven: every reader and writer (the CLI commands and the public functions behind
them) against every hostile kind of file. Each case asserts

* the result: a one-line error (exit status 1) where the file was asked for by name, or the
  right result where it is one file of a folder (the file is named and passed over);
* no traceback;
* no file outside the root changed (a victim file's bytes and mtime, a link's target);
* a time limit (a FIFO, a device or a huge file would otherwise block or exhaust the reader).

Running as root, a file's permissions do not stop a read: the ``unreadable`` kind then makes
``os.open`` refuse that one path, as the kernel would for another user.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from forte_torch import _safe_io
from forte_torch._safe_io import LIMITS, UnreadableFileError
from forte_torch.cli import main

REPO = Path(__file__).resolve().parents[1]
PLANS = REPO / "experiments" / "plans"
FAST = ["--steps", "2", "--set", "mppi.num_samples=8", "--set", "mppi.horizon=3",
        "--set", "threads=1", "--set", "plots=false"]
#: Wall time [s] any case may take (a FIFO or /dev/zero would block or fill memory for ever).
TIME_LIMIT_S = 30.0

READ_KINDS = ("link", "dangling", "loop", "device", "link_to_fifo", "fifo", "folder",
              "unreadable", "huge", "not_utf8", "wrong_type", "wrong_shape", "nan")
WRITE_KINDS = ("link", "dangling", "loop", "device", "link_to_fifo", "fifo", "folder")


# --------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def _within(seconds: float) -> Iterator[None]:
    """Fail (not hang) when the block takes longer than ``seconds`` of wall time."""
    def expired(signum, frame):
        raise TimeoutError(f"the case took more than {seconds:g} s: it hangs")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    t0 = time.perf_counter()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t0 < seconds


class Outside:
    """Files outside the root that no case may change: a victim with content, a FIFO."""

    def __init__(self, base: Path, content: bytes) -> None:
        self.dir = base / "outside"
        self.dir.mkdir()
        self.victim = self.dir / "victim.json"
        self.victim.write_bytes(content)
        self.fifo = self.dir / "pipe"
        os.mkfifo(self.fifo)
        self._before = self.snapshot()

    def snapshot(self) -> dict[str, tuple]:
        out = {}
        for p in sorted(self.dir.iterdir()):
            st = os.lstat(p)
            out[p.name] = (st.st_mode, st.st_size, st.st_mtime_ns,
                           p.read_bytes() if p.is_file() else None)
        return out

    def unchanged(self) -> None:
        assert self.snapshot() == self._before, "a file outside the root changed"


def _plant(kind: str, path: Path, valid: bytes, outside: Outside, *, limit: int,
           wrong_shape: bytes, nan: bytes, monkeypatch: pytest.MonkeyPatch) -> None:
    """Put the hostile ``kind`` at ``path`` (``valid``: the bytes a good file would hold)."""
    if kind == "link":
        path.symlink_to(outside.victim)
    elif kind == "dangling":
        path.symlink_to(outside.dir / "missing.json")
    elif kind == "loop":
        path.symlink_to(path)
    elif kind == "device":
        path.symlink_to("/dev/zero")
    elif kind == "link_to_fifo":
        path.symlink_to(outside.fifo)
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "unreadable":
        path.write_bytes(valid)
        path.chmod(0)
        if os.geteuid() == 0:  # root reads any file: refuse this one path as the kernel would
            real_open, target = os.open, str(path)

            def refusing_open(p, flags, *args, **kw):
                if os.fspath(p) == target:
                    raise PermissionError(13, "Permission denied", target)
                return real_open(p, flags, *args, **kw)

            monkeypatch.setattr(_safe_io.os, "open", refusing_open)
    elif kind == "huge":
        with path.open("wb") as fh:  # sparse: no disk is used
            fh.truncate(limit + 1)
    elif kind == "not_utf8":
        path.write_bytes(b'{"a": "\xff\xfe\xfa"}')
    elif kind == "wrong_type":
        path.write_bytes(b"[1, 2, 3]")
    elif kind == "wrong_shape":
        path.write_bytes(wrong_shape)
    elif kind == "nan":
        path.write_bytes(nan)
    else:  # pragma: no cover
        raise AssertionError(kind)


def _one_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, text
    return lines[0]


def _no_traceback(*texts: str) -> None:
    for t in texts:
        assert "Traceback" not in t, t


# --------------------------------------------------------------------------- shared files


@pytest.fixture(scope="module")
def cache_entry() -> Path:
    """One shipped plan-cache entry (the smallest spring-button one)."""
    return min((p for p in PLANS.glob("spring-button-*.json") if not p.name.endswith(".plan.json")),
               key=lambda p: p.stat().st_size)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A finished two-step run folder (config.json, steps.jsonl, summary.json)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["run", "spring_button", "--out", str(out), *FAST]) == 0
    return out


def spring_facts():
    from forte_torch.tasks import planner_facts

    return planner_facts("spring_button", {"k": 200.0})


def _memory_record() -> bytes:
    """A plan-memory record of the validated scripted plan of :func:`spring_facts`."""
    import tempfile

    from forte_torch.planning import PlanContext, ScriptedPlanner
    from forte_torch.planning.memory import PlanMemory
    from forte_torch.planning.schema import PhasePlan
    from forte_torch.planning.validators import validate_plan

    with tempfile.TemporaryDirectory() as d:
        facts = spring_facts()
        raw = ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text
        plan = validate_plan(PhasePlan.model_validate_json(raw), facts).plan
        rec = PlanMemory(d).add(facts, plan, source="s0")
        return (Path(d) / f"{rec.name}.json").read_bytes()


# --------------------------------------------------------------------------- the readers

# A reader: (setup(tmp, plant) -> call, how it reports).
#   "error":  the named file is refused: exit 1 and one error line naming it;
#   "listed": the file is one of a folder: named and passed over, nothing crashes.
Call = Callable[[], int]


def _config(tmp: Path, plant) -> Call:
    path = tmp / "cfg.json"
    plant(path, b'{"scene": "spring_button"}', limit=LIMITS["config"],
          wrong_shape=b'{"scene": "spring_button", "seed": "many"}',
          nan=b'{"scene": "spring_button", "mppi": {"temperature": NaN}}')
    return lambda: main(["run", "--config", str(path), "--no-out", *FAST])


def _sweep(tmp: Path, plant) -> Call:
    path = tmp / "sweep.json"
    plant(path, b'{"out_dir": "o", "grid": {"seed": [0]}}', limit=LIMITS["config"],
          wrong_shape=b'{"out_dir": "o", "grid": {"seed": 3}}',
          nan=b'{"out_dir": "o", "base": {"steps": NaN}, "grid": {"seed": [0]}}')
    return lambda: main(["sweep", str(path), "--dry-run", "--out", str(tmp / "o")])


def _plan_file(tmp: Path, plant, cache_entry: Path) -> Call:
    path = tmp / "plan.json"
    plant(path, cache_entry.read_bytes(), limit=LIMITS["cache entry"],
          wrong_shape=b'{"phases": "none"}', nan=b'{"phases": [{"name": "initial", "gamma": NaN}]}')
    return lambda: main(["run", "spring_button", "--planner", "file", "--plan-file", str(path),
                         "--no-out", *FAST])


def _cache(action: str) -> Callable:
    def setup(tmp: Path, plant, cache_entry: Path) -> Call:
        plans = tmp / "plans"
        plans.mkdir()
        shutil.copy(cache_entry, plans / cache_entry.name)
        data = json.loads(cache_entry.read_text(encoding="utf-8"))
        bad = dict(data, facts=[1, 2])
        plant(plans / "zz.json", cache_entry.read_bytes(), limit=LIMITS["cache entry"],
              wrong_shape=json.dumps(bad).encode(),
              nan=json.dumps(data).replace('"elapsed_s": ', '"elapsed_s": NaN, "x": ', 1).encode())
        return lambda: main(["cache", action, str(plans)])
    return setup


def _memory(tmp: Path, plant, cache_entry: Path) -> Call:
    mem = tmp / "mem"
    mem.mkdir()
    good = _memory_record()
    rec = json.loads(good)
    plant(mem / "zz.json", good, limit=LIMITS["memory record"],
          wrong_shape=json.dumps(dict(rec, facts={**rec["facts"], "contact_point": [0.1]})).encode(),
          nan=json.dumps(dict(rec, facts={**rec["facts"], "force_budget": 1.0})).replace(
              '"force_budget": 1.0', '"force_budget": NaN').encode())
    return lambda: main(["plan", "--task", "spring_button", "--planner", "scripted", "--memory",
                         str(mem), "--out", str(tmp / "out")])


def _report(tmp: Path, plant, finished_run: Path) -> Call:
    sweep = tmp / "sweep"
    shutil.copytree(finished_run, sweep / "good")
    shutil.copytree(finished_run, sweep / "bad")
    summary = sweep / "bad" / "summary.json"
    good = summary.read_bytes()
    summary.unlink()
    data = json.loads(good)
    plant(summary, good, limit=LIMITS["summary"],
          wrong_shape=json.dumps(dict(data, steps="many")).encode(),
          nan=json.dumps(dict(data, max_force_n=1.5)).replace('"max_force_n": 1.5', '"max_force_n": NaN').encode())
    return lambda: main(["report", str(sweep)])


READERS: dict[str, tuple[Callable, str, str]] = {
    # name: (setup, how it reports, a word the line carries)
    "run --config": (_config, "error", "config file"),
    "sweep CONFIG": (_sweep, "error", "sweep config"),
    "run --plan-file": (_plan_file, "error", "plan file"),
    "cache verify": (_cache("verify"), "listed", "zz.json"),
    "cache rekey": (_cache("rekey"), "listed", "zz.json"),
    "cache list": (_cache("list"), "listed", "zz.json"),
    "plan --memory": (_memory, "listed", "zz.json"),
    "report RUNS": (_report, "listed", "bad"),
}

# What a file that is not what it claims may be, per reader, when it still reads as JSON:
# (kind, reader) pairs whose "file" is valid input read another way (a wrong-shaped plan
# file is refused by the schema, the run then ends plan_error: exit 1, no traceback).
_SETUP_NEEDS = {"run --plan-file": "cache_entry", "cache verify": "cache_entry",
                "cache rekey": "cache_entry", "cache list": "cache_entry",
                "plan --memory": "cache_entry", "report RUNS": "finished_run"}


@pytest.mark.parametrize("kind", READ_KINDS)
@pytest.mark.parametrize("reader", list(READERS))
def test_a_hostile_file_never_crashes_hangs_or_leaks_a_reader(reader, kind, tmp_path, capsys,
                                                               monkeypatch, request):
    setup, how, word = READERS[reader]
    outside = Outside(tmp_path, b'{"scene": "spring_button", "precious": true}\n')

    def plant(path, valid, **kw):
        _plant(kind, path, valid, outside, monkeypatch=monkeypatch, **kw)

    extra = [request.getfixturevalue(_SETUP_NEEDS[reader])] if reader in _SETUP_NEEDS else []
    call = setup(tmp_path, plant, *extra)
    capsys.readouterr()
    with _within(TIME_LIMIT_S):
        rc = call()
    out, err = capsys.readouterr()
    _no_traceback(out, err)
    if how == "error":
        assert rc == 1, (out, err)
        line = _one_line(err) if err.strip() else _one_line([ln for ln in out.splitlines() if "error" in ln][-1])
        assert word in line or "plan_error" in out, line
    else:
        named = [ln for ln in (out + err).splitlines() if word in ln]
        assert named, (out, err)  # the hostile file is named, the rest is served
        if reader.startswith("cache"):  # verify (and rekey, which verifies) fail; list lists
            assert rc == (0 if reader == "cache list" else 1) and any(w in ln for ln in named for w in
                                   ("cannot be read", "is not", "must hold", "malformed", "facts", "not a cache entry")), named
        elif reader == "plan --memory":
            assert rc == 0, (out, err)
        elif reader == "report RUNS":  # the good run's row only
            rows = [ln for ln in out.splitlines() if ln.startswith("| spring_button_")]
            assert rc == 0 and len(rows) == 1 and "warning: skipped" in err, (out, err)
    outside.unchanged()


# ---- the public functions behind them


@pytest.mark.parametrize("kind", READ_KINDS)
def test_the_safe_reader_refuses_every_hostile_kind_in_one_line(kind, tmp_path, monkeypatch):
    from forte_torch._safe_io import read_json

    outside = Outside(tmp_path, b'{"a": 1}')
    path = tmp_path / "f.json"
    _plant(kind, path, b'{"a": 1}', outside, limit=64, wrong_shape=b'{"a": "x"}',
           nan=b'{"a": NaN}', monkeypatch=monkeypatch)
    with _within(TIME_LIMIT_S):
        if kind == "wrong_shape":  # a JSON object: the reader returns it, its caller checks fields
            assert read_json(path, what="test file", limit=64) == {"a": "x"}
            return
        with pytest.raises(UnreadableFileError) as info:
            read_json(path, what="test file", limit=64)
    msg = str(info.value)
    assert "\n" not in msg and "test file" in msg, msg
    outside.unchanged()


@pytest.mark.parametrize("kind", READ_KINDS)
def test_read_steps_and_verify_run_on_a_hostile_run_folder(kind, tmp_path, monkeypatch, finished_run):
    from forte_torch.runner import read_steps
    from forte_torch.runner.sweep import verify_run

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    outside = Outside(tmp_path, (finished_run / "steps.jsonl").read_bytes())
    for name, limit in (("steps.jsonl", LIMITS["step log"]), ("summary.json", LIMITS["summary"])):
        good = (run / name).read_bytes()
        (run / name).unlink()
        _plant(kind, run / name, good, outside, limit=limit, wrong_shape=b'{"steps": "x"}\n',
               nan=b'{"steps": NaN}\n', monkeypatch=monkeypatch)
    with _within(TIME_LIMIT_S):
        summary, why = verify_run(run)
        assert summary is None and why and "\n" not in why, why
        try:
            records = read_steps(run, frame=False)
        except (UnreadableFileError, FileNotFoundError, ValueError) as exc:
            assert "\n" not in str(exc)
        else:  # a step log that reads as JSON lines: whatever it holds, as dicts
            assert all(isinstance(r, dict) for r in records)
    outside.unchanged()


@pytest.mark.parametrize("kind", READ_KINDS)
def test_the_cache_planner_and_memory_pass_over_a_hostile_file(kind, tmp_path, monkeypatch, cache_entry):
    from forte_torch.control.config import OSCConfig
    from forte_torch.planning.cache import CachedPlanner, verify_cache
    from forte_torch.planning.memory import PlanMemory
    from forte_torch.planning.prompts import PlanContext

    outside = Outside(tmp_path, cache_entry.read_bytes())
    plans, mem = tmp_path / "plans", tmp_path / "mem"
    plans.mkdir()
    mem.mkdir()
    for folder, limit in ((plans, LIMITS["cache entry"]), (mem, LIMITS["memory record"])):
        _plant(kind, folder / "zz.json", cache_entry.read_bytes(), outside, limit=limit,
               wrong_shape=b'{"format": 1, "facts": [1]}', nan=b'{"format": 1, "x": NaN}',
               monkeypatch=monkeypatch)
    with _within(TIME_LIMIT_S):
        assert CachedPlanner(plans).lookup(PlanContext(facts=spring_facts())) is None
        n, problems = verify_cache(plans, osc=OSCConfig())
        assert n == (1 if kind == "wrong_shape" else 0) and problems  # a malformed entry is one
        memory = PlanMemory(mem)
        assert memory.recall(spring_facts()) is None
        assert [name for name, _ in memory.skipped] == ["zz.json"]
    outside.unchanged()


def test_a_link_in_a_folder_that_leaves_the_root_is_refused(tmp_path, finished_run, capsys):
    """``forte report SWEEP`` where one run folder of the sweep is a link to a run elsewhere:
    that run is another folder's, and is not reported as this sweep's."""
    from forte_torch.exceptions import SummaryError
    from forte_torch.runner.summary import load_summary

    sweep = tmp_path / "sweep"
    shutil.copytree(finished_run, sweep / "good")
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(finished_run, elsewhere / "other")
    (sweep / "linked").symlink_to(elsewhere / "other", target_is_directory=True)
    with pytest.raises(SummaryError, match="leads out of"):
        load_summary(sweep / "linked" / "summary.json", root=sweep)
    assert main(["report", str(sweep / "linked")]) == 0  # named by the user: it is theirs
    capsys.readouterr()
    assert main(["report", str(sweep)]) == 0
    out = capsys.readouterr().out
    assert len([ln for ln in out.splitlines() if ln.startswith("| spring_button_")]) == 1, out


def test_a_summary_that_links_to_another_runs_summary_is_not_this_runs_row(tmp_path, finished_run, capsys):
    sweep = tmp_path / "sweep"
    shutil.copytree(finished_run, sweep / "a")
    shutil.copytree(finished_run, sweep / "b")
    (sweep / "b" / "summary.json").unlink()
    (sweep / "b" / "summary.json").symlink_to(sweep / "a" / "summary.json")
    assert main(["report", str(sweep)]) == 0
    out, err = capsys.readouterr()
    assert len([ln for ln in out.splitlines() if ln.startswith("| spring_button_")]) == 1, out
    assert "symlink" in err and "b/summary.json" in err


def test_rekey_never_turns_a_link_into_a_file_of_the_cache(tmp_path, cache_entry):
    from forte_torch.planning.cache import rekey_cache

    plans, outside = tmp_path / "plans", tmp_path / "outside"
    plans.mkdir()
    outside.mkdir()
    data = json.loads(cache_entry.read_text(encoding="utf-8"))
    data["facts_hash"] = "0" * 64  # an old key: rekey would move it
    name = cache_entry.name.replace(cache_entry.name.split("-")[2], "00000000", 1)
    (outside / name).write_text(json.dumps(data), encoding="utf-8")
    (plans / name).symlink_to(outside / name)
    assert rekey_cache(plans) == []
    assert sorted(p.name for p in plans.iterdir()) == [name] and (plans / name).is_symlink()


def test_the_memory_recalls_only_what_the_validator_accepts_unchanged(tmp_path):
    from forte_torch.planning.memory import PlanMemory

    mem = tmp_path / "mem"
    mem.mkdir()
    rec = json.loads(_memory_record())
    bad = json.loads(json.dumps(rec))
    for ph in bad["plan"]["phases"]:
        if ph.get("force_band"):
            ph["force_band"] = [99.0, 100.0]
    (mem / "a_band.json").write_text(json.dumps(bad), encoding="utf-8")
    memory = PlanMemory(mem)
    assert memory.recall(spring_facts()) is None
    assert memory.skipped and "the validator changes its plan" in memory.skipped[0][1]
    (mem / "b_good.json").write_text(json.dumps(rec), encoding="utf-8")
    assert PlanMemory(mem).recall(spring_facts()).name == "b_good"


# --------------------------------------------------------------------------- the writers


def _show(flag: str) -> Callable:
    def setup(tmp: Path, target: Path) -> Call:
        argv = ["show", "spring_button", "--width", "32", "--height", "24"]
        argv += ["--out", str(target)] if flag == "--out" else ["--out", str(tmp / "f.png"), "--mp4", str(target)]
        return lambda: main(argv)
    return setup


def _run_file(name: str) -> Callable:
    def setup(tmp: Path, target: Path) -> Call:
        return lambda: main(["run", "spring_button", "--out", str(target.parent), *FAST])
    return setup


WRITERS: dict[str, tuple[Callable, str]] = {
    "show --out": (_show("--out"), "frame.png"),
    "show --mp4": (_show("--mp4"), "video.mp4"),
    "run: config.json": (_run_file("config.json"), "run/config.json"),
    "run: steps.jsonl": (_run_file("steps.jsonl"), "run/steps.jsonl"),
    "run: summary.json": (_run_file("summary.json"), "run/summary.json"),
}


@pytest.mark.parametrize("kind", WRITE_KINDS)
@pytest.mark.parametrize("writer", list(WRITERS))
def test_a_writer_never_writes_through_or_onto_a_hostile_path(writer, kind, tmp_path, capsys, monkeypatch):
    setup, rel = WRITERS[writer]
    outside = Outside(tmp_path, b"ORIGINAL\n")
    target = tmp_path / rel
    target.parent.mkdir(parents=True, exist_ok=True)
    _plant(kind, target, b"", outside, limit=1, wrong_shape=b"", nan=b"", monkeypatch=monkeypatch)
    call = setup(tmp_path, target)
    with _within(TIME_LIMIT_S):
        rc = call()
    out, err = capsys.readouterr()
    _no_traceback(out, err)
    assert rc == 1, (out, err)
    line = _one_line(err)
    assert "refusing to write" in line or "cannot be used" in line, line
    outside.unchanged()
    assert os.path.lexists(target)  # what was there is still there, untouched
