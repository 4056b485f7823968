"""Planner calls run in a worker with a real deadline; revisions land after a simulated
latency while the loop keeps executing the plan in force (issue 11, item 4)."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from planning_helpers import spring_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning import PlanManager, ScriptedPlanner
from forte_torch.planning.calls import call_planner, start_call
from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.monitor import Metrics, MonitorStepResult, RevisionDecision, RevisionMode
from forte_torch.planning.prompts import PlanContext

_FOREVER = threading.Event()  # never set: wait() on it sleeps forever


class HangsAfter(ScriptedPlanner):
    """The scripted template for the first ``n_ok`` calls, then a call that never returns."""

    name = "hangs"

    def __init__(self, n_ok: int = 1) -> None:
        self.n_ok = n_ok
        self.calls = 0

    def generate(self, context):
        self.calls += 1
        if self.calls > self.n_ok:
            _FOREVER.wait()
        return super().generate(context)


class Counting(ScriptedPlanner):
    name = "counting"

    def __init__(self) -> None:
        self.contexts: list[PlanContext] = []

    def generate(self, context):
        self.contexts.append(context)
        return super().generate(context)


def test_a_hung_call_is_abandoned_at_its_deadline():
    call = call_planner(HangsAfter(n_ok=0), PlanContext(facts=spring_facts()), checks="full",
                        timeout_s=0.2)
    assert not call.ok and call.plan is None
    assert "abandoned" in call.failure and "0.2 s deadline" in call.failure


def test_pending_call_polls_without_blocking():
    pending = start_call(HangsAfter(n_ok=0), PlanContext(facts=spring_facts()), checks="full",
                         timeout_s=30.0)
    assert pending.result(wait=False) is None and not pending.done()
    ok = start_call(ScriptedPlanner(), PlanContext(facts=spring_facts()), checks="full", timeout_s=30.0)
    call = ok.result(wait=True)
    assert call.ok and call.proposed is not None and ok.done()


def _due(step: int, name: str) -> MonitorStepResult:
    return MonitorStepResult(step=step, phase_index=0, phase_name=name, advanced=False, events=(),
                             in_band=False, revision=RevisionDecision(due=True, mode=RevisionMode.MODEL,
                                                                      reasons=("periodic",)))


def _quiet(step: int, name: str) -> MonitorStepResult:
    return MonitorStepResult(step=step, phase_index=0, phase_name=name, advanced=False, events=(),
                             in_band=False, revision=RevisionDecision(due=False))


def _metrics(step: int) -> Metrics:
    return Metrics(step=step, ee_to_contact_m=0.05, force_n=0.0, in_contact=False)


def test_revision_lands_after_the_simulated_latency():
    planner = Counting()
    # a thread (asked for): the test reads the planner object's own record of its calls
    mgr = PlanManager(planner, spring_facts(200.0), latency_s=1.0, isolation="thread")
    assert mgr.start().ok
    first = mgr.plan
    dt = 0.05
    rec, plan = mgr.revise(_due(20, mgr.phase.name), _metrics(20), eigenvalues=(900.0,) * 3, now_s=20 * dt)
    assert rec["outcome"] == "asked" and rec["lands_at_s"] == pytest.approx(2.0) and plan is None
    assert mgr.in_flight
    landed_at = None
    for step in range(21, 60):
        decision = _due(step, mgr.phase.name) if step == 30 else _quiet(step, mgr.phase.name)
        rec, plan = mgr.revise(decision, _metrics(step), now_s=step * dt)
        if step == 30:  # a due revision while the model is busy is the rule edit's
            assert rec["mode"] == "rule" and rec["model_in_flight"] and plan is None
        elif rec is not None:
            landed_at = step
            break
        assert mgr.plan is first  # the plan in force keeps running until the revision lands
    assert landed_at == 40, "a 1 s latency at 20 Hz lands 20 steps after the request"
    assert rec["outcome"] == "accepted" and rec["asked_at_s"] == pytest.approx(1.0)
    assert plan is not None and mgr.plan is plan
    assert len(planner.contexts) == 2  # the request made while busy never reached the planner
    assert mgr.revision_delays_s == [pytest.approx(1.0)]


def test_hung_revision_is_a_failure_and_the_plan_stays():
    mgr = PlanManager(HangsAfter(n_ok=1), spring_facts(), timeout_s=0.3, latency_s=0.5,
                      isolation="thread")  # the thread's abandonment is what is tested
    assert mgr.start().ok
    first = mgr.plan
    rec, _ = mgr.revise(_due(20, mgr.phase.name), _metrics(20), now_s=1.0)
    assert rec["outcome"] == "asked"
    rec, plan = mgr.revise(_quiet(30, mgr.phase.name), _metrics(30), now_s=1.5)
    assert rec["outcome"] == "failed" and "abandoned" in rec["failure"] and plan is None
    assert mgr.plan is first and mgr.failures == 1 and not mgr.in_flight


def test_sim_latency_config_is_checked():
    with pytest.raises(ConfigError, match="sim_latency_s"):
        PlannerConfig(sim_latency_s=-1.0)
    with pytest.raises(ConfigError, match="latency_s"):
        PlanManager(ScriptedPlanner(), spring_facts(), latency_s=float("nan"))


# ---- whole episodes


def _episode(tmp_path, planner, **planner_cfg):
    """One 45-step episode with ``planner`` called in a thread (these tests are about a
    thread's abandoned calls and the simulated latency; ``isolation=`` overrides)."""
    from forte_torch.runner import EpisodeConfig, run_episode

    cfg = EpisodeConfig(scene="spring_button", scene_params={"k": 200}, steps=45, seed=0,
                        stop_on_success=False, out_dir=str(tmp_path),
                        mppi={"num_samples": 32, "horizon": 8},
                        planner={"timeout_s": 0.5, "isolation": "thread", **planner_cfg})
    summary = run_episode(cfg, planner=planner)
    log = Path(summary.run_dir) / "steps.jsonl" if summary.run_dir else None
    steps = [json.loads(line) for line in log.read_text().splitlines()] if log is not None and log.exists() else None
    return summary, steps


@pytest.mark.parametrize("latency", [0.0, 0.5])
def test_a_planner_that_sleeps_forever_does_not_stop_an_episode(tmp_path, latency):
    summary, _ = _episode(tmp_path, HangsAfter(n_ok=1), sim_latency_s=latency)
    assert summary.status in ("budget", "success"), summary.error
    assert summary.steps == 45
    assert summary.planner_failures >= 1


def test_a_first_plan_that_never_comes_ends_the_episode_cleanly(tmp_path):
    # a test-module object under the default isolation: a worker process
    summary, _ = _episode(tmp_path, HangsAfter(n_ok=0), isolation="auto")
    assert summary.status == "plan_error"
    assert (summary.error or "").startswith("PlannerTimeoutError") and "killed" in summary.error
    summary, _ = _episode(tmp_path / "thread", HangsAfter(n_ok=0), isolation="thread")
    assert summary.status == "plan_error"
    assert "abandoned" in (summary.error or "") and "told to stop" in summary.error


def test_episode_revisions_land_late_with_sim_latency(tmp_path):
    """At 20 Hz a 1 s latency: the periodic revision asked at step 20 lands at step 40."""
    _summary, steps = _episode(tmp_path, Counting(), sim_latency_s=1.0)
    revs = {s["step"]: s["revision"] for s in steps if s.get("revision")}
    asked = [t for t, r in revs.items() if r.get("outcome") == "asked"]
    landed = [t for t, r in revs.items() if r.get("outcome") == "accepted"]
    assert asked and landed and landed[0] - asked[0] == 20
    assert revs[landed[0]]["asked_at_s"] == pytest.approx(asked[0] * 0.05)
