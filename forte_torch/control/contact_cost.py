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
from forte_torch.control.object_model import rollout_motion_cost
from forte_torch.control.rollout import ContactState, rollout_relative

__all__ = ["face_state", "sample_cost"]


def sample_cost(state: ContactState, params: CostParams, actions: torch.Tensor) -> CostTerms:
    """Roll ``actions`` ``(B, N, H, 3)`` out and return eq. (3) per sample, ``(B, N)`` per term;
    with a motion goal (``params.body``) also the object model's term
    (:func:`forte_torch.control.object_model.rollout_motion_cost`)."""
    if params.has_set:
        state = face_state(state, params)
        normal = params.normal.expand(state.batch_size, 3)
        rel = rollout_relative(state, normal, actions)
        terms = set_horizon_cost_terms(rel, actions, params, state.x_contact, state.sigma_hat, state.k_c)
        if params.body is not None:  # the object model: the body's slide and tilt against its goal
            terms = terms._replace(motion=rollout_motion_cost(rel, params.body, normal, state.sigma_hat,
                                                              state.k_c, state.alpha))
        return terms
    rel = rollout_relative(state, params.normal.expand(state.batch_size, 3), actions)
    return horizon_cost_terms(rel, params, state.x_contact, state.sigma_hat)


def face_state(state: ContactState, params: CostParams) -> ContactState:
    """The state a contact set's face sees: where the set has an extent (a face, not a
    point), the environment pushes back with the stiffness ``k = n^T Sigma_hat n`` along the
    face normal and ``face_stick * k`` along the face's plane:
    ``Sigma_hat -> k (n n^T + s (I - n n^T))``.

    ``s = 0`` is a frictionless face: sliding along it neither predicts force nor stores
    energy. ``s = 1`` is a hand that sticks: on the box faces the pad's friction holds the
    hand, and the box is held by the floor and the wall, so a push along the face moves
    neither. Under a coupled K_c a frictionless face makes a push along the face change the
    predicted normal force (the hand would slide and K_c's coupling would turn the slide
    into a normal force), which the stuck hand never shows: on a rigid wall the MPPI then
    leans the push 40 degrees downward to hold a normal force the plant does not feel. A
    zero-size set keeps the full Sigma_hat (a point target's)."""
    b = state.batch_size
    n = params.normal.expand(b, 3).to(state.sigma_hat.dtype)
    k_n = torch.einsum("bi,bij,bj->b", n, state.sigma_hat, n)
    nn = n.unsqueeze(-1) * n.unsqueeze(-2)
    stick = params.face_stick.expand(b).to(nn.dtype).reshape(b, 1, 1)
    eye = torch.eye(3, dtype=nn.dtype, device=nn.device)
    along = k_n.reshape(b, 1, 1) * (nn + stick * (eye - nn))
    extent = (params.range_hi - params.range_lo).expand(b, 2).abs().sum(-1) > 0
    sigma = torch.where(extent.reshape(b, 1, 1), along, state.sigma_hat)
    return ContactState(x_ee=state.x_ee, x_contact=state.x_contact, sigma_hat=sigma,
                        k_c=state.k_c, alpha=state.alpha)
