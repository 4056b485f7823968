"""Energy-Aware MPPI (Williams et al.) over the task-space contact model, batched in torch.

Functional core :func:`mppi_step` (pure: tensors in, :class:`MPPIResult` out) and a thin
stateful shell :class:`EnergyAwareMPPI` that keeps the plan between control steps and the
seeded generator.

One control step, for each of B independent problems:

1. Sample N action sequences ``V = clip(mean + eps)``, ``eps ~ N(0, Sigma_u)`` per step.
   Warm start: the first ``round(warm_start_fraction * N)`` samples are centred on the
   previous plan shifted by one step, the others on the phase's action prior (constant over
   the horizon). With ``include_nominal`` the first sample of each half is its mean itself.
2. Roll every sample through :func:`forte_torch.control.rollout.rollout_positions` and score
   it with eq. (3) summed over the horizon: ``S`` of shape ``(B, N)``.
3. Weights ``w = exp(-(S - min S) / lambda) / sum(...)``; the new plan is ``sum_n w_n V_n``
   (a convex combination, so it stays inside the action bounds). The action is its first
   step.

NaN costs count as +inf. A problem whose costs are all non-finite is flagged
(``valid = False``): its weights are zero and its plan is the previous plan shifted by one
step (zeros if that is not finite either), so no NaN action is ever returned.

Everything is differentiable (for a fixed noise draw): the expected cost ``sum_n w_n S_n``
has autograd gradients in lambda_E, rho, gamma, Q, Sigma_hat and the nominal plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import torch

from forte_torch.control.config import MPPIConfig, TemperatureMode
from forte_torch.control.contact_cost import sample_cost
from forte_torch.control.cost import CostParams, CostTerms, cost_terms
from forte_torch.control.noise import noise_factor
from forte_torch.control.rollout import ContactState, rollout_positions
from forte_torch.control.terms import make_cost_fn
from forte_torch.exceptions import ConfigError, ShapeError

if TYPE_CHECKING:
    from forte_torch.control.models import RolloutModel
    from forte_torch.control.terms import CostTerm

__all__ = [
    "EnergyAwareMPPI",
    "MPPIConfig",
    "MPPIInputs",
    "MPPIResult",
    "MPPIRows",
    "adaptive_temperature",
    "adaptive_temperatures",
    "mppi_step",
    "noise_factor",  # defined in control.noise, re-exported: the MPPI's noise factor
    "refine_plan",
    "sample_cost",  # defined in control.contact_cost, re-exported: the MPPI's default cost
]


class MPPIInputs(NamedTuple):
    """What :meth:`EnergyAwareMPPI.prepare` hands :func:`mppi_step` for one control step.

    Attributes:
        plan: ``(B, H, 3)`` nominal plan, already shifted to this step [m].
        prior: ``(B, 3)`` the clamped action prior [m per step].
        bound: ``(3,)`` action bound [m].
        temperature: lambda: a float, or ``(B,)`` per problem (adaptive mode).
        generator: the controller's seeded generator for the noise.
    """

    plan: torch.Tensor
    prior: torch.Tensor
    bound: torch.Tensor
    temperature: float | torch.Tensor
    generator: torch.Generator


class MPPIResult(NamedTuple):
    """What one MPPI control step returns (B problems, N samples, H horizon).

    Attributes:
        action: ``(B, 3)`` first action of the plan [m] (target offset); never NaN.
        plan: ``(B, H, 3)`` the updated plan [m].
        weights: ``(B, N)`` sample weights; each row sums to 1 (zeros where not ``valid``).
        costs: ``(B, N)`` total cost S of each sample (non-finite costs reported as +inf).
        cost_terms: :class:`CostTerms` of ``(B, N)``, each term summed over the horizon.
        samples: ``(B, N, H, 3)`` the sampled action sequences [m].
        expected_cost: ``(B,)`` ``sum_n w_n S_n`` (differentiable).
        valid: ``(B,)`` bool; False where every cost was inf/NaN (fallback plan used).
        ess: ``(B,)`` effective sample size ``1 / sum w^2``.
        temperature: ``(B,)`` the lambda each problem's weights used.
    """

    action: torch.Tensor
    plan: torch.Tensor
    weights: torch.Tensor
    costs: torch.Tensor
    cost_terms: CostTerms
    samples: torch.Tensor
    expected_cost: torch.Tensor
    valid: torch.Tensor
    ess: torch.Tensor
    temperature: torch.Tensor | None = None


def shift_plan(plan: torch.Tensor, fill: torch.Tensor) -> torch.Tensor:
    """Drop the first step of ``plan`` ``(B, H, 3)`` and append ``fill`` ``(B, 3)``."""
    return torch.cat([plan[:, 1:], fill.unsqueeze(1)], dim=1)


def fit_box(u: torch.Tensor, bound: torch.Tensor) -> torch.Tensor:
    """``u`` (..., D) shrunk along its own direction into the box ``|u_i| <= bound_i``
    (unchanged inside it): a push keeps the direction of the force it commands."""
    over = (u.abs() / bound).amax(-1, keepdim=True)
    return u / over.clamp_min(1.0)


def mppi_step(
    plan: torch.Tensor,
    action_prior: torch.Tensor,
    state: ContactState,
    params: CostParams,
    *,
    noise_l: torch.Tensor,
    max_offset: torch.Tensor,
    num_samples: int,
    num_warm: int,
    temperature: float | torch.Tensor,
    include_nominal: bool = True,
    generator: torch.Generator | None = None,
    cost_fn: Callable[[ContactState, CostParams, torch.Tensor], CostTerms] = sample_cost,
    noise: torch.Tensor | None = None,
    action_map: torch.Tensor | None = None,
    map_fit: str = "clip",
    map_mask: torch.Tensor | None = None,
) -> MPPIResult:
    """One MPPI update (pure function; the caller shifts the plan beforehand).

    Args:
        plan: ``(B, H, D)`` nominal plan [m], already shifted to this step; it is also the
            fallback when every cost is non-finite. D = 3 (target offsets) in the force
            controller; the functional core takes any action dim D (``noise_l`` (D, D),
            ``action_prior`` (B, D), ``max_offset`` (D,)), e.g. a pendulum's torque.
        action_prior: ``(B, 3)`` the phase's action prior [m per step].
        state, params: rollout inputs and eq. (3) weights (batch B).
        noise_l: ``(3, 3)`` factor of the noise covariance (``L L^T = Sigma_u``) [m], or
            ``(B, 3, 3)``: one factor per problem.
        max_offset: ``(3,)`` action bound [m].
        num_samples, num_warm: N and how many of them are centred on ``plan``.
        temperature: lambda > 0: a float, or ``(B,)`` one per problem.
        include_nominal: first sample of each group is its noise-free mean.
        generator: torch.Generator for the noise (None: the global RNG).
        cost_fn: ``(state, params, actions (B, N, H, D)) -> CostTerms (B, N)``; the state
            and params are passed through untouched (see
            :func:`forte_torch.control.terms.make_cost_fn` for rollout models and named terms).
        noise: optional ``(B, N, H, 3)`` standard-normal draws to use instead of sampling
            (then ``generator`` is unused); they are scaled by ``noise_l`` here.
        action_map: optional ``(B, 3, 3)`` M: the plan and the prior live in a space v and
            the actions rolled out are ``u = M v`` (clipped); the noise is still an offset
            noise (``L eps`` in u). With ``M = k_n K_c^-1`` v is the push the hand makes
            (``K_c u = k_n v``); None: u = v.
        map_fit: how a mapped action is brought into the bound: ``clip`` (per axis) or
            ``scale`` (:func:`fit_box`, along its own direction).
        map_mask: optional ``(B,)`` bool: the rows the map applies to; the others plan
            plain offsets (clipped per axis, their plan in offsets) whatever their map
            holds, so rows that push and rows that do not share one call.
    """
    b, h, d = plan.shape
    dt, dev = plan.dtype, plan.device
    if noise_l.shape != (d, d) and noise_l.shape != (b, d, d):
        raise ShapeError(f"noise_l must be ({d}, {d}) or ({b}, {d}, {d}) for {b} plans of action dim D={d}, "
                         f"got {tuple(noise_l.shape)}")
    if noise is None:
        eps = torch.randn((b, num_samples, h, d), generator=generator, dtype=dt, device=dev)
    elif noise.shape != (b, num_samples, h, d):
        raise ShapeError(f"noise must be ({b}, {num_samples}, {h}, {d}), got {tuple(noise.shape)}")
    else:
        eps = noise.to(dtype=dt, device=dev)
    # (B, N, H, D), a fresh tensor; one flat mm (a broadcast matmul would batch DxD products)
    if noise_l.ndim == 2:
        eps = torch.mm(eps.reshape(-1, d), noise_l.to(dtype=dt, device=dev).T).reshape(b, num_samples, h, d)
    else:  # one factor per problem
        eps = torch.einsum("bij,bnhj->bnhi", noise_l.to(dtype=dt, device=dev), eps)
    rows_mask = None if map_mask is None else map_mask.to(device=dev).reshape(b, 1, 1, 1)
    if action_map is not None:  # the noise stays an offset noise: v-noise = M^-1 (L eps)
        inv = torch.linalg.inv(action_map.to(dtype=dt, device=dev))
        v_eps = torch.einsum("bij,bnhj->bnhi", inv, eps)
        eps = v_eps if rows_mask is None else torch.where(rows_mask, v_eps, eps)
    nw = num_warm
    if include_nominal:
        eps[:, 0] = 0.0
        if nw < num_samples:
            eps[:, nw] = 0.0
    eps[:, :nw] += plan.unsqueeze(1)
    eps[:, nw:] += action_prior.reshape(b, 1, 1, d)
    bound = max_offset.to(dtype=dt, device=dev)
    if action_map is None:
        samples = torch.clamp(eps, -bound, bound)                              # (B, N, H, 3)
        pushes = samples
    else:
        pushes = eps
        mapped = torch.einsum("bij,bnhj->bnhi", action_map.to(dtype=dt, device=dev), eps)
        samples = fit_box(mapped, bound) if map_fit == "scale" else torch.clamp(mapped, -bound, bound)
        if rows_mask is not None:  # the offset rows: exactly the unmapped path
            plain = torch.clamp(eps, -bound, bound)
            samples = torch.where(rows_mask, samples, plain)
            pushes = torch.where(rows_mask, pushes, plain)
    terms = cost_fn(state, params, samples)
    if isinstance(temperature, torch.Tensor):
        lam = temperature.to(dtype=dt, device=dev).reshape(-1)
        temperature = lam.reshape(-1, 1)
    else:
        lam = torch.full((b,), float(temperature), dtype=dt, device=dev)
    inf = float("inf")
    costs = torch.nan_to_num(terms.total, nan=inf, posinf=inf, neginf=inf)     # (B, N)
    # softmax(-S/lambda) == exp(-(S - min S)/lambda) / sum; an all-inf row gives NaN -> 0
    weights = torch.nan_to_num(torch.softmax(costs / -temperature, dim=-1), nan=0.0)
    valid = weights.sum(-1) > 0.5                                              # (B,)
    new_plan = torch.einsum("bn,bnhd->bhd", weights, pushes)
    fallback = torch.nan_to_num(plan, nan=0.0, posinf=0.0, neginf=0.0)
    new_plan = torch.where(valid.reshape(b, 1, 1) & torch.isfinite(new_plan), new_plan, fallback)
    expected = (weights * torch.nan_to_num(costs, posinf=0.0)).sum(-1)
    ess = torch.where(valid, weights.square().sum(-1).reciprocal(), 0.0)
    first = new_plan[:, 0]
    if action_map is not None:
        mapped = torch.einsum("bij,bj->bi", action_map.to(dtype=dt, device=dev), first)
        fitted = fit_box(mapped, bound) if map_fit == "scale" else torch.clamp(mapped, -bound, bound)
        first = fitted if map_mask is None else torch.where(map_mask.to(device=dev).reshape(b, 1), fitted, first)
    return MPPIResult(
        action=first,
        plan=new_plan,
        weights=weights,
        costs=costs,
        cost_terms=terms,
        samples=samples,
        expected_cost=expected,
        valid=valid,
        ess=ess,
        temperature=lam.expand(b),
    )


def adaptive_temperature(costs: torch.Tensor, target_ess: float, floor: float) -> float:
    """The lambda at which ``costs`` (N,) give an effective sample size of ``target_ess * N``.

    ESS(lambda) = 1 / sum softmax(-S/lambda)^2 rises monotonically from 1 (lambda -> 0) to
    the number of finite costs (lambda -> inf); bisection on log lambda over [1e-6, 1e6]
    times the cost spread (40 halvings). Floored at ``floor``; ``floor`` itself when fewer
    than two costs are finite or they are all equal.
    """
    finite = costs[torch.isfinite(costs)].double()
    target = target_ess * costs.numel()
    if finite.numel() < 2 or target <= 1.0:
        return floor
    s = finite - finite.min()
    spread = float(s.max())
    if spread <= 0:
        return floor
    lo, hi = math.log(spread * 1e-6), math.log(spread * 1e6)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        w = torch.softmax(-s / math.exp(mid), dim=0)
        if float(1.0 / (w * w).sum()) < target:
            lo = mid
        else:
            hi = mid
    return max(floor, math.exp(0.5 * (lo + hi)))


def adaptive_temperatures(costs: torch.Tensor, target_ess: float | Sequence[float],
                          floor: float | Sequence[float]) -> list[float]:
    """:func:`adaptive_temperature` for every row of ``costs`` (B, N) at once: the same
    bisection (the same steps in Python floats), with one batched softmax per halving
    instead of one per row. ``target_ess`` and ``floor`` are one value or one per row."""
    b, n = costs.shape
    targets = [float(t) * n for t in (target_ess if isinstance(target_ess, Sequence) else [target_ess] * b)]
    floors = [float(f) for f in (floor if isinstance(floor, Sequence) else [floor] * b)]
    c = costs.detach().double()
    finite = torch.isfinite(c)
    n_finite = finite.sum(-1).tolist()
    lo_c = torch.where(finite, c, float("inf")).amin(-1, keepdim=True)
    s = torch.where(finite, c - torch.where(torch.isfinite(lo_c), lo_c, 0.0), float("inf"))  # (B, N)
    spread = torch.where(finite, s, 0.0).amax(-1).tolist()
    out = list(floors)
    rows = [i for i in range(b) if n_finite[i] >= 2 and targets[i] > 1.0 and spread[i] > 0]
    if not rows:
        return out
    sub = s[rows]
    lo = [math.log(spread[i] * 1e-6) for i in rows]
    hi = [math.log(spread[i] * 1e6) for i in rows]
    tg = [targets[i] for i in rows]
    for _ in range(40):
        mid = [0.5 * (a + z) for a, z in zip(lo, hi, strict=True)]
        scale = torch.tensor([math.exp(m) for m in mid], dtype=sub.dtype).unsqueeze(-1)
        w = torch.softmax(-sub / scale, dim=-1)
        ess = (1.0 / (w * w).sum(-1)).tolist()
        for j, e in enumerate(ess):
            if e < tg[j]:
                lo[j] = mid[j]
            else:
                hi[j] = mid[j]
    for j, i in enumerate(rows):
        out[i] = max(floors[i], math.exp(0.5 * (lo[j] + hi[j])))
    return out


def refine_plan(
    plan: torch.Tensor,
    state: ContactState,
    params: CostParams,
    *,
    steps: int,
    step_size: float,
    max_offset: torch.Tensor,
    cost_fn: Callable[[ContactState, CostParams, torch.Tensor], CostTerms] = sample_cost,
) -> torch.Tensor:
    """A few normalised gradient steps on the plan ``(B, H, 3)``; keeps the best per problem.

    Each step moves the plan by ``step_size`` [m] along ``-grad / max|grad|`` and clips it to
    the bounds. The plan returned is, per problem, the lowest-cost one seen (so never worse).
    Runs under ``torch.enable_grad`` and returns a detached tensor.
    """
    bound = max_offset.to(dtype=plan.dtype, device=plan.device)
    best = plan.detach()
    with torch.enable_grad():
        p = best.clone().requires_grad_(True)
        best_cost = None
        for _ in range(steps + 1):
            c = cost_fn(state, params, p.unsqueeze(1)).total[:, 0]             # (B,)
            c_d = torch.where(torch.isfinite(c), c, torch.full_like(c, float("inf"))).detach()
            if best_cost is None:
                best_cost = c_d
            else:
                better = c_d < best_cost
                best = torch.where(better.reshape(-1, 1, 1), p.detach(), best)
                best_cost = torch.where(better, c_d, best_cost)
            (g,) = torch.autograd.grad(c.sum(), p)
            g = torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
            scale = g.abs().amax(dim=(1, 2), keepdim=True).clamp_min(torch.finfo(p.dtype).tiny)
            p = torch.clamp(p.detach() - step_size * g / scale, -bound, bound).requires_grad_(True)
    return best


class EnergyAwareMPPI:
    """Stateful shell: keeps the plan between control steps and a seeded generator.

    Typical use, each control step::

        result = mppi.step(state, params, action_prior)   # MPPIResult
        target = x_ee + result.action                      # what the OSC tracks

    The batch size B, dtype and device come from ``state``; a change of any of them (or
    :meth:`reset`) starts from a plan equal to the action prior.

    Args:
        config: the :class:`MPPIConfig`.
        rollout: the rollout model (:class:`~forte_torch.control.models.RolloutModel`:
            ``(state, params, actions (B, N, H, 3)) -> Rollout(positions, force)``); None is
            the task-space contact model (:class:`~forte_torch.control.models.ContactRollout`).
            Others: :class:`~forte_torch.control.models.MujocoRollout` (simulator rollouts),
            :class:`~forte_torch.control.models.ModuleRollout` (any ``nn.Module``).
        terms: named user cost terms (:class:`~forte_torch.control.terms.CostTerm`:
            ``(rollout, actions, state, params) -> (B, N, H)``), added to eq. (3) and
            returned beside its terms (``result.cost_terms.named()``).
        eq3: include eq. (3)'s terms (False: the cost is the user terms alone).

    With the defaults (the contact model, no user terms) the cost is the fused
    :func:`sample_cost`, numerically what it has always been.
    """

    def __init__(self, config: MPPIConfig | None = None, *, rollout: RolloutModel | None = None,
                 terms: Mapping[str, CostTerm] | None = None, eq3: bool = True) -> None:
        self.config = config or MPPIConfig()
        self._noise_l = noise_factor(self.config)
        mo = torch.as_tensor(self.config.max_offset, dtype=torch.float64).reshape(-1).expand(3)
        self._max_offset = mo.clone()
        self._generators: dict[str, torch.Generator] = {}
        self._plan: torch.Tensor | None = None
        self._next_temperature: list[float] | None = None
        self.rollout = rollout
        self.terms = dict(terms or {})
        # the model says whether it is the contact model (the protocol's is_contact_model):
        # then eq. (3) alone is the fused sample_cost, which mppi.compile may compile
        contact = rollout is None or bool(getattr(rollout, "is_contact_model", False))
        default = contact and not self.terms and eq3
        differentiable = getattr(rollout, "differentiable", True) if rollout is not None else True
        if self.config.refine_steps > 0 and not differentiable:
            raise ConfigError(f"mppi.refine_steps needs a differentiable rollout model; {rollout!r} is not "
                              "(use refine_steps=0)")
        if self.config.compile and not default:
            raise ConfigError("mppi.compile applies to the built-in contact model and eq. (3) only; "
                              "compile a custom rollout model yourself")
        self._cost_fn: Callable = sample_cost if default else make_cost_fn(rollout, self.terms, eq3=eq3)
        if self.config.compile:
            self._cost_fn = torch.compile(sample_cost, dynamic=False)

    @property
    def plan(self) -> torch.Tensor | None:
        """The current plan ``(B, H, 3)`` [m] (None before the first step)."""
        return self._plan

    def reset(self, plan: torch.Tensor | None = None, *, seed: int | None = None) -> None:
        """Forget the plan (or set it to ``plan`` ``(B, H, 3)``); optionally reseed."""
        self._plan = None if plan is None else self._checked_plan(plan)
        self._next_temperature = None
        if seed is not None:
            self.config = _replace_seed(self.config, seed)
            self._generators.clear()
        elif plan is None:
            self._generators.clear()

    def warm_start(self, plan: torch.Tensor) -> None:
        """Replace the stored plan ``(B, H, 3)`` (the next step shifts it), keeping the
        generator and the adaptive temperature (e.g. after an override of the action)."""
        self._plan = self._checked_plan(plan)

    def _checked_plan(self, plan: torch.Tensor) -> torch.Tensor:
        if plan.ndim != 3 or plan.shape[1:] != (self.config.horizon, 3):
            raise ShapeError(f"plan must be (B, {self.config.horizon}, 3), got {tuple(plan.shape)}")
        return plan.detach().clone()

    def _generator(self, device: torch.device) -> torch.Generator:
        key = str(device)
        gen = self._generators.get(key)
        if gen is None:
            gen = torch.Generator(device=device)
            gen.manual_seed(self.config.seed)
            self._generators[key] = gen
        return gen

    def step(
        self,
        state: ContactState,
        params: CostParams,
        action_prior: torch.Tensor | None = None,
        *,
        nominal: torch.Tensor | None = None,
        action_map: torch.Tensor | None = None,
    ) -> MPPIResult:
        """One control step for B problems.

        Args:
            state: :class:`ContactState` of batch B (its dtype/device set the computation's).
            params: :class:`CostParams` of batch B or 1.
            action_prior: ``(B, 3)`` or ``(3,)`` the phase's action prior [m per step];
                default zeros.
            nominal: optional ``(B, H, 3)`` plan to use instead of the stored one shifted
                (it may require grad: the result is then differentiable in it).
            action_map: optional ``(B, 3, 3)`` map from the plan's space to the actions
                (see :func:`mppi_step`); the prior and the stored plan are in the plan's space.
        """
        inputs = self.prepare(state, params, action_prior, nominal=nominal)
        result = None
        plan = inputs.plan
        for _ in range(self.config.iterations):
            result = mppi_step(
                plan, inputs.prior, state, params,
                noise_l=self._noise_l, max_offset=inputs.bound,
                num_samples=self.config.num_samples, num_warm=self.config.num_warm,
                temperature=inputs.temperature, include_nominal=self.config.include_nominal,
                generator=inputs.generator, cost_fn=self._cost_fn, action_map=action_map,
            )
            plan = result.plan
        assert result is not None
        return self.commit(result, state, params, inputs.bound, action_map=action_map)

    def prepare(
        self,
        state: ContactState,
        params: CostParams,
        action_prior: torch.Tensor | None = None,
        *,
        nominal: torch.Tensor | None = None,
    ) -> MPPIInputs:
        """The first half of :meth:`step`: this step's nominal plan, clamped prior, bound,
        temperature and generator (arguments as in :meth:`step`). A caller that batches
        several controllers into one :func:`mppi_step` (each drawing its noise from its own
        :attr:`MPPIInputs.generator`) calls this, then :meth:`commit` with its rows."""
        cfg = self.config
        b = state.batch_size
        dt, dev = state.x_ee.dtype, state.x_ee.device
        if action_prior is None:
            prior = torch.zeros(b, 3, dtype=dt, device=dev)
        else:
            prior = action_prior.to(dtype=dt, device=dev).reshape(-1, 3).expand(b, 3)
        bound = self._max_offset.to(dtype=dt, device=dev)
        prior = torch.clamp(prior, -bound, bound)
        if params.batch_size not in (1, b):
            raise ShapeError(f"params has batch {params.batch_size}, state has batch {b}")
        if nominal is not None:
            if nominal.shape != (b, cfg.horizon, 3):
                raise ShapeError(f"nominal must be ({b}, {cfg.horizon}, 3), got {tuple(nominal.shape)}")
            plan = nominal
        elif (self._plan is None or self._plan.shape[0] != b or self._plan.dtype != dt
              or self._plan.device != dev):
            plan = prior.unsqueeze(1).expand(b, cfg.horizon, 3)
        else:
            plan = shift_plan(self._plan, prior)
        return MPPIInputs(plan=plan, prior=prior, bound=bound,
                          temperature=self._temperature(b, dt, dev), generator=self._generator(dev))

    def commit(self, result: MPPIResult, state: ContactState, params: CostParams,
               bound: torch.Tensor, *, next_temperature: list[float] | None = None,
               action_map: torch.Tensor | None = None) -> MPPIResult:
        """The second half of :meth:`step`: the optional gradient refinement (not with an
        ``action_map``), then keep the plan and (adaptive mode) the next temperature from
        ``result``'s costs, or ``next_temperature`` when the caller computed it
        (:func:`adaptive_temperatures`)."""
        cfg = self.config
        if cfg.refine_steps > 0 and action_map is None:
            refined = refine_plan(result.plan, state, params, steps=cfg.refine_steps,
                                  step_size=cfg.refine_step_size, max_offset=bound,
                                  cost_fn=self._cost_fn)
            result = result._replace(plan=refined, action=refined[:, 0])
        self._plan = result.plan.detach()
        if cfg.temperature_mode is TemperatureMode.ADAPTIVE:
            if next_temperature is not None:
                self._next_temperature = list(next_temperature)
            else:
                costs = result.costs.detach()
                self._next_temperature = [adaptive_temperature(costs[i], cfg.target_ess, cfg.temperature)
                                          for i in range(costs.shape[0])]
        return result

    @property
    def noise_factor(self) -> torch.Tensor:
        """``L`` (3, 3) float64 with ``L L^T = Sigma_u`` (what :func:`mppi_step` takes)."""
        return self._noise_l

    def _temperature(self, b: int, dtype: torch.dtype, device: torch.device) -> float | torch.Tensor:
        """This step's lambda: the configured one, or the adaptive one the previous step's
        costs gave (per problem; the configured one on the first step or after a batch change)."""
        nxt = self._next_temperature
        if self.config.temperature_mode is TemperatureMode.FIXED or nxt is None or len(nxt) != b:
            return self.config.temperature
        if b == 1:
            return nxt[0]
        return torch.tensor(nxt, dtype=dtype, device=device)

    @property
    def next_temperature(self) -> list[float] | None:
        """The lambda per problem the next step will use (adaptive mode), else None."""
        return None if self._next_temperature is None else list(self._next_temperature)

    def predict(self, state: ContactState, params: CostParams, plan: torch.Tensor | None = None):
        """Roll a plan ``(B, H, 3)`` (default: the stored one) through the model.

        Returns ``(positions (B, H, 3) [m], terms CostTerms of (B, H))`` for logging.
        """
        plan = self._plan if plan is None else plan
        if plan is None:
            raise ShapeError("no plan yet: call step() first or pass plan=")
        pos = rollout_positions(state, params.normal.expand(state.batch_size, 3), plan.unsqueeze(1))
        terms = cost_terms(pos, params, state.x_contact, state.sigma_hat)
        return pos[:, 0], CostTerms(*(None if t is None else t[:, 0] for t in terms))


def _replace_seed(config: MPPIConfig, seed: int) -> MPPIConfig:
    from dataclasses import replace

    return replace(config, seed=seed)


def row_index(rows: Sequence[int]) -> slice | list[int]:
    """An index of ``rows`` for tensors and arrays with a leading row dim: a slice (a view,
    no gather) when the rows are a contiguous ascending range, else the list."""
    rows = list(rows)
    if rows and rows == list(range(rows[0], rows[0] + len(rows))):
        return slice(rows[0], rows[0] + len(rows))
    return rows


class MPPIRows:
    """B independent MPPI problems of one configuration, stepped together or in any subset.

    Each row keeps its own plan, its own adaptive temperature and its own noise stream
    (a generator seeded with the row's seed), so a row's step is what it would be alone:
    which rows share a call, and how many, does not change its numbers. This is the MPPI of
    :class:`~forte_torch.control.ForceController`; :class:`EnergyAwareMPPI` is the shell
    for one problem batch sharing one generator.

    Args:
        config: the :class:`MPPIConfig` every row shares (its ``seed`` is unused).
        seeds: one noise seed per row (B = ``len(seeds)``).
        rollout, terms, eq3: the cost, as in :class:`EnergyAwareMPPI`.
    """

    def __init__(self, config: MPPIConfig, seeds: Sequence[int], *, rollout: RolloutModel | None = None,
                 terms: Mapping[str, CostTerm] | None = None, eq3: bool = True) -> None:
        if len(seeds) < 1:
            raise ShapeError("MPPIRows needs at least one row (one seed per row)")
        self._shell = EnergyAwareMPPI(config, rollout=rollout, terms=terms, eq3=eq3)
        self.config = config
        self.dtype = torch.float64 if config.dtype == "float64" else torch.float32
        self._generators = []
        for s in seeds:
            g = torch.Generator()
            g.manual_seed(int(s))
            self._generators.append(g)
        b = len(seeds)
        self._plan = torch.zeros(b, config.horizon, 3, dtype=self.dtype)
        self._has_plan = torch.zeros(b, dtype=torch.bool)
        self._temperature: list[float | None] = [None] * b

    @property
    def batch_size(self) -> int:
        return len(self._generators)

    @property
    def noise_factor(self) -> torch.Tensor:
        """``L`` (3, 3) float64 with ``L L^T = Sigma_u``."""
        return self._shell.noise_factor

    @property
    def max_offset(self) -> torch.Tensor:
        """(3,) the action bound [m]."""
        return self._shell._max_offset

    @property
    def plan(self) -> torch.Tensor:
        """(B, H, 3) every row's stored plan (rows with none yet hold zeros)."""
        return self._plan

    def temperature(self, rows: Sequence[int]) -> torch.Tensor:
        """(R,) this step's lambda of ``rows``: the configured one, or in adaptive mode the
        one the row's previous costs gave."""
        fixed = self.config.temperature_mode is TemperatureMode.FIXED
        t0 = self.config.temperature
        return torch.tensor([t0 if fixed or self._temperature[r] is None else self._temperature[r]
                             for r in rows], dtype=self.dtype)

    def warm_start(self, rows: Sequence[int], plan: torch.Tensor) -> None:
        """Replace the stored plans of ``rows`` with ``plan`` (R, H, 3); the next step shifts
        them. The generators and temperatures are kept."""
        if plan.shape != (len(rows), self.config.horizon, 3):
            raise ShapeError(f"plan must be ({len(rows)}, {self.config.horizon}, 3), got {tuple(plan.shape)}")
        idx = row_index(rows)
        self._plan[idx] = plan.detach().to(self.dtype)
        self._has_plan[idx] = True

    def step(self, rows: Sequence[int], state: ContactState, params: CostParams, prior: torch.Tensor, *,
             action_map: torch.Tensor | None = None, map_fit: str = "clip",
             map_mask: torch.Tensor | None = None, noise_l: torch.Tensor | None = None) -> MPPIResult:
        """One MPPI step of ``rows`` (R of them): ``state`` and ``params`` of batch R,
        ``prior`` (R, 3) [m per step], ``action_map`` (R, 3, 3) or None (see
        :func:`mppi_step`); ``noise_l`` (R, 3, 3) one noise factor per row (None: the
        configured one). Returns the batched result (R rows) and keeps each row's plan and
        next temperature."""
        cfg = self.config
        r = len(rows)
        if state.batch_size != r or params.batch_size != r or prior.shape != (r, 3):
            raise ShapeError(f"MPPIRows.step: {r} rows need state and params of batch {r} and a ({r}, 3) "
                             f"prior; got {state.batch_size}, {params.batch_size}, {tuple(prior.shape)}")
        dt = self.dtype
        idx = row_index(rows)
        bound = self.max_offset.to(dt)
        prior = torch.clamp(prior.to(dt), -bound, bound)
        fresh = prior.unsqueeze(1).expand(r, cfg.horizon, 3)
        plan = torch.where(self._has_plan[idx].reshape(r, 1, 1), shift_plan(self._plan[idx], prior), fresh)
        temperature = self.temperature(rows)
        shape = (1, cfg.num_samples, cfg.horizon, 3)
        result = None
        for _ in range(cfg.iterations):
            noise = torch.cat([torch.randn(shape, generator=self._generators[i], dtype=dt) for i in rows])
            result = mppi_step(plan, prior, state, params, max_offset=bound,
                               noise_l=self.noise_factor if noise_l is None else noise_l,
                               num_samples=cfg.num_samples, num_warm=cfg.num_warm, temperature=temperature,
                               include_nominal=cfg.include_nominal, cost_fn=self._shell._cost_fn,
                               noise=noise, action_map=action_map, map_fit=map_fit,
                               map_mask=map_mask)
            plan = result.plan
        assert result is not None
        if cfg.refine_steps > 0 and action_map is None:
            refined = refine_plan(result.plan, state, params, steps=cfg.refine_steps,
                                  step_size=cfg.refine_step_size, max_offset=bound,
                                  cost_fn=self._shell._cost_fn)
            result = result._replace(plan=refined, action=refined[:, 0])
        self._plan[idx] = result.plan.detach()
        self._has_plan[idx] = True
        if cfg.temperature_mode is TemperatureMode.ADAPTIVE:  # (one row: the 1-D bisection, the same steps)
            nxt = ([adaptive_temperature(result.costs[0].detach(), cfg.target_ess, cfg.temperature)] if r == 1
                   else adaptive_temperatures(result.costs, [cfg.target_ess] * r, [cfg.temperature] * r))
            for i, t in zip(rows, nxt, strict=True):
                self._temperature[i] = t
        return result
