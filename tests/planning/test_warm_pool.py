"""Issue 33, item 4: a warm planner worker whose call was interrupted is never given back to
the pool, and the pool keeps at most MAX_WARM_WORKERS idle workers (least recently used
closed first). The workers here hold a ``py:`` test planner (no model to load); the pool's
rules do not depend on which planner a worker holds."""

from __future__ import annotations

import dataclasses

import pytest
from planning_helpers import spring_facts

from forte_torch.planning import manager as mgr_mod
from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.manager import (
    MAX_WARM_WORKERS,
    PlanManager,
    close_warm_workers,
    warm_worker_count,
)
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.validators import PlanChecks
from forte_torch.planning.worker import SUPPORTED, ProcessCall

pytestmark = pytest.mark.skipif(not SUPPORTED, reason="planner worker processes need POSIX")


@pytest.fixture(autouse=True)
def _clean_pool(monkeypatch):
    monkeypatch.setenv("FORTE_TORCH_ALLOW_PY_PLANNERS", "1")
    close_warm_workers()
    yield
    close_warm_workers()


def _cfg(name: str = "sleeping", **kw) -> PlannerConfig:
    return PlannerConfig(name=f"py:_hostile_planners:{name}", **kw)


def test_a_worker_with_a_call_in_flight_is_closed_not_given_back():
    cfg = _cfg(timeout_s=60.0)
    worker = mgr_mod._lease(cfg)
    call = worker.start_call(PlanContext(facts=spring_facts()), checks=PlanChecks.of(False),
                             timeout_s=60.0)
    assert worker.busy and not call.done()
    mgr_mod._give_back(cfg, worker)
    assert warm_worker_count() == 0 and not worker.alive
    assert call.result(wait=True) is not None and call.done()


def test_an_episode_interrupted_in_its_first_call_leaves_no_warm_worker(monkeypatch):
    """Ctrl-C while the first plan is awaited: the call is cancelled, its worker closed, and
    the next episode of the same settings starts cleanly (no 'one is in flight' error)."""
    monkeypatch.setattr(PlannerConfig, "is_model", property(lambda self: True))
    cfg = _cfg("sleeping", timeout_s=60.0)

    def interrupted(self, *, wait=True):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(ProcessCall, "result", interrupted)
        manager = PlanManager(cfg, spring_facts(), checks=False)
        assert manager._leased is not None
        with pytest.raises(KeyboardInterrupt):
            manager.start()
        worker = manager.worker
        manager.close()
    assert warm_worker_count() == 0 and worker is not None and not worker.alive
    ok = dataclasses.replace(cfg, name="py:_hostile_planners:spinning_after_first", timeout_s=20.0)
    with PlanManager(ok, spring_facts(), checks=False) as again:
        assert again.start().ok  # a fresh worker answers
    assert warm_worker_count() == 1


def test_the_pool_keeps_at_most_a_few_idle_workers_least_recently_used_out_first():
    cfgs = [_cfg("spinning", n_phases=n) for n in range(1, MAX_WARM_WORKERS + 2)]
    workers = [mgr_mod._lease(c) for c in cfgs]
    for c, w in zip(cfgs, workers, strict=True):
        w.info()
        mgr_mod._give_back(c, w)
    assert warm_worker_count() == MAX_WARM_WORKERS
    assert not workers[0].alive and all(w.alive for w in workers[1:])
    # leasing takes an idle one of its own settings; giving it back makes it the newest
    again = mgr_mod._lease(cfgs[1])
    assert again is workers[1] and warm_worker_count() == MAX_WARM_WORKERS - 1
    mgr_mod._give_back(cfgs[1], again)
    fresh = mgr_mod._lease(cfgs[0])  # its old worker was closed: a new one
    assert fresh is not workers[0]
    mgr_mod._give_back(cfgs[0], fresh)
    assert warm_worker_count() == MAX_WARM_WORKERS
    assert not workers[2].alive and workers[1].alive  # the least recently given back went
