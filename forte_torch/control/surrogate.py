"""A differentiable surrogate of the spring-button episode, for tuning by gradient.

The closed loop of the force controller, run entirely on the torch task-space contact model
so that the task's objective has gradients in the controller's parameters:

* **plant**: :class:`~forte_torch.control.plants.DifferentiablePlant`, the first-order OSC
  response of :mod:`forte_torch.control.rollout` with the TRUE environment ``k n n^T`` (a
  spring button along n) and the controller stiffness ``K_c``; the sensed force is
  ``k n n^T delta``;
* **estimator**: eq. (2) with the normalised step (``eta0``), updated while in contact; the
  contact gate is a sigmoid of depth and force (or a straight-through indicator: hard
  forward, sigmoid backward) and the update is the SPD convex combination
  ``Sigma + g (Sigma' - Sigma)``;
* **plan**: an approach phase (tracking only, as the validated scripted plan has it) and a
  press phase (eq. (3) with the tuned weights), switched at the first contact force by the
  same kind of gate;
* **MPPI**: :func:`~forte_torch.control.mppi.mppi_step` with reparameterised noise (fixed
  standard-normal draws per episode and step, scaled by ``Sigma_u``), softmax weights at the
  tuned temperature, warm start from the shifted plan (full backpropagation through time).

Batched over B episodes (one ``k`` and one noise seed each). The loss is the task's
objective: the share of steps out of band (smoothed band indicator), force above F_max
(relative to F*), the log error of ``n^T Sigma_hat n`` against k at the end, and the
expected time to first contact (a product of smoothed no-contact indicators).

What it shares with the closed loop (:func:`forte_torch.runner.loop.run_loop`), and what
it does not: the plant (:class:`~forte_torch.control.plants.DifferentiablePlant`, behind
the plant protocol), the MPPI kernel (:func:`~forte_torch.control.mppi.mppi_step`), eq. (2)
(:func:`~forte_torch.estimation.riemannian.riemannian_update` with
:func:`~forte_torch.estimation.riemannian.normalized_eta`), the cost parameters
(:class:`~forte_torch.control.CostParams`) and the spring validator's band rule
(:func:`spring_band`). It is not that loop: it is its relaxation, which a gradient needs.
The loop's contact gate, phase switch and band test are hard decisions (smoothed or
straight-through here), its MPPI draws fresh noise and detaches the warm start (here:
fixed draws and backpropagation through the whole horizon), and its temperature and cost
weights are configuration numbers, not tensors with gradients. Nor does it run the
safety layer or the monitor's revisions.

The parameters (:class:`SurrogateParams`) are held unconstrained (logs; the band margin as a
logit onto [0, 0.5)), so any real vector is a valid controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch

from forte_torch.control.cost import CostParams
from forte_torch.control.mppi import mppi_step
from forte_torch.control.plants import DifferentiablePlant
from forte_torch.control.rollout import ContactState
from forte_torch.estimation.riemannian import normalized_eta, riemannian_update
from forte_torch.exceptions import ConfigError, ShapeError
from forte_torch.planning.validators import ValidatorConfig

__all__ = [
    "PARAM_NAMES",
    "SurrogateConfig",
    "SurrogateOutput",
    "SurrogateParams",
    "spring_band",
    "surrogate_episode",
    "surrogate_noise",
]

#: The tuned parameters, in the order of :meth:`SurrogateParams.vector`.
PARAM_NAMES = ("eta0", "lambda_e", "rho", "gamma", "band_margin", "temperature")


def spring_band(f_star: torch.Tensor, cfg: ValidatorConfig | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The spring validator's band rule (:func:`forte_torch.tasks.spring.spring_band`) on
    tensors, differentiable in F*: ``[max(floor, lo_frac F*), max(lo + min_width,
    hi_frac F*)]`` [N], with the numbers of ``cfg`` (default :class:`ValidatorConfig`:
    0.5 N, 0.7, 0.5 N, 1.3)."""
    cfg = cfg or ValidatorConfig()
    lo = torch.clamp(cfg.band_lo_frac * f_star, min=cfg.band_floor_N)
    hi = torch.maximum(lo + cfg.min_band_width_N, cfg.band_hi_frac * f_star)
    return lo, hi


@dataclass(frozen=True, kw_only=True)
class SurrogateConfig:
    """The surrogate episode (defaults mirror the scripted spring-button plan after the
    validator and the loop's MPPI, at a smaller N, H and step count).

    Attributes:
        steps: control steps per episode.
        num_samples, horizon: the MPPI's N and H.
        noise_std: action noise std [m]; max_offset: action bound [m].
        k_c: controller stiffness Lambda Kp [N/m]: a number (isotropic) or a 3x3 matrix
            (:func:`forte_torch.tuning.plant_controller_stiffness` reads the plant's at the
            scene's start pose).
        alpha: settling fraction per control step (0.264 at Kp = 150, 20 Hz).
        prior: initial Sigma_hat [N/m] (MEDIUM: 200 I).
        start_height: EE height above the surface at the start [m].
        d_target: target depth d* [m] (F* = k d*).
        goal_depth: the plan's goal depth past the surface [m] (the validator's 2 cm).
        q_approach, q_press: tracking weights of the two phases.
        prior_approach, prior_press: action priors along the press axis [m per step].
        contact_depth_m, contact_force_N: the estimator's contact gate.
        smooth: width of the smoothed band indicator, as a fraction of the band width.
        w_band, w_over, w_sigma, w_contact: weights of the loss terms.
        success_consecutive: in-band steps in a row for the (reported, hard) success.
        gates: how the contact gate of the estimator and the phase switch are made
            differentiable: ``smooth`` (sigmoids in the forward pass too: the gradient is
            the exact gradient of the surrogate loss, checked against finite differences)
            or ``straight_through`` (hard indicators forward, sigmoid gradients backward).
    """

    steps: int = 60
    num_samples: int = 64
    horizon: int = 12
    noise_std: float = 0.01
    max_offset: float = 0.05
    k_c: float | tuple[tuple[float, float, float], ...] = 450.0
    alpha: float = 0.264
    prior: float = 200.0
    start_height: float = 0.03
    d_target: float = 0.02
    goal_depth: float = 0.02
    q_approach: tuple[float, float, float] = (400.0, 400.0, 200.0)
    q_press: tuple[float, float, float] = (400.0, 400.0, 50.0)
    prior_approach: float = 0.01
    prior_press: float = 0.004
    contact_depth_m: float = 1e-3
    contact_force_N: float = 0.5
    smooth: float = 0.1
    w_band: float = 1.0
    w_over: float = 1.0
    w_sigma: float = 0.5
    w_contact: float = 0.5
    success_consecutive: int = 20
    gates: str = "smooth"

    def __post_init__(self) -> None:
        for name in ("steps", "num_samples", "horizon", "success_consecutive"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"SurrogateConfig.{name} must be an int >= 1, got {v!r}")
        if self.num_samples < 2:
            raise ConfigError("SurrogateConfig.num_samples must be >= 2")
        kc = torch.as_tensor(self.k_c, dtype=torch.float64)
        if kc.shape not in ((), (3, 3)) or not bool(torch.isfinite(kc).all()):
            raise ConfigError(f"SurrogateConfig.k_c must be a number or a 3x3 matrix [N/m], got {self.k_c!r}")
        if kc.shape == (3, 3):
            if not bool(torch.linalg.eigvalsh(0.5 * (kc + kc.T)).min() > 0):
                raise ConfigError("SurrogateConfig.k_c must be symmetric positive definite")
            object.__setattr__(self, "k_c", tuple(tuple(float(v) for v in row) for row in kc.tolist()))
        elif not float(kc) > 0:
            raise ConfigError(f"SurrogateConfig.k_c must be > 0 N/m, got {self.k_c!r}")
        for name in ("noise_std", "max_offset", "prior", "start_height", "d_target", "smooth"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"SurrogateConfig.{name} must be a finite number > 0, got {v!r}")
        if self.gates not in ("smooth", "straight_through"):
            raise ConfigError(f"SurrogateConfig.gates must be 'smooth' or 'straight_through', got {self.gates!r}")
        if not 0 < self.alpha <= 1:
            raise ConfigError(f"SurrogateConfig.alpha must lie in (0, 1], got {self.alpha!r}")


class SurrogateParams(NamedTuple):
    """The tuned controller parameters, each ``()`` or ``(B,)`` (may require grad).

    Attributes:
        eta0: the estimator's normalised gain eta0 (> 0).
        lambda_e, rho, gamma: eq. (3) weights of the press phase (> 0).
        band_margin: the cost's band margin m in [0, 0.5) (ControllerConfig.band_margin).
        temperature: the MPPI temperature lambda (> 0, fixed over the episode).
    """

    eta0: torch.Tensor
    lambda_e: torch.Tensor
    rho: torch.Tensor
    gamma: torch.Tensor
    band_margin: torch.Tensor
    temperature: torch.Tensor

    @classmethod
    def from_values(cls, *, eta0: float = 0.5, lambda_e: float = 1.0, rho: float = 50.0,
                    gamma: float = 50.0, band_margin: float = 0.25, temperature: float = 10.0,
                    dtype: torch.dtype = torch.float64) -> SurrogateParams:
        vals = dict(eta0=eta0, lambda_e=lambda_e, rho=rho, gamma=gamma, band_margin=band_margin,
                    temperature=temperature)
        for k, v in vals.items():
            ok = (0 <= v < 0.5) if k == "band_margin" else v > 0
            if not (math.isfinite(v) and ok):
                raise ConfigError(f"SurrogateParams.{k} must be {'in [0, 0.5)' if k == 'band_margin' else '> 0'}, got {v!r}")
        return cls(**{k: torch.tensor(float(v), dtype=dtype) for k, v in vals.items()})

    @classmethod
    def from_vector(cls, theta: torch.Tensor) -> SurrogateParams:
        """From the unconstrained ``(6,)`` vector: logs of eta0, lambda_E, rho, gamma and
        the temperature, and ``logit(2 m)`` of the band margin."""
        if theta.shape[-1:] != (6,):
            raise ShapeError(f"theta must be (..., 6) = {PARAM_NAMES}, got {tuple(theta.shape)}")
        e = torch.exp(theta)
        return cls(eta0=e[..., 0], lambda_e=e[..., 1], rho=e[..., 2], gamma=e[..., 3],
                   band_margin=0.5 * torch.sigmoid(theta[..., 4]), temperature=e[..., 5])

    def vector(self) -> torch.Tensor:
        """The unconstrained ``(6,)`` vector (inverse of :meth:`from_vector`)."""
        m = (2 * self.band_margin).clamp(1e-6, 1 - 1e-6)
        return torch.stack([self.eta0.log(), self.lambda_e.log(), self.rho.log(), self.gamma.log(),
                            torch.log(m) - torch.log1p(-m), self.temperature.log()], dim=-1)

    def as_dict(self) -> dict[str, float]:
        return {k: float(v.detach()) for k, v in self._asdict().items()}


class SurrogateOutput(NamedTuple):
    """What :func:`surrogate_episode` returns (B episodes; T steps).

    Attributes:
        loss: ``()`` the mean objective (differentiable).
        per_episode: ``(B,)`` the objective of each episode.
        terms: name -> ``(B,)``: ``out_of_band`` (share of steps, smoothed), ``over``
            (sum of ReLU(F - F_max) / F*), ``sigma`` ((log(Sigma_n / k))^2 at the end),
            ``time_to_contact`` (expected steps before the first contact, smoothed).
        force: ``(B, T)`` sensed normal force [N].
        in_band: ``(B, T)`` hard in-band indicator (in contact, F in the band).
        ess: ``(B, T)`` effective sample size of the MPPI weights.
        sigma_n: ``(B,)`` final ``n^T Sigma_hat n`` [N/m].
        success_step: ``(B,)`` first step with ``success_consecutive`` in-band steps in a row
            (-1: none).
    """

    loss: torch.Tensor
    per_episode: torch.Tensor
    terms: dict[str, torch.Tensor]
    force: torch.Tensor
    in_band: torch.Tensor
    ess: torch.Tensor
    sigma_n: torch.Tensor
    success_step: torch.Tensor


def _st(hard: torch.Tensor, soft: torch.Tensor) -> torch.Tensor:
    """Straight-through: the value of ``hard``, the gradient of ``soft``."""
    return hard.to(soft.dtype) + soft - soft.detach()


def surrogate_noise(config: SurrogateConfig, batch: int, seeds: torch.Tensor | list[int] | None = None,
                    dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """The standard-normal draws ``(B, T, N, H, 3)`` of B episodes (episode b from its seed)."""
    seeds = list(range(batch)) if seeds is None else [int(s) for s in seeds]
    if len(seeds) != batch:
        raise ShapeError(f"need one seed per episode: {batch}, got {len(seeds)}")
    out = []
    for s in seeds:
        g = torch.Generator().manual_seed(s)
        out.append(torch.randn((config.steps, config.num_samples, config.horizon, 3), generator=g, dtype=dtype))
    return torch.stack(out)


def surrogate_episode(params: SurrogateParams, k: torch.Tensor, config: SurrogateConfig | None = None,
                      *, noise: torch.Tensor | None = None, seeds: list[int] | None = None) -> SurrogateOutput:
    """Run B surrogate episodes and return the objective with its parts.

    Args:
        params: :class:`SurrogateParams`, each ``()`` (shared) or ``(B,)``.
        k: ``(B,)`` true spring stiffness of each episode [N/m].
        config: :class:`SurrogateConfig`.
        noise: optional ``(B, T, N, H, 3)`` standard-normal draws (default: from ``seeds``,
            see :func:`surrogate_noise`); fixed draws make the loss a deterministic,
            differentiable function of ``params`` (reparameterisation).
        seeds: one noise seed per episode (default 0..B-1).
    """
    cfg = config or SurrogateConfig()
    if k.ndim != 1:
        raise ShapeError(f"k must be (B,) [N/m], got {tuple(k.shape)}")
    b = k.shape[0]
    dt, dev = k.dtype, k.device
    n_s, h, steps = cfg.num_samples, cfg.horizon, cfg.steps
    if noise is None:
        noise = surrogate_noise(cfg, b, seeds, dtype=dt).to(dev)
    if noise.shape != (b, steps, n_s, h, 3):
        raise ShapeError(f"noise must be ({b}, {steps}, {n_s}, {h}, 3), got {tuple(noise.shape)}")
    p = SurrogateParams(*(torch.as_tensor(v, dtype=dt, device=dev).expand(b) for v in params))
    normal = torch.tensor([0.0, 0.0, -1.0], dtype=dt, device=dev).expand(b, 3)
    eye = torch.eye(3, dtype=dt, device=dev)
    nn_t = torch.outer(normal[0], normal[0])
    sigma_true = k.reshape(b, 1, 1) * nn_t                                        # (B, 3, 3)
    kc = torch.as_tensor(cfg.k_c, dtype=dt, device=dev)
    k_c = (kc * eye if kc.ndim == 0 else kc).expand(b, 3, 3)
    alpha = torch.full((b,), cfg.alpha, dtype=dt, device=dev)
    x_c = torch.zeros(b, 3, dtype=dt, device=dev)
    goal = x_c + cfg.goal_depth * normal
    e0 = torch.zeros(b, 3, dtype=dt, device=dev)
    plant = DifferentiablePlant(x_c + (e0 - cfg.start_height * normal), x_c, normal, sigma_true, k_c,
                                alpha, 1.0 / 20.0)
    sigma = (cfg.prior * eye).expand(b, 3, 3).clone()
    f_star = k * cfg.d_target
    lo, hi = spring_band(f_star)
    width = hi - lo
    f_min = lo + p.band_margin * width
    f_max = hi - p.band_margin * width
    q_app = torch.tensor(cfg.q_approach, dtype=dt, device=dev)
    q_prs = torch.tensor(cfg.q_press, dtype=dt, device=dev)
    noise_l = cfg.noise_std * eye
    bound = torch.full((3,), cfg.max_offset, dtype=dt, device=dev)
    plan = (cfg.prior_approach * normal).unsqueeze(1).expand(b, h, 3)
    pressing = torch.zeros(b, dtype=dt, device=dev)       # straight-through phase indicator
    no_contact_yet = torch.ones(b, dtype=dt, device=dev)  # smoothed P(no contact so far)
    ttc = torch.zeros(b, dtype=dt, device=dev)
    out_band = torch.zeros(b, dtype=dt, device=dev)
    over = torch.zeros(b, dtype=dt, device=dev)
    forces, bands, esss = [], [], []
    tau_band = cfg.smooth * width
    st = cfg.gates == "straight_through"
    for t in range(steps):
        # ---- sense (the plant: the force of the true spring at the current position)
        reading = plant.observe()
        e = reading.ee_pos - x_c
        depth = (e * normal).sum(-1)
        delta = e * (depth > 0).to(dt).unsqueeze(-1)
        force = reading.force
        f_n = (force * normal).sum(-1)
        forces.append(f_n)
        # ---- estimate: eq. (2), normalised step, behind the straight-through contact gate
        hard = (depth > cfg.contact_depth_m) & (f_n > cfg.contact_force_N)
        soft = torch.sigmoid((depth - cfg.contact_depth_m) / 1e-3) * torch.sigmoid(
            (f_n - cfg.contact_force_N) / 0.25)
        gate = _st(hard, soft) if st else soft
        eta = normalized_eta(sigma, force, delta, p.eta0)
        upd = riemannian_update(sigma, force, delta, eta=eta).stiffness
        sigma = sigma + gate.reshape(b, 1, 1) * (upd - sigma)
        # ---- metrics of this step
        c_soft = torch.sigmoid((f_n - cfg.contact_force_N) / 0.1)
        in_soft = c_soft * torch.sigmoid((f_n - lo) / tau_band) * torch.sigmoid((hi - f_n) / tau_band)
        out_band = out_band + (1 - in_soft)
        over = over + torch.relu(f_n - hi) / f_star
        ttc = ttc + no_contact_yet
        no_contact_yet = no_contact_yet * (1 - c_soft)
        bands.append((f_n >= lo) & (f_n <= hi) & (f_n > cfg.contact_force_N))
        # ---- the phase: approach until the first contact force, then press
        c_sharp = torch.sigmoid((f_n - cfg.contact_force_N) / 0.05)
        hit = _st(f_n > cfg.contact_force_N, c_sharp) if st else c_sharp
        pressing = pressing + (1 - pressing) * hit
        g = pressing.reshape(b, 1)
        params_t = CostParams(
            q=q_app + g * (q_prs - q_app), lambda_e=p.lambda_e * pressing, rho=p.rho * pressing,
            gamma=p.gamma * pressing, f_min=f_min * pressing, f_max=f_max * pressing + (1 - pressing) * 1e3,
            normal=normal, goal=goal)
        prior = normal * (cfg.prior_approach + pressing * (cfg.prior_press - cfg.prior_approach)).reshape(b, 1)
        state = ContactState(x_ee=x_c + e, x_contact=x_c, sigma_hat=sigma, k_c=k_c, alpha=alpha)
        res = mppi_step(plan, prior, state, params_t, noise_l=noise_l, max_offset=bound,
                        num_samples=n_s, num_warm=n_s // 2, temperature=p.temperature,
                        noise=noise[:, t])
        esss.append(res.ess)
        u = res.action                                                           # (B, 3)
        plan = torch.cat([res.plan[:, 1:], prior.unsqueeze(1)], dim=1)
        # ---- plant: the OSC's first-order response against the true spring
        plant.apply(u)
    sigma_n = torch.einsum("bi,bij,bj->b", normal, sigma, normal)
    sig_err = torch.log(sigma_n / k).square()
    terms = {"out_of_band": out_band / steps, "over": over, "sigma": sig_err,
             "time_to_contact": ttc / steps}
    per = (cfg.w_band * terms["out_of_band"] + cfg.w_over * terms["over"] + cfg.w_sigma * sig_err
           + cfg.w_contact * terms["time_to_contact"])
    in_band = torch.stack(bands, dim=1)                                           # (B, T)
    return SurrogateOutput(loss=per.mean(), per_episode=per, terms=terms, force=torch.stack(forces, 1),
                           in_band=in_band, ess=torch.stack(esss, 1), sigma_n=sigma_n,
                           success_step=_success_step(in_band, cfg.success_consecutive))


def _success_step(in_band: torch.Tensor, need: int) -> torch.Tensor:
    """First step index at which ``need`` consecutive in-band steps end (-1: never)."""
    b, t = in_band.shape
    out = torch.full((b,), -1, dtype=torch.long)
    run = torch.zeros(b, dtype=torch.long)
    for i in range(t):
        run = torch.where(in_band[:, i].cpu(), run + 1, torch.zeros_like(run))
        hit = (run >= need) & (out < 0)
        out = torch.where(hit, torch.full_like(out, i), out)
    return out
