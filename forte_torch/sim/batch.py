"""B MuJoCo environments behind the plant protocol (:class:`~forte_torch.control.plants.BatchPlant`).

:class:`MujocoPlant` holds B :class:`~forte_torch.sim.plant.Plant` objects (any scenes) and
steps the active ones together with :func:`~forte_torch.sim.plant.control_steps`: MuJoCo
steps each environment's data in turn, the 500 Hz OSC runs once for all rows per physics
step. A row that blows up is reported by :meth:`MujocoPlant.apply` and leaves; its neighbours
go on, computing exactly what they would alone.

    plant = MujocoPlant([Plant(make_scene("spring_button", k=k)) for k in (50, 200, 800)])
    failed = plant.apply(torch.tensor([[0.0, 0.0, -0.01]] * 3))
    reading = plant.observe()          # (3, 3) ee_pos and force
    plant.observation(1)               # the full Observation of row 1
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from forte_torch.control.plants import PlantReading
from forte_torch.exceptions import PlantError, ShapeError
from forte_torch.sim.plant import Observation, Plant, control_steps

__all__ = ["MujocoPlant"]


class MujocoPlant:
    """B MuJoCo plants stepped in lockstep (see the module docstring).

    Args:
        plants: the environments, one per row.
        observations: each plant's current :class:`Observation`, if the caller has it
            (default: read from the plants).
    """

    def __init__(self, plants: Sequence[Plant], observations: Sequence[Observation] | None = None) -> None:
        self.plants = list(plants)
        self._obs: list[Observation] = (list(observations) if observations is not None
                                        else [p.observe() for p in self.plants])
        if len(self._obs) != len(self.plants):
            raise ShapeError(f"MujocoPlant: {len(self._obs)} observations for {len(self.plants)} plants")
        self.failed: dict[int, PlantError] = {}

    @property
    def batch_size(self) -> int:
        return len(self.plants)

    def observation(self, row: int) -> Observation:
        """Row ``row``'s full :class:`Observation` (after its last step)."""
        return self._obs[row]

    def observe(self) -> PlantReading:
        obs = self._obs
        return PlantReading(ee_pos=torch.stack([o.ee_pos for o in obs]),
                            force=torch.stack([o.force for o in obs]),
                            time=torch.tensor([o.time for o in obs], dtype=torch.float64))

    def apply(self, actions: torch.Tensor | np.ndarray, active: torch.Tensor | None = None,
              ) -> dict[int, Exception]:
        """One control step of the active rows (offsets from the measured EE position,
        clipped per axis to each plant's ``max_offset``); the rows that failed this step,
        with their :class:`PlantError` (a row that failed before is never stepped again)."""
        b = self.batch_size
        u = actions.detach().cpu().numpy() if isinstance(actions, torch.Tensor) else np.asarray(actions)
        if u.shape != (b, 3):
            raise ShapeError(f"actions must have shape ({b}, 3) (EE target offsets [m]), got {u.shape}")
        if active is not None and (active.shape != (b,) or active.dtype != torch.bool):
            raise ShapeError(f"active must be a ({b},) bool mask, got {tuple(active.shape)} {active.dtype}")
        rows = [i for i in range(b) if (active is None or bool(active[i])) and i not in self.failed]
        return self.step_rows(rows, [u[i] for i in rows])

    def step_rows(self, rows: Sequence[int], actions: Sequence[np.ndarray | torch.Tensor]) -> dict[int, Exception]:
        """:meth:`apply` for the listed rows and their (3,) actions."""
        new: dict[int, Exception] = {}
        moving, targets = [], []
        for i, a in zip(rows, actions, strict=True):
            try:
                targets.append(self.plants[i].action_target(a))
                moving.append(i)
            except PlantError as exc:  # a non-finite action: the row fails before it moves
                new[i] = exc
        if moving:
            outs = control_steps([self.plants[i] for i in moving], np.stack(targets))
            for i, out in zip(moving, outs, strict=True):
                if isinstance(out, PlantError):
                    new[i] = out
                else:
                    self._obs[i] = out
        self.failed.update(new)  # type: ignore[arg-type]
        return new
