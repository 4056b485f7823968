"""A planner call that cannot overrun (issue 19, item 5): a call that spins, sleeps or holds
the GIL is stopped at its deadline in a worker process, and leaves nothing running."""

from __future__ import annotations

import multiprocessing
import threading
import time

import pytest
from planning_helpers import spring_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning import PlanManager, PlannerConfig, ScriptedPlanner
from forte_torch.planning.calls import call_planner
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.worker import PlannerWorker
from forte_torch.runner import EpisodeConfig, run_episode

HOSTILE = ("spinning", "sleeping", "holds_gil")
#: A 0.5 s deadline must be kept within this (it overran to 14 s in a thread).
WALL_BOUND_S = 5.0
TINY = {"scene": "spring_button", "scene_params": {"k": 200}, "seed": 0,
        "mppi": {"num_samples": 16, "horizon": 4}}


@pytest.fixture(autouse=True)
def _allow_py_planners(monkeypatch):
    """The hostile planners are py: planners, which need the explicit opt-in."""
    monkeypatch.setenv("FORTE_TORCH_ALLOW_PY_PLANNERS", "1")


def test_py_planners_need_the_opt_in(monkeypatch):
    monkeypatch.delenv("FORTE_TORCH_ALLOW_PY_PLANNERS")
    from forte_torch.planning.factory import make_planner

    with pytest.raises(ConfigError, match="FORTE_TORCH_ALLOW_PY_PLANNERS=1"):
        make_planner(PlannerConfig(name=_py("spinning")))


def _py(name: str) -> str:
    return f"py:_hostile_planners:{name}"


def _children() -> set[int]:
    """Process ids of this process's live descendants."""
    try:
        import psutil
    except ImportError:
        return {p.pid for p in multiprocessing.active_children()}
    out = set()
    for child in psutil.Process().children(recursive=True):
        try:
            if child.status() != psutil.STATUS_ZOMBIE:
                out.add(child.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _threads() -> set[threading.Thread]:
    return set(threading.enumerate())


def _assert_nothing_left(threads: set[threading.Thread], children: set[int]) -> None:
    assert _threads() - threads == set(), "a planner thread is still running"
    assert _children() - children == set(), "a planner process is still running"


def _clean_episode_s() -> float:
    t0 = time.perf_counter()
    summary = run_episode({**TINY, "steps": 20})
    assert summary.status in ("budget", "success"), summary.error
    return time.perf_counter() - t0


@pytest.mark.parametrize("name", HOSTILE)
def test_a_hostile_first_plan_is_stopped_at_its_deadline(name):
    threads, children = _threads(), _children()
    mgr = PlanManager(PlannerConfig(name=_py(name), timeout_s=0.5), spring_facts())
    assert mgr.isolation == "process"  # the default for a planner that may hang
    try:
        assert not mgr.needs_image  # the worker is up and its planner built: time the call alone
        t0 = time.perf_counter()
        call = mgr.start()
        wall = time.perf_counter() - t0
    finally:
        mgr.close()
    assert not call.ok and call.plan is None
    assert call.failure.startswith("PlannerTimeoutError") and "0.5 s deadline" in call.failure
    assert wall < WALL_BOUND_S, f"a 0.5 s deadline took {wall:.1f} s"
    assert mgr.counts() == {"planner_failure": 1, "planner_timeout": 1}
    _assert_nothing_left(threads, children)
    # what runs next gets the machine to itself (a clean episode: well under a second here)
    assert _clean_episode_s() < 30.0


def test_two_killed_calls_leave_the_next_episode_unslowed():
    threads, children = _threads(), _children()
    with PlannerWorker(PlannerConfig(name=_py("spinning"))) as worker:
        for _ in range(2):
            call = call_planner(worker, PlanContext(facts=spring_facts()), checks="full",
                                timeout_s=0.5)
            assert not call.ok and "killed" in call.failure
        assert worker.kills == 2 and not worker.alive  # killed at once, not replaced in advance
    _assert_nothing_left(threads, children)
    assert _clean_episode_s() < 30.0


@pytest.mark.parametrize("name", HOSTILE)
def test_an_episode_keeps_running_through_a_hostile_revision(name):
    threads, children = _threads(), _children()
    t0 = time.perf_counter()
    summary = run_episode({**TINY, "steps": 25, "stop_on_success": False,
                           "planner": {"name": _py(f"{name}_after_first"), "timeout_s": 0.5}})
    wall = time.perf_counter() - t0
    assert summary.status in ("budget", "success"), summary.error
    assert summary.steps == 25
    assert summary.events.get("planner_timeout", 0) >= 1  # the periodic revision at step 20
    assert summary.planner_failures >= summary.events["planner_timeout"]
    assert wall < 60.0, f"the episode took {wall:.1f} s"
    _assert_nothing_left(threads, children)


def test_an_episode_whose_first_plan_holds_the_gil_ends_cleanly():
    threads, children = _threads(), _children()
    t0 = time.perf_counter()
    summary = run_episode({**TINY, "steps": 25, "planner": {"name": _py("holds_gil"),
                                                            "timeout_s": 0.5}})
    wall = time.perf_counter() - t0
    assert summary.status == "plan_error"
    assert summary.error.startswith("PlannerTimeoutError")
    assert wall < 30.0, f"the episode took {wall:.1f} s"
    _assert_nothing_left(threads, children)


def test_a_revision_in_flight_at_the_end_is_stopped_with_the_episode():
    threads, children = _threads(), _children()
    summary = run_episode({**TINY, "steps": 25, "stop_on_success": False,
                           "planner": {"name": _py("spinning_after_first"), "timeout_s": 60.0,
                                       "sim_latency_s": 5.0}})
    assert summary.status in ("budget", "success"), summary.error
    assert summary.events.get("revision_not_landed") == 1
    _assert_nothing_left(threads, children)


def test_model_planners_run_in_a_worker_process_by_default():
    for name in ("smollm2", "transformers", "hf:org/name", "py:my_lab.planners:make"):
        assert PlannerConfig(name=name).resolved_isolation() == "process", name
    assert PlannerConfig(name="scripted").resolved_isolation() == "thread"
    assert PlannerConfig(name="cache", cache_dir="plans").resolved_isolation() == "thread"
    assert PlannerConfig(name="file", plan_file="p.json").resolved_isolation() == "thread"
    assert PlannerConfig(name="hf:org/name", isolation="thread").resolved_isolation() == "thread"
    assert PlannerConfig(name="scripted", isolation="process").resolved_isolation() == "process"
    with pytest.raises(ConfigError, match=r"planner\.isolation must be one of auto, thread, process"):
        PlannerConfig(isolation="fork")
    assert EpisodeConfig(planner={"name": "hf:org/name"}).planner.resolved_isolation() == "process"


class _Unpicklable(ScriptedPlanner):
    def __init__(self) -> None:
        self.lock = threading.Lock()


def test_a_planner_object_runs_in_a_thread_unless_a_process_is_asked_for():
    facts = spring_facts()
    assert PlanManager(ScriptedPlanner(), facts).isolation == "thread"  # called where it is
    with pytest.raises(ConfigError, match=r"cannot be pickled into a worker process.*isolation='thread'"):
        PlanManager(_Unpicklable(), facts, isolation="process")
    with pytest.raises(ConfigError, match="isolation must be one of auto, thread, process"):
        PlanManager(ScriptedPlanner(), facts, isolation="fork")
    with PlanManager(ScriptedPlanner(), facts, isolation="process") as mgr:  # pickled into it
        assert mgr.isolation == "process" and mgr.start().ok
        assert mgr.worker is not None and mgr.worker.alive
    assert not mgr.worker.alive


def test_py_planner_names_say_what_is_accepted():
    with pytest.raises(ConfigError, match=r"write py:<module>:<factory>"):
        PlannerConfig(name="py:no_colon")
    with pytest.raises(ConfigError, match=r"py:<module>:<factory>"):
        PlannerConfig(name="gpt-4o")
    from forte_torch.planning import make_planner

    with pytest.raises(ConfigError, match="module 'no_such_module_here' cannot be imported"):
        make_planner("py:no_such_module_here:make")
    with pytest.raises(ConfigError, match="has no 'nothing'"):
        make_planner(PlannerConfig(name="py:_hostile_planners:nothing"))
    with pytest.raises(ConfigError, match="not a callable"):
        make_planner("py:_hostile_planners:HOSTILE")
    assert make_planner("py:_hostile_planners:spinning").name == "spinning"
    # a build error in a worker reaches the caller, as it would in this process
    threads, children = _threads(), _children()
    mgr = PlanManager(PlannerConfig(name="py:_hostile_planners:nothing"), spring_facts())
    with pytest.raises(ConfigError, match="has no 'nothing'"):
        assert mgr.needs_image
    _assert_nothing_left(threads, children)


def test_a_worker_that_dies_is_a_failure_and_the_next_call_starts_a_fresh_one():
    threads, children = _threads(), _children()
    with PlannerWorker(PlannerConfig(name=_py("exits"))) as worker:
        first_pid = worker.pid
        call = call_planner(worker, PlanContext(facts=spring_facts()), checks="full", timeout_s=30)
        assert not call.ok and "died during the call (exit code 3)" in call.failure
        again = call_planner(worker, PlanContext(facts=spring_facts()), checks="full", timeout_s=30)
        assert not again.ok and worker.starts == 2 and worker.pid != first_pid
    _assert_nothing_left(threads, children)


def test_a_shared_worker_stays_up_across_episodes():
    threads, children = _threads(), _children()
    with PlannerWorker(PlannerConfig(name="scripted", isolation="process")) as worker:
        pid = worker.pid
        for seed in (0, 1):
            summary = run_episode({**TINY, "steps": 5, "seed": seed}, planner=worker)
            assert summary.status in ("budget", "success") and summary.planner_calls >= 1
        assert worker.alive and worker.pid == pid and worker.starts == 1
    assert not worker.alive
    _assert_nothing_left(threads, children)


@pytest.mark.slow
def test_a_model_planner_stays_warm_in_its_worker(tiny_llama_dir):
    pytest.importorskip("transformers")
    pytest.importorskip("xgrammar")
    threads, children = _threads(), _children()
    cfg = PlannerConfig(name=f"hf:{tiny_llama_dir}", n_phases=1, max_new_tokens=1500,
                        decoder="jump_forward", timeout_s=300.0)
    with PlanManager(cfg, spring_facts(), n_phases=1) as mgr:
        assert mgr.isolation == "process"
        first = mgr.start()
        assert first.ok, first.failure
        again = call_planner(mgr.worker, PlanContext(facts=spring_facts(), n_phases=1),
                             checks="full", timeout_s=300.0)
        assert again.ok, again.failure
        assert mgr.worker.starts == 1 and mgr.worker.kills == 0  # one process, one model load
    # the worker outlives the episode, warm for the next (keep_warm), until it is closed
    from forte_torch.planning.manager import close_warm_workers, warm_worker_count

    assert warm_worker_count() == 1
    close_warm_workers()
    _assert_nothing_left(threads, children)


def test_a_finished_run_resumes_whatever_its_planner_isolation(tmp_path):
    from forte_torch.runner.sweep import run_sweep

    def cfg(isolation: str) -> EpisodeConfig:
        return EpisodeConfig(**TINY, steps=3, name="run", out_dir=str(tmp_path / "run"),
                             planner={"isolation": isolation})

    assert run_sweep([cfg("thread")], progress=False, write_table=False).ran == ["run"]
    again = run_sweep([cfg("process")], progress=False, write_table=False)
    assert again.ran == [] and again.skipped == ["run"]  # where it ran is not what it answered


@pytest.mark.slow
@pytest.mark.render
def test_a_vision_planner_gets_the_rendered_scene_in_its_worker(tiny_vlm_dir, monkeypatch):
    pytest.importorskip("transformers")
    pytest.importorskip("xgrammar")
    from forte_torch.sim.render import available_gl_backend

    backend, why = available_gl_backend()
    if backend is None:
        pytest.skip(f"no offscreen GL backend: {why}")
    monkeypatch.setenv("MUJOCO_GL", backend)
    threads, children = _threads(), _children()
    summary = run_episode({**TINY, "steps": 3, "planner": {
        "name": f"hf:{tiny_vlm_dir}", "n_phases": 1, "max_new_tokens": 1500, "timeout_s": 300.0}})
    # a vision model without its image fails the call ("needs context.image"): it got one
    assert summary.status in ("budget", "success"), (summary.status, summary.error)
    assert summary.planner_calls == 1 and summary.planner_failures == 0
    from forte_torch.planning.manager import close_warm_workers, warm_worker_count

    assert warm_worker_count() == 1  # kept warm for the next episode, until closed
    close_warm_workers()
    _assert_nothing_left(threads, children)
