"""Eq. (3) of sampled action sequences through the task-space contact model, fused: the
MPPI's default cost (:func:`sample_cost`) and the state a contact set's face sees
(:func:`face_state`).

These sit between the model (:mod:`forte_torch.control.rollout`) and the cost
(:mod:`forte_torch.control.cost`) on one side and their users on the other: the MPPI
(:mod:`forte_torch.control.mppi`) takes :func:`sample_cost` as its default cost, and the
rollout models (:mod:`forte_torch.control.models`) predict force with :func:`face_state` and
offer :func:`sample_cost` as the contact model's fused path. Neither of those two modules
imports the other for them.
"""

from __future__ import annotations

import torch

from forte_torch.control.cost import (
    CostParams,
    CostTerms,
    horizon_cost_terms,
    set_horizon_cost_terms,
)
from forte_torch.control.rollout import ContactState, rollout_relative

__all__ = ["face_state", "sample_cost"]


def sample_cost(state: ContactState, params: CostParams, actions: torch.Tensor) -> CostTerms:
    """Roll ``actions`` ``(B, N, H, 3)`` out and return eq. (3) per sample, ``(B, N)`` per term."""
    if params.has_set:
        state = face_state(state, params)
        rel = rollout_relative(state, params.normal.expand(state.batch_size, 3), actions)
        return set_horizon_cost_terms(rel, actions, params, state.x_contact, state.sigma_hat, state.k_c)
    rel = rollout_relative(state, params.normal.expand(state.batch_size, 3), actions)
    return horizon_cost_terms(rel, params, state.x_contact, state.sigma_hat)


def face_state(state: ContactState, params: CostParams) -> ContactState:
    """The state a contact set's face sees: where the set has an extent (a face, not a
    point), the environment pushes back along the face normal only, with the stiffness
    ``n^T Sigma_hat n`` (Sigma_hat -> (n^T Sigma_hat n) n n^T), so sliding along the face
    neither predicts force nor stores energy. A zero-size set keeps the full Sigma_hat (a
    point target's)."""
    b = state.batch_size
    n = params.normal.expand(b, 3).to(state.sigma_hat.dtype)
    k_n = torch.einsum("bi,bij,bj->b", n, state.sigma_hat, n)
    along = k_n.reshape(b, 1, 1) * n.unsqueeze(-1) * n.unsqueeze(-2)
    extent = (params.range_hi - params.range_lo).expand(b, 2).abs().sum(-1) > 0
    sigma = torch.where(extent.reshape(b, 1, 1), along, state.sigma_hat)
    return ContactState(x_ee=state.x_ee, x_contact=state.x_contact, sigma_hat=sigma,
                        k_c=state.k_c, alpha=state.alpha)
