"""The closed loop of one episode, as the data flow of the README's diagram:

    sense -> estimate -> monitor -> plan/revise + validate -> MPPI -> OSC -> plant

Each stage is a named object from the package it belongs to: the task family
(:mod:`forte_torch.tasks`: contact geometry, metrics, evaluation band, success), the
:class:`~forte_torch.control.ForceController` (estimator, MPPI and its temperature policy),
the :class:`~forte_torch.planning.PlanManager` (planner, validator, monitor, revisions) and
the :class:`~forte_torch.sim.Plant`. This module only wires them and records what happened.

The loop that steps episodes (one, or B in lockstep) is :mod:`forte_torch.runner.loop`.
The controller side reads only the plant's :class:`~forte_torch.sim.Observation`, the robot
model (J, M for the controller stiffness) and the scene's declared geometry; ground truth
(:meth:`Plant.ground_truth`) is logged, never fed back.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter, deque
from collections.abc import Generator, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import torch

from forte_torch._safe_io import check_output_dir, check_target, make_output_dir
from forte_torch.control.config import ControllerConfig
from forte_torch.control.controller import ControllerRow
from forte_torch.estimation.friction import FrictionConfig, FrictionEstimator
from forte_torch.estimation.priors import prior_matrix
from forte_torch.exceptions import ConfigError, PlantError
from forte_torch.planning.manager import PlanManager
from forte_torch.planning.results import Planner
from forte_torch.planning.validators import GRAVITY, PlanChecks
from forte_torch.runner.config import EpisodeConfig
from forte_torch.runner.records import (
    CONFIG_FILE,
    PLOT_FILE,
    STEPS_FILE,
    SUMMARY_FILE,
    VIDEO_FILE,
    StepLog,
    write_json,
)
from forte_torch.runner.scene_image import SceneImager
from forte_torch.runner.summary import EpisodeStats, EpisodeSummary, finish_episode, round_record
from forte_torch.runner.video import VideoRecorder
from forte_torch.sim.plant import Observation, Plant
from forte_torch.sim.scenes import make_scene
from forte_torch.tasks import episode_facts, family_of_scene
from forte_torch.tasks.base import StepReading
from forte_torch.tasks.geometry import phase_cost_params

__all__ = ["ActRequest", "ControllerSpec", "Episode", "EstimateRequest"]


class EstimateRequest(NamedTuple):
    """:meth:`Episode.stages` asks for one estimator update (answer: whether Sigma_hat moved)."""

    force: torch.Tensor  # (3,) [N]
    delta: torch.Tensor  # (3,) [m]
    reading: Any  # the controller's ContactReading (its gate decides)


class ActRequest(NamedTuple):
    """:meth:`Episode.stages` asks the controller for this step's safety update and, unless
    the episode ends (``params`` None), one MPPI action (answer: ``(action (3,) [m], log,
    engaged)``, ``engaged``: a back-off started on this reading)."""

    reading: Any  # the controller's ContactReading (the safety layer reads f_n and depth)
    band: tuple[float, float]  # the phase's (f_min, f_max) [N]
    x_ee: torch.Tensor  # (3,) [m]
    x_contact: torch.Tensor  # (3,) [m]
    params: Any = None  # CostParams of batch 1 (None: no action, the episode ends)
    prior: torch.Tensor | None = None  # (3,) action prior [m per step]
    push: bool = False  # plan in pushes (ForceController.push_map)
    hold: bool = False  # the tangent hold may act on this push (the EE site is the contact)


def plans_in_pushes(push_prior: bool, face: Any, in_contact: bool, control: ControllerConfig,
                    known_contact: bool) -> bool:
    """Whether a row plans in pushes this step (:meth:`ForceController.push_map`): on a
    contact set of a family that names pushes (``TaskFamily.push_prior``) in contact or
    outside ``press`` mode; and in contact under ``control.push_in_contact`` where the loop
    knows the point that meets the face (``known_contact``: the EE site on the upright
    spring button, the hand's leading point on the box faces). On the tilted cap a finger's
    corner meets it, and pushes along its normal from a point target left Table III's tilted
    point arm at 0/10 (5/6 with offsets). The episode and plan verification both ask this."""
    on_set = push_prior and face.is_set and (in_contact or face.mode != "press")
    return bool(on_set or (in_contact and control.push_in_contact and known_contact))


class ControllerSpec(NamedTuple):
    """What an episode asks of the loop's controller: its configurations (rows with equal
    ones share one :class:`~forte_torch.control.ForceController`), its start and its seed.

    Attributes:
        estimator, mppi, control, osc: the configurations (``mppi.seed`` aside).
        sigma0: (3, 3) the initial Sigma_hat [N/m].
        seed: the row's MPPI noise seed.
        k_c: (3, 3) a fixed controller stiffness [N/m] (a surrogate with no arm model);
            None: read from the episode's ``robot()`` every ``control.kc_every`` steps.
    """

    estimator: Any
    mppi: Any
    control: Any
    osc: Any
    sigma0: torch.Tensor
    seed: int
    k_c: torch.Tensor | None = None

    def key(self) -> tuple:
        return (repr(self.estimator), repr(dataclasses.replace(self.mppi, seed=0)), repr(self.control),
                repr(self.osc), self.k_c is None)


class Episode:
    """One episode's stages and bookkeeping; :meth:`run` runs it once."""

    def __init__(self, cfg: EpisodeConfig, *, planner: Planner | None = None) -> None:
        self.t_start = time.perf_counter()
        self.cfg = cfg
        if cfg.out_dir is not None:  # a file or a symlink in the way fails before any work
            check_output_dir(cfg.out_dir, "out_dir", use="a run folder")
        scene = make_scene(cfg.scene, **cfg.scene_params)
        self.family = family_of_scene(cfg.scene)
        self.plant = Plant(scene, dataclasses.replace(cfg.plant, seed=cfg.seed))
        # the declared facts, completed by the robot model (e.g. the force it can exert)
        self.facts = episode_facts(cfg)
        monitor = cfg.monitor
        if monitor.watchers is None:
            monitor = dataclasses.replace(monitor, watchers=self.family.watchers)
        # the planner is built where its calls run (planner.isolation: a worker process for
        # model planners, which the manager shuts down when the episode ends)
        self.plans = PlanManager(
            planner if planner is not None else cfg.planner, self.facts,
            checks=PlanChecks(rules=cfg.validator_rules if cfg.use_validator else None,
                              reject_infeasible=cfg.check_feasibility),
            timeout_s=cfg.planner.timeout_s, n_phases=cfg.planner.n_phases,
            revision_mode=cfg.planner.revision_mode, monitor=monitor, latency_s=cfg.planner.sim_latency_s,
            reveal_validated_plan=cfg.planner.reveal_validated_plan,
            isolation=cfg.planner.isolation)
        try:
            if self.plans.needs_image:  # a worker's planner is built by now (or its error raised)
                self.plans.image_fn = SceneImager(self.plant)
            # the folder is made once the planner exists: a missing plan file leaves no folder
            self.run_dir = _prepare_run_dir(cfg)
        except BaseException:
            self.plans.close()
            raise
        self.mppi_config = dataclasses.replace(
            cfg.mppi, dt=1.0 / self.plant.config.control_hz,
            max_offset=self.plant.config.osc.max_offset, seed=cfg.seed)
        self.band = self.family.evaluation_band(self.facts)
        self.log = StepLog(self.run_dir / STEPS_FILE if self.run_dir is not None else None)
        self.video = VideoRecorder(self.plant, cfg.video_camera, cfg.video_every) if cfg.video else None
        self.stats = EpisodeStats()
        self.counts: Counter[str] = Counter()
        self.timing: Counter[str] = Counter()
        self.recent: deque[dict[str, Any]] = deque(maxlen=5)
        self.task_steps: list[dict[str, float]] = []
        self.feasibility: Any = None
        self.plan_source: dict[str, Any] | None = None
        self._params_memo: tuple[Any, ...] | None = None
        # the body's friction, identified online (control.friction=estimated, a family that lifts)
        self.friction: FrictionEstimator | None = None
        self.friction_reading: Any = None
        self._friction_wanted = cfg.control.friction == "estimated" and self.family.lift

    def _prior(self, topology: Any) -> torch.Tensor:
        return prior_matrix(topology, self.cfg.estimator.levels, dtype=torch.float64)

    def start(self) -> EpisodeSummary | None:
        """Ask for the first plan and set the controller's start (:attr:`sigma0`); the
        summary if it failed. The loop then attaches a :class:`ControllerRow`."""
        first = self.plans.start()
        self.plan_source = dict(first.source) or None  # the cache entry replayed, and how
        self.obs = self.plant.observe()
        sigma0 = self._prior(self.cfg.estimator.topology)
        self.controller: ControllerRow | None = None
        if not first.ok:
            if first.feasibility is not None:  # the plan's contact mode needs more than the robot has
                self.feasibility = first.feasibility
                start = self.family.ground_truth_metrics(self.plant.ground_truth(), self.facts)
                if start:  # the task's metrics as it stands (nothing ran)
                    self.task_steps.append(start)
                self.log.write({"step": 0, "kind": "infeasible", "error": first.failure})
                return self._finish("infeasible", first.failure, 0, sigma0)
            self.log.write({"step": 0, "kind": "plan_error", "error": first.failure})
            return self._finish("plan_error", first.failure, 0, sigma0)
        assert first.plan is not None
        # the validator's verdict on the plan, carried by the attempt; judged here only for
        # a plan no validator saw
        self.feasibility = (first.feasibility if first.feasibility is not None
                            else _feasibility(self.family, self.facts, first.plan))
        if self.feasibility is not None and self.feasibility.feasible and self.plans.monitor is not None:
            # rule edits stay under the force the check trusts; where its verdict is
            # infeasible and the run goes on (a forced run, or the spring's nominal 7.5 N
            # budget against a k = 1600 band), its figure is no limit of the plant
            self.plans.monitor.force_cap_n = float(self.feasibility.budget_N)
        if self._friction_wanted:
            self.friction = FrictionEstimator(
                *self._friction_prior(first.plan),
                FrictionConfig(optimistic=self.cfg.control.friction_optimistic))
        if self.cfg.estimator.prior is None:
            sigma0 = self._prior(first.plan.stiffness_prior)
        self.topology = tuple(lvl.value for lvl in first.plan.stiffness_prior)
        self.sigma0 = sigma0  # the loop builds the controller rows (controller_key) and attaches one
        # the hand's leading point along the press axis: for the box families and wherever
        # the plans carry contact sets (the tilted cap meets a finger's corner, not the site)
        tool = (self.plant.hand_support(self.facts.press_axis)
                if self.family.uses_hand_support or self.family.plans_contact_set(self.facts) else 0.0)
        self.geometry = self.family.contact_geometry(self.facts, self.obs,
                                                     contact_set=self.cfg.control.contact_set,
                                                     tool_offset=tool)
        # the tangent hold steers the EE site: only where the site is what meets the face
        # (the families that judge the face by it; a finger's corner meets the tilted cap)
        self.site_is_contact = self.family.face_radius(self.facts) is not None
        self.first_repairs = [r.to_dict() for r in first.repairs]
        self.status, self.error, self.last_step = "budget", None, 0
        return None

    def moves(self, t: int, done: bool) -> bool:
        """After step ``t`` (``done``: it ended the episode): whether the plant is to take
        ``self.action`` (False: the episode is over)."""
        self.last_step = t
        if done:
            self.status = "success" if self.stats.success_step is not None else "budget"
            return False
        return True

    def land(self, t: int, result: Observation | PlantError) -> bool:
        """Take the plant's answer to step ``t``'s action (its observation, or the error
        that ended it); True when the episode is over."""
        if isinstance(result, PlantError):
            self._plant_failed(result, t)
            return True
        self.obs = result
        if self.video is not None:
            self.video.grab(t)
        return False

    def _plant_failed(self, exc: PlantError, t: int) -> None:
        self.status, self.error, self.last_step = "plant_error", f"PlantError: {exc}", t + 1
        self.counts["plant_error"] += 1

    def finish(self) -> EpisodeSummary:
        """The summary of an episode that :meth:`advance` ended (or that ran out of steps)."""
        assert self.controller is not None
        last_step = self.last_step
        if (self.status == "success" and self.cfg.stop_on_success and self.cfg.hold_after_success == 0
                and self.stats.success_step is not None):
            last_step = self.stats.success_step
        return self._finish(self.status, self.error, last_step, self.controller.sigma)

    def controller_spec(self) -> Any:
        """The controller row this episode needs."""
        return ControllerSpec(estimator=self.cfg.estimator, mppi=self.mppi_config, control=self.cfg.control,
                              osc=self.plant.config.osc, sigma0=self.sigma0, seed=self.mppi_config.seed)

    def robot(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The arm model the controller reads for K_c: ``(J (6, 7), M (7, 7))``."""
        return self.plant.ee_jacobian(), self.plant.mass_matrix()

    def estimate(self, request: EstimateRequest) -> bool:
        """Answer :meth:`stages`' estimate request with this episode's controller row."""
        ctl = self.controller
        assert ctl is not None
        t0 = time.perf_counter()
        out = ctl.estimate(request.force, request.delta, request.reading)
        if request.reading.gate:
            self.timing["estimator_s"] += time.perf_counter() - t0
        return out

    def stages(self, t: int) -> Generator[EstimateRequest | ActRequest, Any, bool]:
        """One control step as a generator: it yields an :class:`EstimateRequest` (answer:
        whether Sigma_hat moved), then an :class:`ActRequest` (answer: ``(action (3,), log
        record, engaged)``; no MPPI step on the step that ends the episode), and returns
        True when the episode ends."""
        ts = time.perf_counter()
        ctl, plans, obs = self.controller, self.plans, self.obs
        assert ctl is not None
        # ---- sense (contact sets follow the object's sensed pose)
        phase_idx, plan = plans.phase_index, plans.plan
        self.geometry.update(*self.family.sensed_pose(self.facts, obs))
        face = self.geometry.of(plans.phase)
        x_ee, force = obs.ee_pos, obs.force
        delta = x_ee - self.geometry.contact_point(face, x_ee)                # (3,) [m]
        on_face = self.geometry.on_face(face, x_ee) if self.cfg.control.face_gate else True
        reading = ctl.sense(face.normal, delta, force, on_face=on_face,
                            free=not self.family.uses_hand_support)
        valid = reading.f_n == reading.f_n and bool(torch.isfinite(force).all())
        if not valid:  # a NaN reading: skipped and counted, never estimated or monitored
            reading = dataclasses.replace(reading, in_contact=False, gate=False)
            self.counts["nan_reading"] += 1
        # ---- estimate (only in contact: measured, or predicted past the surface), and the
        # body's friction where it is estimated
        est_updated = yield EstimateRequest(force, delta, reading)
        self.friction_reading = self._sense_friction(reading, force, x_ee, valid)
        # ---- ground truth (logged and judged, never fed back)
        gt = self.plant.ground_truth()
        task_gt = self.family.ground_truth_metrics(gt, self.facts)
        if task_gt:
            self.task_steps.append(task_gt)
        # ---- monitor
        step_reading = StepReading(step=t, x_ee=x_ee, f_n=reading.f_n, depth=reading.depth,
                                   in_contact=reading.in_contact,
                                   eval_force=self.family.evaluation_force(task_gt, reading.f_n),
                                   task=task_gt, on_face=on_face, clear=reading.clear)
        task = self.family.metrics(step_reading, obs, self.geometry, face, plan, phase_idx)
        restores = plans.monitor.restores if plans.monitor is not None else 0
        mres = plans.observe(task.monitor) if valid else plans.hold(t)
        if plans.monitor is not None and plans.monitor.restores > restores:
            self.counts["band_restore"] += 1
        for e in mres.events:
            self.counts[e.value] += 1
        # ---- plan / revise + validate
        revision = self._revise(mres, task.monitor, t / self.plant.config.control_hz)
        phase_idx, phase = plans.phase_index, plans.phase
        face = self.geometry.of(phase)
        x_c = self.geometry.contact_point(face, x_ee)
        # ---- evaluate (the family's band and success predicate)
        band = self.band if self.band is not None else tuple(sorted((phase.f_min, phase.f_max)))
        in_band = valid and self.family.in_band(step_reading, phase_idx, band,
                                                self.plans.monitor_config.in_band_min_force_N)
        self.stats.observe(t, reading.f_n, reading.in_contact, phase_idx, in_band,
                           lambda streak: self.family.success(streak, self.cfg.success_consecutive,
                                                              step_reading, self.facts),
                           valid=valid)
        if self.stats.success_step == t:
            self.stats.sigma_at_success = ctl.press_stiffness(face.normal)
        f_true_n = self.family.true_normal_force(gt.contact_forces, face.normal)
        self.stats.max_force_true = max(self.stats.max_force_true, f_true_n)
        done = ((self.stats.success_step is not None and self.cfg.stop_on_success
                 and t >= self.stats.success_step + self.cfg.hold_after_success) or t == self.cfg.steps)
        # ---- safety layer, then the MPPI with Sigma_hat (for all rows at once, by the loop)
        request = self._act_request(done, reading, phase, face, x_ee, x_c, force if valid else None)
        self.action, mppi_log, engaged = yield request
        if engaged:
            self.counts["safety_backoff"] += 1
        self._record(t, mres, revision, reading, delta, est_updated, in_band, x_c, face, gt,
                     f_true_n, mppi_log, task.extra, task_gt)
        self.timing["loop_s"] += time.perf_counter() - ts
        return done

    def _act_request(self, done: bool, reading: Any, phase: Any, face: Any, x_ee: torch.Tensor,
                     x_c: torch.Tensor, force: torch.Tensor | None) -> ActRequest:
        """The step's :class:`ActRequest`: the safety layer's inputs, and unless the episode
        ends the MPPI's (``force``: the sensed force, None on an invalid reading)."""
        band_phase = (phase.f_min, phase.f_max)
        if done:
            return ActRequest(reading, band_phase, x_ee, x_c)
        ctl = self.controller
        assert ctl is not None
        params, prior = self._cost_params(phase, face, ctl.dtype, x_ee)
        if params.body is not None:
            # the hand's load along the face as the rollout's start: the contact point moved
            # back along the motion axis by F_t / k_n, so the face's predicted force Sigma e
            # starts at the sensed one (the point under the EE would start it at zero)
            up = params.body.up[0].to(torch.float64)
            k_n = max(ctl.press_stiffness(face.normal), 1.0)
            f_t = float(force.to(torch.float64) @ up) if force is not None else 0.0
            x_c = x_c - up.to(x_c.dtype) * (f_t / k_n)
        # held by the contact (or carrying the body): plan in pushes (ForceController.push_map)
        push = plans_in_pushes(self.family.push_prior, face, reading.in_contact, self.cfg.control,
                               self.site_is_contact or self.family.uses_hand_support)
        return ActRequest(reading, band_phase, x_ee, x_c, params, prior, push, self.site_is_contact)

    def _cost_params(self, phase: Any, face: Any, dtype: torch.dtype, x_ee: torch.Tensor,
                     ) -> tuple[Any, torch.Tensor]:
        """The phase's eq. (3) parameters on ``face`` and its action prior, built again only
        when the phase or the face is a new object (a point target's face is cached by the
        geometry; a contact set's moves with the sensed pose, a new face every step). With
        ``control.object_model`` and a motion goal, the body for the object model."""
        memo = self._params_memo
        if memo is None or memo[0] is not phase or memo[1] is not face or memo[2] != dtype:
            control = self.cfg.control
            body = None
            if control.object_model and face.is_set:
                body = self.family.body_params(self.facts, phase, self.geometry, x_ee,
                                               friction=self.friction_in_force(), control=control,
                                               dtype=dtype)
            params = phase_cost_params(phase, face, control.band_margin, dtype,
                                       stick=control.face_stick, cone_mean=control.push_cone == "mean",
                                       body=body)
            prior = torch.tensor([float(v) for v in phase.action_prior], dtype=dtype)
            memo = self._params_memo = (phase, face, dtype, params, prior)
        return memo[3], memo[4]

    def friction_in_force(self) -> tuple[float, float] | None:
        """(mu_wall, mu_hand) the object model takes: the online estimate with
        ``control.friction=estimated``; None: the declared ones."""
        est = self.friction
        return None if est is None else (est.plan_mu_wall, est.mu_hand)

    def _friction_prior(self, plan: Any) -> tuple[float, float]:
        """The friction estimator's start: ``control.friction_prior``, else the prior the
        plan's first motion goal states (``motion.friction``), else the declared values."""
        if self.cfg.control.friction_prior is not None:
            return self.cfg.control.friction_prior
        for ph in plan.phases:
            cs = ph.contact.contact_set
            if cs is not None and cs.motion is not None and cs.motion.friction is not None:
                return float(cs.motion.friction[0]), float(cs.motion.friction[1])
        return float(self.facts.friction or 0.0), float(self.facts.extra.get("mu_hand", 1.0))

    def friction_summary(self) -> dict[str, Any] | None:
        """The declared friction and, when estimated, the prior, the estimates and the
        reading counts (``summary.json``'s ``friction``); None where no body is lifted."""
        if not self.family.lift:
            return None
        out: dict[str, Any] = {"mode": self.cfg.control.friction, "mu_wall": float(self.facts.friction or 0.0),
                               "mu_hand": float(self.facts.extra.get("mu_hand", 1.0))}
        if self.friction is not None:
            out.update(prior=list(self.friction.prior), mu_wall_est=round(self.friction.mu_wall, 6),
                       mu_wall_plan=round(self.friction.plan_mu_wall, 6),
                       mu_hand_est=round(self.friction.mu_hand, 6), readings=self.friction.counts())
        return out

    def _sense_friction(self, reading: Any, force: torch.Tensor, x_ee: torch.Tensor, valid: bool) -> Any:
        """One step of the friction estimator (None without one): the hand's force split
        along the push normal and world z, the box's sensed height and the hand's."""
        est, centre = self.friction, self.geometry.now_pos
        if est is None or centre is None:
            return None
        f_t = float(force[2]) if valid else math.nan
        return est.update(f_n=float(reading.f_n) if valid else math.nan, f_t=f_t, body_rise=float(centre[2]),
                          hand_rise=float(x_ee[2]), weight=float(self.facts.object_mass or 0.0) * GRAVITY,
                          dt=1.0 / self.plant.config.control_hz)

    def _revise(self, mres: Any, metrics: Any, now_s: float) -> dict[str, Any] | None:
        """Hand a due revision to the plan manager (and land one in flight); adopt an
        accepted plan's prior."""
        ctl = self.controller
        assert ctl is not None
        eig = tuple(float(v) for v in torch.linalg.eigvalsh(ctl.sigma)) if mres.revision.due else ()
        record, accepted = self.plans.revise(mres, metrics, eigenvalues=eig, recent=tuple(self.recent),
                                             now_s=now_s)
        if accepted is not None:
            new_top = tuple(lvl.value for lvl in accepted.stiffness_prior)
            if not self.cfg.keep_matrix:
                ctl.reset_estimate(self._prior(new_top))
            self.topology = new_top
        return record

    def _record(self, t: int, mres: Any, revision: Any, reading: Any, delta: torch.Tensor,
                est_updated: bool, in_band: bool, x_c: torch.Tensor, face: Any, gt: Any,
                f_true_n: float, mppi_log: dict[str, Any], extra: Mapping[str, float],
                task_gt: Mapping[str, float]) -> None:
        """Write the step's record to the log and remember it for revision prompts."""
        ctl, obs, phase = self.controller, self.obs, self.plans.phase
        assert ctl is not None
        record = {
            "step": t, "time": obs.time, "phase": phase.name, "phase_index": self.plans.phase_index,
            "advanced": mres.advanced, "events": [e.value for e in mres.events],
            "revision": revision, "repairs": self.first_repairs if t == 0 else [],
            "in_contact": reading.in_contact, "depth": reading.depth, "f_n": reading.f_n,
            "in_band": in_band, "in_phase_band": bool(mres.in_band),
            "consecutive": self.stats.consecutive, "force": obs.force, "delta": delta,
            "est_updated": est_updated, "valid_reading": reading.f_n == reading.f_n,
            "safety": ctl.backing_off, "sigma_hat": ctl.sigma,
            "sigma_eig": torch.linalg.eigvalsh(ctl.sigma), "sigma_press": ctl.press_stiffness(face.normal),
            "x_contact": x_c, "topology": list(self.topology), "band_phase": [phase.f_min, phase.f_max],
            "action": self.action, "ee_pos": obs.ee_pos, "ee_rot": obs.ee_rot,
            **({"f_n_raw": reading.f_raw} if reading.f_raw is not None else {}),
            **({"friction": self.friction_reading.to_dict()} if self.friction_reading is not None else {}),
            "gt": {"ee_pos": gt.ee_pos, "contact_forces": {k: v.tolist() for k, v in gt.contact_forces.items()},
                   "joint_qpos": gt.joint_qpos, "f_n": f_true_n,
                   **({"task": dict(task_gt)} if task_gt else {})},
            **({"task": dict(extra)} if extra else {}),
            **mppi_log,
        }
        self.log.write(round_record(record))
        f_pos = reading.f_n if reading.f_n == reading.f_n else 0.0
        self.recent.append({"step": t, "phase": phase.name, "force_n": round(max(f_pos, 0.0), 4),
                            "in_contact": reading.in_contact, "depth_m": round(reading.depth, 5)})

    def _finish(self, status: str, error: str | None, steps: int, sigma: torch.Tensor) -> EpisodeSummary:
        self.plans.close()  # a revision still in flight never lands
        self.log.close()
        self.counts.update(self.plans.counts())
        self.timing["planner_s"] += self.plans.planner_s
        return finish_episode(self, status=status, error=error, steps=steps, sigma=sigma)


def _feasibility(family: Any, facts: Any, plan: Any) -> Any:
    """The family's force-budget verdict on the plan in force (None if it cannot judge)."""
    try:
        return family.feasibility(facts, plan)
    except (ConfigError, ValueError):
        return None


def _prepare_run_dir(cfg: EpisodeConfig) -> Path | None:
    """Create the run folder, drop a stale summary, write the resolved config."""
    if cfg.out_dir is None:
        return None
    run_dir = make_output_dir(cfg.out_dir, "out_dir", use="a run folder")
    for name in (CONFIG_FILE, STEPS_FILE, SUMMARY_FILE, PLOT_FILE, VIDEO_FILE):
        # a planted link, FIFO, device or folder: refused before the run
        check_target(run_dir / name, "run file")
    try:
        (run_dir / SUMMARY_FILE).unlink(missing_ok=True)
        write_json(run_dir / CONFIG_FILE, cfg.resolved())
    except OSError as exc:
        raise ConfigError(f"out_dir {cfg.out_dir!r} cannot be used as a run folder: "
                          f"{exc.strerror or exc}") from None
    return run_dir
