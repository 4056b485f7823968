"""Sweep engines: local processes (default) and Ray tasks give the same summaries and resume
the same way."""

from __future__ import annotations

import csv
import json

import pytest

from forte_torch.cli import main
from forte_torch.exceptions import ConfigError
from forte_torch.runner.engines import run_jobs
from forte_torch.runner.sweep import SweepConfig, expand_sweep, run_sweep

TINY = {"steps": 6, "mppi": {"num_samples": 16, "horizon": 4}, "plots": False}
GRID = {"scene_params.k": [50, 200], "seed": [0, 1]}


def _double(job):
    return [{"x": 2 * c["x"]} for c in job]


def test_local_engine_yields_every_job_once():
    jobs = [[{"x": i}] for i in range(5)]
    got = dict(run_jobs(_double, jobs))
    assert got == {i: [{"x": 2 * i}] for i in range(5)}


def test_engine_errors_name_what_is_accepted(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown sweep engine 'rya'.*did you mean 'ray'.*local, ray"):
        list(run_jobs(_double, [], engine="rya"))
    with pytest.raises(ConfigError, match="needs --engine ray"):
        list(run_jobs(_double, [], address="auto"))
    cfgs = expand_sweep(SweepConfig(out_dir=str(tmp_path / "s"), base=TINY, grid=GRID))
    with pytest.raises(ConfigError, match="batch must be an integer >= 1"):
        run_sweep(cfgs, batch=0, progress=False)
    with pytest.raises(ConfigError, match="unknown sweep engine"):
        run_sweep(cfgs, engine="dask", progress=False)


@pytest.fixture(scope="module")
def ray_runtime():
    """A local Ray runtime with 2 CPUs, shared by this module's tests and shut down after."""
    ray = pytest.importorskip("ray")
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray
    if started:
        ray.shutdown()


@pytest.mark.slow
def test_ray_sweep_matches_local_and_resumes(ray_runtime, tmp_path, capsys):
    ray_dir, local_dir = tmp_path / "ray", tmp_path / "local"
    cfgs = expand_sweep(SweepConfig(out_dir=str(ray_dir), base=TINY, grid=GRID))
    # an interrupted sweep: half of the runs finished on Ray
    first = run_sweep(cfgs[:2], engine="ray", workers=2, progress=False)
    assert sorted(first.ran) == sorted(c.run_name for c in cfgs[:2])  # in completion order
    # the same command again, from the CLI, on Ray: only the rest runs
    spec = tmp_path / "sweep.json"
    spec.write_text(json.dumps({"out_dir": str(ray_dir), "base": TINY, "grid": GRID}))
    assert main(["sweep", str(spec), "--engine", "ray", "--workers", "2", "--no-progress"]) == 0
    assert "2 run, 2 skipped" in capsys.readouterr().out
    again = run_sweep(cfgs, engine="ray", workers=2, progress=False)
    assert again.ran == [] and len(again.skipped) == 4
    # the same summaries (and step logs, by digest) as the local engine
    local = run_sweep(expand_sweep(SweepConfig(out_dir=str(local_dir), base=TINY, grid=GRID)),
                      workers=2, progress=False)
    assert [s.deterministic() for s in again.summaries] == [s.deterministic() for s in local.summaries]
    with (ray_dir / "results.csv").open(encoding="utf-8") as fh:
        assert [r["name"] for r in csv.DictReader(fh)] == [c.run_name for c in cfgs]


def _double_or_die(job):
    """``_double``, except that a job marked ``die`` kills its own worker process."""
    import os
    import signal

    if any(c.get("die") for c in job):
        os.kill(os.getpid(), signal.SIGKILL)
    return _double(job)


@pytest.mark.slow
def test_a_killed_ray_worker_is_a_lost_job_and_the_others_finish(ray_runtime):
    import sys

    ray_runtime.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    jobs = [[{"x": 0}], [{"x": 1, "die": True}], [{"x": 2}]]
    lost = []

    def record_lost(job, why):
        lost.append(job)
        return [{"lost": why}]

    got = dict(run_jobs(_double_or_die, jobs, engine="ray", workers=2, lost=record_lost))
    assert got[0] == [{"x": 0}] and got[2] == [{"x": 4}]
    assert lost == [jobs[1]] and "died" in got[1][0]["lost"]
