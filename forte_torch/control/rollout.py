"""Task-space model of the end effector under the OSC, pressing a compliant environment.

The MPPI rolls its samples through this model. It predicts where the end effector goes and,
through :func:`forte_torch.control.cost.penetration`, how deep it presses and with what force,
using only the stiffness estimate ``Sigma_hat``, the controller stiffness ``K_c`` and the
measured EE state. It never touches the simulator or the true stiffness.

Model (one control step of length dt, action ``u_k`` [m] = commanded target offset)
--------------------------------------------------------------------------------
Write ``e = x - x_c`` for the EE position relative to the contact point and ``n`` for the
unit contact normal (into the surface). The OSC target is ``x_k + u_k`` (the authors'
semantics: the target is an offset from the current EE position). The environment pushes
back with ``Sigma_hat delta`` when in contact, ``delta = e`` (cost module's definition).

1. Quasi-static equilibrium. For a target ``p = e_k + u_k`` the EE would settle where the
   controller spring balances the environment::

       K_c (p - e*) = Sigma_hat e*     if  n^T p > 0  (target past the surface: contact)
       e* = p                          otherwise      (free space)

   so ``e* = (K_c + Sigma_hat)^{-1} K_c p`` in contact.
2. First-order settling. Within one control step the EE covers a fraction ``alpha`` of the
   way to ``e*``: ``e_{k+1} = e_k + alpha (e* - e_k)``. Hence, with
   ``A = (K_c + Sigma_hat)^{-1}``::

       free:     e_{k+1} = e_k + alpha u_k
       contact:  e_{k+1} = (I - alpha A Sigma_hat) e_k + alpha A K_c u_k

Assumptions: ``K_c`` (the OSC's task-space stiffness Lambda*Kp [N/m]) and ``Sigma_hat`` are
constant over the horizon; the environment is a linear spring about ``x_c`` with no
friction, damping or mass of its own; orientation is held by the OSC; the EE's velocity is
not carried from step to step (the critically damped OSC is summarised by ``alpha``, see
:func:`osc_settling_fraction`); the contact branch is chosen per step from the sign of
``n^T (e_k + u_k)``. Both branches are affine in ``(e_k, u_k)``; the switch between them is
the only reason for a loop over H. The loop is one fused ``baddbmm`` plus one ``where`` per
step, vectorised over B x N in a component-major ``(B, 3, N)`` layout (the select then runs
on contiguous rows); all products with ``u`` are precomputed for the whole horizon.

Shapes: B problems, N samples, H horizon; positions and actions ``(B, N, H, 3)`` [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from forte_torch._tensor import check_trailing_shape
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = [
    "ContactState",
    "contact_step_matrices",
    "inv3",
    "osc_settling_fraction",
    "predict_step",
    "rollout_positions",
    "rollout_relative",
]


def osc_settling_fraction(dt: float, *, kp: float = 150.0, damping_ratio: float = 1.0) -> float:
    """Fraction ``alpha`` of the gap to equilibrium the EE covers per control step.

    The OSC is ``xdd = Kp e - Kd xd`` per axis (Lambda cancels the arm's inertia), with
    ``Kd = 2 zeta sqrt(Kp)``. With the target re-set every step to ``x + u`` the arm
    reaches the steady speed ``Kp u / Kd``, so its first-order rate is ``Kp / Kd`` and
    ``alpha = 1 - exp(-dt Kp / Kd)``. For Kp = 150, zeta = 1, dt = 0.05 s: alpha ~ 0.264.
    This is a model choice; the runner may instead fit alpha to the plant.
    """
    if not (dt > 0 and kp > 0 and damping_ratio > 0):
        raise ConfigError(f"need dt > 0, kp > 0, damping_ratio > 0; got dt={dt}, kp={kp}, damping_ratio={damping_ratio}")
    kd = 2.0 * damping_ratio * math.sqrt(kp)
    return 1.0 - math.exp(-dt * kp / kd)


def _batched(t, trailing: tuple[int, ...], name: str, b: int | None, dtype, device) -> torch.Tensor:
    t = t.to(dtype=dtype, device=device) if isinstance(t, torch.Tensor) else torch.as_tensor(
        t, dtype=dtype, device=device)
    if t.ndim == len(trailing):
        t = t.unsqueeze(0)
    if t.ndim != len(trailing) + 1 or tuple(t.shape[1:]) != trailing:
        want = ", ".join(map(str, trailing))
        raise ShapeError(f"{name} must have shape ({want}) or (B, {want}), got {tuple(t.shape)}")
    if b is not None and t.shape[0] not in (1, b):
        raise ShapeError(f"{name} has batch {t.shape[0]}, expected 1 or {b}")
    return t


@dataclass(frozen=True, kw_only=True)
class ContactState:
    """What the rollout needs each control step, batched over B problems.

    Attributes:
        x_ee: ``(B, 3)`` measured EE position [m], task frame.
        x_contact: ``(B, 3)`` contact point x_c [m] (object surface at rest).
        sigma_hat: ``(B, 3, 3)`` stiffness estimate [N/m], SPD.
        k_c: ``(B, 3, 3)`` controller task-space stiffness Lambda*Kp [N/m].
        alpha: ``(B,)`` settling fraction per control step, in (0, 1].
    """

    x_ee: torch.Tensor
    x_contact: torch.Tensor
    sigma_hat: torch.Tensor
    k_c: torch.Tensor
    alpha: torch.Tensor

    @classmethod
    def create(cls, *, x_ee, x_contact, sigma_hat, k_c, alpha, dtype=None, device=None) -> ContactState:
        """Build from tensors or numbers; ``(3,)``/``(3, 3)``/scalar inputs get B = 1 and any
        batch-1 field broadcasts to the largest B. ``k_c`` may be a scalar [N/m] (isotropic)."""
        first = next((v for v in (x_ee, x_contact, sigma_hat, k_c, alpha) if isinstance(v, torch.Tensor)), None)
        dtype = dtype or (first.dtype if first is not None and first.is_floating_point() else torch.float32)
        device = device or (first.device if first is not None else torch.device("cpu"))
        kc = torch.as_tensor(k_c, dtype=dtype, device=device) if not isinstance(k_c, torch.Tensor) else k_c.to(dtype=dtype, device=device)
        if kc.ndim == 0:
            kc = kc * torch.eye(3, dtype=dtype, device=device)
        al = torch.as_tensor(alpha, dtype=dtype, device=device) if not isinstance(alpha, torch.Tensor) else alpha.to(dtype=dtype, device=device)
        al = al.reshape(-1)
        parts = {
            "x_ee": _batched(x_ee, (3,), "x_ee", None, dtype, device),
            "x_contact": _batched(x_contact, (3,), "x_contact", None, dtype, device),
            "sigma_hat": _batched(sigma_hat, (3, 3), "sigma_hat", None, dtype, device),
            "k_c": _batched(kc, (3, 3), "k_c", None, dtype, device),
        }
        b = max([t.shape[0] for t in parts.values()] + [al.shape[0]])
        for k, t in parts.items():
            if t.shape[0] not in (1, b):
                raise ShapeError(f"{k} has batch {t.shape[0]}, expected 1 or {b}")
            parts[k] = t.expand(b, *t.shape[1:])
        if al.shape[0] not in (1, b):
            raise ShapeError(f"alpha has batch {al.shape[0]}, expected 1 or {b}")
        with torch.no_grad():
            if bool(((al <= 0) | (al > 1)).any()):
                raise ConfigError(f"alpha must lie in (0, 1], got {al.tolist()}")
        return cls(alpha=al.expand(b), **parts)

    @property
    def batch_size(self) -> int:
        return int(self.x_ee.shape[0])

    def index(self, i: int | slice) -> ContactState:
        sl = slice(i, i + 1) if isinstance(i, int) else i
        return ContactState(x_ee=self.x_ee[sl], x_contact=self.x_contact[sl],
                            sigma_hat=self.sigma_hat[sl], k_c=self.k_c[sl], alpha=self.alpha[sl])


def inv3(m: torch.Tensor) -> torch.Tensor:
    """Inverse of ``(..., 3, 3)`` matrices by the adjugate (cheaper than LU at this size).

    The rows of ``adj(m)^T`` are cross products of the rows of ``m``; no pivoting, so use
    it for well-conditioned matrices such as ``K_c + Sigma_hat`` (SPD + SPD).
    """
    r0, r1, r2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    cof = torch.stack([torch.linalg.cross(r1, r2), torch.linalg.cross(r2, r0),
                       torch.linalg.cross(r0, r1)], dim=-1)                 # adj(m), (..., 3, 3)
    det = (r0 * cof[..., :, 0]).sum(-1)
    return cof / det[..., None, None]


def contact_step_matrices(sigma_hat: torch.Tensor, k_c: torch.Tensor, alpha: torch.Tensor):
    """The in-contact step ``e' = M e + G u``.

    Args:
        sigma_hat: ``(B, 3, 3)`` [N/m]; k_c: ``(B, 3, 3)`` [N/m]; alpha: ``(B,)``.

    Returns:
        ``(M, G)``, each ``(B, 3, 3)``: ``M = I - alpha A Sigma``, ``G = alpha A K_c``
        with ``A = (K_c + Sigma)^{-1}``.
    """
    a = alpha.reshape(-1, 1, 1)
    ag = inv3(k_c + sigma_hat) @ torch.cat([sigma_hat, k_c], dim=-1)  # (B, 3, 6) = A [S | K]
    eye = torch.eye(3, dtype=sigma_hat.dtype, device=sigma_hat.device)
    return eye - a * ag[..., :3], a * ag[..., 3:]


def rollout_relative(state: ContactState, normal: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Predicted positions relative to the contact point, horizon-major (the hot path).

    Args:
        state: the :class:`ContactState` (batch B).
        normal: ``(B, 3)`` unit contact normal, into the surface.
        actions: ``(B, N, H, 3)`` target offsets [m].

    Returns:
        ``(B, H, N, 3)`` ``e = x - x_c`` [m] after each action (note the H-before-N layout;
        a permuted view of a contiguous ``(B, 3, H, N)`` component-major tensor).
    """
    check_trailing_shape(actions, (3,), "actions")
    if actions.ndim != 4:
        raise ShapeError(f"actions must be (B, N, H, 3), got {tuple(actions.shape)}")
    b, n, h, _ = actions.shape
    m, g = contact_step_matrices(state.sigma_hat, state.k_c, state.alpha)
    nrm = normal.expand(b, 3).unsqueeze(-2)                                   # (B, 1, 3)
    eye = torch.eye(3, dtype=actions.dtype, device=actions.device).expand(b, 3, 3)
    a = state.alpha.reshape(b, 1, 1)
    # Component-major: W @ e_k (e_k as (B, 3, N)) gives the rows [contact part | free part |
    # n.e], each row contiguous over the N samples, so the per-step select runs on
    # contiguous rows; U @ u_k gives the u-dependent parts.
    w = torch.cat([m, eye, nrm], dim=-2)                                      # (B, 7, 3)
    wu = torch.cat([g, a * eye, nrm], dim=-2)                                 # (B, 7, 3)
    # (B, 7, H, N): all u-products for the horizon, one bmm.
    add = torch.bmm(wu, actions.permute(0, 3, 2, 1).reshape(b, 3, h * n)).reshape(b, 7, h, n)
    e = (state.x_ee - state.x_contact).unsqueeze(-1).expand(b, 3, n)
    out = []
    for k in range(h):
        z = torch.baddbmm(add[:, :, k], w, e)                                 # (B, 7, N)
        e = torch.where(z[:, 6:] > 0, z[:, :3], z[:, 3:6])                    # (B, 3, N)
        out.append(e)
    return torch.stack(out, dim=2).permute(0, 2, 3, 1)                        # (B, H, N, 3)


def rollout_positions(state: ContactState, normal: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Predicted EE positions after each action of each sample.

    Args:
        state: the :class:`ContactState` (batch B).
        normal: ``(B, 3)`` unit contact normal, into the surface.
        actions: ``(B, N, H, 3)`` target offsets [m].

    Returns:
        ``(B, N, H, 3)`` positions [m]: entry h is the position after applying ``u_h``.
    """
    rel = rollout_relative(state, normal, actions).transpose(1, 2)
    return rel + state.x_contact.reshape(-1, 1, 1, 3)


def predict_step(state: ContactState, normal: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """One-step prediction of the EE position: ``(B, 3)`` action [m] -> ``(B, 3)`` position [m]."""
    check_trailing_shape(action, (3,), "action")
    act = action.reshape(-1, 1, 1, 3).expand(state.batch_size, 1, 1, 3)
    return rollout_positions(state, normal, act)[:, 0, 0]
