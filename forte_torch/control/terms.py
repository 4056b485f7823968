"""The MPPI's cost as a sum of named terms: eq. (3)'s four (and the push cone) plus any
the user adds.

The cost protocol (:class:`CostTerm`): a callable

    term(rollout: Rollout, actions, state: ContactState, params: CostParams) -> (B, N, H)

giving a stage cost per sample and horizon step (``actions`` ``(B, N, H, 3)`` [m]); the MPPI
sums it over the horizon. :func:`make_cost_fn` turns a rollout model and a mapping of named
terms into the ``cost_fn(state, params, actions) -> CostTerms`` that
:func:`forte_torch.control.mppi.mppi_step` takes; what it returns is a :class:`CostSum`: the
eq. (3) :class:`~forte_torch.control.cost.CostTerms` (zeros with ``eq3=False``) with the user
terms beside them, each ``(B, N)``, in ``extra``. ``total`` and ``named()`` include them, so
the controller's log records every term by name.

With the default rollout model and no user terms the MPPI keeps its fused eq. (3) path
(:func:`~forte_torch.control.contact_cost.sample_cost`): the default numbers do not change.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Protocol

import torch

from forte_torch.control.cost import CostParams, CostTerms
from forte_torch.control.models import ContactRollout, Rollout, RolloutModel, rollout_cost_terms
from forte_torch.control.rollout import ContactState
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = ["EQ3_TERMS", "CostSum", "CostTerm", "make_cost_fn"]

#: The names eq. (3) uses (and the contact set's push cone, and the object model's motion
#: term); a user term may not take one.
EQ3_TERMS = ("tracking", "energy", "force_upper", "contact", "push_cone", "motion")


class CostTerm(Protocol):
    """``term(rollout, actions (B, N, H, 3), state, params) -> (B, N, H)`` stage costs."""

    def __call__(self, rollout: Rollout, actions: torch.Tensor, state: ContactState,
                 params: CostParams) -> torch.Tensor: ...


class CostSum(CostTerms):
    """:class:`CostTerms` (the eq. (3) terms) plus named user terms in ``extra``.

    Iterating it gives the six :class:`CostTerms` fields only (so code that slices
    :class:`CostTerms` field by field keeps working); ``total``, ``named()`` and
    ``sum_horizon()`` include the user terms. With ``eq3=False`` the eq. (3) fields are zeros
    and ``named()`` leaves them out.
    """

    def __new__(cls, tracking, energy, force_upper, contact, push_cone=None, motion=None, *,
                extra: Mapping[str, torch.Tensor] | None = None, eq3: bool = True):
        self = super().__new__(cls, tracking, energy, force_upper, contact, push_cone, motion)
        self.extra = dict(extra or {})
        self.eq3 = eq3
        return self

    @property
    def total(self) -> torch.Tensor:
        base = super().total if getattr(self, "eq3", True) else torch.zeros_like(self.tracking)
        for t in getattr(self, "extra", {}).values():
            base = base + t
        return base

    def named(self) -> dict[str, torch.Tensor]:
        out = super().named() if getattr(self, "eq3", True) else {}
        out.update(getattr(self, "extra", {}))
        return out

    def sum_horizon(self) -> CostSum:
        return CostSum(*(None if t is None else t.sum(dim=-1) for t in self),
                       extra={k: v.sum(dim=-1) for k, v in getattr(self, "extra", {}).items()},
                       eq3=getattr(self, "eq3", True))


def _check_terms(terms: Mapping[str, CostTerm] | None) -> dict[str, CostTerm]:
    out: dict[str, CostTerm] = {}
    for name, fn in (terms or {}).items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"a cost term's name must be an identifier, got {name!r}")
        if name in EQ3_TERMS:
            raise ConfigError(f"cost term name {name!r} is taken by eq. (3); eq. (3)'s names are "
                              f"{', '.join(EQ3_TERMS)} (pass eq3=False to replace eq. (3) entirely)")
        if not callable(fn):
            raise ConfigError(f"cost term {name!r} must be callable (rollout, actions, state, params) "
                              f"-> (B, N, H), got {type(fn).__name__}")
        out[name] = fn
    return out


def make_cost_fn(rollout: RolloutModel | None = None, terms: Mapping[str, CostTerm] | None = None,
                 *, eq3: bool = True) -> Callable[[ContactState, CostParams, torch.Tensor], CostTerms]:
    """The ``cost_fn(state, params, actions (B, N, H, 3)) -> CostTerms (B, N)`` of a rollout
    model and named user terms (see the module docstring).

    ``rollout`` None is the task-space contact model. With the contact model (or any model
    with a ``fused_cost``) and neither user terms nor ``eq3=False``, the fused eq. (3) path
    is returned as it is (``sample_cost`` for the contact model).
    """
    model = ContactRollout() if rollout is None else rollout
    if not callable(model):
        raise ConfigError(f"a rollout model must be callable (state, params, actions) -> Rollout, "
                          f"got {type(model).__name__}")
    user = _check_terms(terms)
    if not eq3 and not user:
        raise ConfigError("eq3=False needs at least one user cost term (the cost would be zero)")
    fused = getattr(model, "fused_cost", None)
    if fused is not None and not user and eq3:
        return fused

    def cost_fn(state: ContactState, params: CostParams, actions: torch.Tensor) -> CostTerms:
        ro = model(state, params, actions)
        if eq3:
            base = rollout_cost_terms(ro, actions, state, params)
        else:
            z = actions.new_zeros(actions.shape[:2])
            base = CostTerms(z, z, z, z, z)
        extra = {}
        for name, fn in user.items():
            t = fn(ro, actions, state, params)
            if t.shape != actions.shape[:3]:
                raise ShapeError(f"cost term {name!r} must return (B, N, H) = {tuple(actions.shape[:3])}, "
                                 f"got {tuple(t.shape)}")
            extra[name] = t.sum(-1)
        return CostSum(*base, extra=extra, eq3=eq3)

    return cost_fn
