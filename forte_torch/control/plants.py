"""Plants behind one protocol: B environments that a closed loop senses and acts on.

A loop sees a plant only through two calls, for all B rows at once:

* :meth:`BatchPlant.observe` -> :class:`PlantReading`: what the controller may sense (the
  end-effector position and the force it exerts on the environment, (B, 3) tensors);
* :meth:`BatchPlant.observation` ``(row)``: one row's reading as its episode senses it
  (at least ``ee_pos`` (3,), ``force`` (3,) and ``time``, equal to that row of
  :meth:`observe`; the MuJoCo plant's is the full :class:`~forte_torch.sim.Observation`);
* :meth:`BatchPlant.apply` ``(actions (B, 3), active (B,) | None)``: one control step of
  the active rows (the others hold); returns the rows that failed, with their errors.

Ground truth stays behind the protocol. Three plants implement it:

* :class:`forte_torch.sim.batch.MujocoPlant`: B MuJoCo environments of the Panda, the
  500 Hz OSC computed once for all rows per physics step (the toolkit's ground truth);
* :class:`ContactSurrogatePlant`: plan verification's surrogate: the task-space contact
  model (:mod:`forte_torch.control.rollout`) whose environment is each row's own belief
  Sigma_hat (a plan's prior), and whose contact is the face the loop names
  (:meth:`~ContactSurrogatePlant.set_contact`); no simulator, no declared stiffness;
* :class:`DifferentiablePlant`: the tuning surrogate: the OSC's first-order response against
  a true spring ``k n n^T``, differentiable in the actions (backpropagation through time).

Sign convention (project-wide): ``force`` is what the end effector exerts ON the environment;
pressing along the inward face normal ``n`` gives ``n . force > 0``.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import torch

from forte_torch.control.cost import penetration, predicted_force
from forte_torch.control.rollout import ContactState, contact_step_matrices, predict_step
from forte_torch.exceptions import ShapeError

__all__ = ["BatchPlant", "ContactSurrogatePlant", "DifferentiablePlant", "PlantReading"]


class PlantReading(NamedTuple):
    """What the controller may sense of B rows.

    Attributes:
        ee_pos: (B, 3) end-effector position [m], world (task) frame.
        force: (B, 3) force the end effector exerts on the environment [N].
        time: (B,) simulated time of each row [s].
    """

    ee_pos: torch.Tensor
    force: torch.Tensor
    time: torch.Tensor


@runtime_checkable
class BatchPlant(Protocol):
    """B environments stepped together (see the module docstring)."""

    @property
    def batch_size(self) -> int: ...

    def observe(self) -> PlantReading: ...

    def observation(self, row: int) -> Any: ...

    def apply(self, actions: torch.Tensor, active: torch.Tensor | None = None) -> dict[int, Exception]: ...


def _active(active: torch.Tensor | None, b: int, device: torch.device) -> torch.Tensor:
    if active is None:
        return torch.ones(b, dtype=torch.bool, device=device)
    if active.shape != (b,) or active.dtype != torch.bool:
        raise ShapeError(f"active must be a ({b},) bool mask, got {tuple(active.shape)} {active.dtype}")
    return active


def _check_actions(actions: torch.Tensor, b: int) -> None:
    if actions.shape != (b, 3):
        raise ShapeError(f"actions must have shape ({b}, 3) (EE target offsets [m]), got {tuple(actions.shape)}")


class ContactSurrogatePlant:
    """Plan verification's plant: the contact model under each row's belief Sigma_hat.

    Each row's end effector follows the OSC's first-order response
    (:func:`~forte_torch.control.rollout.predict_step`) against the environment
    ``Sigma_hat`` at the contact the loop names with :meth:`set_contact` (in verification:
    the face of the plan's phase, which may move with a pushed body).

    Args:
        x_ee: (B, 3) start positions [m]. sigma: (B, 3, 3) each row's Sigma_hat [N/m].
        k_c: (B, 3, 3) the OSC's task-space stiffness [N/m]. alpha: (B,) settling fraction
            per control step. dt: control period [s].
    """

    def __init__(self, x_ee: torch.Tensor, sigma: torch.Tensor, k_c: torch.Tensor, alpha: torch.Tensor,
                 dt: float) -> None:
        b = x_ee.shape[0]
        if x_ee.shape != (b, 3) or sigma.shape != (b, 3, 3) or k_c.shape != (b, 3, 3) or alpha.shape != (b,):
            raise ShapeError("ContactSurrogatePlant needs x_ee (B, 3), sigma (B, 3, 3), k_c (B, 3, 3), "
                             f"alpha (B,); got {tuple(x_ee.shape)}, {tuple(sigma.shape)}, "
                             f"{tuple(k_c.shape)}, {tuple(alpha.shape)}")
        self.x, self.sigma, self.k_c, self.alpha, self.dt = x_ee, sigma, k_c, alpha, float(dt)
        self.x_contact = x_ee.clone()
        self.normal = torch.zeros_like(x_ee)
        self.normal[:, 2] = -1.0
        self.steps = torch.zeros(b, dtype=torch.long)

    @property
    def batch_size(self) -> int:
        return self.x.shape[0]

    def set_contact(self, x_contact: torch.Tensor, normal: torch.Tensor) -> None:
        """The contact point (B, 3) [m] and inward unit normal (B, 3) of each row's surface."""
        b = self.batch_size
        if x_contact.shape != (b, 3) or normal.shape != (b, 3):
            raise ShapeError(f"set_contact needs x_contact and normal of shape ({b}, 3), got "
                             f"{tuple(x_contact.shape)} and {tuple(normal.shape)}")
        self.x_contact, self.normal = x_contact.clone(), normal.clone()  # rows are written in place

    def set_contact_row(self, row: int, x_contact: torch.Tensor, normal: torch.Tensor) -> None:
        """:meth:`set_contact` for one row: its contact point (3,) [m] and inward normal (3,)."""
        if x_contact.shape != (3,) or normal.shape != (3,):
            raise ShapeError(f"set_contact_row needs x_contact and normal of shape (3,), got "
                             f"{tuple(x_contact.shape)} and {tuple(normal.shape)}")
        self.x_contact[row] = x_contact.to(self.x_contact.dtype)
        self.normal[row] = normal.to(self.normal.dtype)

    def observation(self, row: int) -> PlantReading:
        """Row ``row``'s reading (its (3,) ee_pos and force, and its time)."""
        delta = penetration(self.x[row:row + 1], self.x_contact[row:row + 1], self.normal[row:row + 1])
        force = (self.sigma[row:row + 1] @ delta.unsqueeze(-1)).squeeze(-1)
        return PlantReading(ee_pos=self.x[row], force=force[0], time=self.steps[row].to(self.x.dtype) * self.dt)

    def observe(self) -> PlantReading:
        delta = penetration(self.x, self.x_contact, self.normal)
        force = (self.sigma @ delta.unsqueeze(-1)).squeeze(-1)
        return PlantReading(ee_pos=self.x, force=force, time=self.steps.to(self.x.dtype) * self.dt)

    def normal_force(self, row: int) -> float:
        """Row ``row``'s force along its normal, ``|n^T Sigma delta|`` [N], computed for the
        row alone (so it does not depend on which rows share the batch)."""
        x, x_c, n = self.x[row:row + 1], self.x_contact[row:row + 1], self.normal[row:row + 1]
        return float(predicted_force(penetration(x, x_c, n), self.sigma[row:row + 1], n).reshape(()))

    def apply(self, actions: torch.Tensor, active: torch.Tensor | None = None) -> dict[int, Exception]:
        _check_actions(actions, self.batch_size)
        act = _active(active, self.batch_size, self.x.device)
        state = ContactState.create(x_ee=self.x, x_contact=self.x_contact, sigma_hat=self.sigma,
                                    k_c=self.k_c, alpha=self.alpha, dtype=self.x.dtype)
        moved = predict_step(state, self.normal, actions)
        self.x = moved if active is None else torch.where(act.unsqueeze(-1), moved, self.x)
        self.steps = self.steps + act.to(torch.long)
        return {}


class DifferentiablePlant:
    """The tuning surrogate's plant: the OSC's first-order response against a true spring.

    Row b's environment is ``sigma_true[b]`` at the contact point ``x_contact[b]`` with the
    inward normal ``normal[b]``; the end effector moves by ``alpha u`` in free space and by
    the contact step (:func:`~forte_torch.control.rollout.contact_step_matrices`) where the
    commanded point lies past the surface. Everything is differentiable in the actions and
    in the stiffnesses (no in-place updates).

    Args:
        x_ee: (B, 3) start positions [m]. x_contact, normal: (B, 3). sigma_true: (B, 3, 3)
            [N/m]. k_c: (B, 3, 3) [N/m]. alpha: (B,). dt: control period [s].
    """

    def __init__(self, x_ee: torch.Tensor, x_contact: torch.Tensor, normal: torch.Tensor,
                 sigma_true: torch.Tensor, k_c: torch.Tensor, alpha: torch.Tensor, dt: float) -> None:
        b = x_ee.shape[0]
        for name, v, shape in (("x_contact", x_contact, (b, 3)), ("normal", normal, (b, 3)),
                               ("sigma_true", sigma_true, (b, 3, 3)), ("k_c", k_c, (b, 3, 3)),
                               ("alpha", alpha, (b,))):
            if v.shape != shape:
                raise ShapeError(f"DifferentiablePlant: {name} must have shape {shape}, got {tuple(v.shape)}")
        self.x_contact, self.normal, self.sigma_true = x_contact, normal, sigma_true
        self.alpha, self.dt = alpha, float(dt)
        eye = torch.eye(3, dtype=sigma_true.dtype, device=sigma_true.device)
        self._m, self._g = contact_step_matrices(sigma_true + 1e-9 * eye, k_c, alpha)
        self.e = x_ee - x_contact  # the state: the EE relative to the contact point
        self.steps = torch.zeros(b, dtype=torch.long)

    @property
    def batch_size(self) -> int:
        return self.e.shape[0]

    def observe(self) -> PlantReading:
        depth = (self.e * self.normal).sum(-1)
        delta = self.e * (depth > 0).to(self.e.dtype).unsqueeze(-1)
        force = torch.einsum("bij,bj->bi", self.sigma_true, delta)
        return PlantReading(ee_pos=self.x_contact + self.e, force=force,
                            time=self.steps.to(self.e.dtype) * self.dt)

    def observation(self, row: int) -> PlantReading:
        """Row ``row``'s reading (its (3,) ee_pos and force, and its time)."""
        e, n = self.e[row], self.normal[row]
        delta = e * ((e * n).sum() > 0).to(e.dtype)
        return PlantReading(ee_pos=self.x_contact[row] + e, force=self.sigma_true[row] @ delta,
                            time=self.steps[row].to(e.dtype) * self.dt)

    def apply(self, actions: torch.Tensor, active: torch.Tensor | None = None) -> dict[int, Exception]:
        b = self.batch_size
        _check_actions(actions, b)
        act = _active(active, b, self.e.device)
        e, u = self.e, actions
        inside = ((e + u) * self.normal).sum(-1, keepdim=True) > 0
        e_contact = torch.einsum("bij,bj->bi", self._m, e) + torch.einsum("bij,bj->bi", self._g, u)
        moved = torch.where(inside, e_contact, e + self.alpha.reshape(b, 1) * u)
        self.e = moved if active is None else torch.where(act.unsqueeze(-1), moved, e)
        self.steps = self.steps + act.to(torch.long)
        return {}
