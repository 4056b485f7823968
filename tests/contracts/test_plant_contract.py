"""Contract every plant behind the protocol meets (:class:`forte_torch.control.plants.BatchPlant`):
MuJoCo, the plan-verification surrogate and the differentiable surrogate.

Each factory builds B = 3 rows (springs of k = 50, 200, 800 N/m under the end effector, the
inward normal pointing down). The contract: readings of the right shape, dtype and sign;
rest in free space; pressing along the normal makes the force grow; inactive rows hold;
a row does not depend on the rows beside it; the same inputs give the same readings; a bad
action is refused with an error that names the shape."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from forte_torch.control.plants import BatchPlant, ContactSurrogatePlant, DifferentiablePlant
from forte_torch.exceptions import ShapeError
from forte_torch.sim.batch import MujocoPlant
from forte_torch.sim.plant import Plant
from forte_torch.sim.scenes import make_scene
from forte_torch.tasks.spring import CAP_TOP_HEIGHT

KS = (50.0, 200.0, 800.0)
DOWN = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
D = torch.float64


def _mujoco(rows: tuple[int, ...]) -> MujocoPlant:
    plants = [Plant(make_scene("spring_button", k=KS[r])) for r in rows]
    for p in plants:  # over the cap, 1 cm above it, at rest
        for _ in range(40):
            p.control_step_to(np.array([0.55, 0.0, CAP_TOP_HEIGHT + 0.01]))
    return MujocoPlant(plants)


def _start(rows: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    b = len(rows)
    x0 = torch.tensor([0.5, 0.0, 0.30], dtype=D).expand(b, 3).clone()
    return x0, x0 + 0.01 * DOWN  # the surface 1 cm below the end effector


def _surrogate(rows: tuple[int, ...]) -> ContactSurrogatePlant:
    x0, x_c = _start(rows)
    b = len(rows)
    sigma = torch.stack([KS[r] * torch.outer(DOWN, DOWN) + 1e-3 * torch.eye(3, dtype=D) for r in rows])
    plant = ContactSurrogatePlant(x0, sigma, torch.full((b, 3, 3), 0.0, dtype=D) + 450.0 * torch.eye(3, dtype=D),
                                  torch.full((b,), 0.264, dtype=D), 0.05)
    plant.set_contact(x_c, DOWN.expand(b, 3).clone())
    return plant


def _differentiable(rows: tuple[int, ...]) -> DifferentiablePlant:
    x0, x_c = _start(rows)
    b = len(rows)
    sigma = torch.stack([KS[r] * torch.outer(DOWN, DOWN) for r in rows])
    return DifferentiablePlant(x0, x_c, DOWN.expand(b, 3).clone(), sigma, 450.0 * torch.eye(3, dtype=D).expand(b, 3, 3),
                               torch.full((b,), 0.264, dtype=D), 0.05)


PLANTS: dict[str, Callable[[tuple[int, ...]], BatchPlant]] = {
    "mujoco": _mujoco, "contact_surrogate": _surrogate, "differentiable": _differentiable}
# free-space force tolerance [N]: MuJoCo's sensed force is estimated from joint torques
FREE_FORCE = {"mujoco": 1.0, "contact_surrogate": 0.0, "differentiable": 0.0}
PRESS_STEPS = {"mujoco": 30, "contact_surrogate": 12, "differentiable": 12}


def _press(plant: BatchPlant, steps: int, active: torch.Tensor | None = None) -> list:
    b = plant.batch_size
    readings = []
    for _ in range(steps):
        assert plant.apply(0.02 * DOWN.expand(b, 3).clone(), active) == {}
        readings.append(plant.observe())
    return readings


@pytest.fixture(params=sorted(PLANTS))
def name(request) -> str:
    return request.param


def test_reading_shapes_dtypes_and_rest(name: str) -> None:
    plant = PLANTS[name]((0, 1, 2))
    assert isinstance(plant, BatchPlant) and plant.batch_size == 3
    r0 = plant.observe()
    for field, shape in (("ee_pos", (3, 3)), ("force", (3, 3)), ("time", (3,))):
        v = getattr(r0, field)
        assert v.shape == shape and v.dtype == torch.float64 and bool(torch.isfinite(v).all()), field
    for _ in range(3):  # free space, zero action: the hand stays and feels nothing
        assert plant.apply(torch.zeros(3, 3, dtype=D)) == {}
    r1 = plant.observe()
    assert float((r1.ee_pos - r0.ee_pos).norm(dim=-1).max()) < 1e-3
    assert float(r1.force.norm(dim=-1).max()) <= FREE_FORCE[name]
    assert bool((r1.time > r0.time).all())


def test_pressing_along_the_normal_makes_the_force_grow(name: str) -> None:
    plant = PLANTS[name]((0, 1, 2))
    readings = _press(plant, PRESS_STEPS[name])
    f_n = torch.stack([r.force @ DOWN for r in readings])  # (T, B)
    assert bool(torch.isfinite(f_n).all())
    assert bool((f_n[-1] > 1.0).all()), f"no contact force after pressing: {f_n[-1].tolist()}"
    assert bool((f_n[-1] > f_n[0] + 1.0).all()), f"the force did not grow: {f_n[0].tolist()} -> {f_n[-1].tolist()}"
    # under the same press the stiffer spring gives way less: its hand stays higher
    z = readings[-1].ee_pos[:, 2]
    assert float(z[2]) > float(z[1]) > float(z[0]), z.tolist()


def test_one_rows_observation_is_that_row_of_observe(name: str) -> None:
    plant = PLANTS[name]((0, 1, 2))
    _press(plant, 4)
    whole = plant.observe()
    for row in range(3):
        one = plant.observation(row)
        torch.testing.assert_close(torch.as_tensor(one.ee_pos), whole.ee_pos[row], rtol=0, atol=1e-15)
        torch.testing.assert_close(torch.as_tensor(one.force), whole.force[row], rtol=0, atol=1e-12)
        assert float(one.time) == float(whole.time[row])


def test_inactive_rows_hold(name: str) -> None:
    plant = PLANTS[name]((0, 1, 2))
    r0 = plant.observe()
    active = torch.tensor([True, False, True])
    r1 = _press(plant, 3, active)[-1]
    torch.testing.assert_close(r1.ee_pos[1], r0.ee_pos[1], rtol=0, atol=0)
    torch.testing.assert_close(r1.time[1], r0.time[1], rtol=0, atol=0)
    assert float((r1.ee_pos[0] - r0.ee_pos[0]).norm()) > 1e-3


def test_a_row_does_not_depend_on_its_neighbours(name: str) -> None:
    batch = _press(PLANTS[name]((0, 1, 2)), 8)[-1]
    alone = _press(PLANTS[name]((1,)), 8)[-1]
    torch.testing.assert_close(batch.ee_pos[1], alone.ee_pos[0], rtol=0, atol=0)
    torch.testing.assert_close(batch.force[1], alone.force[0], rtol=0, atol=0)


def test_same_inputs_same_readings(name: str) -> None:
    a, b = _press(PLANTS[name]((0, 1, 2)), 5)[-1], _press(PLANTS[name]((0, 1, 2)), 5)[-1]
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=0)


def test_a_bad_action_is_refused_naming_the_shape(name: str) -> None:
    plant = PLANTS[name]((0, 1, 2))
    with pytest.raises(ShapeError, match=r"\(3, 3\)"):
        plant.apply(torch.zeros(2, 3, dtype=D))
    with pytest.raises(ShapeError, match="bool mask"):
        plant.apply(torch.zeros(3, 3, dtype=D), torch.ones(3))


def test_the_differentiable_plant_has_gradients_in_the_actions() -> None:
    plant = _differentiable((0, 1, 2))
    u = torch.full((3, 3), 0.0, dtype=D, requires_grad=True)
    total = torch.zeros((), dtype=D)
    for _ in range(6):
        plant.apply(u + 0.02 * DOWN)
        total = total + (plant.observe().force @ DOWN).sum()
    (g,) = torch.autograd.grad(total, u)
    assert bool(torch.isfinite(g).all()) and float(g[:, 2].abs().min()) > 0
