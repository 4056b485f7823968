"""The Energy-Aware MPPI cost, eq. (3) of the paper, one term at a time.

For a predicted end-effector position ``x`` (task frame, world-aligned by default) the
stage cost is::

    J(x) = ||x - x_goal||^2_Q                       tracking
         + lambda_E * delta^T Sigma_hat delta          interaction energy
         + rho   * ReLU(F_pred - F_max)^2              force upper bound
         + gamma * ReLU(F_min - F_pred)^2              contact maintenance

with ``F_pred = |n^T Sigma_hat delta|``.

Penetration ``delta`` (the definition every term uses)
-----------------------------------------------------
Let ``x_c`` be the contact point (the object's contact surface at rest, e.g. the top
centre of the button cap) and ``n`` the phase's unit contact normal pointing INTO the
surface (``(0, 0, -1)`` to press a button downward). With ``e = x - x_c`` the signed depth
is ``d = n^T e`` and::

    delta = e   if d > 0   (the EE is past the surface: in contact)
    delta = 0   otherwise  (out of contact: no energy, no force)

This is the same ``delta = x_ee - x_contact`` the stiffness estimator fits ``F ~ Sigma delta``
with, so the cost predicts force with the estimate exactly as it was identified. Out of
contact ``delta`` is exactly zero, so the energy and the force vanish there and the contact
term equals ``gamma * F_min^2``. At the surface (``d = 0``) the lateral part of ``e`` makes
``delta`` jump; the jump is zero when the EE meets the surface on the normal through
``x_c`` (the usual case), and its gradient is that of the in-contact branch for ``d > 0``.
Sign convention: ``F = Sigma delta`` is the force the EE exerts ON the environment [N].

Shapes: positions ``(B, N, H, 3)`` [m]; one parameter set per problem ``b`` of the
batch (see :class:`CostParams`). Every term is differentiable in every weight and in
``Sigma_hat``. Letters: B problems, N samples, H horizon.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import torch

from forte_torch._tensor import check_trailing_shape
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = [
    "BodyParams",
    "CostParams",
    "CostTerms",
    "cost_terms",
    "horizon_cost_terms",
    "outside_rectangle",
    "penetration",
    "predicted_force",
    "push_cone_cost",
    "set_horizon_cost_terms",
]


class CostTerms(NamedTuple):
    """The four terms of eq. (3), each of the same shape (e.g. ``(B, N, H)`` or ``(B, N)``),
    and the contact set's push-cone term (zeros without a contact set; None only in a
    ``CostTerms`` built by hand from four terms, which ``total`` reads as zero).

    Units: tracking [Q * m^2], energy [lambda_E * J*2], the force terms [rho or gamma * N^2],
    push_cone [rho * N^2], motion (the body's motion goal, :class:`BodyParams`; None
    without one) [goal_weight * m^2 + tilt_weight * rad^2].
    """

    tracking: torch.Tensor
    energy: torch.Tensor
    force_upper: torch.Tensor
    contact: torch.Tensor
    push_cone: torch.Tensor | None = None
    motion: torch.Tensor | None = None

    @property
    def total(self) -> torch.Tensor:
        """The summed cost, same shape as each term."""
        total = self.tracking + self.energy + self.force_upper + self.contact
        for extra in (self.push_cone, self.motion):
            if extra is not None:
                total = total + extra
        return total

    def sum_horizon(self) -> CostTerms:
        """Sum every ``(..., H)`` term over its last (horizon) dimension."""
        return CostTerms(*(None if t is None else t.sum(dim=-1) for t in self))

    def named(self) -> dict[str, torch.Tensor]:
        """The terms present, by name."""
        return {k: v for k, v in self._asdict().items() if v is not None}


#: The optional contact-set fields of :class:`CostParams`.
_SET_FIELDS = ("face_axes", "range_lo", "range_hi", "cone_tan", "cone_weight", "face_stick", "cone_mean")


def _as_batched(value, trailing: tuple[int, ...], name: str,
                dtype, device) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=dtype, device=device) if not isinstance(
        value, torch.Tensor) else value.to(dtype=dtype, device=device)
    if trailing:
        check_trailing_shape(t, trailing, name)
        if t.ndim == len(trailing):
            t = t.unsqueeze(0)
        if t.ndim != len(trailing) + 1:
            raise ShapeError(f"{name} must have shape {trailing} or (B, {', '.join(map(str, trailing))}), got {tuple(t.shape)}")
    else:
        if t.ndim == 0:
            t = t.reshape(1)
        if t.ndim != 1:
            raise ShapeError(f"{name} must be a scalar or of shape (B,), got {tuple(t.shape)}")
    return t


#: The fields of :class:`BodyParams`, each ``(B,)`` but ``up`` ``(B, 3)``.
_BODY_FIELDS = ("up", "weight", "mu_wall", "mu_hand", "lever", "half_height", "depth", "goal",
                "goal_weight", "tilt_now", "tilt_max", "tilt_weight", "rise")


@dataclass(frozen=True, kw_only=True)
class BodyParams:
    """The manipulated body of a phase with a motion goal, for the object model
    (:mod:`forte_torch.control.object_model`), batched over B problems.

    Attributes (each ``(B,)`` but ``up``):
        up: ``(B, 3)`` unit direction the body is to move along the face (world +z to lift).
        weight: the body's weight along ``-up`` [N]. mu_wall, mu_hand: the wall's and the
            hand's friction on it.
        lever: the contact's height on the pushed face, a fraction of ``half_height`` (-1
            the lower edge). half_height: the face's half-extent along ``up`` [m]. depth: the
            body's extent along the push normal [m].
        goal: the rise still to go [m] (the goal's height minus the body's sensed rise).
        goal_weight: [1/m^2]. tilt_now: the body's sensed tilt [rad]. tilt_max: the tilt
            limit [rad]. tilt_weight: [1/rad^2].
        rise: the body's sensed rise above where it started [m] (where the floor is, for a
            rollout model that simulates the body; optional in :meth:`create`, default 0).
    """

    up: torch.Tensor
    weight: torch.Tensor
    mu_wall: torch.Tensor
    mu_hand: torch.Tensor
    lever: torch.Tensor
    half_height: torch.Tensor
    depth: torch.Tensor
    goal: torch.Tensor
    goal_weight: torch.Tensor
    tilt_now: torch.Tensor
    tilt_max: torch.Tensor
    tilt_weight: torch.Tensor
    rise: torch.Tensor

    def __post_init__(self) -> None:
        b = self.up.shape[0]
        if self.up.ndim != 2 or self.up.shape[1] != 3:
            raise ShapeError(f"BodyParams.up must be (B, 3), got {tuple(self.up.shape)}")
        for name in _BODY_FIELDS[1:]:
            t = getattr(self, name)
            if not isinstance(t, torch.Tensor) or t.shape != (b,):
                raise ShapeError(f"BodyParams.{name} must be a tensor of shape ({b},), got "
                                 f"{getattr(t, 'shape', type(t).__name__)}; use BodyParams.create(...)")
        with torch.no_grad():
            for name in ("weight", "mu_wall", "mu_hand", "goal_weight", "tilt_max", "tilt_weight"):
                t = getattr(self, name)
                if bool((t < 0).any()) or not bool(torch.isfinite(t).all()):
                    raise ConfigError(f"BodyParams.{name} must be finite and >= 0, got {t.tolist()}")
            for name in ("half_height", "depth"):
                if not bool((getattr(self, name) > 0).all()):
                    raise ConfigError(f"BodyParams.{name} must be > 0 m, got {getattr(self, name).tolist()}")
            if bool(((self.up.norm(dim=-1) - 1).abs() > 1e-4).any()):
                raise ConfigError(f"BodyParams.up must be unit vectors, got {self.up.tolist()}")

    @classmethod
    def create(cls, *, dtype: torch.dtype = torch.float32, device=None, **values) -> BodyParams:
        """Build from numbers or tensors (scalars broadcast to ``(1,)``, ``up`` ``(3,)`` to
        ``(1, 3)``; batch-1 fields broadcast to the largest B). Every field is required."""
        values.setdefault("rise", 0.0)
        missing = [n for n in _BODY_FIELDS if n not in values]
        unknown = sorted(set(values) - set(_BODY_FIELDS))
        if missing or unknown:
            raise ConfigError(f"BodyParams.create needs exactly {', '.join(_BODY_FIELDS)}; "
                              f"missing {missing}, unknown {unknown}")
        out = {"up": _as_batched(values["up"], (3,), "up", dtype, device)}
        for n in _BODY_FIELDS[1:]:
            out[n] = _as_batched(values[n], (), n, dtype, device)
        b = max(t.shape[0] for t in out.values())
        for n, t in out.items():
            if t.shape[0] not in (1, b):
                raise ShapeError(f"BodyParams.{n} has batch {t.shape[0]}, expected 1 or {b}")
            out[n] = t.expand(b, *t.shape[1:])
        return cls(**out)

    @classmethod
    def inert(cls, b: int, dtype: torch.dtype, device=None) -> BodyParams:
        """B problems with no motion goal (zero weights: the term is zero), to stack with
        problems that have one."""
        z = torch.zeros(b, dtype=dtype, device=device)
        up = torch.zeros(b, 3, dtype=dtype, device=device)
        up[:, 2] = 1.0
        one = torch.ones(b, dtype=dtype, device=device)
        return cls(up=up, weight=z, mu_wall=z, mu_hand=z, lever=z, half_height=one, depth=one,
                   goal=z, goal_weight=z, tilt_now=z, tilt_max=z, tilt_weight=z, rise=z)

    def index(self, sl: slice) -> BodyParams:
        return BodyParams(**{n: getattr(self, n)[sl] for n in _BODY_FIELDS})

    def to(self, dtype: torch.dtype | None = None, device=None) -> BodyParams:
        return BodyParams(**{n: getattr(self, n).to(dtype=dtype, device=device) for n in _BODY_FIELDS})

    @staticmethod
    def cat(items: list[BodyParams]) -> BodyParams:
        return BodyParams(**{n: torch.cat([getattr(p, n) for p in items], 0) for n in _BODY_FIELDS})



@dataclass(frozen=True, kw_only=True)
class CostParams:
    """Per-phase weights of eq. (3), batched over B independent problems.

    Build it with :meth:`create` from plain numbers (one problem) or tensors (a batch);
    it is decoupled from the pydantic phase plan on purpose. Every field holds a tensor
    with a leading batch dim B (B = 1 for a single problem); fields may require grad.

    Attributes:
        q: ``(B, 3)`` per-axis tracking weights [1/m^2 cost units], >= 0.
        lambda_e: ``(B,)`` energy weight lambda_E, >= 0.
        rho: ``(B,)`` force-upper-bound weight [1/N^2], >= 0.
        gamma: ``(B,)`` contact-maintenance weight [1/N^2], >= 0.
        f_min: ``(B,)`` lower end of the force band [N], >= 0.
        f_max: ``(B,)`` upper end of the force band [N], >= f_min.
        normal: ``(B, 3)`` unit contact normal pointing INTO the surface (task frame).
        goal: ``(B, 3)`` goal position x_goal [m] (task frame): the point target, or the
            centre of reference of the contact set's rectangle.
        face_axes: ``(B, 2, 3)`` the contact set's in-plane unit axes t_u, t_v (None: a point
            target; the tracking term is then ``||x - x_goal||^2_Q``).
        range_lo, range_hi: ``(B, 2)`` the rectangle's extent [m] along t_u, t_v relative to
            ``goal``: the tracking term penalises only the part of ``x - x_goal`` outside
            it (``lo == hi == 0`` is exactly the point target).
        cone_tan: ``(B,)`` tangent of the push cone's half-angle; cone_weight ``(B,)`` its
            weight [1/N^2] (0: no cone term). See :func:`push_cone_cost`.
        face_stick: ``(B,)`` in [0, 1]: how stiffly the face holds the hand along its plane,
            as a share of its stiffness along n (0: a frictionless face the hand slides on;
            1: the hand sticks, the face resists along its plane as along n). See
            :func:`forte_torch.control.contact_cost.face_state`.
        cone_mean: ``(B,)``: > 0 judges the push cone on each sample's push held over the
            horizon, 0 step by step (see :func:`push_cone_cost`).
        body: the manipulated body and its motion goal (:class:`BodyParams`; None: no
            object model, the cost has no motion term). Needs the contact set.
    """

    q: torch.Tensor
    lambda_e: torch.Tensor
    rho: torch.Tensor
    gamma: torch.Tensor
    f_min: torch.Tensor
    f_max: torch.Tensor
    normal: torch.Tensor
    goal: torch.Tensor
    face_axes: torch.Tensor | None = None
    range_lo: torch.Tensor | None = None
    range_hi: torch.Tensor | None = None
    cone_tan: torch.Tensor | None = None
    cone_weight: torch.Tensor | None = None
    face_stick: torch.Tensor | None = None
    cone_mean: torch.Tensor | None = None
    body: BodyParams | None = None

    def __post_init__(self) -> None:
        b = self.q.shape[0]
        if self.body is not None:
            if not isinstance(self.body, BodyParams):
                raise ConfigError("CostParams.body must be a BodyParams (BodyParams.create(...)) or None")
            if self.body.up.shape[0] != b:
                raise ShapeError(f"CostParams.body has batch {self.body.up.shape[0]}, expected {b}")
            if self.face_axes is None:
                raise ConfigError("CostParams.body (a motion goal) needs the contact-set fields")
        set_fields = [getattr(self, n) is None for n in _SET_FIELDS]
        if any(set_fields) and not all(set_fields):
            raise ConfigError(f"CostParams: the contact-set fields {', '.join(_SET_FIELDS)} "
                              "are given together or not at all")
        for f in fields(self):
            t = getattr(self, f.name)
            if f.name == "body" or (t is None and f.name in _SET_FIELDS):
                continue
            if not isinstance(t, torch.Tensor):
                raise ConfigError(f"CostParams.{f.name} must be a tensor; use CostParams.create(...)")
            if t.shape[0] != b:
                raise ShapeError(
                    f"CostParams fields must share the batch size B={b}; {f.name} has shape {tuple(t.shape)}")
        with torch.no_grad():
            for name in ("q", "lambda_e", "rho", "gamma", "f_min"):
                t = getattr(self, name)
                if bool((t < 0).any()) or not bool(torch.isfinite(t).all()):
                    raise ConfigError(f"CostParams.{name} must be finite and >= 0, got {t.tolist()}")
            if bool((self.f_max < self.f_min).any()):
                raise ConfigError(
                    f"force band needs f_max >= f_min, got f_min={self.f_min.tolist()}, f_max={self.f_max.tolist()}")
            norm = self.normal.norm(dim=-1)
            if bool(((norm - 1).abs() > 1e-4).any()):
                raise ConfigError(f"CostParams.normal must be unit vectors, got norms {norm.tolist()}")
            if self.face_axes is not None:
                if bool((self.range_hi < self.range_lo).any()):
                    raise ConfigError("CostParams.range_hi must be >= range_lo, got "
                                      f"lo={self.range_lo.tolist()}, hi={self.range_hi.tolist()}")
                if bool((self.cone_weight < 0).any()) or bool((self.cone_tan < 0).any()):
                    raise ConfigError("CostParams.cone_tan and cone_weight must be >= 0")
                if bool(((self.face_stick < 0) | (self.face_stick > 1)).any()):
                    raise ConfigError(f"CostParams.face_stick must lie in [0, 1], got {self.face_stick.tolist()}")

    @property
    def has_set(self) -> bool:
        """Whether the contact-set terms are present (a rectangle or a cone)."""
        return self.face_axes is not None

    @property
    def has_body(self) -> bool:
        """Whether the object model's motion term is present (:attr:`body`)."""
        return self.body is not None

    @classmethod
    def create(
        cls,
        *,
        q,
        lambda_e,
        rho,
        gamma,
        f_min,
        f_max,
        normal,
        goal,
        face_axes=None,
        range_lo=None,
        range_hi=None,
        cone_tan=None,
        cone_weight=None,
        face_stick=None,
        cone_mean=None,
        body: BodyParams | None = None,
        dtype: torch.dtype | None = None,
        device: torch.device | str | None = None,
    ) -> CostParams:
        """Build from numbers, sequences or tensors; scalars broadcast to ``(1,)``.

        ``q`` may be a scalar (same weight on each axis), ``(3,)`` or ``(B, 3)``; ``normal``
        and ``goal`` are ``(3,)`` or ``(B, 3)``; the scalar weights are scalars or ``(B,)``.
        The contact set (optional): ``face_axes`` ``(2, 3)`` or ``(B, 2, 3)``, ``range_lo``
        and ``range_hi`` ``(2,)`` or ``(B, 2)``, ``cone_tan`` and ``cone_weight`` scalars or
        ``(B,)`` (the last two default to 0), ``face_stick`` and ``cone_mean`` scalars or ``(B,)`` (default 0).
        Any field of batch 1 broadcasts to the largest B. ``dtype``/``device`` default to
        those of the first tensor argument, else float32 / CPU.
        """
        args = dict(q=q, lambda_e=lambda_e, rho=rho, gamma=gamma, f_min=f_min, f_max=f_max,
                    normal=normal, goal=goal)
        first = next((v for v in args.values() if isinstance(v, torch.Tensor)), None)
        if dtype is None:
            dtype = first.dtype if first is not None and first.is_floating_point() else torch.float32
        if device is None:
            device = first.device if first is not None else torch.device("cpu")
        qt = torch.as_tensor(q, dtype=dtype, device=device) if not isinstance(q, torch.Tensor) else q.to(dtype=dtype, device=device)
        if qt.ndim == 0:
            qt = qt.expand(3)
        out = {
            "q": _as_batched(qt, (3,), "q", dtype, device),
            "normal": _as_batched(normal, (3,), "normal", dtype, device),
            "goal": _as_batched(goal, (3,), "goal", dtype, device),
        }
        for name in ("lambda_e", "rho", "gamma", "f_min", "f_max"):
            out[name] = _as_batched(args[name], (), name, dtype, device)
        if face_axes is not None:
            out["face_axes"] = _as_batched(face_axes, (2, 3), "face_axes", dtype, device)
            out["range_lo"] = _as_batched(range_lo if range_lo is not None else (0.0, 0.0), (2,),
                                          "range_lo", dtype, device)
            out["range_hi"] = _as_batched(range_hi if range_hi is not None else (0.0, 0.0), (2,),
                                          "range_hi", dtype, device)
            out["cone_tan"] = _as_batched(0.0 if cone_tan is None else cone_tan, (), "cone_tan", dtype, device)
            out["cone_weight"] = _as_batched(0.0 if cone_weight is None else cone_weight, (),
                                             "cone_weight", dtype, device)
            out["face_stick"] = _as_batched(0.0 if face_stick is None else face_stick, (),
                                            "face_stick", dtype, device)
            out["cone_mean"] = _as_batched(0.0 if cone_mean is None else cone_mean, (),
                                           "cone_mean", dtype, device)
        elif any(v is not None for v in (range_lo, range_hi, cone_tan, cone_weight, face_stick, cone_mean)):
            raise ConfigError("CostParams.create: range_lo, range_hi, cone_tan, cone_weight, face_stick and cone_mean "
                              "need face_axes (the contact set's in-plane axes)")
        b = max(t.shape[0] for t in out.values())
        for name, t in out.items():
            if t.shape[0] not in (1, b):
                raise ShapeError(f"{name} has batch {t.shape[0]}, expected 1 or {b}")
            if t.shape[0] == 1 and b > 1:
                out[name] = t.expand(b, *t.shape[1:])
        if body is not None:
            body = body.to(dtype=dtype, device=device)
            if body.up.shape[0] == 1 and b > 1:
                body = BodyParams.cat([body] * b)
        return cls(**out, body=body)

    @property
    def batch_size(self) -> int:
        return int(self.q.shape[0])

    def index(self, i: int | slice) -> CostParams:
        """The problems ``i`` of the batch (keeps the batch dim)."""
        sl = slice(i, i + 1) if isinstance(i, int) else i
        return CostParams(**{f.name: None if getattr(self, f.name) is None
                             else (self.body.index(sl) if f.name == "body" else getattr(self, f.name)[sl])
                             for f in fields(self)})

    def with_set(self) -> CostParams:
        """The same problems with the contact-set fields present (a zero-size point set
        with no cone where they were absent), e.g. to stack with problems that have a set."""
        if self.has_set:
            return self
        b, dt, dev = self.batch_size, self.q.dtype, self.q.device
        axes = torch.zeros(b, 2, 3, dtype=dt, device=dev)
        zeros2 = torch.zeros(b, 2, dtype=dt, device=dev)
        zeros = torch.zeros(b, dtype=dt, device=dev)
        return CostParams(**{f.name: getattr(self, f.name) for f in fields(self)
                             if f.name not in _SET_FIELDS},
                          face_axes=axes, range_lo=zeros2, range_hi=zeros2.clone(), cone_tan=zeros,
                          cone_weight=zeros.clone(), face_stick=zeros.clone(), cone_mean=zeros.clone())

    @staticmethod
    def stack(items: list[CostParams]) -> CostParams:
        """Concatenate several parameter sets along the batch dim (a point target stacked
        with contact sets becomes a zero-size set)."""
        if any(p.has_set for p in items) and not all(p.has_set for p in items):
            items = [p.with_set() for p in items]
        body = None
        if any(p.has_body for p in items):
            body = BodyParams.cat([p.body if p.body is not None
                                   else BodyParams.inert(p.batch_size, p.q.dtype, p.q.device) for p in items])
        return CostParams(**{f.name: None if getattr(items[0], f.name) is None
                             else torch.cat([getattr(p, f.name) for p in items], 0)
                             for f in fields(CostParams) if f.name != "body"}, body=body)

    def to(self, dtype: torch.dtype | None = None, device=None) -> CostParams:
        return CostParams(**{f.name: None if getattr(self, f.name) is None
                             else getattr(self, f.name).to(dtype=dtype, device=device)
                             for f in fields(self)})  # BodyParams.to as well


def penetration(positions: torch.Tensor, x_contact: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """Penetration delta of each position past the contact surface (see module docstring).

    Args:
        positions: ``(B, ..., 3)`` EE positions [m], task frame.
        x_contact: ``(B, 3)`` contact point [m].
        normal: ``(B, 3)`` unit normal pointing into the surface.

    Returns:
        ``(B, ..., 3)`` delta [m]: ``x - x_c`` where ``n^T (x - x_c) > 0``, else 0.
    """
    extra = positions.ndim - 2
    shape = (positions.shape[0],) + (1,) * extra + (3,)
    e = positions - x_contact.reshape(shape)
    depth = (e * normal.reshape(shape)).sum(-1, keepdim=True)
    return e * (depth > 0).to(e.dtype)


def predicted_force(delta: torch.Tensor, sigma_hat: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """F_pred = |n^T Sigma_hat delta| [N], the predicted normal force.

    Args:
        delta: ``(B, ..., 3)`` penetration [m].
        sigma_hat: ``(B, 3, 3)`` stiffness estimate [N/m] (SPD).
        normal: ``(B, 3)`` unit contact normal.

    Returns:
        ``(B, ...)`` force magnitude [N].
    """
    extra = delta.ndim - 2
    sn = (sigma_hat.transpose(-1, -2) @ normal.unsqueeze(-1)).squeeze(-1)  # (B, 3) = Sigma^T n
    return (delta * sn.reshape((sn.shape[0],) + (1,) * extra + (3,))).sum(-1).abs()


def _as_sigma(sigma_hat: torch.Tensor, batch: int) -> torch.Tensor:
    check_trailing_shape(sigma_hat, (3, 3), "sigma_hat")
    if sigma_hat.ndim == 2:
        sigma_hat = sigma_hat.unsqueeze(0)
    if sigma_hat.ndim != 3 or sigma_hat.shape[0] not in (1, batch):
        raise ShapeError(f"sigma_hat must be (3, 3) or (B={batch}, 3, 3), got {tuple(sigma_hat.shape)}")
    return sigma_hat.expand(batch, 3, 3)


def cost_terms(
    positions: torch.Tensor,
    params: CostParams,
    x_contact: torch.Tensor,
    sigma_hat: torch.Tensor,
) -> CostTerms:
    """The four stage-cost terms of eq. (3) at every predicted position.

    Args:
        positions: ``(B, N, H, 3)`` (or any ``(B, ..., 3)``) predicted EE positions [m].
        params: the per-problem weights, batch B (or 1, broadcast).
        x_contact: ``(B, 3)`` or ``(3,)`` contact point [m].
        sigma_hat: ``(B, 3, 3)`` or ``(3, 3)`` stiffness estimate [N/m].

    Returns:
        :class:`CostTerms` of shape ``(B, N, H)`` (the shape of ``positions`` minus the last dim).
    """
    check_trailing_shape(positions, (3,), "positions")
    if positions.ndim < 2:
        raise ShapeError(f"positions must be (B, ..., 3), got {tuple(positions.shape)}")
    b = positions.shape[0]
    if params.batch_size not in (1, b):
        raise ShapeError(f"params has batch {params.batch_size}, positions has batch {b}")
    sigma = _as_sigma(sigma_hat, b)
    xc = x_contact.reshape(-1, 3).expand(b, 3)
    extra = positions.ndim - 2
    bshape = (b,) + (1,) * extra

    def per(t: torch.Tensor) -> torch.Tensor:
        return t.expand(b, *t.shape[1:]).reshape(bshape + t.shape[1:])

    normal = params.normal.expand(b, 3)
    delta = penetration(positions, xc, normal)                       # (B, N, H, 3)
    err = positions - per(params.goal)
    if params.has_set:
        err = outside_rectangle(err, params)
    tracking = (err * err * per(params.q)).sum(-1)
    sd = torch.einsum("bij,b...j->b...i", sigma, delta)                # Sigma delta, (B, N, H, 3)
    energy = per(params.lambda_e) * (delta * sd).sum(-1)
    force = (sd * normal.reshape((*bshape, 3))).sum(-1).abs()        # |n^T Sigma delta|
    upper = per(params.rho) * torch.relu(force - per(params.f_max)).square()
    lower = per(params.gamma) * torch.relu(per(params.f_min) - force).square()
    # the push cone needs the actions (see push_cone_cost); per position it is not defined
    return CostTerms(tracking, energy, upper, lower, torch.zeros_like(tracking))


def outside_rectangle(err: torch.Tensor, params: CostParams) -> torch.Tensor:
    """The part of ``err = x - x_goal`` ``(B, ..., 3)`` outside the contact set's rectangle.

    With ``a_k = t_k . err`` the coordinates along the in-plane axes, the nearest point of
    the rectangle is ``x_goal + sum_k clamp(a_k, lo_k, hi_k) t_k``; what is returned is
    ``err - sum_k clamp(a_k, lo_k, hi_k) t_k`` (zero inside the rectangle's plane region,
    exactly ``err`` for a zero-size range).
    """
    b = err.shape[0]
    extra = err.ndim - 2
    axes = params.face_axes.expand(b, 2, 3)
    shape2 = (b,) + (1,) * extra + (2,)
    a = torch.einsum("b...i,bki->b...k", err, axes)                              # (B, ..., 2)
    lo = params.range_lo.expand(b, 2).reshape(shape2)
    hi = params.range_hi.expand(b, 2).reshape(shape2)
    inside = torch.minimum(torch.maximum(a, lo), hi)
    return err - torch.einsum("b...k,bki->b...i", inside, axes)


def push_cone_cost(actions: torch.Tensor, rel: torch.Tensor, params: CostParams,
                   k_c: torch.Tensor) -> torch.Tensor:
    """The push-cone term of the contact set, per sample ``(B, N)``.

    The push of an action ``u`` is the force the controller commands with it at rest,
    ``f = K_c u``; with ``f_n = n . f`` and ``f_t = |f - f_n n|`` the term is::

        cone_weight * sum_h [n . e_h > 0] * ReLU(f_t - tan(theta) f_n)^2

    over the predicted in-contact steps (``rel`` = predicted ``e = x - x_c``, horizon-major
    ``(B, H, N, 3)``; ``actions`` ``(B, N, H, 3)``). A push along the normal costs nothing;
    one leaning past the cone (e.g. beyond the hand's friction cone, where the pad slips)
    costs as much as a force above F_max by the same amount.

    With ``cone_mean`` (the loop's default, ``control.push_cone="mean"``) the cone judges
    each sample's push held over the horizon, the mean of ``f`` over its in-contact steps,
    counted once per such step: a pad slips under a sustained lean, not under one step's
    exploration noise. Judged step by step, the noise alone (about 6 N across the normal
    per sample at the tilted cap, against a 15 degree cone that allows 2 N) made the term
    about 40 000 on every press step, twice the band's, and the hand never pushed into the
    band (``forte run tilted_spring --k 400 --set scene_params.tilt_deg=30``).
    """
    b = actions.shape[0]
    nrm = params.normal.expand(b, 3)
    f = torch.einsum("bij,bnhj->bhni", k_c.expand(b, 3, 3).to(actions.dtype), actions)  # (B, H, N, 3)
    inside = (torch.einsum("bhni,bi->bhn", rel, nrm) > 0).to(actions.dtype)
    tan = params.cone_tan.expand(b).reshape(b, 1, 1)
    on_mean = (params.cone_mean.expand(b) > 0).reshape(b, 1)
    weight = params.cone_weight.expand(b).reshape(b, 1)
    sustained = per_step = None
    if bool(on_mean.any()):  # each sample's push held over its in-contact steps
        count = inside.sum(1)                                                       # (B, N)
        mean = (inside.unsqueeze(-1) * f).sum(1) / count.clamp_min(1.0).unsqueeze(-1)  # (B, N, 3)
        mn = torch.einsum("bni,bi->bn", mean, nrm)
        mt = (mean - mn.unsqueeze(-1) * nrm.reshape(b, 1, 3)).norm(dim=-1)
        sustained = count * torch.relu(mt - tan[:, 0] * mn).square()                # (B, N)
        if bool(on_mean.all()):
            return weight * sustained
    fn = torch.einsum("bhni,bi->bhn", f, nrm)
    ft = (f - fn.unsqueeze(-1) * nrm.reshape(b, 1, 1, 3)).norm(dim=-1)
    per_step = (inside * torch.relu(ft - tan * fn).square()).sum(1)                  # (B, N)
    return weight * (per_step if sustained is None else torch.where(on_mean, sustained, per_step))


def set_horizon_cost_terms(rel: torch.Tensor, actions: torch.Tensor, params: CostParams,
                           state_x_contact: torch.Tensor, sigma_hat: torch.Tensor,
                           k_c: torch.Tensor) -> CostTerms:
    """:func:`horizon_cost_terms` with the contact set: the tracking term measured to the
    rectangle (:func:`outside_rectangle`) and the push-cone term added."""
    terms = horizon_cost_terms(rel, params, state_x_contact, sigma_hat)
    b = rel.shape[0]
    off = (state_x_contact.reshape(-1, 3).expand(b, 3) - params.goal.expand(b, 3)).reshape(b, 1, 1, 3)
    err = outside_rectangle(rel + off, params)                                  # (B, H, N, 3)
    tracking = (err * err * params.q.expand(b, 3).reshape(b, 1, 1, 3)).sum(-1).sum(1)
    cone = push_cone_cost(actions, rel, params, k_c)
    return CostTerms(tracking, terms.energy, terms.force_upper, terms.contact, cone)


def horizon_cost_terms(
    rel: torch.Tensor,
    params: CostParams,
    x_contact: torch.Tensor,
    sigma_hat: torch.Tensor,
) -> CostTerms:
    """Eq. (3) summed over the horizon, fused for the MPPI hot path.

    Same numbers as ``cost_terms(x_c + rel, ...).sum_horizon()`` but from positions
    relative to the contact point in the rollout's horizon-major layout, with one batched
    matmul (component-major, rows contiguous over H x N) for every linear form (Sigma e, Q e, n^T Sigma e, n^T e, o^T Q e).

    Args:
        rel: ``(B, H, N, 3)`` ``e = x - x_c`` [m] (from ``rollout_relative``).
        params: weights, batch B (or 1).
        x_contact: ``(B, 3)`` contact point [m].
        sigma_hat: ``(B, 3, 3)`` stiffness estimate [N/m].

    Returns:
        :class:`CostTerms`, each ``(B, N)``.
    """
    b, h, n, _ = rel.shape
    sigma = _as_sigma(sigma_hat, b)
    nrm = params.normal.expand(b, 3)
    q = params.q.expand(b, 3)
    off = x_contact.reshape(-1, 3).expand(b, 3) - params.goal.expand(b, 3)   # x_c - x_goal
    zero = torch.zeros_like(q)
    sym = 0.5 * (sigma + sigma.transpose(-1, -2))
    diag = torch.diagonal(sym, dim1=-2, dim2=-1)                               # (B, 3)
    cross = 2 * torch.stack([sym[:, 0, 1], sym[:, 1, 2], sym[:, 2, 0]], dim=-1)
    sn = (sigma.transpose(-1, -2) @ nrm.unsqueeze(-1)).squeeze(-1)            # Sigma^T n
    # features phi(e) = [e, e*e, (ex ey, ey ez, ez ex)] -> columns
    # [e'Sigma e, e'Qe + 2 o'Qe, n'Sigma e, n'e]  (o = x_c - x_goal)
    w = torch.stack([
        torch.cat([zero, diag, cross], -1),
        torch.cat([2 * q * off, q, zero], -1),
        torch.cat([sn, zero, zero], -1),
        torch.cat([nrm, zero, zero], -1),
    ], dim=-1)                                                                # (B, 9, 4)
    # component-major (B, 3, HN): a view when rel comes from rollout_relative, else one copy
    e = rel.permute(0, 3, 1, 2).reshape(b, 3, h * n)
    phi = torch.cat([e, e * e, e * e.roll(-1, dims=1)], dim=1)                # (B, 9, HN)
    y = torch.bmm(w.transpose(-1, -2), phi)                                   # (B, 4, HN)
    inside = y[:, 3] > 0
    col = lambda t: t.expand(b).reshape(b, 1)  # noqa: E731
    tracking = y[:, 1] + (q * off * off).sum(-1, keepdim=True)
    energy = col(params.lambda_e) * torch.where(inside, y[:, 0], 0.0)
    force = torch.where(inside, y[:, 2].abs(), 0.0)
    upper = col(params.rho) * (force - col(params.f_max)).clamp_min(0.0).square()
    lower = col(params.gamma) * (col(params.f_min) - force).clamp_min(0.0).square()
    sums = torch.stack([tracking, energy, upper, lower]).reshape(4, b, h, n).sum(2)  # (4, B, N)
    return CostTerms(sums[0], sums[1], sums[2], sums[3], torch.zeros_like(sums[0]))
