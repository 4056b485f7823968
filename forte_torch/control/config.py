"""Configurations of the control stack: the OSC, the MPPI and the force controller.

These are the one source of every control default: the standalone components and the
closed loop (:class:`forte_torch.runner.EpisodeConfig` nests these very classes) run the
same numbers. The module imports neither torch nor MuJoCo, so a configuration is checked in
milliseconds, before anything heavy loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from forte_torch.exceptions import ConfigError
from forte_torch.types import OptionEnum

__all__ = [
    "PANDA_TORQUE_LIMITS",
    "ControllerConfig",
    "MPPIConfig",
    "OSCConfig",
    "RolloutKind",
    "TemperatureMode",
]

#: Reject unknown keys when pydantic validates these dataclasses inside an episode config.
_STRICT: dict[str, Any] = {"extra": "forbid"}

#: Franka's documented joint torque limits [N m].
PANDA_TORQUE_LIMITS: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: The paper's rotational OSC gain [1/s^2].
PAPER_KP_ROT = 150.0


def _finite(name: str, v: Any, lo: float, hi: float, *, lo_open: bool = True, owner: str = "") -> None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ConfigError(f"{owner}{name} must lie in {left}{lo:g}, {hi:g}], got {v!r}")


def _values(name: str, v: Any, *, owner: str) -> list[float]:
    vals = list(v) if isinstance(v, list | tuple) else [v]
    if len(vals) not in (1, 3) or not all(isinstance(x, int | float) and math.isfinite(x) for x in vals):
        raise ConfigError(f"{owner}{name} must be one or three finite numbers, got {v!r}")
    return [float(x) for x in vals]


@dataclass(frozen=True, kw_only=True)
class OSCConfig:
    """Gains and limits of the OSC.

    Attributes:
        kp: translational stiffness gain [1/s^2] (paper: 150).
        damping_ratio: zeta of the translational axes (paper: 1).
        kp_rot: rotational stiffness gain [1/s^2] (paper: 150); None (the default): the
            scene's (:attr:`forte_torch.sim.scenes.Scene.kp_rot`: 150 but on the box scenes,
            whose hand must hold its pitch under a push up the wall), and 150 outside a scene.
        damping_ratio_rot: zeta of the rotational axes.
        null_kp: posture gain of the null-space term [1/s^2].
        null_damping_ratio: zeta of the posture term.
        max_offset: per-axis clip of the action (target offset) [m] (paper: 0.05).
        max_rot_error: clip of the orientation error norm [rad] (paper: 0.5).
        force_limit: optional per-axis clip of the translational task force [N]; None = off.
        torque_limits: per-joint torque limits [N m].
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = _STRICT

    kp: float = 150.0
    damping_ratio: float = 1.0
    kp_rot: float | None = None
    damping_ratio_rot: float = 1.0
    null_kp: float = 10.0
    null_damping_ratio: float = 1.0
    max_offset: float = 0.05
    max_rot_error: float = 0.5
    force_limit: float | None = None
    torque_limits: tuple[float, ...] = PANDA_TORQUE_LIMITS

    def __post_init__(self) -> None:
        for name in ("kp", "kp_rot", "max_offset", "max_rot_error"):
            v = getattr(self, name)
            if name == "kp_rot" and v is None:
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"OSCConfig.{name} must be a finite number > 0, got {v!r}")
        for name in ("damping_ratio", "damping_ratio_rot", "null_kp", "null_damping_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"OSCConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.force_limit is not None and not self.force_limit > 0:
            raise ConfigError(f"OSCConfig.force_limit must be > 0 N or None, got {self.force_limit!r}")
        if len(self.torque_limits) != 7 or not all(t > 0 for t in self.torque_limits):
            raise ConfigError(f"OSCConfig.torque_limits must be 7 positive values [N m], got {self.torque_limits!r}")

    @property
    def kd(self) -> float:
        """Translational damping gain 2 zeta sqrt(kp) [1/s]."""
        return 2.0 * self.damping_ratio * math.sqrt(self.kp)

    @property
    def rot_gain(self) -> float:
        """The rotational gain in force [1/s^2]: ``kp_rot``, or the paper's 150 where it is None."""
        return PAPER_KP_ROT if self.kp_rot is None else float(self.kp_rot)

    @property
    def kd_rot(self) -> float:
        return 2.0 * self.damping_ratio_rot * math.sqrt(self.rot_gain)

    @property
    def null_kd(self) -> float:
        return 2.0 * self.null_damping_ratio * math.sqrt(self.null_kp)

    @property
    def nominal_force_budget(self) -> float:
        """kp * max_offset [N] (7.5 with the paper's gains): the paper's per-axis figure."""
        return self.kp * self.max_offset


class RolloutKind(OptionEnum):
    """The rollout model the MPPI plans through (:mod:`forte_torch.control.models`)."""

    CONTACT = "contact"
    MUJOCO = "mujoco"
    MUJOCO_BODY = "mujoco_body"

    @classmethod
    def option_name(cls) -> str:
        return "rollout"


class TemperatureMode(OptionEnum):
    """How the MPPI picks its temperature lambda each step."""

    FIXED = "fixed"
    ADAPTIVE = "adaptive"

    @classmethod
    def option_name(cls) -> str:
        return "temperature_mode"


@dataclass(frozen=True, kw_only=True)
class MPPIConfig:
    """Settings of :class:`~forte_torch.control.EnergyAwareMPPI` (resolved once at construction).

    Attributes:
        num_samples: N in [2, 65536].
        horizon: H in [1, 200] control steps.
        dt: control period [s] (20 Hz -> 0.05). In an episode it is the plant's control
            period, so an episode config may not set it.
        temperature: lambda > 0 of the weights exp(-(S - min S) / lambda) [cost units]; with
            ``temperature_mode="adaptive"`` the floor of the adaptive value.
        temperature_mode: ``adaptive`` (default): each step uses the lambda at which the
            previous step's sample costs would have had an effective sample size of
            ``target_ess * N`` (bisection on log lambda, floored at ``temperature``).
            eq. (3) costs range from ~0.1 (free-space tracking) to ~1e3 (a force error of a
            few N under rho = gamma = 50), so a fixed lambda collapses the weights onto one
            sample (ESS = 1) in contact. ``fixed`` uses ``temperature`` at every step.
        target_ess: the adaptive mode's effective sample size, as a fraction of N, in (0, 1).
        noise_std: per-axis std [m] of the action noise (scalar or 3 values, each <= 0.05);
            ignored when ``noise_covariance`` is given.
        noise_covariance: optional (3, 3) symmetric PSD covariance Sigma_u [m^2].
        max_offset: action bound [m] per axis (scalar or 3 values): u in [-max, max]. In an
            episode it is the OSC's ``max_offset``.
        warm_start_fraction: share of samples centred on the shifted previous plan, [0, 1].
        include_nominal: make the first sample of each group its noise-free mean.
        iterations: sampling updates per control step, in [1, 20].
        refine_steps: autograd steps on the plan after sampling, in [0, 50] (0 = off).
        refine_step_size: length [m] of each normalised refine step (largest component).
        dtype: ``float64`` or ``float32``: the dtype the episode runs the MPPI in.
        seed: seed of the controller's own torch.Generator. In an episode, the episode's
            ``seed``.
        compile: wrap the rollout + cost in torch.compile (opt-in).
        rollout: ``contact`` (default): the task-space contact model in torch;
            ``mujoco``: simulator rollouts of a reduced scene through ``mujoco.rollout``
            (:class:`~forte_torch.control.models.MujocoRollout`, with Sigma_hat and K_c);
            ``mujoco_body``: the same with the manipulated body as a free box against its
            wall and floor where a phase has a motion goal
            (:class:`~forte_torch.control.models.MujocoBodyRollout`).
        sim_timestep: physics step [s] of the ``mujoco`` rollouts (<= dt).
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = _STRICT

    num_samples: int = 128
    horizon: int = 24
    dt: float = 0.05
    temperature: float = 0.05
    temperature_mode: TemperatureMode | str = TemperatureMode.ADAPTIVE
    target_ess: float = 0.1
    noise_std: float | tuple[float, float, float] = 0.01
    noise_covariance: tuple[tuple[float, float, float], ...] | None = None
    max_offset: float | tuple[float, float, float] = 0.05
    warm_start_fraction: float = 0.5
    include_nominal: bool = True
    iterations: int = 1
    refine_steps: int = 0
    refine_step_size: float = 2e-3
    dtype: str = "float64"
    seed: int = 0
    compile: bool = False
    rollout: RolloutKind | str = RolloutKind.CONTACT
    sim_timestep: float = 0.01

    def __post_init__(self) -> None:
        own = "mppi."
        if not isinstance(self.num_samples, int) or not 2 <= self.num_samples <= 65536:
            raise ConfigError(f"{own}num_samples must be an int in [2, 65536] (MPPI weights need several samples), got {self.num_samples!r}")
        if not isinstance(self.horizon, int) or not 1 <= self.horizon <= 200:
            raise ConfigError(f"{own}horizon must be an int in [1, 200], got {self.horizon!r}")
        _finite("dt", self.dt, 0.0, 1.0, owner=own)
        _finite("temperature", self.temperature, 0.0, 1e4, owner=own)
        try:
            object.__setattr__(self, "temperature_mode", TemperatureMode.parse(self.temperature_mode))
        except ConfigError as exc:
            raise ConfigError(f"{own}temperature_mode: {exc}") from None
        if not (isinstance(self.target_ess, int | float) and 0.0 < self.target_ess < 1.0):
            raise ConfigError(f"{own}target_ess must lie in (0, 1) (a fraction of num_samples), got {self.target_ess!r}")
        _finite("warm_start_fraction", self.warm_start_fraction, 0.0, 1.0, lo_open=False, owner=own)
        if not isinstance(self.iterations, int) or not 1 <= self.iterations <= 20:
            raise ConfigError(f"{own}iterations must be an int in [1, 20], got {self.iterations!r}")
        if not isinstance(self.refine_steps, int) or not 0 <= self.refine_steps <= 50:
            raise ConfigError(f"{own}refine_steps must be an int in [0, 50], got {self.refine_steps!r}")
        _finite("refine_step_size", self.refine_step_size, 0.0, 0.05, owner=own)
        if self.dtype not in ("float64", "float32"):
            raise ConfigError(f"{own}dtype must be float64 or float32, got {self.dtype!r}")
        mo = _values("max_offset", self.max_offset, owner=own)
        if not all(v > 0 for v in mo):
            raise ConfigError(f"{own}max_offset must be one or three values > 0 m, got {self.max_offset!r}")
        if self.noise_covariance is None:
            std = _values("noise_std", self.noise_std, owner=own)
            if not all(0 <= v <= 0.05 for v in std) or not any(v > 0 for v in std):
                raise ConfigError(f"{own}noise_std must be one or three values in [0, 0.05] m, not all zero, got {self.noise_std!r}")
        else:
            from forte_torch.control.noise import noise_factor  # torch only for a covariance

            noise_factor(self)  # raises on a covariance that is not PSD
        try:
            object.__setattr__(self, "rollout", RolloutKind.parse(self.rollout))
        except ConfigError as exc:
            raise ConfigError(f"{own}rollout: {exc}") from None
        _finite("sim_timestep", self.sim_timestep, 0.0, self.dt, owner=own)
        if self.rollout is RolloutKind.MUJOCO and (self.refine_steps or self.compile):
            raise ConfigError(f"{own}rollout='mujoco' is not differentiable: it needs refine_steps=0 and compile=False")

    @property
    def num_warm(self) -> int:
        """Number of samples centred on the shifted previous plan."""
        return round(self.warm_start_fraction * self.num_samples)


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """How the force controller turns a phase into the MPPI's cost and contact model.

    Attributes:
        alpha: settling fraction of the rollout model per control step; None: from the OSC
            gains (:func:`forte_torch.control.osc_settling_fraction`, 0.264 at 20 Hz).
        band_margin: the cost aims inside the phase band: it uses
            ``[lo + m (hi - lo), hi - m (hi - lo)]``, m in [0, 0.5). With m = 0 the energy
            term parks the force on the band's lower edge, where half the steps fall out of
            band.
        kc_every: recompute the controller stiffness Lambda*Kp every this many steps.
        contact_set: the contact point is the point of the face plane under the EE (the
            paper's "contact set" direction), so delta lies along the face normal; False
            uses the declared face point itself, and a lateral offset of the EE then reads
            as penetration and biases Sigma_hat along the press axis.
        contact_depth_m, contact_force_N: the estimator updates only while the penetration
            exceeds ``contact_depth_m`` [m] and F_n exceeds ``contact_force_N`` [N]
            (REFERENCE: 1 mm, 0.5 N); the same test decides "in contact".
        update_on_prediction: also update while the penetration is past
            ``contact_depth_m`` and the *predicted* normal force ``n^T Sigma_hat delta``
            exceeds ``contact_force_N`` although the measured one does not: an
            over-estimated Sigma_hat otherwise holds the end effector where the measured
            force stays under the gate and never learns (seen with a HIGH prior at k = 50).
        safety: the force safety layer below the MPPI: when the sensed F_n exceeds
            ``safety_factor`` x the phase's F_max for ``safety_steps`` consecutive steps, the
            controller stops following the MPPI and backs off along -n (it commands the
            middle of the phase band through K_c) until F_n is back at or below F_max; from
            then on, past the surface, the push along n is capped so that the quasi-static
            force it asks for (K_c u) stays at or below ``safety_factor`` x F_max. On by
            default; off for ablations.
        safety_factor, safety_steps: its trigger, in [1, 10] and [1, 100] (1.2, and 1 step:
            a back-off starts on the first reading over the limit).
        safety_cap: cap the push from the first step, not only after an over-force. Off by
            default: it bounds the peak force but slows every press (the MPPI relies on
            offsets larger than the equilibrium one to move a soft spring within a step).
        cost_weights: optional ``(lambda_E, rho, gamma)`` that replace the plan's eq. (3)
            weights in the phases that regulate force (those whose plan has rho > 0 or
            gamma > 0; an approach phase keeps its zeros); None: the plan's weights. What
            ``forte tune`` sets.
        face_gate: the estimator's gate stays shut while the EE site is not over the face it
            presses, and the monitor sees the hand leave the face (``off_face``), for the
            families that declare a face radius (the upright spring button). False: where
            the hand is does not count (the ablation; the loop as it was before issue 21).
        push_in_contact: in contact, a row whose contact point the loop knows (the EE site on
            the upright spring button, the hand's leading point on the box faces; the loop
            decides, :func:`~forte_torch.runner.episode.plans_in_pushes`) plans in pushes
            (:meth:`~forte_torch.control.ForceController.push_map`): the offset ``u = M v``
            commands the force ``k_n v`` along the push ``v``. On the Panda's pressing poses
            K_c couples the axes (an offset along -z alone leans the force by about 10
            degrees), and the lean walks the hand off a small face. False: only the families'
            contact sets plan in pushes (the loop before issue 21).
        push_fit: how a push's offset is brought inside the action box: ``scale`` shrinks
            the whole offset along its own direction (the force keeps its direction),
            ``clip`` clips each axis (the force leans wherever an axis saturates; the loop
            before issue 21).
        tangent_gain: for a point target planned in pushes, the share in [0, 1] of the goal's
            offset in the face plane added to the action each step: position control along
            the face, force control along n (0: none, the loop before issue 21). The loop
            applies it where the EE site is what meets the face (the families with a face
            radius: the upright spring button). The
            eq. (3) tracking term alone does not hold the hand: a lateral error of 3 cm costs
            less than a force error of 1 N under the plans' weights.
        tangent_ramp_steps: the tangent hold's share rises linearly over the first this many
            steps of a push (from contact), so a hand that lands off the goal's line is not
            pulled sideways at once under load (one SmolLM2 plan at k = 800 landed 2.4 cm off
            the cap's axis, and the full pull at contact slipped the fingers off the cap's
            rim). 0: the full share from the first step.
        tangent_target: what the tangent hold holds along the face. ``landing``: the EE's
            position where the row's first push began, moving to the point target's line
            over ``tangent_settle_steps`` holding steps (a hand that lands off the line is
            brought to it slowly, under load, not pulled at once). ``goal``: the line from
            the first step (a SmolLM2 plan that landed 3.3 cm off the cap's axis was dragged
            off the rim).
        tangent_settle_steps: those steps (0: the landing point for good; then a hand that
            lands 2.4 cm off the axis and drifts under the lean walks off the cap).
        force_filter: filter the sensed normal force where the sensor shows noise (see
            :meth:`~forte_torch.control.ForceController.sense`): the sensor's noise is
            measured on the readings taken with the hand clear of the surface, and while it
            is zero the reading passes through unchanged. The filtered force is what the
            loop reads (contact, the monitor, the safety layer, the in-band count); the
            estimator keeps the raw wrench. False: the raw reading everywhere (the loop
            before issue 21).
        force_filter_q: the filter's process noise [N per step], in (0, 10]: how far the
            true force may move in a step beyond what ``n^T Sigma_hat n`` times the change in
            penetration predicts.
        force_filter_rel: the process noise's share of that predicted change, in [0, 10].
        noise_clearance_m: readings with the hand at least this far clear of the surface
            [m], in [0, 0.1], are the free-hand readings the noise is measured on.
        noise_band_share: in contact (a row planning in pushes), the MPPI's exploration noise
            is scaled down so that the normal force one sample's noise moves in one control
            step is at most this share of the phase band's width, in [0, 10] (see
            :meth:`~forte_torch.control.ForceController._noise_scale`). It acts on stiff
            contact only: on rigid contact an offset is ``K_c`` times itself in force at
            once, so the default 10 mm noise is about 9 N per sample against the foam
            wall's 5 N band. 0: the configured noise everywhere (the loop before).
        face_stick: how stiffly a contact set's face holds the hand along its plane, as a
            share in [0, 1] of its stiffness along n, in the rollout model (1: the hand
            sticks, as the pad's friction holds it on the box faces; 0: a frictionless face,
            the loop before). See :func:`~forte_torch.control.contact_cost.face_state`.
        push_cone: how a contact set's push-cone term judges a sample: ``mean``, its push held
            over the horizon (a pad slips under a sustained lean); ``step``, every step's push
            (the loop before: the exploration noise alone then made the term twice the
            band's on the tilted cap). See :func:`~forte_torch.control.cost.push_cone_cost`.
        object_model: where a phase states a motion goal for the body (a contact set's
            ``motion``), the rollout predicts the body's slide and tilt with the quasi-static
            object model and the cost adds the motion term
            (:mod:`forte_torch.control.object_model`); False: the goal is ignored, the loop before.
        motion_weight: the motion term's weight on the rise still to go [1/m^2]. 2e5: at the
            earlier 2e4 the lift held its band but pushed the box up at about the wall's
            resistance, 0.3-0.5 mm a step, and ran out of steps (on ten failing points of the
            region sweep, draw seed 1: 0/10 at 2e4, 8/10 at 8e4, 9/10 at 2e5).
        tilt_weight: the motion term's weight on the predicted tilt [1/rad^2].
        friction: what the object model takes for the body's friction: ``declared`` (the
            scene facts' mu and mu_hand) or ``estimated`` (the online estimate, from the prior
            the plan states or ``friction_prior``;
            :class:`~forte_torch.estimation.friction.FrictionEstimator`). The validator's lift
            rules keep the declared values: they judge a plan before any reading, and the
            revisions' validation does not take the estimate yet.
        friction_prior: (mu_wall, mu_hand), the estimator's start; None: the prior the plan's
            motion goal states (``contact_set.motion.friction``), else the declared ones.
        friction_optimistic: with ``friction=estimated``, plan with the least wall friction
            the readings allow until a slip has measured it
            (:attr:`~forte_torch.estimation.friction.FrictionConfig.optimistic`).
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = _STRICT

    alpha: float | None = None
    band_margin: float = 0.25
    kc_every: int = 1
    contact_set: bool = True
    contact_depth_m: float = 2e-4
    contact_force_N: float = 0.5
    update_on_prediction: bool = True
    safety: bool = True
    safety_factor: float = 1.2
    safety_steps: int = 1
    safety_cap: bool = False
    cost_weights: tuple[float, float, float] | None = None
    face_gate: bool = True
    push_in_contact: bool = True
    push_fit: str = "scale"
    tangent_gain: float = 0.5
    tangent_ramp_steps: int = 10
    tangent_target: str = "landing"
    tangent_settle_steps: int = 40
    force_filter: bool = True
    force_filter_q: float = 0.03
    force_filter_rel: float = 0.25
    noise_clearance_m: float = 0.005
    noise_band_share: float = 0.25
    face_stick: float = 1.0
    push_cone: str = "mean"
    object_model: bool = True
    motion_weight: float = 2e5
    tilt_weight: float = 1e3
    friction: str = "declared"
    friction_prior: tuple[float, float] | None = None
    friction_optimistic: bool = True

    def __post_init__(self) -> None:
        own = "control."
        if not isinstance(self.object_model, bool):
            raise ConfigError(f"{own}object_model must be true or false, got {self.object_model!r}")
        _finite("motion_weight", self.motion_weight, 0.0, 1e9, lo_open=False, owner=own)
        _finite("tilt_weight", self.tilt_weight, 0.0, 1e9, lo_open=False, owner=own)
        if self.friction not in ("declared", "estimated"):
            raise ConfigError(f"{own}friction must be 'declared' or 'estimated', got {self.friction!r}")
        if not isinstance(self.friction_optimistic, bool):
            raise ConfigError(f"{own}friction_optimistic must be true or false, got {self.friction_optimistic!r}")
        if self.friction_prior is not None:
            fp = tuple(self.friction_prior)
            if len(fp) != 2 or not all(isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= 5 for v in fp):
                raise ConfigError(f"{own}friction_prior must be two numbers in [0, 5] (mu_wall, mu_hand), "
                                  f"got {self.friction_prior!r}")
            object.__setattr__(self, "friction_prior", tuple(float(v) for v in fp))
        if not isinstance(self.tangent_settle_steps, int) or not 0 <= self.tangent_settle_steps <= 10000:
            raise ConfigError(f"{own}tangent_settle_steps must be an int in [0, 10000], got "
                              f"{self.tangent_settle_steps!r}")
        if self.tangent_target not in ("landing", "goal"):
            raise ConfigError(f"{own}tangent_target must be 'landing' or 'goal', got {self.tangent_target!r}")
        if self.push_fit not in ("scale", "clip"):
            raise ConfigError(f"{own}push_fit must be 'scale' or 'clip', got {self.push_fit!r}")
        _finite("tangent_gain", self.tangent_gain, 0.0, 1.0, lo_open=False, owner=own)
        _finite("force_filter_q", self.force_filter_q, 0.0, 10.0, owner=own)
        _finite("force_filter_rel", self.force_filter_rel, 0.0, 10.0, lo_open=False, owner=own)
        _finite("noise_clearance_m", self.noise_clearance_m, 0.0, 0.1, lo_open=False, owner=own)
        _finite("noise_band_share", self.noise_band_share, 0.0, 10.0, lo_open=False, owner=own)
        _finite("face_stick", self.face_stick, 0.0, 1.0, lo_open=False, owner=own)
        if self.push_cone not in ("mean", "step"):
            raise ConfigError(f"{own}push_cone must be 'mean' or 'step', got {self.push_cone!r}")
        if not isinstance(self.force_filter, bool):
            raise ConfigError(f"{own}force_filter must be true or false, got {self.force_filter!r}")
        if not isinstance(self.tangent_ramp_steps, int) or not 0 <= self.tangent_ramp_steps <= 1000:
            raise ConfigError(f"{own}tangent_ramp_steps must be an int in [0, 1000], got {self.tangent_ramp_steps!r}")
        if self.cost_weights is not None:
            w = tuple(self.cost_weights)
            if len(w) != 3 or not all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in w):
                raise ConfigError(f"{own}cost_weights must be three finite numbers >= 0 (lambda_E, rho, gamma), "
                                  f"got {self.cost_weights!r}")
            object.__setattr__(self, "cost_weights", tuple(float(v) for v in w))
        _finite("safety_factor", self.safety_factor, 1.0, 10.0, lo_open=False, owner=own)
        if not isinstance(self.safety_steps, int) or not 1 <= self.safety_steps <= 100:
            raise ConfigError(f"{own}safety_steps must be an int in [1, 100], got {self.safety_steps!r}")
        if self.alpha is not None:
            _finite("alpha", self.alpha, 0.0, 1.0, owner=own)
        if not (isinstance(self.band_margin, int | float) and 0.0 <= self.band_margin < 0.5):
            raise ConfigError(f"{own}band_margin must lie in [0, 0.5), got {self.band_margin!r}")
        if not isinstance(self.kc_every, int) or not 1 <= self.kc_every <= 1000:
            raise ConfigError(f"{own}kc_every must be an int in [1, 1000], got {self.kc_every!r}")
        _finite("contact_depth_m", self.contact_depth_m, 0.0, 0.05, lo_open=False, owner=own)
        _finite("contact_force_N", self.contact_force_N, 0.0, 50.0, lo_open=False, owner=own)
