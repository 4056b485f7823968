"""Online identification of a pushed body's friction: the wall's ``mu_w`` and the hand's ``mu_h``.

Beyond the paper (it declares the friction in the scene facts). The way the stiffness
estimate is identified from ``F ~ Sigma delta``, the friction is identified from what the
controller senses each control step: the hand's force ``F`` (split into the normal part
``F_n`` along the push normal and the part ``F_t`` along the motion axis), the body's
sensed rise and the hand's rise along that axis, and the body's weight ``W``.

The quasi-static balance of :mod:`forte_torch.control.object_model` gives two kinds of
reading, for each of the two frictions:

* **slip** (the interface moves: the body rises at more than ``slide_speed``, or the hand
  rises faster than the body by more than ``slide_speed`` and more than ``slip_share`` of
  the body's own speed): the friction is at its limit, so
  ``mu_w = (F_t - W) / F_n`` (the wall's) or ``mu_h = F_t / F_n`` (the hand's) is a
  measurement;
* **stick** under load (the interface holds while ``F_t`` pushes along it): the friction is
  at least that ratio, a lower bound.

The estimate starts from the prior. Each measurement moves it by ``rate`` of the way
(an exponential average), and the median of the last ``window`` lower bounds lifts it
when it is below them (a single noisy step cannot). A reading with ``F_n`` under
``min_normal_n`` (no contact to judge), a NaN, or a ratio outside [0, ``mu_max``] changes
nothing and is counted as skipped.

Limits: a prior that is too high is only corrected once the body slides, because sticking
says nothing against it; the body's weight is taken as declared.

Why ``slip_share``: on the wall lift the sensed hand creeps up the box at 6-10 mm/s while
the box rises at 27-74 mm/s (the pad's compliance and the box's few degrees of tilt).
Counted as slips at the ratio the pad was carrying, that put mu_hand at 0.75-0.77 against
the declared 1.0; a hand that slips moves on the box faster than the box moves. A slip is
read only where the pad pushes along it with at least ``min_load_n``: at first contact
the hand settles on the face with no load along it (ratios of 0.1 there pulled the
estimate from 1.0 to 0.68 in two steps).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from forte_torch.exceptions import ConfigError

__all__ = ["FrictionConfig", "FrictionEstimator", "FrictionReading"]


@dataclass(frozen=True, kw_only=True)
class FrictionConfig:
    """Settings of :class:`FrictionEstimator`.

    Attributes:
        rate: share of the way to a measurement each slip reading moves the estimate, (0, 1].
        slide_speed: [m/s] a rise (of the body, or of the hand relative to it) faster than
            this is a slip.
        slip_share: the hand slips on the body only where it rises faster than the body by
            more than this share of the body's speed too (a creep with the body is no slip).
        min_normal_n: [N] readings with less normal force are skipped.
        min_load_n: [N] a stick reading bounds the friction only where the load along the
            interface is at least this (below it the bound says nothing).
        window: how many recent lower bounds the median is taken over.
        mu_max: ratios above this are skipped as implausible.
        optimistic: until a slip has measured the wall's friction, plan with the least wall
            friction the readings allow (:attr:`FrictionEstimator.plan_mu_wall`): the median
            of the recent stick bounds, 0 before any, and never above the estimate. A prior
            that is too high is otherwise never corrected: under it the object model says no
            push lifts the body, so the controller never pushes hard enough to make it slide
            (the wall lift with the prior mu_wall 1.0 against 0.5: 0/10 without, Table III).
            With it, the wall's first slips are averaged (the n-th at rate ``max(rate, 1/n)``):
            a slide of the body is a direct reading, and the short slides a too-high prior
            allows (2-5 slips a run) left the estimate at 0.59-0.76 at rate 0.2.
    """

    rate: float = 0.2
    slide_speed: float = 0.005
    slip_share: float = 0.5
    min_normal_n: float = 1.0
    min_load_n: float = 0.5
    window: int = 5
    mu_max: float = 3.0
    optimistic: bool = True

    def __post_init__(self) -> None:
        if not (0.0 < self.rate <= 1.0):
            raise ConfigError(f"FrictionConfig.rate must lie in (0, 1], got {self.rate!r}")
        if not (isinstance(self.slip_share, int | float) and 0.0 <= self.slip_share <= 10.0):
            raise ConfigError(f"FrictionConfig.slip_share must lie in [0, 10], got {self.slip_share!r}")
        for name in ("slide_speed", "min_normal_n", "min_load_n", "mu_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"FrictionConfig.{name} must be a finite number > 0, got {v!r}")
        if not isinstance(self.optimistic, bool):
            raise ConfigError(f"FrictionConfig.optimistic must be true or false, got {self.optimistic!r}")
        if not (isinstance(self.window, int) and 1 <= self.window <= 1000):
            raise ConfigError(f"FrictionConfig.window must be an int in [1, 1000], got {self.window!r}")


@dataclass(frozen=True)
class FrictionReading:
    """What one step said: the estimates after it, and which readings it gave (``wall``,
    ``hand``: ``slip``, ``stick``, or None for none)."""

    mu_wall: float
    mu_hand: float
    wall: str | None
    hand: str | None

    def to_dict(self) -> dict[str, Any]:
        return {"mu_wall": round(self.mu_wall, 6), "mu_hand": round(self.mu_hand, 6),
                "wall": self.wall, "hand": self.hand}


@dataclass
class _One:
    """One friction's estimate, its recent lower bounds and its counts."""

    value: float
    bounds: deque = field(default_factory=deque)
    slips: int = 0
    sticks: int = 0

    def measure(self, mu: float, rate: float, *, mean_first: bool = False) -> None:
        """Move the estimate ``rate`` of the way to ``mu``; with ``mean_first`` the first
        slips are averaged (rate ``1/n`` for the n-th while above ``rate``): the prior is
        dropped at the first measurement."""
        self.slips += 1
        step = max(rate, 1.0 / self.slips) if mean_first else rate
        self.value += step * (mu - self.value)

    def least(self) -> float:
        """The least value the recent stick readings allow: their median (0 before any)."""
        return statistics.median(self.bounds) if self.bounds else 0.0

    def bound(self, mu: float, window: int) -> None:
        self.bounds.append(mu)
        while len(self.bounds) > window:
            self.bounds.popleft()
        self.sticks += 1
        if len(self.bounds) == window:
            self.value = max(self.value, statistics.median(self.bounds))


class FrictionEstimator:
    """The wall's and the hand's friction on one body, from a prior (see the module docstring).

    Use: ``est.update(f_n=..., f_t=..., body_rise=..., hand_rise=..., weight=..., dt=...)``
    once per control step; :attr:`mu_wall` and :attr:`mu_hand` are the estimates.
    """

    def __init__(self, mu_wall: float, mu_hand: float, config: FrictionConfig | None = None) -> None:
        for name, v in (("mu_wall", mu_wall), ("mu_hand", mu_hand)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"FrictionEstimator: the prior {name} must be a finite number >= 0, got {v!r}")
        self.config = config if config is not None else FrictionConfig()
        self.prior = (float(mu_wall), float(mu_hand))
        self._wall = _One(float(mu_wall))
        self._hand = _One(float(mu_hand))
        self._last: tuple[float, float] | None = None
        self.skipped = 0

    @property
    def mu_wall(self) -> float:
        return self._wall.value

    @property
    def mu_hand(self) -> float:
        return self._hand.value

    @property
    def plan_mu_wall(self) -> float:
        """The wall friction to plan with: :attr:`mu_wall`, or while no slip has measured it
        and ``config.optimistic``, the least the stick readings allow (never above the
        estimate). Pushing at that level either slides the body (a slip measures the
        friction) or sticks and raises the bound."""
        if self.config.optimistic and self._wall.slips == 0:
            return min(self._wall.value, self._wall.least())
        return self._wall.value

    def counts(self) -> dict[str, int]:
        """How many slip and stick readings each friction took, and the skipped steps."""
        return {"wall_slip": self._wall.slips, "wall_stick": self._wall.sticks,
                "hand_slip": self._hand.slips, "hand_stick": self._hand.sticks, "skipped": self.skipped}

    def update(self, *, f_n: float, f_t: float, body_rise: float, hand_rise: float, weight: float,
               dt: float) -> FrictionReading:
        """One control step: ``f_n`` [N] the hand's normal force, ``f_t`` [N] its push along
        the motion axis, ``body_rise`` and ``hand_rise`` [m] the body's and the hand's
        positions along that axis (any origin), ``weight`` [N], ``dt`` [s] since the last call."""
        cfg = self.config
        values = (f_n, f_t, body_rise, hand_rise, weight)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in values) or not dt > 0:
            self.skipped += 1
            self._last = None
            return self._reading(None, None)
        last, self._last = self._last, (body_rise, hand_rise)
        if last is None or f_n < cfg.min_normal_n:
            return self._reading(None, None)
        v_body = (body_rise - last[0]) / dt
        v_slip = (hand_rise - last[1]) / dt - v_body
        wall = hand = None
        load_w = f_t - weight  # what the wall's friction carries (the floor takes none once f_t > W)
        if v_body > cfg.slide_speed and load_w > 0:
            mu = load_w / f_n
            if mu <= cfg.mu_max:
                self._wall.measure(mu, cfg.rate, mean_first=cfg.optimistic)
                wall = "slip"
        elif abs(v_body) <= cfg.slide_speed and load_w >= cfg.min_load_n:
            mu = load_w / f_n
            if mu <= cfg.mu_max:
                self._wall.bound(mu, cfg.window)
                wall = "stick"
        slipping = abs(v_slip) > max(cfg.slide_speed, cfg.slip_share * abs(v_body))
        # a slip reads the friction only where the pad pushes along its slip with a load
        # (at a landing the hand settles on the face with no load along it)
        if slipping and math.copysign(1.0, v_slip) * f_t >= cfg.min_load_n:
            mu = abs(f_t) / f_n
            if mu <= cfg.mu_max:
                self._hand.measure(mu, cfg.rate)
                hand = "slip"
        elif not slipping and abs(f_t) >= cfg.min_load_n:
            mu = abs(f_t) / f_n
            if mu <= cfg.mu_max:
                self._hand.bound(mu, cfg.window)
                hand = "stick"
        return self._reading(wall, hand)

    def _reading(self, wall: str | None, hand: str | None) -> FrictionReading:
        return FrictionReading(mu_wall=self.mu_wall, mu_hand=self.mu_hand, wall=wall, hand=hand)
