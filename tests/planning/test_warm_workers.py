"""Model planners' worker processes stay warm across episodes (``PlannerConfig.keep_warm``):
the next episode of the same model borrows the worker and its loaded model, and answers as
a fresh worker would for its own seed."""

from __future__ import annotations

import dataclasses

import pytest

from forte_torch.planning.factory import PlannerConfig
from forte_torch.planning.manager import PlanManager, close_warm_workers, warm_worker_count
from forte_torch.planning.worker import SUPPORTED

pytestmark = pytest.mark.skipif(not SUPPORTED, reason="planner worker processes need POSIX")


def _first(cfg: PlannerConfig, facts):
    with PlanManager(cfg, facts, n_phases=1, checks=False) as m:
        attempt = m.start()
        pid = m.worker.pid if m.worker is not None else None
    return attempt, pid


def test_the_next_episode_borrows_the_warm_worker_and_answers_for_its_own_seed(tiny_llama_dir,
                                                                                 spring200):
    close_warm_workers()
    cfg = PlannerConfig(name=f"hf:{tiny_llama_dir}", n_phases=1, max_new_tokens=600,
                        timeout_s=300.0, seed=1)
    try:
        a1, pid1 = _first(cfg, spring200)
        assert warm_worker_count() == 1          # kept after the episode
        a2, pid2 = _first(dataclasses.replace(cfg, seed=5), spring200)
        assert pid2 == pid1 and warm_worker_count() == 1
        cold, pid3 = _first(dataclasses.replace(cfg, seed=5, keep_warm=False), spring200)
        assert pid3 != pid1 and warm_worker_count() == 1   # its own worker, closed at its end
        assert (a2.ok, a2.schema_plan) == (cold.ok, cold.schema_plan)  # the seed, not the worker
        assert a1.ok and a2.ok
    finally:
        close_warm_workers()
    assert warm_worker_count() == 0


def test_non_model_planners_get_no_warm_worker(spring200):
    close_warm_workers()
    cfg = PlannerConfig(name="scripted", isolation="process")
    attempt, _ = _first(cfg, spring200)
    assert attempt.ok and warm_worker_count() == 0
