"""The force controller: the estimator, the MPPI and its temperature policy, as one stage.

One control step of the loop calls, in order:

    reading = controller.sense(normal, delta, force)     # depth, F_n, contact, update gate
    controller.estimate(force, delta, reading)           # eq. (2) only in contact
    action, log = controller.act(x_ee, x_contact, params, prior, robot)

The controller predicts force from its own estimate Sigma_hat, never from the true k. It
knows the robot only through the controller stiffness Lambda*Kp
(:func:`~forte_torch.control.task_stiffness`), recomputed every ``kc_every`` steps from the
Jacobian and mass matrix the caller provides.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from forte_torch.control.config import ControllerConfig, MPPIConfig, OSCConfig
from forte_torch.control.cost import CostParams
from forte_torch.control.models import make_rollout
from forte_torch.control.mppi import EnergyAwareMPPI
from forte_torch.control.osc import task_stiffness
from forte_torch.control.rollout import ContactState, osc_settling_fraction
from forte_torch.estimation.config import EstimatorConfig
from forte_torch.estimation.estimator import update_function

__all__ = ["ContactReading", "ForceController"]


@dataclass(frozen=True)
class ContactReading:
    """What one force reading says along the contact normal.

    Attributes:
        depth: penetration ``n . delta`` [m] (positive past the surface).
        f_n: normal force ``n . F`` [N] (may be negative or NaN: a raw reading).
        in_contact: depth and F_n both past the gate thresholds.
        gate: whether the estimator may update (in contact, or past the surface with a
            predicted force above the threshold under ``update_on_prediction``).
    """

    depth: float
    f_n: float
    in_contact: bool
    gate: bool


def _scalar(x: torch.Tensor) -> float:
    return float(x.detach())


class ForceController:
    """Owns Sigma_hat, the estimator update, the MPPI (with its temperature policy) and K_c.

    Args:
        estimator, mppi, control, osc: the component configurations.
        sigma0: (3, 3) initial Sigma_hat [N/m] (float64).
    """

    def __init__(self, *, estimator: EstimatorConfig, mppi: MPPIConfig, control: ControllerConfig,
                 osc: OSCConfig, sigma0: torch.Tensor) -> None:
        self.estimator_config = estimator
        self.config = control
        self._update = update_function(estimator)
        self.mppi = EnergyAwareMPPI(mppi, rollout=make_rollout(mppi))
        self.dtype = torch.float64 if mppi.dtype == "float64" else torch.float32
        self.osc = osc
        self.alpha = control.alpha if control.alpha is not None else osc_settling_fraction(
            mppi.dt, kp=osc.kp, damping_ratio=osc.damping_ratio)
        self.sigma = sigma0.to(torch.float64)
        self._kc: torch.Tensor | None = None
        self._step = 0
        self._over = 0
        self.backing_off = False
        self.backoffs = 0
        self._band = (0.0, 0.0)
        self._past_surface = False
        self._latched = False
        self._last_f = 0.0
        self._pushing = False
        self._backoff_steps = 0
        self._backoff_target = 0.0

    # ---- sense and estimate
    def sense(self, normal: torch.Tensor, delta: torch.Tensor, force: torch.Tensor) -> ContactReading:
        """Read depth and F_n along ``normal`` and decide contact and the update gate."""
        c = self.config
        depth = float(normal @ delta)
        f_n = float(normal @ force)
        in_contact = depth > c.contact_depth_m and f_n > c.contact_force_N
        gate = in_contact
        if not gate and c.update_on_prediction and depth > c.contact_depth_m:
            gate = float(normal @ (self.sigma @ delta)) > c.contact_force_N
        return ContactReading(depth=depth, f_n=f_n, in_contact=in_contact, gate=gate)

    def estimate(self, force: torch.Tensor, delta: torch.Tensor, reading: ContactReading) -> bool:
        """One estimator update when the gate is open; returns whether Sigma_hat moved."""
        if not reading.gate:
            return False
        res = self._update(self.sigma, force, delta)
        self.sigma = res.stiffness
        return bool(res.updated)

    def reset_estimate(self, sigma: torch.Tensor) -> None:
        """Replace Sigma_hat (a revision that re-initialises it to the new prior)."""
        self.sigma = sigma.to(torch.float64)

    def press_stiffness(self, normal: torch.Tensor) -> float:
        """``n^T Sigma_hat n`` [N/m]."""
        return float(normal @ self.sigma @ normal)

    # ---- the force safety layer
    def guard(self, reading: ContactReading, band: tuple[float, float]) -> bool:
        """Update the safety layer with this step's reading and the phase band [N]; returns
        True on the step it engages (a new back-off). A NaN reading changes nothing."""
        if not self.config.safety or reading.f_n != reading.f_n:
            return False
        lo, hi = sorted(band)
        over = hi > 0 and reading.f_n > self.config.safety_factor * hi
        self._over = self._over + 1 if over else 0
        if self.backing_off and reading.f_n <= hi:
            self.backing_off = False
        engaged = not self.backing_off and self._over >= self.config.safety_steps
        self._last_f = reading.f_n
        if not self.backing_off:
            self._backoff_steps = 0
        if engaged:
            self.backing_off = True
            self.backoffs += 1
            self._latched = True  # after an over-force, every later push is capped
        self._band = (lo, hi)
        self._past_surface = reading.depth > self.config.contact_depth_m
        return engaged

    def _cap(self, action: torch.Tensor, normal: torch.Tensor) -> tuple[torch.Tensor, bool]:
        """Past the surface, limit the push along n so that the quasi-static force it asks
        for, K_c u, stays at or below ``safety_factor`` x F_max."""
        capping = self.config.safety and (self.config.safety_cap or self._latched)
        if not (capping and self._past_surface) or self._kc is None:
            return action, False
        hi = self._band[1]
        k_n = float(normal @ self._kc @ normal)
        if hi <= 0 or k_n <= 0:
            return action, False
        cap = self.config.safety_factor * hi / k_n
        u_n = float(normal @ action)
        if u_n <= cap:
            return action, False
        return action - (u_n - cap) * normal, True

    def _backoff_action(self, normal: torch.Tensor) -> torch.Tensor:
        """Command the middle of the phase band along n through K_c (a retreat from an
        over-force): u = n F_mid / (n^T K_c n). While the force stays above F_max after the
        first back-off step (the contact does not give: friction, a stuck body), the
        commanded force is lowered by the excess each step, down to zero."""
        assert self._kc is not None
        lo, hi = self._band
        k_n = float(normal @ self._kc @ normal)
        mid = 0.5 * (lo + hi)
        if self._backoff_steps > 0 and self._last_f == self._last_f and self._last_f > hi:
            self._backoff_target = max(0.0, self._backoff_target - (self._last_f - hi))
        else:
            self._backoff_target = mid
        self._backoff_steps += 1
        return normal * (self._backoff_target / max(k_n, 1e-6))

    # ---- act
    def push_map(self, normal: torch.Tensor) -> torch.Tensor:
        """``M = k_n K_c^-1`` (3, 3), ``k_n = n^T K_c n``: the offset ``u = M v`` commands the
        quasi-static force ``K_c u = k_n v``, along the push ``v``.

        The OSC's force at rest is ``K_c u`` with ``K_c = Lambda Kp``; where the arm's
        task-space inertia is coupled, an offset along n commands a force that leans off n
        (at the box scenes' contact pose a +x offset pushes 39 degrees downward and an
        upward offset pulls the hand off the face). Sampling pushes instead of offsets
        decouples the normal force from the push along the face.
        """
        assert self._kc is not None
        kc = self._kc.to(torch.float64)
        n = normal.to(torch.float64)
        return float(n @ kc @ n) * torch.linalg.inv(kc)

    def act(self, x_ee: torch.Tensor, x_contact: torch.Tensor, params: CostParams,
            prior: torch.Tensor, *, jacobian: Callable[[], torch.Tensor],
            mass_matrix: Callable[[], torch.Tensor], push: bool = False,
            ) -> tuple[torch.Tensor, dict[str, Any]]:
        """One MPPI step with Sigma_hat; returns the action (3,) [m] and its log record.

        With ``push`` the plan, the prior and the samples are pushes (:meth:`push_map`),
        for a hand the contact holds in place. While the safety layer backs off, the MPPI
        still runs (its warm start is set to the back-off, so it resumes from there) but
        the back-off is the action. ``jacobian`` and ``mass_matrix`` are called only when
        K_c is due (every ``kc_every`` calls).
        """
        params = self.apply_weights(params)
        amap = self.begin_act(params, prior, push=push, jacobian=jacobian, mass_matrix=mass_matrix)
        state = ContactState.create(x_ee=x_ee, x_contact=x_contact, sigma_hat=self.sigma,
                                    k_c=self._kc, alpha=self.alpha, dtype=self.dtype)
        result = self.mppi.step(state, params, prior.to(self.dtype),
                                action_map=None if amap is None else amap.to(self.dtype).unsqueeze(0))
        w = result.weights[0]
        log = {
            "cost_terms": {name: _scalar((w * term[0]).sum())
                           for name, term in result.cost_terms.named().items()},
            "expected_cost": _scalar(result.expected_cost[0]),
            "ess": _scalar(result.ess[0]), "valid": bool(result.valid[0]),
            "temperature": float(result.temperature[0]) if result.temperature is not None
            else self.mppi.config.temperature,
            **({"push": True} if push else {}),
        }
        return self.finish_act(result.action[0], params, log, amap)

    def apply_weights(self, params: CostParams) -> CostParams:
        """``params`` with ``control.cost_weights`` (lambda_E, rho, gamma) in place of the
        plan's, where the plan regulates force (rho > 0 or gamma > 0); unchanged without."""
        w = self.config.cost_weights
        if w is None:
            return params
        regulates = (params.rho > 0) | (params.gamma > 0)
        if not bool(regulates.any()):
            return params
        dt = params.rho.dtype
        return dataclasses.replace(
            params,
            lambda_e=torch.where(regulates, torch.tensor(w[0], dtype=dt), params.lambda_e),
            rho=torch.where(regulates, torch.tensor(w[1], dtype=dt), params.rho),
            gamma=torch.where(regulates, torch.tensor(w[2], dtype=dt), params.gamma))

    @property
    def controller_stiffness(self) -> torch.Tensor | None:
        """K_c (3, 3) [N/m] in force (None before the first :meth:`act`)."""
        return self._kc

    def begin_act(self, params: CostParams, prior: torch.Tensor, *, push: bool,
                  jacobian: Callable[[], torch.Tensor],
                  mass_matrix: Callable[[], torch.Tensor]) -> torch.Tensor | None:
        """The bookkeeping before one MPPI step (also what a batched runner calls per row):
        refresh K_c when due, count the step, and return the push map (None without
        ``push``); a switch between offsets and pushes restarts the stored plan from the
        prior."""
        if self._kc is None or self._step % self.config.kc_every == 0:
            self._kc = task_stiffness(jacobian(), mass_matrix(), self.osc.kp)
        self._step += 1
        normal0 = params.normal.reshape(-1, 3)[0].to(torch.float64)
        amap = self.push_map(normal0) if push else None
        if push != self._pushing:  # the stored plan changes meaning: restart from the prior
            self.mppi.warm_start(prior.to(self.dtype).reshape(1, 1, 3).expand(
                1, self.mppi.config.horizon, 3))
            self._pushing = push
        return amap

    def finish_act(self, mppi_action: torch.Tensor, params: CostParams, log: dict[str, Any],
                   amap: torch.Tensor | None) -> tuple[torch.Tensor, dict[str, Any]]:
        """The safety layer after the MPPI step: the back-off while it backs off (the
        MPPI's warm start set to it), else the MPPI's action (3,), capped when latched."""
        normal = params.normal.reshape(-1, 3)[0].to(torch.float64)
        if self.backing_off:
            action = self._backoff_action(normal)
            h = self.mppi.config.horizon
            plan0 = action if amap is None else torch.linalg.solve(amap, action)
            self.mppi.warm_start(plan0.to(self.dtype).reshape(1, 1, 3).expand(1, h, 3))
            log["safety_backoff"] = True
            return action, log
        action, capped = self._cap(mppi_action.to(torch.float64), normal)
        if capped:
            log["safety_cap"] = True
        return action, log
