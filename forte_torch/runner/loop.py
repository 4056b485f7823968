"""The closed loop, written once: B episodes of one task family stepped in lockstep.

:func:`run_episodes` builds one :class:`~forte_torch.runner.Episode` per config and steps
them together; :func:`run_episode` is ``run_episodes([config])[0]`` (with an optional
explicit planner). Every control step runs each episode's :meth:`Episode.stages
<forte_torch.runner.Episode.stages>` (sense, monitor, plan/revise, evaluate, record) up to
its two requests, and answers them:

* **estimate**: each episode's own update (a batch of one; see :meth:`_Lockstep._estimate`);
* **act**: one batched MPPI step over ``(B, N, H, 3)`` (one per compatible MPPI
  configuration), each episode's noise drawn from its own seeded generator, its own warm
  start and adaptive temperature, then its own safety layer;

then the plants of all B episodes take one control step together
(:func:`~forte_torch.sim.plant.control_steps`: MuJoCo per environment, the 500 Hz OSC
once for all B rows per physics step).

Episodes that are done (success, budget, plant error) drop out of the batch: the done
mask.

Equivalence: an episode's row does not depend on its neighbours. Its summary and step log
equal running it alone: status, step and in-band counts exactly, Sigma_hat and the step
log bitwise in our tests, alone, in a pair and among 48 mixed configs, under the machine's
native vector width and under AVX2 (``tests/runner/test_batch_rows.py``). The one
batch-dependent path there was, the estimator's (a Python-float path up to 8 elements,
tensors beyond), is served per episode. The batched MPPI call shares one (B, N, H, 3)
tensor, and its kernels treat each row alone (per-row reductions over N and H, batched
matrix products of one shape per row); the batched OSC likewise
(:func:`~forte_torch.control.osc.osc_torques_numpy`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch

from forte_torch.control.config import TemperatureMode
from forte_torch.control.cost import CostParams
from forte_torch.control.mppi import MPPIResult, adaptive_temperatures, mppi_step
from forte_torch.control.rollout import ContactState
from forte_torch.exceptions import ConfigError
from forte_torch.planning.results import Planner
from forte_torch.runner.config import EpisodeConfig
from forte_torch.runner.episode import ActRequest, Episode, EstimateRequest
from forte_torch.runner.summary import EpisodeSummary
from forte_torch.sim.batch import MujocoPlant

__all__ = ["run_episode", "run_episodes"]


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
            and is called in a thread of this process (``planner.isolation="process"``: pickled
            into a worker process), or be a :class:`~forte_torch.planning.PlannerWorker`, whose
            process keeps its model warm across episodes (the caller closes it).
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
            return _Lockstep(episodes).run()
    finally:
        for ep in episodes:  # a batch that raised leaves no planner worker behind
            ep.plans.close()
        torch.set_num_threads(threads)


class _Lockstep:
    """Steps a list of episodes together; see the module docstring."""

    def __init__(self, episodes: list[Episode]) -> None:
        self.eps = episodes

    def run(self) -> list[EpisodeSummary]:
        out: list[EpisodeSummary | None] = [None] * len(self.eps)
        active = []
        for i, ep in enumerate(self.eps):
            early = ep.start()
            if early is not None:
                out[i] = early
            else:
                active.append(i)
        # the episodes' plants behind the plant protocol, from where each start left them
        self.plant = MujocoPlant([ep.plant for ep in self.eps], [ep.obs for ep in self.eps])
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
        return out  # type: ignore[return-value]

    def _move(self, t: int, moving: list[int], out: list[EpisodeSummary | None]) -> list[int]:
        """One control step of the moving episodes' plants together; the episodes still
        running after it (the others are finished into ``out``)."""
        if not moving:
            return []
        t0 = time.perf_counter()
        failed = self.plant.step_rows(moving, [self.eps[i].action for i in moving])
        share = (time.perf_counter() - t0) / len(moving)
        still = []
        for i in moving:
            ep = self.eps[i]
            ep.timing["plant_s"] += share
            if ep.land(t, failed[i] if i in failed else self.plant.observation(i)):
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

    # ---------------------------------------------------------------- estimate

    def _estimate(self, reqs: dict[int, EstimateRequest]) -> dict[int, bool]:
        """Each episode's estimator update, by the episode itself (:meth:`Episode.serve`).

        Not one batched call: the update takes a Python-float path for up to
        :data:`~forte_torch.estimation._small.SMALL_BATCH` elements and the tensor path
        beyond (or for a whole call when one element needs the eigenvalue floor), and the
        two differ in the last bits (the tensor path's vectorised exp/log are not the
        scalar libm's). A batched call would make a row's Σ̂ depend on how many and which
        episodes share its batch; served by the episode it is what the episode computes
        alone. The update is a few hundred flops: microseconds per episode-step.
        """
        return {i: self.eps[i].serve(r) for i, r in reqs.items()}

    # ---------------------------------------------------------------- act

    def _act(self, reqs: dict[int, ActRequest]) -> dict[int, tuple[torch.Tensor, dict[str, Any]]]:
        """One batched MPPI step per compatible MPPI configuration, then each episode's
        safety layer; mirrors :meth:`ForceController.act` row by row. A group of one (a lone
        episode) is the controller's own step: the same operations, without the stacking."""
        answers: dict[int, tuple[torch.Tensor, dict[str, Any]]] = {}
        for group in _groups(list(reqs), lambda i: (*_mppi_key(self.eps[i]), reqs[i].push,
                                                    _set_key(reqs[i].params))):
            if len(group) == 1:
                answers[group[0]] = self.eps[group[0]].serve(reqs[group[0]])  # times itself
                continue
            t0 = time.perf_counter()
            answers.update(self._act_group(group, reqs))
            share = (time.perf_counter() - t0) / len(group)
            for i in group:
                self.eps[i].timing["mppi_s"] += share
        return answers

    def _act_group(self, group: list[int], reqs: dict[int, ActRequest]) -> dict[int, Any]:
        eps = [self.eps[i] for i in group]
        ctls = [ep.controller for ep in eps]
        c0 = ctls[0]
        dt = c0.dtype
        amaps: list[torch.Tensor | None] = []
        for ep, ctl, i in zip(eps, ctls, group, strict=True):  # as ForceController.act, row by row
            r = reqs[i]
            amaps.append(ctl.begin_act(r.params, r.prior, push=r.push, jacobian=ep.plant.ee_jacobian,
                                       mass_matrix=ep.plant.mass_matrix))
        state = ContactState.create(
            x_ee=torch.stack([reqs[i].x_ee for i in group]),
            x_contact=torch.stack([reqs[i].x_contact for i in group]),
            sigma_hat=torch.stack([c.sigma for c in ctls]),
            k_c=torch.stack([c.controller_stiffness for c in ctls]),
            alpha=torch.tensor([c.alpha for c in ctls], dtype=torch.float64), dtype=dt)
        params = _cat_params([c.apply_weights(reqs[i].params) for i, c in zip(group, ctls, strict=True)])
        amap = None if amaps[0] is None else torch.stack([m.to(dt) for m in amaps])  # (B, 3, 3)
        inputs = [c.mppi.prepare(state.index(j), reqs[i].params, reqs[i].prior.to(dt))
                  for j, (i, c) in enumerate(zip(group, ctls, strict=True))]
        cfg = c0.mppi.config
        plan = torch.cat([x.plan for x in inputs])                                   # (B, H, 3)
        prior = torch.cat([x.prior for x in inputs])                                 # (B, 3)
        temperature = torch.tensor([float(x.temperature) if not isinstance(x.temperature, torch.Tensor)
                                    else float(x.temperature.reshape(-1)[0]) for x in inputs],
                                   dtype=dt)
        shape = (1, cfg.num_samples, cfg.horizon, 3)
        result = None
        for _ in range(cfg.iterations):
            noise = torch.cat([torch.randn(shape, generator=x.generator, dtype=dt) for x in inputs])
            result = mppi_step(plan, prior, state, params, noise_l=c0.mppi.noise_factor,
                               max_offset=inputs[0].bound, num_samples=cfg.num_samples,
                               num_warm=cfg.num_warm, temperature=temperature,
                               include_nominal=cfg.include_nominal, cost_fn=c0.mppi._cost_fn,
                               noise=noise, action_map=amap)
            plan = result.plan
        assert result is not None
        temps: list[float | None] = [None] * len(group)
        if cfg.temperature_mode is TemperatureMode.ADAPTIVE:
            temps = list(adaptive_temperatures(
                result.costs, [c.mppi.config.target_ess for c in ctls],
                [c.mppi.config.temperature for c in ctls]))
        weighted = {name: (result.weights * term).sum(-1).tolist()
                    for name, term in result.cost_terms.named().items()}
        expected, ess = result.expected_cost.tolist(), result.ess.tolist()
        valid, lam = result.valid.tolist(), result.temperature.tolist()
        out = {}
        for j, (i, c) in enumerate(zip(group, ctls, strict=True)):
            row_map = None if amap is None else amap[j:j + 1]
            row = c.mppi.commit(_row(result, j), state.index(j), reqs[i].params, inputs[j].bound,
                                next_temperature=None if temps[j] is None else [temps[j]],
                                action_map=row_map)
            log = {"cost_terms": {name: v[j] for name, v in weighted.items()},
                   "expected_cost": expected[j], "ess": ess[j], "valid": bool(valid[j]),
                   "temperature": float(lam[j]), **({"push": True} if reqs[i].push else {})}
            out[i] = c.finish_act(row.action[0], reqs[i].params, log, amaps[j])
        return out


def _row(result: MPPIResult, j: int) -> MPPIResult:
    """Row ``j`` of a batched result, as a batch of one."""
    sl = slice(j, j + 1)
    return MPPIResult(
        action=result.action[sl], plan=result.plan[sl], weights=result.weights[sl],
        costs=result.costs[sl],
        cost_terms=type(result.cost_terms)(*(None if t is None else t[sl] for t in result.cost_terms)),
        samples=result.samples[sl], expected_cost=result.expected_cost[sl], valid=result.valid[sl],
        ess=result.ess[sl], temperature=None if result.temperature is None else result.temperature[sl])


def _cat_params(ps: Sequence[CostParams]) -> CostParams:
    """Concatenate batch-1 cost parameters along the batch dim (every field, whatever the
    family's cost adds)."""
    if len(ps) == 1:
        return ps[0]
    out = {}
    for f in dataclasses.fields(ps[0]):
        vals = [getattr(p, f.name) for p in ps]
        out[f.name] = None if vals[0] is None else torch.cat(vals)
    return type(ps[0])(**out)


def _mppi_key(ep: Episode) -> tuple:
    """Episodes whose MPPI steps can share one batched call: the same sampling shape,
    noise, bounds, dtype and cost function. Seeds, temperatures and plans may differ."""
    ctl = ep.controller
    assert ctl is not None
    c = ctl.mppi.config
    return (c.num_samples, c.horizon, c.num_warm, c.include_nominal, c.iterations, c.dtype,
            c.refine_steps, c.refine_step_size, c.temperature_mode, c.compile, c.rollout, c.sim_timestep,
            tuple(ctl.mppi.noise_factor.reshape(-1).tolist()),
            tuple(ctl.mppi._max_offset.tolist()), type(ep.family).__name__)


def _set_key(params: CostParams) -> tuple:
    """Which optional cost fields are present (rows of one call must agree)."""
    return tuple(getattr(params, f.name) is None for f in dataclasses.fields(params))


def _groups(items: list[int], key: Callable[[int], Any]) -> list[list[int]]:
    out: dict[Any, list[int]] = {}
    for i in items:
        out.setdefault(key(i), []).append(i)
    return list(out.values())
