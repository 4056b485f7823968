"""The force controller: the estimator, the MPPI and its temperature policy, and the force
safety layer, as one stage, over B rows (episodes, or plan candidates) at once.

One control step of the loop, per row ``r`` then for the rows together:

    reading = controller.sense(normal, delta, force, row=r)   # depth, F_n, contact, update gate
    controller.estimate(force, delta, reading, row=r)          # eq. (2) only in contact
    engaged = controller.guard(rows, f_n, depth, bands)        # the safety layer, (R,) masks
    actions, logs = controller.act(rows, x_ee, x_contact, params, priors, push=..., robot=...)

Row state is held as arrays with a leading B dim: Sigma_hat ``(B, 3, 3)`` and the controller
stiffness K_c ``(B, 3, 3)`` as tensors (K_c refreshed, for the rows due, every ``kc_every``
steps from the Jacobian and mass matrix the caller provides), the safety layer's counters,
latches and band ``(B,)`` as NumPy arrays (a dozen elementwise operations on a few rows a
step: NumPy's per-call overhead on small arrays is below torch's, and the arithmetic is the same IEEE
operations), and in :class:`~forte_torch.control.mppi.MPPIRows` each row's plan, adaptive
temperature and seeded noise stream. :meth:`act` works on any subset of rows (finished rows
leave the batch), and a row's numbers do not depend on which rows share the call: every
per-row quantity is computed elementwise or with one matrix per row (no BLAS reductions
whose order could depend on the batch).

The estimator update is the one per-row call (:meth:`estimate`): it takes a Python-float
path for a single reading, bit-identical to what one episode computes alone.

The controller predicts force from its own estimate Sigma_hat, never from the true k. It
knows the robot only through K_c = Lambda*Kp (:func:`~forte_torch.control.task_stiffness`).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from forte_torch.control.config import ControllerConfig, MPPIConfig, OSCConfig
from forte_torch.control.cost import CostParams
from forte_torch.control.models import make_rollout
from forte_torch.control.mppi import MPPIRows, fit_box, row_index
from forte_torch.control.osc import task_stiffness
from forte_torch.control.rollout import ContactState, osc_settling_fraction
from forte_torch.estimation.config import EstimatorConfig
from forte_torch.estimation.estimator import update_function
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = ["ContactReading", "ControllerRow", "ForceController"]

#: The force filter measures the sensor's noise on the last this many free-hand readings
#: (and starts once it has ``_NOISE_MIN`` of them).
_NOISE_WINDOW = 40
_NOISE_MIN = 8

#: ``robot(row) -> (J (6, 7), M (7, 7))``: the arm model of one controller row, read only
#: when that row's K_c is due.
RobotModel = Callable[[int], tuple[torch.Tensor, torch.Tensor]]


@dataclass(frozen=True)
class ContactReading:
    """What one force reading says along the contact normal.

    Attributes:
        depth: penetration ``n . delta`` [m] (positive past the surface).
        f_n: normal force ``n . F`` [N] as the loop reads it: the force filter's estimate
            (``control.force_filter``; the raw reading while the sensor shows no noise). May
            be negative, or NaN for a NaN reading.
        in_contact: depth and F_n both past the gate thresholds.
        gate: whether the estimator may update (in contact, or past the surface with a
            predicted force above the threshold under ``update_on_prediction``; never off
            the face).
        on_face: the hand is over the face it presses.
        f_raw: the raw ``n . F`` [N] where the force filter changed it (None: ``f_n`` is
            the raw reading).
        clear: the hand is at least ``control.noise_clearance_m`` clear of the surface
            (under ``control.force_filter``): the force there is taken to be zero, its
            readings measure the sensor's noise, and a force trigger does not fire on them.
    """

    depth: float
    f_n: float
    in_contact: bool
    gate: bool
    on_face: bool = True
    f_raw: float | None = None
    clear: bool = False

    @property
    def f_sensed(self) -> float:
        """The raw reading ``n . F`` [N] (``f_n`` where no filter acted)."""
        return self.f_n if self.f_raw is None else self.f_raw


def _dot(a: Any, b: Any) -> Any:
    """Row-wise ``a . b`` of (R, 3) arrays (tensors or NumPy), in a fixed order: elementwise
    operations only, so a row's value does not depend on the batch or the library."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _quad(n: Any, k: Any) -> Any:
    """Row-wise ``n^T K n`` of (R, 3) and (R, 3, 3) arrays, in a fixed order."""
    kn = k[:, :, 0] * n[:, 0:1] + k[:, :, 1] * n[:, 1:2] + k[:, :, 2] * n[:, 2:3]   # (R, 3)
    return _dot(n, kn)


def _np(x: Any) -> np.ndarray:
    """A float64 NumPy view (or copy) of a tensor, array or list."""
    if isinstance(x, torch.Tensor):
        return x.detach().to(torch.float64).numpy()
    return np.asarray(x, dtype=np.float64)


def noise_variance(readings: np.ndarray) -> float:
    """The variance [N^2] of white noise on ``readings`` (T,) of a force that is constant
    but for rare steps: half the mean squared successive difference, over the differences
    within 3 sigma of the median's estimate (a step, such as a touch, is dropped), corrected
    for that truncation (E[chi2_1 | chi2_1 <= 9] = 0.9707). 0 for a constant signal."""
    d2 = np.diff(np.asarray(readings, dtype=np.float64)) ** 2
    if d2.size == 0:
        return 0.0
    scale = float(np.median(d2)) / 0.4549   # 2 sigma^2, from the median of chi2_1
    kept = d2[d2 <= 9.0 * scale]
    if scale <= 0.0 or kept.size == 0:
        return 0.0
    return float(kept.mean()) / (2.0 * 0.9707)


class ForceController:
    """Sigma_hat, the estimator update, the MPPI (with its temperature policy), K_c and the
    safety layer of B rows sharing one configuration.

    Args:
        estimator, mppi, control, osc: the component configurations (shared by the rows).
        sigma0: (3, 3) or (B, 3, 3) initial Sigma_hat [N/m].
        seeds: one MPPI noise seed per row (default: ``mppi.seed`` for every row).
    """

    def __init__(self, *, estimator: EstimatorConfig, mppi: MPPIConfig, control: ControllerConfig,
                 osc: OSCConfig, sigma0: torch.Tensor, seeds: Sequence[int] | None = None) -> None:
        sigma = torch.as_tensor(sigma0, dtype=torch.float64)
        if sigma.ndim == 2:
            sigma = sigma.unsqueeze(0)
        if sigma.ndim != 3 or sigma.shape[1:] != (3, 3):
            raise ShapeError(f"sigma0 must be (3, 3) or (B, 3, 3) [N/m], got {tuple(sigma.shape)}")
        b = sigma.shape[0]
        seeds = [mppi.seed] * b if seeds is None else [int(s) for s in seeds]
        if len(seeds) != b:
            raise ConfigError(f"ForceController: {len(seeds)} seeds for {b} rows (one per row, or none)")
        self.estimator_config = estimator
        self.config = control
        self.osc = osc
        self._update = update_function(estimator)
        self.mppi = MPPIRows(mppi, seeds, rollout=make_rollout(mppi))
        self.dtype = self.mppi.dtype
        self.alpha = control.alpha if control.alpha is not None else osc_settling_fraction(
            mppi.dt, kp=osc.kp, damping_ratio=osc.damping_ratio)
        self.sigma = sigma.clone()                       # (B, 3, 3) Sigma_hat [N/m]
        self._kc = torch.zeros(b, 3, 3, dtype=torch.float64)  # (B, 3, 3) K_c [N/m]
        self._held_kc = False                            # K_c given, never refreshed
        self._has_kc = np.zeros(b, dtype=bool)
        self._steps = np.zeros(b, dtype=np.int64)        # act calls per row
        self._since_set = np.zeros(b, dtype=np.int64)    # estimator updates since Sigma_hat was set
        self._pushing = np.zeros(b, dtype=bool)
        self._push_steps = np.zeros(b, dtype=np.int64)  # consecutive act calls in pushes
        self._landing = np.zeros((b, 3))                 # the EE where the row's first push began
        self._landed = np.zeros(b, dtype=bool)
        self._since_landing = np.zeros(b, dtype=np.int64)  # holding steps since the landing
        # the safety layer
        self._over = np.zeros(b, dtype=np.int64)         # consecutive over-force readings
        self.backing_off = np.zeros(b, dtype=bool)
        self.backoffs = np.zeros(b, dtype=np.int64)
        self._latched = np.zeros(b, dtype=bool)          # an over-force happened: cap every push
        self._band = np.zeros((b, 2))                    # the phase band (lo, hi) [N]
        self._past_surface = np.zeros(b, dtype=bool)
        self._last_f = np.zeros(b)
        self._backoff_steps = np.zeros(b, dtype=np.int64)
        self._backoff_target = np.zeros(b)
        # the force filter (control.force_filter): per-row state, and the free-hand readings
        # the sensor's noise is measured on
        self._f_hat = np.zeros(b)
        self._f_var = np.zeros(b)
        self._f_depth = np.full(b, np.nan)               # the last filtered reading's depth
        self._free: list[deque[float]] = [deque(maxlen=_NOISE_WINDOW + 1) for _ in range(b)]
        self._noise_var = np.zeros(b)

    @property
    def batch_size(self) -> int:
        return self.sigma.shape[0]

    def row(self, r: int) -> ControllerRow:
        """The per-row view of row ``r`` (what one episode holds)."""
        if not 0 <= r < self.batch_size:
            raise ShapeError(f"row {r} is outside this controller's {self.batch_size} rows")
        return ControllerRow(self, r)

    # ---- sense and estimate (one row, one reading)
    def sense(self, normal: torch.Tensor, delta: torch.Tensor, force: torch.Tensor, *,
              row: int = 0, on_face: bool = True, free: bool = True) -> ContactReading:
        """Read depth and F_n along ``normal`` and decide contact and the update gate. Off
        the face (``on_face`` False: the hand slid past its edge) the gate stays shut: a
        reading there is not the face's stiffness. ``free``: a reading with the hand clear
        of the surface is a free hand's (False where the hand carries a body to the face,
        as on the box scenes: the force filter then neither measures the noise nor marks
        a reading ``clear``)."""
        c = self.config
        depth = float(normal @ delta)
        f_n = float(normal @ force)
        f_raw = None
        clear = c.force_filter and free and depth < -c.noise_clearance_m
        if c.force_filter and f_n == f_n:
            filtered = self._filter(row, f_n, depth, normal, clear)
            if filtered != f_n:
                f_n, f_raw = filtered, f_n
        in_contact = depth > c.contact_depth_m and f_n > c.contact_force_N
        gate = in_contact
        if not gate and c.update_on_prediction and depth > c.contact_depth_m:
            gate = float(normal @ (self.sigma[row] @ delta)) > c.contact_force_N
        return ContactReading(depth=depth, f_n=f_n, in_contact=in_contact, gate=gate and on_face,
                              on_face=on_face, f_raw=f_raw, clear=clear)

    def _filter(self, row: int, f_n: float, depth: float, normal: torch.Tensor, clear: bool) -> float:
        """One step of the force filter of ``row``; the filtered F_n [N].

        The sensor's noise variance R is measured where the true force is known to be
        zero: on the readings with the hand at least ``control.noise_clearance_m`` clear of
        the surface (``clear``), over the last :data:`_NOISE_WINDOW` of them
        (:func:`noise_variance`). While R is zero (a noiseless sensor, as in every scene
        without the fault) the reading passes through unchanged. Otherwise a scalar Kalman
        filter tracks F_n: the prediction adds ``n^T Sigma_hat n`` times the change in
        penetration past the surface, with a process noise of ``force_filter_q`` [N] per
        step plus ``force_filter_rel`` of the predicted change (the estimate's error).
        """
        c = self.config
        if clear:
            free = self._free[row]
            free.append(f_n)
            if len(free) >= _NOISE_MIN:
                self._noise_var[row] = noise_variance(np.asarray(free))
        r = self._noise_var[row]
        last = self._f_depth[row]
        self._f_depth[row] = depth
        if r <= 0.0 or last != last:
            self._f_hat[row], self._f_var[row] = f_n, r
            return f_n
        k_n = float(normal @ self.sigma[row] @ normal)
        step = k_n * (max(depth, 0.0) - max(float(last), 0.0))
        prior = self._f_hat[row] + step
        p = self._f_var[row] + c.force_filter_q ** 2 + (c.force_filter_rel * step) ** 2
        gain = p / (p + r)
        self._f_hat[row] = prior + gain * (f_n - prior)
        self._f_var[row] = (1.0 - gain) * p
        return float(self._f_hat[row])

    def estimate(self, force: torch.Tensor, delta: torch.Tensor, reading: ContactReading, *,
                 row: int = 0) -> bool:
        """One estimator update of ``row`` when the gate is open; whether Sigma_hat moved."""
        if not reading.gate:
            return False
        cfg = self.estimator_config
        eta = cfg.gain(int(self._since_set[row])) if cfg.gain_decay else None
        res = self._update(self.sigma[row].clone(), force, delta, eta=eta)
        self.sigma[row] = res.stiffness
        self._since_set[row] += int(bool(res.updated))
        return bool(res.updated)

    def reset_estimate(self, sigma: torch.Tensor, *, row: int = 0) -> None:
        """Replace a row's Sigma_hat (a revision that re-initialises it to the new prior); its
        gain schedule starts again."""
        self.sigma[row] = sigma.to(torch.float64)
        self._since_set[row] = 0

    def press_stiffness(self, normal: torch.Tensor, *, row: int = 0) -> float:
        """``n^T Sigma_hat n`` [N/m] of one row."""
        return float(normal @ self.sigma[row] @ normal)

    # ---- the controller stiffness
    def hold_stiffness(self, k_c: torch.Tensor) -> None:
        """Fix K_c (B, 3, 3) [N/m] for every row (a surrogate with no arm model: plan
        verification); :meth:`act` then takes no ``robot``."""
        kc = torch.as_tensor(k_c, dtype=torch.float64)
        self._kc = kc.expand(self.batch_size, 3, 3).clone()
        self._has_kc[:] = True
        self._held_kc = True

    @property
    def controller_stiffness(self) -> torch.Tensor:
        """(B, 3, 3) K_c [N/m] (zeros for a row before its first :meth:`act`)."""
        return self._kc

    def _refresh_stiffness(self, rows: Sequence[int], robot: RobotModel | None) -> None:
        """K_c of the rows that are due (never computed, or every ``kc_every`` steps)."""
        if self._held_kc:
            return
        every = self.config.kc_every
        due = [r for r in rows if not self._has_kc[r] or self._steps[r] % every == 0]
        if not due:
            return
        if robot is None:
            raise ConfigError("ForceController.act needs robot= (J and M of each row) to refresh K_c, "
                              "or hold_stiffness() first")
        for r in due:  # each row's J and M come from its own arm; one task_stiffness each
            jac, mass = robot(r)
            self._kc[r] = task_stiffness(jac, mass, self.osc.kp)
            self._has_kc[r] = True

    def push_map(self, normal: torch.Tensor, rows: Sequence[int] | None = None) -> torch.Tensor:
        """``M = k_n K_c^-1`` (R, 3, 3), ``k_n = n^T K_c n``, for ``rows`` (default: all) and
        their normals (R, 3): the offset ``u = M v`` commands the quasi-static force
        ``K_c u = k_n v``, along the push ``v``.

        The OSC's force at rest is ``K_c u`` with ``K_c = Lambda Kp``; where the arm's
        task-space inertia is coupled, an offset along n commands a force that leans off n
        (at the box scenes' contact pose a +x offset pushes 39 degrees downward and an
        upward offset pulls the hand off the face). Sampling pushes instead of offsets
        decouples the normal force from the push along the face.
        """
        kc = self._kc if rows is None else self._kc[row_index(rows)]
        n = normal.to(torch.float64).reshape(-1, 3).expand(kc.shape[0], 3)
        return _quad(n, kc).reshape(-1, 1, 1) * torch.linalg.inv(kc)

    # ---- the force safety layer
    def guard(self, rows: Sequence[int], f_n: Any, depth: Any, band: Any) -> np.ndarray:
        """Update the safety layer of ``rows`` with this step's readings ``f_n`` (R,) [N],
        ``depth`` (R,) [m] and phase bands ``band`` (R, 2) [N] (either order; arrays, tensors
        or lists); the (R,) mask of rows on which a back-off engages. A NaN reading changes
        nothing."""
        r = len(rows)
        if not self.config.safety:
            return np.zeros(r, dtype=bool)
        idx = row_index(rows)
        f = _np(f_n).reshape(r)
        bd = _np(band).reshape(r, 2)
        ok = f == f
        lo, hi = bd.min(-1), bd.max(-1)
        over = (hi > 0) & (f > self.config.safety_factor * hi)
        count = np.where(ok, np.where(over, self._over[idx] + 1, 0), self._over[idx])
        backing = self.backing_off[idx] & ~(ok & (f <= hi))
        engaged = ok & ~backing & (count >= self.config.safety_steps)
        self._over[idx] = count
        self._last_f[idx] = np.where(ok, f, self._last_f[idx])
        self._backoff_steps[idx] = np.where(ok & ~backing, 0, self._backoff_steps[idx])
        self.backing_off[idx] = backing | engaged
        self.backoffs[idx] += engaged
        self._latched[idx] |= engaged
        self._band[idx] = np.where(ok[:, None], np.stack([lo, hi], -1), self._band[idx])
        self._past_surface[idx] = np.where(ok, _np(depth).reshape(r) > self.config.contact_depth_m,
                                           self._past_surface[idx])
        return engaged

    def _backoff(self, idx: Any, normal: np.ndarray) -> np.ndarray:
        """The back-off of rows ``idx`` (R,): command the middle of the phase band along n
        through K_c, ``u = n F_mid / (n^T K_c n)``. While the force stays above F_max after
        the first back-off step (the contact does not give: friction, a stuck body), the
        commanded force is lowered by the excess each step, down to zero."""
        lo, hi = self._band[idx, 0], self._band[idx, 1]
        k_n = _quad(normal, self._kc.numpy()[idx])
        last = self._last_f[idx]
        lower = (self._backoff_steps[idx] > 0) & (last == last) & (last > hi)
        target = np.where(lower, np.maximum(self._backoff_target[idx] - (last - hi), 0.0), 0.5 * (lo + hi))
        self._backoff_target[idx] = target
        self._backoff_steps[idx] += 1
        return normal * (target / np.maximum(k_n, 1e-6))[:, None]

    def _cap(self, idx: Any, action: np.ndarray, normal: np.ndarray,
             held: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Past the surface, limit the push along n so that the normal force it asks for stays
        at or below ``safety_factor`` x F_max; (actions, capped mask).

        Where the face holds the hand (``held``: a contact set's face with ``face_stick``,
        the pad's friction on the box faces), the hand does not slide and the force is the
        quasi-static ``n^T K_c u`` of the whole offset: under the coupled K_c of the box pose an
        upward offset lowers it, and a cap on the offset along n alone left the lift pushing
        up with 0-4 N into the face. Elsewhere (a point target, where the hand may slide
        along the surface) the offset along n is judged, ``k_n u_n``: at k = 1600 on the
        cap's rim the whole-offset reading let 14 of the old loop's over-force steps through
        where this one lets 10. Either way the excess is taken off along n."""
        c = self.config
        if not c.safety:
            return action, np.zeros(action.shape[0], dtype=bool)
        capping = (self._latched[idx] | c.safety_cap) & self._past_surface[idx]
        hi = self._band[idx, 1]
        kc = self._kc.numpy()[idx]
        k_n = _quad(normal, kc)
        # held: the normal part of the quasi-static force of the whole offset, n^T K_c u;
        # else the offset along n, k_n u_n
        kc_u = kc[:, :, 0] * action[:, 0:1] + kc[:, :, 1] * action[:, 1:2] + kc[:, :, 2] * action[:, 2:3]
        whole = held if held is not None else np.zeros(action.shape[0], dtype=bool)
        f_n = np.where(whole, _dot(normal, kc_u), k_n * _dot(normal, action))
        cap = c.safety_factor * hi
        capped = capping & (hi > 0) & (k_n > 0) & (f_n > cap)
        excess = (f_n - cap) / np.where(k_n > 0, k_n, 1.0)
        out = np.where(capped[:, None], action - excess[:, None] * normal, action)
        return out, capped

    def _noise_scale(self, idx: Any, normal: torch.Tensor, pushing: np.ndarray) -> np.ndarray | None:
        """The factor (R,) on the exploration noise of rows ``idx``, or None where it is 1 on
        every row (``control.noise_band_share``).

        A sample's offset noise ``L eps`` moves the normal force within one control step by
        about ``alpha_c k_s / k_n n^T K_c L eps``: ``k_s`` is the series stiffness of the
        estimate ``k = n^T Sigma_hat n`` and the controller's ``k_n = n^T K_c n`` (the
        force once the hand settles), and ``alpha_c = 1 - (1 - alpha)^(1 + k / k_n)`` the
        share of that settling done in one step (the surface's spring beside the
        controller's speeds the OSC's first-order rate ``Kp / Kd`` by ``(k_n + k) / k_n``).
        On a soft spring the offset noise is a small and slow force noise; on rigid contact
        (``k >> k_n``) it is ``K_c`` times the offset at once, several newtons per sample
        against a band a few newtons wide. A pushing row's noise is scaled down so that this
        one-step force noise per sample is at most ``noise_band_share`` of the phase band's
        width. On the spring buttons (band width ``0.6 k d*``) the factor is 1 once Sigma_hat
        has learned k; on a soft spring still read with a stiffer prior it is below 1."""
        share = self.config.noise_band_share
        if share <= 0 or not pushing.any():
            return None
        lo, hi = self._band[idx, 0], self._band[idx, 1]
        kc = self._kc[idx]
        n = normal.reshape(-1, 3).expand(kc.shape[0], 3)
        k_n = np.maximum(_quad(n, kc).numpy(), 1e-9)
        k = np.maximum(_quad(n, self.sigma[idx].to(torch.float64)).numpy(), 0.0)
        k_s = k * k_n / (k + k_n)
        settle = 1.0 - (1.0 - float(self.alpha)) ** (1.0 + k / k_n)
        spread = torch.linalg.norm(self.mppi.noise_factor.to(torch.float64).T @ (kc @ n.unsqueeze(-1)), dim=-2)
        sigma_f = settle * k_s / k_n * spread.reshape(-1).numpy()
        width = hi - lo
        ok = pushing & (hi > 0) & (width > 0) & (sigma_f > 0)
        scale = np.where(ok, np.minimum(1.0, share * width / np.where(sigma_f > 0, sigma_f, 1.0)), 1.0)
        return None if bool((scale >= 1.0).all()) else scale

    def _hold_tangent(self, action: np.ndarray, goal: torch.Tensor, x_ee: torch.Tensor,
                      normal: np.ndarray, push_steps: np.ndarray) -> np.ndarray:
        """``action`` (R, 3) plus ``tangent_gain`` times the offset of ``goal`` (R, 3) or (3,)
        (the point target, or where the push began: ``control.tangent_target``) from the EE
        in the face plane, brought back into the action box along its own direction: the hand is
        position-controlled along the face while the MPPI regulates the force along n. The
        share ramps up over the first ``tangent_ramp_steps`` steps of a push (``push_steps``
        (R,): this one's count, 1 on the first)."""
        err = goal.detach().to(torch.float64).reshape(-1, 3).expand(action.shape[0], 3).numpy() \
            - x_ee.detach().to(torch.float64).numpy()
        err_t = err - _dot(err, normal)[:, None] * normal
        ramp = self.config.tangent_ramp_steps
        share = self.config.tangent_gain * (np.minimum(1.0, push_steps / ramp) if ramp > 0 else 1.0)
        out = torch.from_numpy(action + np.reshape(share, (-1, 1)) * err_t)
        return fit_box(out, self.mppi.max_offset.to(torch.float64)).numpy()

    # ---- act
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

    def act(self, rows: Sequence[int], x_ee: torch.Tensor, x_contact: torch.Tensor,
            params: Sequence[CostParams], prior: torch.Tensor, *, push: Sequence[bool] | torch.Tensor,
            hold: Sequence[bool] | None = None,
            robot: RobotModel | None = None) -> tuple[torch.Tensor, list[dict[str, Any]]]:
        """One MPPI step with Sigma_hat for ``rows`` (R of them); their actions (R, 3) [m]
        and log records.

        Args:
            rows: the controller rows that act this step (call :meth:`guard` first).
            x_ee, x_contact: (R, 3) [m]. params: one batch-1 :class:`CostParams` per row.
            prior: (R, 3) the phases' action priors [m per step].
            push: (R,) plan in pushes (:meth:`push_map`), for a hand the contact holds in
                place; a row that switches restarts its stored plan from the prior.
            robot: each row's J and M, read when its K_c is due (None after
                :meth:`hold_stiffness`).
            hold: (R,) rows on which the tangent hold (``control.tangent_gain``) may act,
                when they push on a point target (None: every such row). The loop passes
                the rows whose EE site is what meets the face.

        Rows are stepped in one MPPI call per set of optional cost fields present (rows that
        push and rows that do not share it, through a row mask; with ``refine_steps`` they
        are split, as the refinement works on offsets). While the safety layer backs a
        row off, its MPPI still runs (its warm start is set to the back-off, so it resumes
        from there) but the back-off is its action; otherwise the action is capped when
        latched.
        """
        r = len(rows)
        push_t = np.asarray(push, dtype=bool).reshape(r)
        hold_t = np.ones(r, dtype=bool) if hold is None else np.asarray(hold, dtype=bool).reshape(r)
        if x_ee.shape != (r, 3) or x_contact.shape != (r, 3) or prior.shape != (r, 3) or len(params) != r:
            raise ShapeError(f"act: {r} rows need x_ee, x_contact and prior of shape ({r}, 3) and {r} params")
        self._refresh_stiffness(rows, robot)
        idx = row_index(rows)
        self._steps[idx] += 1
        switch = push_t != self._pushing[idx]  # the stored plan changes meaning: restart from the prior
        if switch.any():
            js = np.flatnonzero(switch).tolist()
            self.mppi.warm_start([rows[j] for j in js], prior[js].to(self.dtype).unsqueeze(1).expand(
                len(js), self.mppi.config.horizon, 3))
        self._push_steps[idx] = np.where(push_t, self._push_steps[idx] + 1, 0)
        self._pushing[idx] = push_t
        actions = torch.zeros(r, 3, dtype=torch.float64)
        logs: list[dict[str, Any]] = [{} for _ in range(r)]
        groups: dict[tuple, list[int]] = {}
        for j in range(r):
            key = tuple(getattr(params[j], f.name) is None for f in dataclasses.fields(params[j]))
            if self.mppi.config.refine_steps > 0:  # the refinement runs on offset plans only
                key = (*key, bool(push_t[j]))
            groups.setdefault(key, []).append(j)
        if len(groups) == 1:  # the common case: one MPPI call for every row
            return self._act_group(list(rows), x_ee, x_contact, list(params), prior, push_t, hold_t)
        for js in groups.values():
            a, lg = self._act_group([rows[j] for j in js], x_ee[js], x_contact[js],
                                    [params[j] for j in js], prior[js], push_t[js], hold_t[js])
            actions[js] = a
            for j, rec in zip(js, lg, strict=True):
                logs[j] = rec
        return actions, logs

    def _act_group(self, rows: list[int], x_ee: torch.Tensor, x_contact: torch.Tensor,
                   params: list[CostParams], prior: torch.Tensor, pushing: np.ndarray,
                   hold: np.ndarray) -> tuple[torch.Tensor, list[dict[str, Any]]]:
        """One MPPI call for rows that agree on the cost fields present; ``pushing`` (R,)
        marks the rows that plan in pushes (the others plan offsets, through an identity
        map that changes none of their numbers)."""
        dt = self.dtype
        idx = row_index(rows)
        p = CostParams.stack(params) if len(params) > 1 else params[0]
        normal = p.normal.to(torch.float64).reshape(-1, 3)
        amap = mask = None
        if pushing.any():
            amap = self.push_map(normal, rows)
            if not pushing.all():
                mask = torch.from_numpy(pushing.copy())
                amap = torch.where(mask.reshape(-1, 1, 1), amap, torch.eye(3, dtype=torch.float64))
        state = ContactState.create(x_ee=x_ee, x_contact=x_contact, sigma_hat=self.sigma[idx],
                                    k_c=self._kc[idx], alpha=torch.full((len(rows),), float(self.alpha),
                                                                        dtype=torch.float64), dtype=dt)
        scale = self._noise_scale(idx, normal, pushing)
        noise_l = None
        if scale is not None:
            noise_l = (torch.from_numpy(scale).reshape(-1, 1, 1) * self.mppi.noise_factor).to(dt)
        result = self.mppi.step(rows, state, self.apply_weights(p), prior.to(dt),
                                action_map=None if amap is None else amap.to(dt),
                                map_fit=self.config.push_fit, map_mask=mask, noise_l=noise_l)
        weighted = {name: (result.weights * term).sum(-1).tolist()
                    for name, term in result.cost_terms.named().items()}
        expected, ess = result.expected_cost.tolist(), result.ess.tolist()
        valid, lam = result.valid.tolist(), result.temperature.tolist()
        logs = [{"cost_terms": {name: v[j] for name, v in weighted.items()},
                 "expected_cost": expected[j], "ess": ess[j], "valid": bool(valid[j]),
                 "temperature": float(lam[j]), **({"push": True} if pushing[j] else {})}
                for j in range(len(rows))]
        # the safety layer after the MPPI step
        n_np = normal.detach().numpy()
        raw = result.action.detach().to(torch.float64).numpy()
        holding = pushing & hold
        if holding.any() and not p.has_set and self.config.tangent_gain > 0:
            first = (self._push_steps[idx] == 1) & ~self._landed[idx]
            x_np = x_ee.detach().to(torch.float64).numpy()
            self._landing[idx] = np.where(first[:, None], x_np, self._landing[idx])
            self._landed[idx] |= first
            self._since_landing[idx] = np.where(first, 0, self._since_landing[idx] + holding)
            if self.config.tangent_target == "landing":  # from the landing point to the goal's line
                settle = self.config.tangent_settle_steps
                goal = p.goal.detach().to(torch.float64).reshape(-1, 3).expand(len(rows), 3).numpy()
                blend = np.minimum(1.0, self._since_landing[idx] / settle)[:, None] if settle > 0 else 0.0
                target = torch.from_numpy(self._landing[idx] + blend * (goal - self._landing[idx]))
            else:
                target = p.goal
            held = self._hold_tangent(raw, target, x_ee, n_np, self._push_steps[idx])
            raw = np.where(holding[:, None], held, raw)
        held = np.zeros(len(rows), dtype=bool)
        if p.has_set and p.face_stick is not None:  # a contact set's face holds the hand
            held = p.face_stick.detach().to(torch.float64).reshape(-1).expand(len(rows)).numpy() > 0
        action, capped = self._cap(idx, raw, n_np, held)
        back = self.backing_off[idx]
        if back.any():
            b_rows = np.flatnonzero(back)
            b_act = torch.from_numpy(self._backoff(np.asarray(rows)[b_rows], n_np[b_rows]))
            plan0 = b_act
            if amap is not None:  # a pushing row's plan is in pushes
                solved = torch.linalg.solve(amap[torch.from_numpy(b_rows)], b_act)
                plan0 = torch.where(torch.from_numpy(pushing[b_rows]).reshape(-1, 1), solved, b_act)
            self.mppi.warm_start([rows[j] for j in b_rows.tolist()], plan0.to(dt).unsqueeze(1).expand(
                len(b_rows), self.mppi.config.horizon, 3))
            action = action.copy()
            action[b_rows] = b_act.numpy()
        for j in np.flatnonzero(back | capped).tolist():
            logs[j]["safety_backoff" if back[j] else "safety_cap"] = True
        return torch.from_numpy(np.ascontiguousarray(action)), logs


class ControllerRow:
    """One row of a :class:`ForceController`: what one episode senses, estimates and reads
    (the acting, for all rows at once, is the controller's)."""

    def __init__(self, controller: ForceController, row: int) -> None:
        self.controller, self.index = controller, row

    @property
    def dtype(self) -> torch.dtype:
        return self.controller.dtype

    @property
    def sigma(self) -> torch.Tensor:
        """(3, 3) this row's Sigma_hat [N/m] (a copy)."""
        return self.controller.sigma[self.index].clone()

    @property
    def backing_off(self) -> bool:
        return bool(self.controller.backing_off[self.index])

    @property
    def backoffs(self) -> int:
        return int(self.controller.backoffs[self.index])

    @property
    def controller_stiffness(self) -> torch.Tensor:
        """(3, 3) this row's K_c [N/m]."""
        return self.controller.controller_stiffness[self.index].clone()

    def sense(self, normal: torch.Tensor, delta: torch.Tensor, force: torch.Tensor, *,
              on_face: bool = True, free: bool = True) -> ContactReading:
        return self.controller.sense(normal, delta, force, row=self.index, on_face=on_face, free=free)

    def estimate(self, force: torch.Tensor, delta: torch.Tensor, reading: ContactReading) -> bool:
        return self.controller.estimate(force, delta, reading, row=self.index)

    def reset_estimate(self, sigma: torch.Tensor) -> None:
        self.controller.reset_estimate(sigma, row=self.index)

    def press_stiffness(self, normal: torch.Tensor) -> float:
        return self.controller.press_stiffness(normal, row=self.index)
