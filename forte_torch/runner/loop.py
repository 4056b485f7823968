"""The closed loop, written once: B episodes stepped in lockstep against one plant.

:func:`run_loop` steps any episodes that follow the stage protocol (:class:`LoopEpisode`)
against any :class:`~forte_torch.control.plants.BatchPlant`: :func:`run_episodes` runs
:class:`~forte_torch.runner.Episode` objects of one task family against a
:class:`~forte_torch.sim.batch.MujocoPlant`, and plan verification
(:func:`forte_torch.runner.verify.score_plans`) its surrogate episodes against the
:class:`~forte_torch.control.plants.ContactSurrogatePlant`. :func:`run_episode` is
``run_episodes([config])[0]``.

Every control step runs each episode's ``stages(t)`` (sense, monitor, plan/revise,
evaluate, record) up to its two requests, and answers them:

* **estimate**: each episode's own update on its controller row (see
  :meth:`_Lockstep._estimate`);
* **act**: per :class:`~forte_torch.control.ForceController` (one per group of episodes
  with one controller configuration, a row each): the safety layer for all its rows, then
  one batched MPPI step over ``(R, N, H, 3)`` for the rows that act, each drawing its noise
  from its own seeded generator, with its own warm start and adaptive temperature;

then the plant steps the moving rows together (MuJoCo per environment, the 500 Hz OSC
once for all rows per physics step). Episodes that are done (success, budget, plant
error) drop out of the batch.

Equivalence: an episode's row does not depend on its neighbours. Its summary and step log
equal running it alone: status, step and in-band counts exactly, Sigma_hat and the step
log bitwise in our tests, alone, in a pair and among 48 mixed configs, under the machine's
native vector width and under AVX2 (``tests/runner/test_batch_rows.py``). The estimator
update is served per row (its Python-float path for one reading); the controller computes
every per-row quantity elementwise or one matrix per row; the MPPI kernels reduce each row
alone; the batched OSC likewise (:func:`~forte_torch.control.osc.osc_torques_numpy`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import torch

from forte_torch.control.controller import ForceController
from forte_torch.control.plants import BatchPlant
from forte_torch.exceptions import ConfigError
from forte_torch.planning.results import Planner
from forte_torch.runner.config import EpisodeConfig
from forte_torch.runner.episode import ActRequest, ControllerSpec, Episode, EstimateRequest
from forte_torch.runner.summary import EpisodeSummary
from forte_torch.sim.batch import MujocoPlant

__all__ = ["ControllerSpec", "LoopEpisode", "run_episode", "run_episodes", "run_loop"]


def run_episode(config: EpisodeConfig | Mapping[str, Any], *,
                planner: Planner | None = None) -> EpisodeSummary:
    """Run one closed-loop episode and return its summary (writes the run folder if
    ``config.out_dir`` is set): :func:`run_episodes` for a batch of one.

    It is a pure function of its :class:`EpisodeConfig` (and the files it names): the same
    config and seed give the same summary, so any engine can dispatch it.

    Args:
        config: an :class:`EpisodeConfig` or a mapping validated into one (unknown keys and
            out-of-range values raise :class:`~forte_torch.exceptions.ConfigError` naming
            the field, before anything runs).
        planner: an explicit planner instead of ``config.planner`` (tests, engines that share
            a loaded model). It must follow the :class:`~forte_torch.planning.Planner` protocol
            or be a :class:`~forte_torch.planning.PlannerWorker`, whose process keeps its
            model warm across episodes (the caller closes it). Where a planner object's calls
            run is :func:`~forte_torch.planning.worker.resolve_isolation`'s rule under
            ``planner.isolation``: with ``auto``, a built-in planner that cannot hang is
            called in a thread of this process, any other is pickled into a worker process
            (so that a call past its deadline is killed); ``planner.isolation="thread"``
            calls it where it is, with its state.
    """
    return run_episodes([config], planners=[planner])[0]


def run_episodes(configs: Sequence[EpisodeConfig | Mapping[str, Any]], *,
                 planners: Sequence[Planner | None] | None = None) -> list[EpisodeSummary]:
    """Run B episodes of one task family in lockstep; their summaries, in order.

    Args:
        configs: episode configs (or mappings validated into them), all of one task family;
            distinct ``out_dir`` values (or None). ``threads`` of the first config sets
            torch's threads for the whole batch.
        planners: optional, one per config: an explicit planner instead of that config's
            ``planner`` (None: the config's); see :func:`run_episode`.

    Raises:
        ConfigError: an invalid config, configs of several families, or a shared out_dir.
    """
    cfgs = [EpisodeConfig.model_validate(c) for c in configs]
    if not cfgs:
        return []
    if planners is None:
        planners = [None] * len(cfgs)
    if len(planners) != len(cfgs):
        raise ConfigError(f"run_episodes: got {len(planners)} planners for {len(cfgs)} configs "
                          "(one per config, or none)")
    from forte_torch.tasks import family_of_scene

    fams = {type(family_of_scene(c.scene)).__name__: c.scene for c in cfgs}
    if len(fams) > 1:
        raise ConfigError("run_episodes steps episodes of one task family together; got scenes of "
                          f"{len(fams)} families ({', '.join(sorted(fams.values()))}): split them")
    dirs = [c.out_dir for c in cfgs if c.out_dir is not None]
    if len(set(dirs)) != len(dirs):
        raise ConfigError("run_episodes: every episode needs its own out_dir (or None)")
    threads = torch.get_num_threads()
    if cfgs[0].threads is not None:
        torch.set_num_threads(cfgs[0].threads)
    episodes: list[Episode] = []
    try:
        with torch.no_grad():
            for c, planner in zip(cfgs, planners, strict=True):
                episodes.append(Episode(c, planner=planner))
            return run_loop(episodes)
    finally:
        for ep in episodes:  # a batch that raised leaves no planner worker behind
            ep.plans.close()
        torch.set_num_threads(threads)


class LoopEpisode(Protocol):
    """What the loop steps (an :class:`Episode`, or plan verification's surrogate
    episode): :meth:`start`, then per control step :meth:`stages` (a generator of
    :class:`EstimateRequest` and :class:`ActRequest`), :meth:`moves` and :meth:`land`,
    and :meth:`finish` for its result."""

    timing: Any
    action: torch.Tensor
    controller: Any

    def start(self) -> Any: ...

    def controller_spec(self) -> ControllerSpec: ...

    def robot(self) -> tuple[torch.Tensor, torch.Tensor]: ...

    def stages(self, t: int) -> Any: ...

    def estimate(self, request: EstimateRequest) -> bool: ...

    def moves(self, t: int, done: bool) -> bool: ...

    def land(self, t: int, result: Any) -> bool: ...

    def finish(self) -> Any: ...


def run_loop(episodes: Sequence[LoopEpisode], plant: BatchPlant | None = None) -> list[Any]:
    """The closed loop over B episodes in lockstep, against ``plant`` (row i is episode i;
    None: a :class:`~forte_torch.sim.batch.MujocoPlant` of the episodes' own plants, from
    where each start left them); each episode's :meth:`finish` result, in order."""
    return _Lockstep(list(episodes), plant).run()


class _Lockstep:
    """Steps a list of episodes together; see the module docstring."""

    def __init__(self, episodes: list[LoopEpisode], plant: BatchPlant | None) -> None:
        self.eps = episodes
        self.plant = plant

    def run(self) -> list[Any]:
        out: list[Any] = [None] * len(self.eps)
        active = []
        for i, ep in enumerate(self.eps):
            early = ep.start()
            if early is not None:
                out[i] = early
            else:
                active.append(i)
        self._attach(active)
        if self.plant is None:
            self.plant = MujocoPlant([ep.plant for ep in self.eps], [ep.obs for ep in self.eps])  # type: ignore[attr-defined]
        t = 0
        while active:
            done = self._step(t, active)
            moving = []
            for i in active:
                if self.eps[i].moves(t, done[i]):
                    moving.append(i)
                else:
                    out[i] = self.eps[i].finish()
            active = self._move(t, moving, out)
            t += 1
        assert all(s is not None for s in out)
        return out

    def _move(self, t: int, moving: list[int], out: list[EpisodeSummary | None]) -> list[int]:
        """One control step of the moving episodes' plants together; the episodes still
        running after it (the others are finished into ``out``)."""
        if not moving:
            return []
        t0 = time.perf_counter()
        plant = self.plant
        assert plant is not None
        actions = torch.zeros(len(self.eps), 3, dtype=torch.float64)
        active = torch.zeros(len(self.eps), dtype=torch.bool)
        for i in moving:
            actions[i] = self.eps[i].action
            active[i] = True
        failed = plant.apply(actions, active)
        share = (time.perf_counter() - t0) / len(moving)
        still = []
        for i in moving:
            ep = self.eps[i]
            ep.timing["plant_s"] += share
            if ep.land(t, failed[i] if i in failed else plant.observation(i)):
                out[i] = ep.finish()
            else:
                still.append(i)
        return still

    def _step(self, t: int, active: list[int]) -> dict[int, bool]:
        """One control step of every active episode; whether each ended."""
        gens = {i: self.eps[i].stages(t) for i in active}
        done: dict[int, bool] = {}
        pending: dict[int, Any] = {}

        def advance(i: int, answer: Any, first: bool = False) -> None:
            try:
                pending[i] = next(gens[i]) if first else gens[i].send(answer)
            except StopIteration as stop:
                pending.pop(i, None)
                done[i] = bool(stop.value)

        for i in active:
            advance(i, None, first=True)
        while pending:
            est = [i for i, r in pending.items() if isinstance(r, EstimateRequest)]
            kind, serve = (est, self._estimate) if est else (list(pending), self._act)
            answers = serve({i: pending[i] for i in kind})
            for i in kind:
                advance(i, answers[i])
        return done

    # ---------------------------------------------------------------- controllers

    def _attach(self, rows: list[int]) -> None:
        """One :class:`ForceController` per group of episodes with one controller
        configuration (:meth:`ControllerSpec.key`), a row for each episode."""
        self.ctl: dict[int, tuple[ForceController, int]] = {}
        specs = {i: self.eps[i].controller_spec() for i in rows}
        groups: dict[tuple, list[int]] = {}
        for i in rows:
            groups.setdefault(specs[i].key(), []).append(i)
        for members in groups.values():
            s0 = specs[members[0]]
            ctl = ForceController(estimator=s0.estimator, mppi=s0.mppi, control=s0.control, osc=s0.osc,
                                  sigma0=torch.stack([specs[i].sigma0 for i in members]),
                                  seeds=[specs[i].seed for i in members])
            if s0.k_c is not None:
                ctl.hold_stiffness(torch.stack([specs[i].k_c for i in members]))  # type: ignore[misc]
            for r, i in enumerate(members):
                self.eps[i].controller = ctl.row(r)
                self.ctl[i] = (ctl, r)

    # ---------------------------------------------------------------- estimate

    def _estimate(self, reqs: dict[int, EstimateRequest]) -> dict[int, bool]:
        """Each episode's estimator update, on its own controller row
        (:meth:`Episode.estimate`).

        Not one batched call: the update takes a Python-float path for up to
        :data:`~forte_torch.estimation._small.SMALL_BATCH` elements and the tensor path
        beyond (or for a whole call when one element needs the eigenvalue floor), and the
        two differ in the last bits (the tensor path's vectorised exp/log are not the
        scalar libm's). A batched call would make a row's Σ̂ depend on how many and which
        episodes share its batch; served per row it is what the episode computes alone.
        The update is a few hundred flops: microseconds per episode-step.
        """
        return {i: self.eps[i].estimate(r) for i, r in reqs.items()}

    # ---------------------------------------------------------------- act

    def _act(self, reqs: dict[int, ActRequest]) -> dict[int, tuple[torch.Tensor, dict[str, Any], bool]]:
        """Each controller's safety layer for its rows, then one batched MPPI step
        (:meth:`ForceController.act`) for the rows that act."""
        answers: dict[int, tuple[torch.Tensor, dict[str, Any], bool]] = {}
        by_ctl: dict[int, list[int]] = {}
        for i in reqs:
            by_ctl.setdefault(id(self.ctl[i][0]), []).append(i)
        for members in by_ctl.values():
            t0 = time.perf_counter()
            ctl = self.ctl[members[0]][0]
            rows = [self.ctl[i][1] for i in members]
            rq = [reqs[i] for i in members]
            engaged = ctl.guard(rows, [q.reading.f_n for q in rq], [q.reading.depth for q in rq],
                                [q.band for q in rq]).tolist()
            acting = [j for j, q in enumerate(rq) if q.params is not None]
            for j, i in enumerate(members):
                answers[i] = (torch.zeros(3, dtype=torch.float64), {}, bool(engaged[j]))
            if acting:
                eps = {rows[j]: self.eps[members[j]] for j in acting}  # controller row -> episode
                actions, logs = ctl.act(
                    [rows[j] for j in acting], torch.stack([rq[j].x_ee for j in acting]),
                    torch.stack([rq[j].x_contact for j in acting]), [rq[j].params for j in acting],
                    torch.stack([rq[j].prior for j in acting]), push=[rq[j].push for j in acting],
                    hold=[rq[j].hold for j in acting], robot=lambda r, eps=eps: eps[r].robot())
                for k, j in enumerate(acting):
                    answers[members[j]] = (actions[k], logs[k], bool(engaged[j]))
            share = (time.perf_counter() - t0) / len(members)
            for i in members:
                self.eps[i].timing["mppi_s"] += share
        return answers
