"""The closed loop of one episode (ARCHITECTURE.md), one 20 Hz control step at a time:

    sense -> estimate (only in contact) -> monitor -> plan/revise + validate
          -> MPPI with Sigma_hat -> OSC -> plant

:func:`run_episode` is a pure function of its :class:`EpisodeConfig` (and the files it names):
the same config and seed give the same summary, so any engine can dispatch it.

What the controller side reads: the plant's :class:`~forte_torch.sim.Observation` (joint
state, EE pose from FK, EE force from joint torques, sensed object poses), the robot model
(J, M for the controller stiffness Lambda*Kp) and the scene's declared geometry
(contact point). The MPPI predicts force from Sigma_hat, never from the true k; the
validator may read the declared k (SceneFacts) as the paper allows. Ground truth
(:meth:`Plant.ground_truth`) is logged, never fed back.

Phase -> cost (eq. 3): the contact normal ``n`` points into the face the phase names
(``contact.face_axis``/``sign``, rotated by the object's sensed orientation at the start);
the face point is the scene's declared contact point for the press face; the goal is the
face point moved back by ``standoff_m`` along ``-n`` and by ``vertical_offset_m`` along
world z; the cost's band is the phase band shrunk by ``control.band_margin`` at each end.

Evaluation (the paper's): a step is in band when, in a phase after the first, the EE is in
contact and ``F_n`` lies in the task band ``[0.7 F*, 1.3 F*]`` (F* = k d*; the declared band
for the force-hold scene; the phase band where the scene declares none) and ``F_n >= 0.25``.
Success is ``success_consecutive`` such steps in a row.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from forte_torch.control import (
    ContactState,
    CostParams,
    EnergyAwareMPPI,
    MPPIConfig,
    OSCConfig,
    osc_settling_fraction,
    task_stiffness,
)
from forte_torch.estimation import EstimatorConfig, prior_matrix, update_function
from forte_torch.exceptions import PlantError
from forte_torch.planning.monitor import Metrics, MonitorConfig, RevisionMode, SemanticMonitor
from forte_torch.planning.planners import Planner
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import Phase, PhasePlan, ProximityTrigger
from forte_torch.planning.validators import spring_band, validate_plan
from forte_torch.runner.config import EpisodeConfig
from forte_torch.runner.planning import build_planner, call_planner
from forte_torch.runner.records import (
    CONFIG_FILE,
    PLOT_FILE,
    STEPS_FILE,
    SUMMARY_FILE,
    VIDEO_FILE,
    StepLog,
    jsonable,
    plot_episode,
    write_json,
)
from forte_torch.sim import Plant, PlantConfig, make_scene
from forte_torch.types import SceneFacts

__all__ = ["EpisodeSummary", "evaluation_band", "run_episode"]

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True, kw_only=True)
class EpisodeSummary:
    """What one episode did (``summary.json``).

    Attributes:
        name, scene, scene_params, seed, planner, estimator, keep_matrix, use_validator:
            what ran.
        status: ``success`` | ``budget`` (ran out of steps) | ``plan_error`` (no first
            plan) | ``plant_error`` (the physics blew up; ``error`` says how).
        success: 20 (``success_consecutive``) consecutive in-band steps reached.
        steps: control steps applied. success_step: the step index of success (None).
        steps_in_band: in-band steps before the end; in_band_ratio = steps_in_band / steps.
        max_consecutive_in_band: the longest in-band streak.
        max_force_n: the largest sensed F_n [N]; max_force_n_true: the largest ground-truth
            hand-object normal force [N].
        first_contact_step: first step in contact (None: never).
        press_step: first step in a phase after the first (None: never).
        band: the task band [N] used for evaluation; target_force: F* [N].
        k_true: the declared stiffness along the press axis [N/m] (None: none declared).
        revisions_model, revisions_rule, planner_calls, planner_failures, events: revision
            bookkeeping (``events`` counts monitor events and planner failures by name).
        sigma_hat: final estimate (3, 3) [N/m]; sigma_eig: its eigenvalues, ascending.
        sigma_press: final n^T Sigma_hat n [N/m]; sigma_press_rel_error: (sigma_press - k)/k.
        sigma_press_at_success, sigma_press_rel_error_at_success: the same at success.
        estimator_updates: contact steps that updated Sigma_hat.
        error: the error message (plant_error / plan_error).
        run_dir: the run folder (None without ``out_dir``).
        timing: wall-clock numbers (not part of the deterministic summary).
    """

    name: str
    scene: str
    scene_params: dict[str, Any]
    seed: int
    planner: str
    estimator: str
    keep_matrix: bool
    use_validator: bool
    status: str
    success: bool
    steps: int
    success_step: int | None
    steps_in_band: int
    in_band_ratio: float
    max_consecutive_in_band: int
    max_force_n: float
    max_force_n_true: float
    first_contact_step: int | None
    press_step: int | None
    band: tuple[float, float] | None
    target_force: float | None
    k_true: float | None
    revisions_model: int
    revisions_rule: int
    planner_calls: int
    planner_failures: int
    events: dict[str, int]
    sigma_hat: list[list[float]]
    sigma_eig: list[float]
    sigma_press: float
    sigma_press_rel_error: float | None
    sigma_press_at_success: float | None
    sigma_press_rel_error_at_success: float | None
    estimator_updates: int
    error: str | None = None
    run_dir: str | None = None
    timing: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return jsonable(asdict(self))

    def deterministic(self) -> dict[str, Any]:
        """:meth:`to_dict` without the wall-clock numbers and the folder (for comparisons)."""
        d = self.to_dict()
        d.pop("timing")
        d.pop("run_dir")
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeSummary:
        d = dict(data)
        if d.get("band") is not None:
            d["band"] = tuple(d["band"])
        return cls(**d)


def evaluation_band(facts: SceneFacts) -> tuple[float, float] | None:
    """The task band the paper evaluates against: [0.7 F*, 1.3 F*] (spring), the declared
    band (force-hold), else None (then the active phase's band is used)."""
    if facts.task_family == "spring" and facts.target_force is not None:
        return spring_band(facts.target_force)
    if facts.force_band is not None:
        return (float(facts.force_band[0]), float(facts.force_band[1]))
    return None


def _quat_to_rot(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return torch.tensor([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ], dtype=torch.float64)


@dataclass(frozen=True)
class _Geometry:
    """Where the phase's contact is: unit normal into the face and the face point [m]."""

    normal: torch.Tensor   # (3,)
    point: torch.Tensor    # (3,)
    goal: torch.Tensor     # (3,)


class _Faces:
    """Face geometry from the declared contact point and the object pose sensed at start."""

    def __init__(self, facts: SceneFacts, obj_pos: torch.Tensor | None,
                 obj_rot: torch.Tensor | None) -> None:
        self.facts = facts
        self.rot = obj_rot if obj_rot is not None else torch.eye(3, dtype=torch.float64)
        self.point = torch.tensor(facts.contact_point, dtype=torch.float64)
        self.press = torch.tensor(facts.press_axis, dtype=torch.float64)
        self.center = obj_pos
        self.reach = (float((self.point - obj_pos).norm()) if obj_pos is not None else 0.0)
        self._cache: dict[tuple, _Geometry] = {}

    def of(self, phase: Phase) -> _Geometry:
        c = phase.contact
        key = (c.face_axis, c.sign, c.standoff_m, c.vertical_offset_m)
        if key in self._cache:
            return self._cache[key]
        s = 1.0 if c.sign == "+" else -1.0
        outward = s * self.rot[:, _AXES[c.face_axis]]                     # (3,) world
        normal = -outward / outward.norm()
        if float(normal @ self.press) > 1.0 - 1e-6 or self.center is None:
            point = self.point
        else:
            point = self.center + self.reach * outward
        goal = point - c.standoff_m * normal
        goal = goal + torch.tensor([0.0, 0.0, c.vertical_offset_m], dtype=torch.float64)
        geo = _Geometry(normal=normal, point=point, goal=goal)
        self._cache[key] = geo
        return geo


def _contact_point(geo: _Geometry, x_ee: torch.Tensor, contact_set: bool) -> torch.Tensor:
    """The contact point x_c (3,) [m]: the declared face point, or with ``contact_set`` the
    point of the face plane under the EE (so that delta = x_ee - x_c lies along the normal:
    sliding along a flat face is not penetration)."""
    if not contact_set:
        return geo.point
    n = geo.normal
    e = x_ee - geo.point
    return geo.point + (e - (n @ e) * n)


def _proximity_distance(plan: PhasePlan, idx: int, x_ee: torch.Tensor, facts: SceneFacts,
                        geo: _Geometry) -> float:
    """EE distance to the target of the next phase's proximity trigger (inf if that target
    is not in the scene), else to the active face point."""
    if idx + 1 < len(plan.phases):
        trig = plan.phases[idx + 1].trigger
        if isinstance(trig, ProximityTrigger) and trig.target not in facts.objects:
            return math.inf
    return float((x_ee - geo.point).norm())


def _cost_params(phase: Phase, geo: _Geometry, margin: float, dtype: torch.dtype) -> CostParams:
    lo, hi = sorted((phase.f_min, phase.f_max))
    width = hi - lo
    return CostParams.create(
        q=[float(v) for v in phase.Q], lambda_e=float(phase.lambda_E), rho=float(phase.rho),
        gamma=float(phase.gamma), f_min=lo + margin * width, f_max=hi - margin * width,
        normal=geo.normal, goal=geo.goal, dtype=dtype)


def _scalar(x: torch.Tensor) -> float:
    return float(x.detach().reshape(()).item())


def _round(x: Any, nd: int = 6) -> Any:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().tolist()
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, list):
        return [_round(v, nd) for v in x]
    if isinstance(x, float):
        return round(x, nd) if math.isfinite(x) else None
    return x


class _Video:
    def __init__(self, plant: Plant, camera: str, every: int) -> None:
        from forte_torch.sim.render import FrameRenderer

        self.renderer = FrameRenderer(plant.model, width=480, height=360)
        self.plant, self.camera, self.every = plant, camera, every
        self.frames: list[np.ndarray] = []

    def grab(self, step: int) -> None:
        if step % self.every == 0:
            self.frames.append(self.renderer.render(self.plant.data, self.camera))


def run_episode(config: EpisodeConfig | Mapping[str, Any], *,
                planner: Planner | None = None) -> EpisodeSummary:
    """Run one closed-loop episode and return its summary (writes the run folder if
    ``config.out_dir`` is set).

    Args:
        config: an :class:`EpisodeConfig` or a mapping validated into one (unknown keys and
            out-of-range values raise pydantic's ``ValidationError`` naming the field,
            before anything runs).
        planner: an explicit planner instance instead of ``config.planner`` (tests, engines
            that share a loaded model). It must follow the :class:`Planner` protocol.
    """
    cfg = config if isinstance(config, EpisodeConfig) else EpisodeConfig.model_validate(config)
    threads = torch.get_num_threads()
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    try:
        with torch.no_grad():
            return _run(cfg, planner)
    finally:
        torch.set_num_threads(threads)


def _run(cfg: EpisodeConfig, planner_override: Planner | None) -> EpisodeSummary:
    t_start = time.perf_counter()
    dtype = torch.float64 if cfg.mppi.dtype == "float64" else torch.float32
    run_dir: Path | None = None
    if cfg.out_dir is not None:
        run_dir = Path(cfg.out_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / SUMMARY_FILE).unlink(missing_ok=True)
        write_json(run_dir / CONFIG_FILE, cfg.resolved())

    scene = make_scene(cfg.scene, **cfg.scene_params)
    facts = scene.facts
    planner = planner_override if planner_override is not None else build_planner(cfg.planner)
    osc = OSCConfig(kp=cfg.plant.kp)
    plant = Plant(scene, PlantConfig(
        timestep=cfg.plant.timestep, osc=osc, backend=cfg.plant.backend,
        force_noise_std=cfg.plant.force_noise_std, force_latency=cfg.plant.force_latency,
        pose_noise_std=cfg.plant.pose_noise_std, pose_latency=cfg.plant.pose_latency,
        seed=cfg.seed))
    dt = 1.0 / plant.config.control_hz
    alpha = cfg.control.alpha if cfg.control.alpha is not None else osc_settling_fraction(
        dt, kp=osc.kp, damping_ratio=osc.damping_ratio)
    band = evaluation_band(facts)
    press_axis = torch.tensor(facts.press_axis, dtype=torch.float64)
    k_true = facts.declared_stiffness
    timing: Counter[str] = Counter()

    est_cfg = EstimatorConfig(kind=cfg.estimator.kind, eta=cfg.estimator.eta,
                              floor=cfg.estimator.floor, step_clip=cfg.estimator.step_clip,
                              normalized=bool(cfg.estimator.normalized))
    update = update_function(est_cfg)
    mppi = EnergyAwareMPPI(MPPIConfig(
        num_samples=cfg.mppi.num_samples, horizon=cfg.mppi.horizon, dt=dt,
        temperature=cfg.mppi.temperature, noise_std=cfg.mppi.noise_std,
        max_offset=osc.max_offset, warm_start_fraction=cfg.mppi.warm_start_fraction,
        iterations=cfg.mppi.iterations, refine_steps=cfg.mppi.refine_steps, seed=cfg.seed))
    mon_cfg = MonitorConfig(in_band_min_force_N=cfg.in_band_min_force_N,
                            over_force_steps=cfg.monitor.over_force_steps,
                            revision_period=cfg.monitor.revision_period,
                            max_model_revisions=cfg.monitor.max_model_revisions,
                            max_failures=cfg.monitor.max_failures)
    validate: bool | str = cfg.validator_rules if cfg.use_validator else False
    log = StepLog(run_dir / STEPS_FILE if run_dir is not None else None)
    video = _Video(plant, cfg.video_camera, cfg.video_every) if cfg.video else None

    counts: Counter[str] = Counter()
    planner_calls = 0
    revisions_model = revisions_rule = 0

    # ---- first plan
    t0 = time.perf_counter()
    first = call_planner(planner, PlanContext(facts=facts, n_phases=cfg.planner.n_phases),
                         validate=validate, timeout_s=cfg.planner.timeout_s)
    timing["planner_s"] += time.perf_counter() - t0
    planner_calls += 1
    obs = plant.observe()
    sigma = prior_matrix(cfg.estimator.prior or ("MEDIUM",) * 3, dtype=torch.float64)
    if not first.ok:
        counts["planner_failure"] += 1
        log.write({"step": 0, "kind": "plan_error", "error": first.failure})
        log.close()
        return _finish(cfg, run_dir, status="plan_error", error=first.failure, steps=0,
                       facts=facts, band=band, k_true=k_true, sigma=sigma, press=press_axis,
                       stats=_Stats(), counts=counts, planner_calls=planner_calls,
                       revisions=(0, 0), records=log.records, timing=timing, t_start=t_start)
    assert first.plan is not None
    monitor = SemanticMonitor(first.plan, mon_cfg)
    if cfg.estimator.prior is None:
        sigma = prior_matrix(first.plan.stiffness_prior, dtype=torch.float64)
    topology = tuple(lvl.value for lvl in first.plan.stiffness_prior)

    obj_label = facts.objects[0] if facts.objects else None
    faces = _Faces(facts, obs.object_pos.get(obj_label) if obj_label else None,
                   _quat_to_rot(obs.object_quat[obj_label])
                   if obj_label and obj_label in obs.object_quat else None)

    stats = _Stats()
    recent: deque[dict[str, Any]] = deque(maxlen=5)
    kc: torch.Tensor | None = None
    lam_next: float | None = None
    status, error = "budget", None
    last_step = 0
    plan_repairs = [r.to_dict() for r in first.repairs]
    for t in range(cfg.steps + 1):
        last_step = t
        ts = time.perf_counter()
        # ---- sense
        phase_idx = monitor.state.phase_index
        phase = monitor.plan.phases[phase_idx]
        geo = faces.of(phase)
        x_ee = obs.ee_pos
        x_c = _contact_point(geo, x_ee, cfg.control.contact_set)
        delta = x_ee - x_c                                                  # (3,) [m]
        force = obs.force                                                   # (3,) [N] on env
        depth = float(geo.normal @ delta)
        f_n = float(geo.normal @ force)
        in_contact = depth > cfg.estimator.contact_depth_m and f_n > cfg.estimator.contact_force_N
        gate = in_contact
        if not gate and cfg.estimator.update_on_prediction and depth > cfg.estimator.contact_depth_m:
            gate = float(geo.normal @ (sigma @ delta)) > cfg.estimator.contact_force_N
        # ---- estimate (only in contact: measured, or predicted past the surface)
        est_updated = False
        if gate:
            te = time.perf_counter()
            res = update(sigma, force, delta, eta=est_cfg.eta)
            est_updated = bool(res.updated)
            sigma = res.stiffness
            timing["estimator_s"] += time.perf_counter() - te
        # ---- monitor
        metrics = Metrics(step=t, ee_to_contact_m=_proximity_distance(
            monitor.plan, phase_idx, x_ee, facts, geo), force_n=max(f_n, 0.0),
            in_contact=in_contact)
        mres = monitor.step(metrics)
        for e in mres.events:
            counts[e.value] += 1
        # ---- plan / revise + validate
        revision: dict[str, Any] | None = None
        if mres.revision.due and cfg.planner.revision_mode != "off":
            mode = mres.revision.mode
            if cfg.planner.revision_mode == "rule_only":
                mode = RevisionMode.RULE
            revision = {"reasons": list(mres.revision.reasons), "mode": mode.value if mode else None}
            if mode is RevisionMode.MODEL:
                eig = tuple(float(v) for v in torch.linalg.eigvalsh(sigma))
                ctx = PlanContext(facts=facts, current_plan=monitor.plan,
                                  phase_index=monitor.state.phase_index,
                                  events=tuple(mres.revision.reasons),
                                  recent_metrics=tuple(recent), eigenvalues=eig,
                                  n_phases=cfg.planner.n_phases)
                tp = time.perf_counter()
                call = call_planner(planner, ctx, validate=validate,
                                    timeout_s=cfg.planner.timeout_s)
                timing["planner_s"] += time.perf_counter() - tp
                planner_calls += 1
                if call.ok:
                    assert call.plan is not None
                    monitor.accept_revision(call.plan, call.repairs)
                    revisions_model += 1
                    new_top = tuple(lvl.value for lvl in call.plan.stiffness_prior)
                    if not cfg.keep_matrix:
                        sigma = prior_matrix(new_top, dtype=torch.float64)
                    topology = new_top
                    revision.update(outcome="accepted", repairs=[r.to_dict() for r in call.repairs],
                                    resume_phase=monitor.phase.name)
                else:
                    monitor.record_failure(call.failure or "failed")
                    counts["planner_failure"] += 1
                    revision.update(outcome="failed", failure=call.failure)
            elif mode is RevisionMode.RULE:
                repairs = monitor.apply_rule_edit(mres, metrics.force_n)
                if repairs:
                    revisions_rule += 1
                    if validate:
                        monitor.plan = validate_plan(monitor.plan, facts, cfg.validator_rules).plan
                revision.update(outcome="rule_edit" if repairs else "no_change",
                                repairs=[r.to_dict() for r in repairs])
        phase_idx = monitor.state.phase_index
        phase = monitor.plan.phases[phase_idx]
        geo = faces.of(phase)
        x_c = _contact_point(geo, x_ee, cfg.control.contact_set)
        # ---- evaluate (paper's in-band definition, task band)
        ev_band = band if band is not None else tuple(sorted((phase.f_min, phase.f_max)))
        in_band = bool(phase_idx > 0 and in_contact and ev_band[0] <= f_n <= ev_band[1]
                       and f_n >= cfg.in_band_min_force_N)
        stats.observe(t, f_n, in_contact, phase_idx, in_band, cfg.success_consecutive)
        if stats.success_step == t:
            stats.sigma_at_success = float(geo.normal @ sigma @ geo.normal)
        # ---- ground truth (logged only)
        gt = plant.ground_truth()
        f_true = {k: v.tolist() for k, v in gt.contact_forces.items()}
        f_true_n = max((float(np.dot(geo.normal.numpy(), np.asarray(v)))
                        for k, v in gt.contact_forces.items() if k.startswith("hand->")),
                       default=0.0)
        stats.max_force_true = max(stats.max_force_true, f_true_n)
        done = (stats.success_step is not None and cfg.stop_on_success) or t == cfg.steps
        # ---- MPPI with Sigma_hat
        action = torch.zeros(3, dtype=torch.float64)
        mppi_log: dict[str, Any] = {}
        if not done:
            tm = time.perf_counter()
            if kc is None or t % cfg.control.kc_every == 0:
                kc = task_stiffness(plant.ee_jacobian(), plant.mass_matrix(), osc.kp)
            state = ContactState.create(x_ee=x_ee, x_contact=x_c, sigma_hat=sigma,
                                        k_c=kc, alpha=alpha, dtype=dtype)
            params = _cost_params(phase, geo, cfg.control.band_margin, dtype)
            prior = torch.tensor([float(v) for v in phase.action_prior], dtype=dtype)
            if cfg.mppi.temperature_mode == "adaptive" and lam_next is not None:
                mppi.config = dataclasses.replace(mppi.config, temperature=lam_next)
            result = mppi.step(state, params, prior)
            lam_used = mppi.config.temperature
            if cfg.mppi.temperature_mode == "adaptive":
                lam_next = _adaptive_temperature(result.costs[0], cfg)
            action = result.action[0].to(torch.float64)
            w = result.weights[0]
            mppi_log = {
                "cost_terms": {name: _scalar((w * term[0]).sum())
                               for name, term in result.cost_terms._asdict().items()},
                "expected_cost": _scalar(result.expected_cost[0]),
                "ess": _scalar(result.ess[0]), "valid": bool(result.valid[0]),
                "temperature": lam_used,
            }
            timing["mppi_s"] += time.perf_counter() - tm
        eig = torch.linalg.eigvalsh(sigma)
        record = {
            "step": t, "time": obs.time, "phase": phase.name, "phase_index": phase_idx,
            "advanced": mres.advanced, "events": [e.value for e in mres.events],
            "revision": revision, "repairs": plan_repairs if t == 0 else [],
            "in_contact": in_contact, "depth": depth, "f_n": f_n, "in_band": in_band,
            "in_phase_band": bool(mres.in_band), "consecutive": stats.consecutive,
            "force": obs.force, "delta": delta, "est_updated": est_updated,
            "sigma_hat": sigma, "sigma_eig": eig, "sigma_press": float(geo.normal @ sigma @ geo.normal),
            "x_contact": x_c, "topology": list(topology), "band_phase": [phase.f_min, phase.f_max],
            "action": action, "ee_pos": x_ee, "ee_rot": obs.ee_rot,
            "gt": {"ee_pos": gt.ee_pos, "contact_forces": f_true, "joint_qpos": gt.joint_qpos,
                   "f_n": f_true_n},
            **mppi_log,
        }
        log.write(_round_record(record))
        recent.append({"step": t, "phase": phase.name, "force_n": round(max(f_n, 0.0), 4),
                       "in_contact": in_contact, "depth_m": round(depth, 5)})
        timing["loop_s"] += time.perf_counter() - ts
        if done:
            status = "success" if stats.success_step is not None else "budget"
            break
        # ---- OSC + plant
        tp = time.perf_counter()
        try:
            obs = plant.control_step(action)
        except PlantError as exc:
            status, error = "plant_error", f"PlantError: {exc}"
            counts["plant_error"] += 1
            timing["plant_s"] += time.perf_counter() - tp
            last_step = t + 1
            break
        timing["plant_s"] += time.perf_counter() - tp
        if video is not None:
            video.grab(t)
    if status in ("budget", "success"):
        last_step = last_step if status == "budget" or not cfg.stop_on_success else (
            stats.success_step if stats.success_step is not None else last_step)
    log.close()
    if video is not None and run_dir is not None and video.frames:
        from forte_torch.sim.render import write_mp4

        write_mp4(run_dir / VIDEO_FILE, video.frames, fps=plant.config.control_hz / cfg.video_every)
    return _finish(cfg, run_dir, status=status, error=error, steps=last_step, facts=facts,
                   band=band, k_true=k_true, sigma=sigma, press=press_axis, stats=stats,
                   counts=counts, planner_calls=planner_calls,
                   revisions=(revisions_model, revisions_rule), records=log.records,
                   timing=timing, t_start=t_start)


def _adaptive_temperature(costs: torch.Tensor, cfg: EpisodeConfig) -> float:
    """lambda at which ``costs`` (N,) give an effective sample size of target_ess * N.

    ESS(lambda) = 1 / sum softmax(-S/lambda)^2 rises monotonically from 1 (lambda -> 0) to
    the number of finite costs (lambda -> inf); bisection on log lambda over [1e-6, 1e6]
    times the cost spread. Floored at ``cfg.mppi.temperature``.
    """
    finite = costs[torch.isfinite(costs)].double()
    target = cfg.mppi.target_ess * costs.numel()
    if finite.numel() < 2 or target <= 1.0:
        return cfg.mppi.temperature
    s = finite - finite.min()
    spread = float(s.max())
    if spread <= 0:
        return cfg.mppi.temperature
    lo, hi = math.log(spread * 1e-6), math.log(spread * 1e6)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        w = torch.softmax(-s / math.exp(mid), dim=0)
        if float(1.0 / (w * w).sum()) < target:
            lo = mid
        else:
            hi = mid
    return max(cfg.mppi.temperature, math.exp(0.5 * (lo + hi)))


def _round_record(rec: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in rec.items():
        if isinstance(v, dict):
            out[k] = _round_record(v)
        else:
            out[k] = _round(v)
    return out


@dataclass
class _Stats:
    consecutive: int = 0
    best_streak: int = 0
    in_band_steps: int = 0
    max_force: float = 0.0
    max_force_true: float = 0.0
    first_contact: int | None = None
    press_step: int | None = None
    success_step: int | None = None
    sigma_at_success: float | None = None

    def observe(self, t: int, f_n: float, in_contact: bool, phase_idx: int, in_band: bool,
                need: int) -> None:
        self.max_force = max(self.max_force, f_n)
        if in_contact and self.first_contact is None:
            self.first_contact = t
        if phase_idx > 0 and self.press_step is None:
            self.press_step = t
        if self.success_step is not None:
            return
        self.consecutive = self.consecutive + 1 if in_band else 0
        self.in_band_steps += int(in_band)
        self.best_streak = max(self.best_streak, self.consecutive)
        if self.consecutive >= need:
            self.success_step = t


def _rel(value: float | None, k: float | None) -> float | None:
    if value is None or k is None:
        return None
    return (value - k) / k


def _finish(cfg: EpisodeConfig, run_dir: Path | None, *, status: str, error: str | None,
            steps: int, facts: SceneFacts, band, k_true, sigma: torch.Tensor,
            press: torch.Tensor, stats: _Stats, counts: Counter, planner_calls: int,
            revisions: tuple[int, int], records, timing: Counter, t_start: float,
            ) -> EpisodeSummary:
    n = press
    sig_press = float(n @ sigma @ n)
    wall = time.perf_counter() - t_start
    tdict = {k: round(v, 4) for k, v in timing.items()}
    tdict["wall_s"] = round(wall, 4)
    tdict["steps_per_s"] = round(steps / wall, 2) if wall > 0 else 0.0
    est_updates = sum(1 for r in records if r.get("est_updated"))
    summary = EpisodeSummary(
        name=cfg.run_name, scene=cfg.scene, scene_params=dict(cfg.scene_params), seed=cfg.seed,
        planner=cfg.planner.name, estimator=cfg.estimator.kind
        + ("+normalized" if cfg.estimator.normalized else ""),
        keep_matrix=cfg.keep_matrix, use_validator=cfg.use_validator, status=status,
        success=stats.success_step is not None, steps=steps, success_step=stats.success_step,
        steps_in_band=stats.in_band_steps,
        in_band_ratio=round(stats.in_band_steps / steps, 6) if steps else 0.0,
        max_consecutive_in_band=stats.best_streak, max_force_n=round(stats.max_force, 6),
        max_force_n_true=round(stats.max_force_true, 6),
        first_contact_step=stats.first_contact, press_step=stats.press_step,
        band=band, target_force=facts.target_force, k_true=k_true,
        revisions_model=revisions[0], revisions_rule=revisions[1], planner_calls=planner_calls,
        planner_failures=counts.get("planner_failure", 0), events=dict(sorted(counts.items())),
        sigma_hat=_round(sigma.tolist()), sigma_eig=_round(torch.linalg.eigvalsh(sigma).tolist()),
        sigma_press=round(sig_press, 6), sigma_press_rel_error=_round(_rel(sig_press, k_true)),
        sigma_press_at_success=_round(stats.sigma_at_success),
        sigma_press_rel_error_at_success=_round(_rel(stats.sigma_at_success, k_true)),
        estimator_updates=est_updates, error=error,
        run_dir=str(run_dir) if run_dir is not None else None, timing=tdict,
    )
    if run_dir is not None:
        if cfg.plots and records:
            steps_only = [r for r in records if "sigma_press" in r]
            if steps_only:
                plot_episode(run_dir / PLOT_FILE, steps_only, k_true=k_true, band=band,
                             title=f"{summary.name}: {status}")
        write_json(run_dir / SUMMARY_FILE, summary.to_dict())
    return summary
