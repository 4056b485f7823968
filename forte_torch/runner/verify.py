"""Plan verification: the model proposes K plans, the toolkit checks them before the robot moves.

Each candidate is validated, then scored by a *surrogate episode*: the whole phase plan run
closed loop on the torch contact model (:mod:`forte_torch.control.rollout`), with the same
semantic monitor switching phases on the triggers, the same eq. (3) cost parameters
(:func:`~forte_torch.tasks.geometry.phase_cost_params`) and the same Energy-Aware MPPI as the
real loop, batched over the K candidates (one MPPI call per step for all of them). The
environment of the surrogate is the candidate's own prior Sigma_hat (its stiffness prior
through the estimator's prior levels): no simulator steps, and the declared stiffness is
never read. The robot's state at the start (end-effector position, the OSC's task-space
stiffness K_c from J and M, the contact geometry from the sensed object pose) comes from
:func:`surrogate_start`, i.e. from what a real robot reports before it moves.

What the score can and cannot see: it checks that a plan's own numbers (tracking weights,
triggers, action prior, standoffs, band) drive the modelled hand into its band and hold it
there, under the plan's belief about the stiffness; it cannot check that belief, since no
k is available. Ranking (best first): success in the surrogate (``success_consecutive``
in-band steps), then the earlier success step, then more in-band steps, then fewer
over-force steps, then the earlier first contact. Ties keep the sampling order.

The module belongs to the closed loop's layer, not to planning: it builds the plant, the
family's geometry and the MPPI, which :mod:`forte_torch.planning` may not import.

    start = surrogate_start(episode_config)
    scores = score_plans([plan_a, plan_b], start)
    best = min(range(len(scores)), key=lambda i: scores[i].rank_key)
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from forte_torch.exceptions import ConfigError
from forte_torch.planning.monitor import Metrics, MonitorConfig, SemanticMonitor
from forte_torch.planning.schema import Phase, PhasePlan

__all__ = ["PlanScore", "SurrogateStart", "VerifyConfig", "push_body", "score_plans", "select_plan",
           "surrogate_start"]


@dataclass(frozen=True, kw_only=True)
class VerifyConfig:
    """Settings of the surrogate episode.

    Attributes:
        steps: control steps per surrogate episode (the real budget: 200).
        num_samples, horizon: the MPPI's N and H in the surrogate (smaller than the loop's:
            the surrogate ranks plans, it does not control a robot).
        success_consecutive: in-band steps in a row that count as success (20).
        in_band_min_force_N: least force of an in-band step [N] (the monitor's 0.25).
        band_margin: the cost aims this fraction of the band width inside each edge (0.25,
            the loop's default).
        seed: the MPPI noise seed (every candidate sees the same noise stream).
    """

    steps: int = 200
    num_samples: int = 64
    horizon: int = 12
    success_consecutive: int = 20
    in_band_min_force_N: float = 0.25
    band_margin: float = 0.25
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "num_samples", "horizon", "success_consecutive"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ConfigError(f"VerifyConfig.{name} must be an int >= 1, got {v!r}")
        if not 0 <= self.band_margin < 0.5:
            raise ConfigError(f"VerifyConfig.band_margin must lie in [0, 0.5), got {self.band_margin!r}")


@dataclass(frozen=True)
class SurrogateStart:
    """The robot's state before it moves, as the surrogate needs it.

    Attributes:
        x_ee: (3,) end-effector position [m], world.
        k_c: (3, 3) the OSC's task-space stiffness Lambda Kp at the start pose [N/m].
        alpha: settling fraction per control step (:func:`osc_settling_fraction`).
        geometry: the family's contact geometry (faces, goals, contact points).
        dt: control period [s].
        levels: the estimator's prior levels (stiffness prior -> Sigma_hat).
        push: the family plans pushes on a contact set (``TaskFamily.push_prior``): while
            the hand is on a set face (in contact, or a set not in ``press`` mode) the MPPI
            samples pushes ``v`` with offsets ``u = k_n K_c^-1 v``, as the loop does.
        site_contact: the EE site is what meets the face (the family judges the face by it),
            so the tangent hold may act on a point target's push, as in the loop.
        hand_support: the family's faces are met by the hand's leading point
            (``TaskFamily.uses_hand_support``); with ``site_contact``, where a point target
            plans pushes in contact.
    """

    x_ee: torch.Tensor
    k_c: torch.Tensor
    alpha: float
    geometry: Any
    dt: float
    levels: Any = None
    push: bool = False
    site_contact: bool = False
    hand_support: bool = False


def surrogate_start(config: Any) -> SurrogateStart:
    """The start state of an episode configuration (an :class:`EpisodeConfig` or a mapping):
    builds the scene and the robot at its start pose and reads what the robot reports (EE
    position, J and M for K_c, the sensed object pose); the plant is not stepped."""
    from forte_torch.control.osc import task_stiffness
    from forte_torch.control.rollout import osc_settling_fraction
    from forte_torch.runner.config import EpisodeConfig
    from forte_torch.sim.plant import Plant
    from forte_torch.sim.scenes import make_scene
    from forte_torch.tasks import episode_facts, family_of_scene

    cfg = EpisodeConfig.model_validate(config)
    scene = make_scene(cfg.scene, **cfg.scene_params)
    family = family_of_scene(cfg.scene)
    plant = Plant(scene, dataclasses.replace(cfg.plant, seed=cfg.seed))
    try:
        facts = episode_facts(cfg)
        obs = plant.observe()
        tool = (plant.hand_support(facts.press_axis)
                if family.uses_hand_support or family.plans_contact_set(facts) else 0.0)
        geometry = family.contact_geometry(facts, obs, contact_set=cfg.control.contact_set,
                                           tool_offset=tool)
        k_c = task_stiffness(plant.ee_jacobian(), plant.mass_matrix(), plant.config.osc.kp)
        dt = 1.0 / plant.config.control_hz
        alpha = cfg.control.alpha if cfg.control.alpha is not None else osc_settling_fraction(
            dt, kp=plant.config.osc.kp, damping_ratio=plant.config.osc.damping_ratio)
        x_ee = torch.as_tensor(obs.ee_pos, dtype=torch.float64).clone()
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
    return SurrogateStart(x_ee=x_ee, k_c=torch.as_tensor(k_c, dtype=torch.float64), alpha=float(alpha),
                          geometry=geometry, dt=dt, levels=cfg.estimator.levels,
                          push=bool(family.push_prior), site_contact=family.face_radius(facts) is not None,
                          hand_support=bool(family.uses_hand_support))


@dataclass(frozen=True)
class PlanScore:
    """One candidate's surrogate episode.

    Attributes:
        success: ``success_consecutive`` in-band steps in a row were reached.
        success_step: the step of success (None: never).
        steps_in_band: in-band steps (in a phase after the first, in contact, F in band).
        over_force_steps: steps with the predicted force above the active band.
        first_contact_step: the first step in contact (None: never).
        max_force_n: the largest predicted normal force [N].
        final_phase: the phase index at the end.
    """

    success: bool
    success_step: int | None
    steps_in_band: int
    over_force_steps: int
    first_contact_step: int | None
    max_force_n: float
    final_phase: int

    @property
    def rank_key(self) -> tuple:
        """Sort key, best first (see the module docstring)."""
        big = 10**9
        return (not self.success, self.success_step if self.success_step is not None else big,
                -self.steps_in_band, self.over_force_steps,
                self.first_contact_step if self.first_contact_step is not None else big)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def score_plans(plans: Sequence[PhasePlan], start: SurrogateStart,
                config: VerifyConfig | None = None) -> list[PlanScore]:
    """Run one surrogate episode per plan, batched; their scores, in order.

    This is the closed loop (:func:`~forte_torch.runner.loop.run_loop`) over the surrogate
    plant (:class:`~forte_torch.control.plants.ContactSurrogatePlant`): each candidate is a
    row of the loop's :class:`~forte_torch.control.ForceController` (its MPPI, push map and
    warm start), with the safety layer off, K_c held at the start pose's and no estimator
    updates; each row draws its noise from its own generator (seeded ``config.seed``), so a
    candidate's score does not depend on which others it is batched with."""
    from forte_torch.control.plants import ContactSurrogatePlant
    from forte_torch.estimation.priors import prior_matrix
    from forte_torch.runner.loop import run_loop

    cfg = config or VerifyConfig()
    if not plans:
        return []
    b = len(plans)
    dt_ = torch.float64
    sigma = torch.stack([prior_matrix([lvl.value for lvl in p.stiffness_prior], start.levels,
                                      dtype=dt_) for p in plans])                      # (B, 3, 3)
    # the surrogate plant: the contact model under each candidate's own prior Sigma_hat
    plant = ContactSurrogatePlant(start.x_ee.to(dt_).reshape(1, 3).repeat(b, 1), sigma,
                                  start.k_c.to(dt_).expand(b, 3, 3).clone(),
                                  torch.full((b,), start.alpha, dtype=dt_), start.dt)
    return run_loop([_Candidate(i, p, sigma[i], start, cfg, plant) for i, p in enumerate(plans)], plant)


class _Candidate:
    """One plan's surrogate episode, as the loop steps it: read the force on the face its
    phase names (after pushing the body), let the monitor switch phases (its revisions are
    not made), tally the step, and ask for an action; no estimator updates (the plant's
    environment is the plan's own prior)."""

    def __init__(self, row: int, plan: PhasePlan, sigma0: torch.Tensor, start: SurrogateStart,
                 cfg: VerifyConfig, plant: Any) -> None:
        from collections import Counter

        self.row, self.plan, self.sigma0, self.surrogate, self.cfg, self.plant = row, plan, sigma0, start, cfg, plant
        self.monitor = SemanticMonitor(plan, MonitorConfig())
        self.geometry = copy.deepcopy(start.geometry)  # its own copy of the object
        self.stats: dict[str, Any] = dict(success_step=None, in_band=0, over=0, first_contact=None, max_f=0.0)
        self.streak = 0  # in-band steps in a row
        self.timing: Counter[str] = Counter()
        self.action = torch.zeros(3, dtype=torch.float64)
        self.controller: Any = None
        self.obs = plant.observation(row)

    def start(self) -> None:
        return None

    @functools.cached_property
    def control(self) -> Any:
        """The candidate's :class:`ControllerConfig`: the loop's defaults, no safety layer."""
        from forte_torch.control.config import ControllerConfig

        return ControllerConfig(alpha=self.surrogate.alpha, safety=False)

    def controller_spec(self) -> Any:
        from forte_torch.control.config import MPPIConfig, OSCConfig
        from forte_torch.estimation.config import EstimatorConfig
        from forte_torch.runner.episode import ControllerSpec

        st, cfg = self.surrogate, self.cfg
        return ControllerSpec(
            estimator=EstimatorConfig(), osc=OSCConfig(), sigma0=self.sigma0, seed=cfg.seed, k_c=st.k_c.to(torch.float64),
            mppi=MPPIConfig(num_samples=cfg.num_samples, horizon=cfg.horizon, dt=st.dt, seed=cfg.seed, dtype="float64"),
            control=self.control)

    def robot(self) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError("the surrogate has no arm model: its K_c is held")

    def estimate(self, request: Any) -> bool:
        return False

    def stages(self, t: int) -> Any:
        from forte_torch.control.controller import ContactReading
        from forte_torch.runner.episode import ActRequest, plans_in_pushes
        from forte_torch.tasks.geometry import phase_cost_params

        dt_, i, mon, geometry = torch.float64, self.row, self.monitor, self.geometry
        x = self.obs.ee_pos
        face = push_body(geometry, mon.phase, x)
        point = geometry.contact_point(face, x)
        self.plant.set_contact_row(i, point.to(dt_).reshape(3), face.normal.to(dt_).reshape(3))
        f = self.plant.normal_force(i)
        phase, face, x_c, in_contact = self._observe(x, face, point, f, t)
        x_c = x_c.to(dt_).reshape(3)
        self.plant.set_contact_row(i, x_c, face.normal.to(dt_).reshape(3))  # the face after the switch
        depth = float((x - x_c) @ face.normal.to(dt_).reshape(3))
        reading = ContactReading(depth=depth, f_n=f, in_contact=in_contact, gate=False)
        band = (phase.f_min, phase.f_max)
        if t == self.cfg.steps - 1:  # the last step is scored; its action would not be
            yield ActRequest(reading, band, x, x_c)
            return True
        params = phase_cost_params(phase, face, self.cfg.band_margin, dt_)
        prior = torch.tensor([float(v) for v in phase.action_prior], dtype=dt_)
        push = plans_in_pushes(self.surrogate.push, face, in_contact, self.control,
                               self.surrogate.site_contact or self.surrogate.hand_support)
        self.action, _, _ = yield ActRequest(reading, band, x, x_c, params, prior, push, self.surrogate.site_contact)
        return False

    def _observe(self, x: torch.Tensor, face: Any, x_c: torch.Tensor, f: float,
                 t: int) -> tuple[Any, Any, Any, bool]:
        """The step before the MPPI: with the force ``f`` [N] the plant row reads at ``x`` on
        ``face`` (contact point ``x_c``), the monitor's phase switch and the step's tally.
        Returns ``(phase, face, contact point, in contact)`` after the switch."""
        mon, geometry, st, cfg = self.monitor, self.geometry, self.stats, self.cfg
        n = face.normal.to(torch.float64).reshape(3)
        in_contact = float((x - x_c) @ n) > 0
        # the monitor reads what the loop's family metrics give it: the distance to the
        # next proximity target (the contact set's rectangle), the force and contact
        res = mon.step(Metrics(
            step=t, ee_to_contact_m=geometry.proximity_distance(mon.plan, mon.state.phase_index, x, face),
            force_n=f, in_contact=in_contact))
        phase = mon.phase
        face = geometry.of(phase)
        x_c = geometry.contact_point(face, x)
        lo, hi = sorted((phase.f_min, phase.f_max))
        if in_contact and st["first_contact"] is None:
            st["first_contact"] = t
        st["max_f"] = max(st["max_f"], f)
        in_band = res.phase_index > 0 and in_contact and lo <= f <= hi and f >= cfg.in_band_min_force_N
        if f > hi and res.phase_index > 0:
            st["over"] += 1
        if in_band:
            st["in_band"] += 1
            self.streak += 1
            if self.streak >= cfg.success_consecutive and st["success_step"] is None:
                st["success_step"] = t
        else:
            self.streak = 0
        return phase, face, x_c, in_contact

    def moves(self, t: int, done: bool) -> bool:
        return not done

    def land(self, t: int, result: Any) -> bool:
        if isinstance(result, Exception):
            raise result
        self.obs = result
        return False

    def finish(self) -> PlanScore:
        st = self.stats
        return PlanScore(success=st["success_step"] is not None, success_step=st["success_step"],
                         steps_in_band=st["in_band"], over_force_steps=st["over"],
                         first_contact_step=st["first_contact"], max_force_n=round(st["max_f"], 6),
                         final_phase=self.monitor.state.phase_index)


def push_body(geometry: Any, phase: Phase, x_ee: torch.Tensor) -> Any:
    """The surrogate's model of a pushed body: the face ``phase`` names, after moving the
    object (for a contact set pressed in ``press`` mode) ahead of the hand.

    A body whose pressed face is not yet at its declared reaction surface (a box short of
    the wall) slides along the face normal with the hand, without resistance, until that
    face reaches the reaction surface; from there on the hand presses through it into the
    reaction surface (the force the prior Sigma_hat predicts). Friction while sliding, tilt
    and lift are not modelled. Other faces are returned as they are."""
    face = geometry.of(phase)
    if not (face.is_set and face.surface is not None and face.mode == "press"
            and geometry.now_pos is not None):
        return face
    n = face.normal.to(torch.float64)
    room = float((face.point - face.surface) @ n)       # how far the body can still slide [m]
    ahead = float((x_ee.to(torch.float64) - face.surface) @ n)  # hand past the face [m]
    shift = min(ahead, room)
    if shift <= 0:
        return face
    geometry.update(geometry.now_pos + shift * n, geometry.now_rot)
    return geometry.of(phase)


def select_plan(plans: Sequence[PhasePlan | None], start: SurrogateStart,
                config: VerifyConfig | None = None) -> tuple[int | None, list[PlanScore | None]]:
    """The index of the best candidate (None: none valid) and every candidate's score
    (None for a candidate the validator rejected)."""
    valid = [i for i, p in enumerate(plans) if p is not None]
    scored = score_plans([plans[i] for i in valid], start, config)  # type: ignore[misc]
    scores: list[PlanScore | None] = [None] * len(plans)
    for i, s in zip(valid, scored, strict=True):
        scores[i] = s
    if not valid:
        return None, scores
    best = min(valid, key=lambda i: scores[i].rank_key)  # type: ignore[union-attr]
    return best, scores
