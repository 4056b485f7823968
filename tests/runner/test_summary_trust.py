"""A summary is checked, not trusted (issue 19, item 4).

A run counts as finished only when its summary.json parses through the typed schema, its
summary digest covers that content and the run's config.json (and the step log's digest
inside it matches the log), and the config (less ``out_dir``) is the one the sweep wants.
A bad summary is one rerun (sweep) or one skipped run (report) with a one-line warning;
a killed worker is a failed run and the sweep goes on; a moved sweep folder resumes as is.

The module imports only light modules at the top: the killed-worker tests pickle functions
of this module into spawned worker processes, which import it.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import signal
from pathlib import Path

import pytest

from forte_torch.runner.engines import run_jobs

TINY = {"steps": 5, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}
GRID = {"scene_params.k": [200, 800]}


def _configs(out: Path, grid: dict | None = None) -> list:
    from forte_torch.runner.sweep import SweepConfig, expand_sweep

    return expand_sweep(SweepConfig(out_dir=str(out), base=TINY, grid=grid or GRID))


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished two-run sweep (k=200, k=800); tests work on copies (:func:`_clone`)."""
    from forte_torch.runner.sweep import run_sweep

    out = tmp_path_factory.mktemp("trust") / "sweep"
    res = run_sweep(_configs(out), progress=False)
    assert sorted(res.ran) == ["k=200", "k=800"]
    return out


def _clone(src: Path, dst: Path) -> Path:
    """A copy of a sweep folder that looks as if it had been run at ``dst`` (config.json's
    out_dir and summary.json's run_dir rewritten), so that only what a test changes differs."""
    shutil.copytree(src, dst)
    for run in dst.iterdir():
        if not run.is_dir():
            continue
        cfg = json.loads((run / "config.json").read_text())
        cfg["out_dir"] = str(run)
        (run / "config.json").write_text(json.dumps(cfg, indent=1))
        summary = json.loads((run / "summary.json").read_text())
        summary["run_dir"] = str(run)
        (run / "summary.json").write_text(json.dumps(summary, indent=1))
    return dst


def _rows(out: Path) -> dict[str, dict[str, str]]:
    with (out / "results.csv").open(encoding="utf-8") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def _edit(path: Path, **changes) -> None:
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data, indent=1))


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


# --------------------------------------------------------------------------- edited summaries


@pytest.mark.parametrize(("field", "value"), [("steps", 999), ("max_force_n", 123.5)])
def test_an_edited_summary_is_rerun_on_resume(field, value, finished, tmp_path, caplog):
    from forte_torch.runner.sweep import run_sweep

    out = _clone(finished, tmp_path / "sweep")
    true = json.loads((out / "k=200" / "summary.json").read_text())[field]
    _edit(out / "k=200" / "summary.json", **{field: value})  # the log is untouched
    res = run_sweep(_configs(out), progress=False)
    assert res.ran == ["k=200"] and res.skipped == ["k=800"] and res.damaged == ["k=200"]
    assert "does not match" in res.reasons["k=200"]
    assert any("k=200" in w and "does not match" in w for w in _warnings(caplog))
    assert float(_rows(out)["k=200"][field]) == float(true)  # the rerun's number, not the edit


@pytest.mark.parametrize(("field", "value"), [("steps", 999), ("max_force_n", 123.5)])
def test_an_edited_summary_is_left_out_of_the_report(field, value, finished, tmp_path, capsys):
    from forte_torch.cli import main

    out = _clone(finished, tmp_path / "sweep")
    _edit(out / "k=200" / "summary.json", **{field: value})
    assert main(["report", str(out)]) == 0
    captured = capsys.readouterr()
    assert "| k=800" in captured.out and "| k=200" not in captured.out
    warned = [ln for ln in captured.err.splitlines() if "warning: skipped" in ln]
    assert len(warned) == 1 and "k=200" in warned[0] and "does not match" in warned[0]


def test_a_log_and_summary_copied_from_another_run_are_not_trusted(finished, tmp_path, capsys):
    from forte_torch.cli import main
    from forte_torch.runner.sweep import run_sweep

    out = _clone(finished, tmp_path / "sweep")
    for name in ("steps.jsonl", "summary.json"):  # k=200's results under k=800's config
        shutil.copy(out / "k=200" / name, out / "k=800" / name)
    assert main(["report", str(out)]) == 0
    captured = capsys.readouterr()
    assert "warning: skipped" in captured.err and "k=800" in captured.err
    res = run_sweep(_configs(out), progress=False)
    assert res.ran == ["k=800"] and res.skipped == ["k=200"]
    row = _rows(out)["k=800"]
    assert float(row["k_true"]) == 800.0 and float(row["config.scene_params.k"]) == 800.0


def test_a_summary_without_a_digest_is_reported_but_rerun_by_a_sweep(finished, tmp_path, capsys):
    """Backwards compatibility: a summary written before summary digests still reads."""
    from forte_torch.cli import main
    from forte_torch.runner.sweep import run_sweep

    out = _clone(finished, tmp_path / "sweep")
    path = out / "k=200" / "summary.json"
    data = json.loads(path.read_text())
    data.pop("summary_digest")
    path.write_text(json.dumps(data, indent=1))
    assert main(["report", str(out)]) == 0
    captured = capsys.readouterr()
    assert "| k=200" in captured.out and "warning" not in captured.err
    res = run_sweep(_configs(out), progress=False)
    assert res.ran == ["k=200"] and "summary digest" in res.reasons["k=200"]


def test_report_csv_reads_a_legacy_run_whose_config_is_not_an_object(finished, tmp_path, capsys):
    from forte_torch.cli import main

    out = _clone(finished, tmp_path / "sweep")
    path = out / "k=200" / "summary.json"
    data = json.loads(path.read_text())
    data.pop("summary_digest")  # a legacy summary: nothing covers config.json
    path.write_text(json.dumps(data))
    (out / "k=200" / "config.json").write_text("[1, 2]")
    assert main(["report", str(out), "--format", "csv"]) == 0
    rows = {r["name"]: r for r in csv.DictReader(capsys.readouterr().out.splitlines())}
    assert rows["k=200"]["config.scene"] == "" and rows["k=800"]["config.scene"] == "spring_button"


# --------------------------------------------------------------------------- corrupt summaries


def _set(**kv):
    def corrupt(path: Path) -> None:
        _edit(path, **kv)
    return corrupt


def _drop(key):
    def corrupt(path: Path) -> None:
        data = json.loads(path.read_text())
        del data[key]
        path.write_text(json.dumps(data))
    return corrupt


def _text(text: str | bytes):
    def corrupt(path: Path) -> None:
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
    return corrupt


def _truncated(path: Path) -> None:
    text = path.read_text()
    path.write_text(text[: len(text) // 2])


def _nan_force(path: Path) -> None:
    data = json.loads(path.read_text())
    data["max_force_n"] = float("nan")
    path.write_text(json.dumps(data))  # a NaN literal, which json.loads accepts


def _folder(path: Path) -> None:
    path.unlink()
    path.mkdir()


#: kind -> (how to corrupt k=200's summary.json, what the warning must name)
CORRUPT = {
    "steps_string": (_set(steps="x"), "steps"),
    "steps_numeric_string": (_set(steps="5"), "steps"),
    "steps_bool": (_set(steps=True), "steps"),
    "max_force_string": (_set(max_force_n="x"), "max_force_n"),
    "max_force_nan": (_nan_force, "max_force_n"),
    "band_one_value": (_set(band=[2.8]), "band"),
    "band_string": (_set(band="2.8-5.2"), "band"),
    "events_list": (_set(events=["contact"]), "events"),
    "events_count_string": (_set(events={"contact": "1"}), "events"),
    "status_numeric": (_set(status=3), "status"),
    "status_unknown": (_set(status="finished"), "status"),
    "name_null": (_set(name=None), "name"),
    "k_true_string": (_set(k_true="200"), "k_true"),
    "sigma_hat_2x2": (_set(sigma_hat=[[1.0, 0.0], [0.0, 1.0]]), "sigma_hat"),
    "sigma_eig_strings": (_set(sigma_eig=["a", "b", "c"]), "sigma_eig"),
    "timing_list": (_set(timing=[1.0]), "timing"),
    "missing_field": (_drop("steps"), "steps"),
    "extra_junk_field": (_set(junk={"x": 1}), "junk"),
    "json_list": (_text("[1, 2]"), "JSON object"),
    "json_null": (_text("null"), "JSON object"),
    "json_number": (_text("3"), "JSON object"),
    "invalid_json": (_text("{broken"), "not valid JSON"),
    "truncated_json": (_truncated, "not valid JSON"),
    "empty_file": (_text(""), "not valid JSON"),
    "binary_garbage": (_text(b"\xff\xfe\x00\x81"), "UTF-8"),
    "deeply_nested": (_text("[" * 200_000 + "]" * 200_000), "nested"),
    "folder": (_folder, "folder"),
}


@pytest.mark.parametrize("kind", sorted(CORRUPT))
def test_report_skips_a_corrupt_summary_with_one_warning(kind, finished, tmp_path, capsys):
    from forte_torch.cli import main

    out = _clone(finished, tmp_path / "sweep")
    corrupt, named = CORRUPT[kind]
    corrupt(out / "k=200" / "summary.json")
    assert main(["report", str(out)]) == 0
    assert main(["report", str(out), "--format", "csv"]) == 0
    captured = capsys.readouterr()
    assert "| k=800" in captured.out and "| k=200" not in captured.out
    warned = [ln for ln in captured.err.splitlines() if "warning: skipped" in ln]
    assert len(warned) == 2, captured.err  # once per report
    assert "k=200" in warned[0] and named in warned[0], warned[0]


@pytest.mark.parametrize("kind", sorted(CORRUPT))
def test_a_corrupt_summary_is_one_rerun_run_and_the_tables_are_written(kind, finished, tmp_path,
                                                                       caplog):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    from forte_torch.runner.sweep import run_sweep

    out = _clone(finished, tmp_path / "sweep")
    corrupt, named = CORRUPT[kind]
    corrupt(out / "k=200" / "summary.json")
    res = run_sweep(_configs(out), progress=False)
    assert res.skipped == ["k=800"] and res.ran == ["k=200"] and res.damaged == ["k=200"]
    assert named in res.reasons["k=200"]
    assert [w for w in _warnings(caplog) if "k=200" in w and named in w]
    status = {s.name: s.status for s in res.summaries}
    # a folder named summary.json cannot be replaced: that run fails, the sweep goes on
    assert status == {"k=200": "error" if kind == "folder" else "budget", "k=800": "budget"}
    frame = pd.read_parquet(out / "results.parquet")
    assert sorted(frame["name"]) == ["k=200", "k=800"]
    assert frame["max_force_n"].dtype.kind == "f" and frame["steps"].dtype.kind == "i"
    if kind != "folder":  # the rerun run is finished now: the next resume skips both
        assert run_sweep(_configs(out), progress=False).ran == []


# --------------------------------------------------------------------------- a moved sweep folder


def test_a_moved_sweep_folder_resumes_without_rerunning(tmp_path, capsys):
    from forte_torch.cli import main
    from forte_torch.runner.sweep import run_sweep

    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"out_dir": str(tmp_path / "a"), "base": TINY, "grid": GRID}))
    assert main(["sweep", str(sweep), "--no-progress"]) == 0
    assert "2 run, 0 skipped" in capsys.readouterr().out
    shutil.move(tmp_path / "a", tmp_path / "b")
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "0 run, 2 skipped" in out and "rerun" not in out
    rows = _rows(tmp_path / "b")
    assert rows["k=800"]["config.out_dir"] == str(tmp_path / "b" / "k=800")
    res = run_sweep(_configs(tmp_path / "b"), progress=False)
    assert res.ran == [] and {s.run_dir for s in res.summaries} == {
        str(tmp_path / "b" / "k=200"), str(tmp_path / "b" / "k=800")}


# --------------------------------------------------------------------------- a killed worker


def _double_or_die(job):
    """An engine job; one that asks for it kills its own worker process."""
    if any(c.get("die") for c in job):
        os.kill(os.getpid(), signal.SIGKILL)
    return [{"x": 2 * c["x"]} for c in job]


def test_a_killed_worker_is_a_lost_job_and_the_others_finish(caplog):
    jobs = [[{"x": 0}], [{"x": 1, "die": True}], [{"x": 2}], [{"x": 3}]]
    lost: list = []

    def record_lost(job, why):
        lost.append((job, why))
        return [{"lost": why}]

    got = dict(run_jobs(_double_or_die, jobs, workers=2, lost=record_lost))
    assert got[0] == [{"x": 0}] and got[2] == [{"x": 4}] and got[3] == [{"x": 6}]
    assert [job for job, _ in lost] == [jobs[1]] and "died" in got[1][0]["lost"]
    pool_lines = [w for w in _warnings(caplog) if "worker process died" in w]
    assert pool_lines and all("\n" not in w for w in pool_lines)


def _sweep_job_killing_k800(config_jsons):
    """The sweep's engine job, except that the run k=800 kills its own worker process."""
    from forte_torch.runner.sweep import _job

    if any(c["name"] == "k=800" for c in config_jsons):
        os.kill(os.getpid(), signal.SIGKILL)
    return _job(config_jsons)


@pytest.mark.slow
def test_a_killed_worker_is_an_error_run_and_the_sweep_goes_on(tmp_path, monkeypatch, caplog):
    from forte_torch.runner.sweep import run_sweep, verify_run

    monkeypatch.setattr("forte_torch.runner.sweep._job", _sweep_job_killing_k800)
    cfgs = _configs(tmp_path / "sweep")
    res = run_sweep(cfgs, workers=2, progress=False)
    status = {s.name: s.status for s in res.summaries}
    assert status == {"k=200": "budget", "k=800": "error"}
    assert "died" in res.errors[0].error
    assert any("k=800" in w and "died" in w for w in _warnings(caplog))
    assert set(_rows(tmp_path / "sweep")) == {"k=200", "k=800"}
    assert verify_run(cfgs[1].out_dir)[1] == "error run"
    monkeypatch.undo()  # nothing was lost: the resume runs k=800 alone
    again = run_sweep(cfgs, progress=False)
    assert again.ran == ["k=800"] and again.skipped == ["k=200"]
