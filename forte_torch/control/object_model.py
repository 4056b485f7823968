"""A quasi-static model of a body the hand pushes along a wall: does it slide, does it tip.

The body is a rigid block pressed by the hand against a wall (the wall-lift box). In the
plane of the push normal ``n`` and the motion axis ``t`` (up the wall), with

* ``F_n`` the normal force the hand presses with [N] (the wall pushes back as much),
* ``f_t`` the hand's push along ``t`` [N] (in the rollout: the part along ``t`` of the force
  the contact model predicts, ``Sigma e``, which settles at the commanded ``K_c u``),
* ``W`` the body's weight along ``-t`` (``m g`` on a vertical wall) [N],
* ``mu_w`` the wall's friction and ``mu_h`` the hand's (the pad's) on the body,
* ``v`` the contact's height on the pushed face as a fraction of the face's half-height
  ``a`` (-1: the lower edge, 1: the upper edge), ``d`` the body's depth along ``n``,

two thresholds decide what the body does:

* **slide**: the wall's friction gives way when ``f_t > R = W + mu_w F_n``
  (:func:`slide_threshold`);
* **tip**: about the wall's upper edge, the hand's push along ``t`` turns the body when its
  moment beats those of the normal push and the weight,
  ``d f_t > (1 - v) a F_n + (d / 2) W``, i.e. ``f_t > T* = (1 - v) a F_n / d + W / 2``
  (:func:`tip_threshold`). ``T* >= R`` is the moment balance of a sliding body: the wall's
  reaction stays on the face (the validator's contact-height rule reads it, :func:`lift_window`).

Motion per control step (the OSC covers ``alpha`` of the way to its quasi-static rest, as
in :mod:`forte_torch.control.rollout`). The lower threshold ``L = min(R, T*)`` gives way
first, and while the body moves it passes no more than ``L`` back to the hand, so the pad
holds as long as its friction can pass that much, ``mu_h F_n >= L`` (else it slips up the
face and the body stays). The push beyond ``L`` moves the hand with the body:

* ``T* >= R``: the body slides, the hand and the body together along ``t`` by
  ``ds = alpha relu(f_t - R) / k_t``, where ``k_t`` is the controller's stiffness along ``t``.
  The force the body feels is R, whose moment the wall balances: it does not tip.
* ``T* < R``: the body turns about the wall's upper edge before it can slide, by
  ``dphi = alpha relu(f_t - T*) / (k_t d)`` (the hand's contact, ``d`` from the pivot, rises
  with it).

A body that neither slides nor tips stays (the hand sticks to it: the contact set's
``face_stick``). A push past the hand's friction cone does not by itself slip the pad: the
pad feels the body's resistance, not the push (measured on the forced-push scene of
``experiments/object_model_check.py``: at 50 degrees and 6 N the pad carried the sliding
box with 3.4 N along the face under 4.8 N of normal force).

Why quasi-static and planar: the box moves at centimetres per second against forces of
newtons; its inertia (0.09 kg at 2 cm/s^2) is two orders below the friction it must beat,
so the force balance decides the motion, and the push, the wall normal and gravity share
one plane. The model predicts what the MuJoCo scene does when the hand holds its
orientation (``experiments/object_model_check.py`` measures it against forced pushes).
Not modelled: the floor (the body is carried once ``c > W``), rotation about ``n`` or
about the lower edge, and the body's own dynamics.

Every function takes floats or broadcastable tensors and is differentiable almost
everywhere (``relu`` and ``min``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

__all__ = [
    "LiftWindow",
    "body_cost",
    "body_motion",
    "force_motion_cost",
    "lift_window",
    "max_lever",
    "min_lift_normal",
    "min_upright_normal",
    "motion_cost",
    "motion_of_forces",
    "rollout_motion",
    "rollout_motion_cost",
    "slide_threshold",
    "tip_threshold",
]


def _relu(x: Any) -> Any:
    return torch.relu(x) if isinstance(x, torch.Tensor) else max(x, 0.0)


def slide_threshold(f_n: Any, weight: Any, mu_wall: Any) -> Any:
    """``R = W + mu_w F_n`` [N]: the push along the face that starts the body sliding up the wall."""
    return weight + mu_wall * _relu(f_n)


def tip_threshold(f_n: Any, weight: Any, lever: Any, *, half_height: Any, depth: Any) -> Any:
    """``T* = (1 - v) a F_n / d + W / 2`` [N]: the push along the face that turns the body
    about the wall's upper edge (``lever`` = v, ``half_height`` = a, ``depth`` = d)."""
    return (1.0 - lever) * half_height * _relu(f_n) / depth + 0.5 * weight


def body_motion(f_n: torch.Tensor, f_t: torch.Tensor, *, weight, mu_wall, mu_hand, lever,
                half_height, depth, k_t, alpha) -> tuple[torch.Tensor, torch.Tensor]:
    """One control step of the body: ``(ds, dphi)``, the rise along the face [m] and the turn
    about the wall's upper edge [rad], for normal forces ``f_n`` and pushes along the face
    ``f_t`` of any shape; the other arguments broadcast against them (``k_t`` [N/m] is the
    controller's stiffness along the face, ``alpha`` the OSC's settling fraction)."""
    r = slide_threshold(f_n, weight, mu_wall)
    t_star = tip_threshold(f_n, weight, lever, half_height=half_height, depth=depth)
    slides = (t_star >= r).to(f_n.dtype)
    give = torch.minimum(r, t_star)                       # the threshold that gives way first
    held = (mu_hand * f_n.clamp_min(0.0) >= give).to(f_n.dtype)  # the pad can pass it
    drive = held * torch.relu(f_t - give) / k_t
    ds = alpha * slides * drive
    dphi = alpha * (1.0 - slides) * drive / depth
    return ds, dphi


def motion_cost(rise: torch.Tensor, tilt: torch.Tensor, *, goal, goal_weight, tilt_now,
                tilt_max, tilt_weight) -> torch.Tensor:
    """The motion-goal term per predicted step: ``goal_weight relu(goal - rise)^2`` (the rise
    still to go [m]) plus ``tilt_weight (tilt^2 + 100 relu(tilt_now + tilt - tilt_max)^2)``
    (any predicted turn costs, one beyond the limit a hundred times more; radians)."""
    short = torch.relu(goal - rise)
    over = torch.relu(tilt_now + tilt - tilt_max)
    return goal_weight * short.square() + tilt_weight * (tilt.square() + 100.0 * over.square())


@dataclass(frozen=True)
class LiftWindow:
    """The pushes that slide a body up the wall at normal force ``f_n`` [N] without tipping:
    the push along the face must lie in ``[lo_n, hi_n]`` [N] (``lo_n``: the wall's
    resistance R; ``hi_n``: the least of the hand's friction ``mu_h F_n`` and the tip
    threshold T*). ``lo_deg``/``hi_deg`` are the same window as the push's angle from the
    normal. ``ok`` says whether the window is open; ``why`` names what closes it."""

    f_n: float
    lo_n: float
    hi_n: float
    lo_deg: float
    hi_deg: float
    ok: bool
    why: str


def lift_window(f_n: float, *, weight: float, mu_wall: float, mu_hand: float, lever: float,
                half_height: float, depth: float) -> LiftWindow:
    """The :class:`LiftWindow` at normal force ``f_n`` (floats; the thresholds of
    :func:`body_motion`)."""
    r = float(slide_threshold(f_n, weight, mu_wall))
    hand = mu_hand * max(f_n, 0.0)
    tip = float(tip_threshold(f_n, weight, lever, half_height=half_height, depth=depth))
    hi = min(hand, tip)
    deg = (lambda t: math.degrees(math.atan2(t, f_n))) if f_n > 0 else (lambda t: 90.0)
    if f_n <= 0:
        why = "no normal force"
    elif hand <= r:
        why = (f"the hand's friction mu_h F_n = {hand:.2f} N is at most the wall's resistance "
               f"W + mu_w F_n = {r:.2f} N: the pad slips before the box slides")
    elif tip < r:
        why = (f"the push that turns the box about the wall's upper edge, T* = {tip:.2f} N, is "
               f"below the wall's resistance {r:.2f} N: the contact is too high (v = {lever:g})")
    else:
        why = f"pushes of {r:.2f} to {hi:.2f} N along the face lift the box"
    return LiftWindow(f_n=f_n, lo_n=r, hi_n=hi, lo_deg=deg(r), hi_deg=deg(hi), ok=hi > r and f_n > 0, why=why)


def motion_of_forces(f_n: torch.Tensor, f_t: torch.Tensor, body: Any, k_c: torch.Tensor,
                     alpha: torch.Tensor, *, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The body's cumulative rise [m] and turn [rad] over the horizon from the hand's
    predicted normal force ``f_n`` and push along the face ``f_t`` [N], both ``(B, ...)``
    with the horizon on dimension ``dim`` (the other arguments as in :func:`rollout_motion`)."""
    b, dt = f_n.shape[0], f_n.dtype
    up = body.up.to(dt)
    kc = k_c.to(dt).expand(b, 3, 3)
    k_t = torch.einsum("bi,bij,bj->b", up, kc, up).clamp_min(1e-6)
    shape = (b,) + (1,) * (f_n.ndim - 1)

    def col(t: torch.Tensor) -> torch.Tensor:
        return t.to(dt).expand(b).reshape(shape)

    ds, dphi = body_motion(f_n, f_t, weight=col(body.weight), mu_wall=col(body.mu_wall),
                           mu_hand=col(body.mu_hand), lever=col(body.lever),
                           half_height=col(body.half_height), depth=col(body.depth),
                           k_t=col(k_t), alpha=col(alpha.reshape(-1)))
    return ds.cumsum(dim), dphi.cumsum(dim)


def body_cost(rise: torch.Tensor, tilt: torch.Tensor, body: Any, *, dim: int) -> torch.Tensor:
    """:func:`motion_cost` of the body's goal, summed over the horizon (dimension ``dim``)."""
    b, dt = rise.shape[0], rise.dtype
    shape = (b,) + (1,) * (rise.ndim - 1)

    def col(t: torch.Tensor) -> torch.Tensor:
        return t.to(dt).expand(b).reshape(shape)

    cost = motion_cost(rise, tilt, goal=col(body.goal), goal_weight=col(body.goal_weight),
                       tilt_now=col(body.tilt_now), tilt_max=col(body.tilt_max),
                       tilt_weight=col(body.tilt_weight))
    return cost.sum(dim)


def rollout_motion(rel: torch.Tensor, body: Any, normal: torch.Tensor, sigma_hat: torch.Tensor,
                   k_c: torch.Tensor, alpha: torch.Tensor,
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The body's predicted rise and turn over the horizon of each sample, through the task
    space contact model.

    Args:
        rel: ``(B, H, N, 3)`` predicted ``e = x - x_c`` [m] (the contact rollout's layout).
        body: the :class:`~forte_torch.control.cost.BodyParams` (batch B).
        normal: ``(B, 3)`` unit push normal into the face. sigma_hat: ``(B, 3, 3)`` the
            stiffness the rollout predicts force with [N/m] (the face's). k_c: ``(B, 3, 3)``
            the controller stiffness [N/m]. alpha: ``(B,)`` the OSC's settling fraction.

    Returns:
        ``(rise, tilt, f_n)``, each ``(B, H, N)``: the cumulative rise [m] and turn [rad]
        after each step, and the predicted normal force [N]. The hand's force is the
        model's ``Sigma e`` in contact, split along ``normal`` and ``body.up``.
    """
    b = rel.shape[0]
    dt = rel.dtype
    n = normal.expand(b, 3).to(dt)
    up = body.up.to(dt)
    sig = sigma_hat.to(dt)
    inside = torch.einsum("bhni,bi->bhn", rel, n) > 0
    f_n = torch.where(inside, torch.einsum("bhni,bi->bhn", rel, torch.einsum("bij,bi->bj", sig, n)),
                      0.0).clamp_min(0.0)
    f_t = torch.where(inside, torch.einsum("bhni,bi->bhn", rel, torch.einsum("bij,bi->bj", sig, up)), 0.0)
    rise, tilt = motion_of_forces(f_n, f_t, body, k_c, alpha, dim=1)
    return rise, tilt, f_n


def rollout_motion_cost(rel: torch.Tensor, body: Any, normal: torch.Tensor, sigma_hat: torch.Tensor,
                        k_c: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """The motion-goal term of each sample, summed over the horizon, ``(B, N)``
    (:func:`rollout_motion` scored by :func:`motion_cost`)."""
    rise, tilt, _ = rollout_motion(rel, body, normal, sigma_hat, k_c, alpha)
    return body_cost(rise, tilt, body, dim=1)


def force_motion_cost(force: torch.Tensor, body: Any, normal: torch.Tensor, k_c: torch.Tensor,
                      alpha: torch.Tensor) -> torch.Tensor:
    """The motion-goal term ``(B, N)`` of any rollout model's predicted force ``(B, N, H, 3)``
    [N] (the MuJoCo rollouts' and a module's, :func:`forte_torch.control.models.rollout_cost_terms`)."""
    b = force.shape[0]
    f_n = torch.einsum("bnhi,bi->bnh", force, normal.expand(b, 3).to(force.dtype)).clamp_min(0.0)
    f_t = torch.einsum("bnhi,bi->bnh", force, body.up.to(force.dtype))
    rise, tilt = motion_of_forces(f_n, f_t, body, k_c, alpha, dim=2)
    return body_cost(rise, tilt, body, dim=2)


def max_lever(f_n: float, *, weight: float, mu_wall: float, half_height: float, depth: float) -> float:
    """The highest contact ``v`` on the face at which a body sliding up the wall under normal
    force ``f_n`` does not tip: where the tip threshold meets the slide threshold,
    ``T*(v) = R``, i.e. ``v = 1 - d (R - W / 2) / (a F_n)`` (-inf without a normal force)."""
    if not f_n > 0:
        return -math.inf
    r = float(slide_threshold(f_n, weight, mu_wall))
    return 1.0 - depth * (r - 0.5 * weight) / (half_height * f_n)


def min_lift_normal(*, weight: float, mu_wall: float, mu_hand: float) -> float:
    """The least normal force at which the hand's friction can carry the body up the wall:
    ``mu_h F_n >= W + mu_w F_n`` (the pad passes the :func:`slide_threshold`),
    ``F_n = W / (mu_h - mu_w)``; inf where ``mu_h <= mu_w``."""
    den = mu_hand - mu_wall
    return weight / den if den > 0 else math.inf


def min_upright_normal(lever: float, *, weight: float, mu_wall: float, half_height: float,
                       depth: float) -> float:
    """The least normal force at which the body slides up the wall without tipping with the
    contact at ``lever``: where :func:`max_lever` reaches it,
    ``F_n = (d W / 2) / ((1 - v) a - d mu_w)``; inf where no force suffices (the contact is
    too high for the wall's friction: ``(1 - v) a <= d mu_w``)."""
    den = (1.0 - lever) * half_height - depth * mu_wall
    return 0.5 * depth * weight / den if den > 0 else math.inf
