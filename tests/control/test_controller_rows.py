"""The force controller over B rows: a row's numbers do not depend on which rows share it.

Every check compares a B-row controller, stepped in one call or in subsets, against B
one-row controllers stepped alone; equality is bitwise (assert_close with zero tolerance).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ControllerConfig, CostParams, ForceController, MPPIConfig, OSCConfig
from forte_torch.estimation import EstimatorConfig

D = torch.float64
KC = torch.tensor([[900.0, 40.0, -120.0], [40.0, 700.0, 30.0], [-120.0, 30.0, 820.0]], dtype=D)
N = torch.tensor([0.0, 0.0, -1.0], dtype=D)


def _sigma(r: int) -> torch.Tensor:
    return 200 * torch.eye(3, dtype=D) * (1 + 0.5 * r)


def _ctl(b: int, seeds: list[int], first: int = 0, **control) -> ForceController:
    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=32, horizon=6, dtype="float64"),
                          control=ControllerConfig(**control), osc=OSCConfig(),
                          sigma0=torch.stack([_sigma(first + i) for i in range(b)]), seeds=seeds)
    ctl.hold_stiffness(KC)
    return ctl


def _params(f_lo: float, f_hi: float) -> CostParams:
    return CostParams.create(q=10.0, lambda_e=1.0, rho=50.0, gamma=50.0, f_min=f_lo, f_max=f_hi,
                             normal=N.tolist(), goal=[0.0, 0.0, 0.0], dtype=D)


# per step, per row: (f_n [N], depth [m], band). Row 0 goes over 1.2 F_max on step 2, row 1 on
# step 0 and stays over F_max (it keeps backing off), row 2 reads NaN once (changes nothing)
READINGS = [
    [(3.0, 0.004, (2.0, 6.0)), (9.0, 0.006, (2.0, 6.0)), (float("nan"), 0.003, (2.0, 6.0))],
    [(5.0, 0.004, (2.0, 6.0)), (8.0, 0.01, (2.0, 6.0)), (2.0, 0.003, (2.0, 6.0))],
    [(12.0, 0.02, (2.0, 6.0)), (11.0, 0.02, (2.0, 6.0)), (4.0, 0.004, (2.0, 6.0))],
]


def _run(ctl: ForceController, rows: list[int], step: int, push: list[bool]) -> tuple[torch.Tensor, list]:
    f = torch.tensor([READINGS[step][r][0] for r in rows], dtype=D)
    d = torch.tensor([READINGS[step][r][1] for r in rows], dtype=D)
    band = torch.tensor([READINGS[step][r][2] for r in rows], dtype=D)
    ctl.guard(rows, f, d, band)
    x = torch.tensor([[0.0, 0.0, 0.01 * (r + 1)] for r in rows], dtype=D)
    return ctl.act(rows, x, torch.zeros(len(rows), 3, dtype=D), [_params(2.0, 6.0) for _ in rows],
                   torch.tensor([[0.0, 0.0, -0.002]] * len(rows), dtype=D), push=push)


@pytest.mark.parametrize("push", [False, True])
def test_rows_together_equal_rows_alone(push: bool) -> None:
    together = _ctl(3, [5, 6, 7])
    alone = [_ctl(1, [s], first=r) for r, s in enumerate((5, 6, 7))]
    for step in range(3):
        a, logs = _run(together, [0, 1, 2], step, [push] * 3)
        for r in range(3):
            single = alone[r]
            f, d, band = READINGS[step][r]
            single.guard([0], torch.tensor([f], dtype=D), torch.tensor([d], dtype=D), torch.tensor([band], dtype=D))
            x = torch.tensor([[0.0, 0.0, 0.01 * (r + 1)]], dtype=D)
            a1, logs1 = single.act([0], x, torch.zeros(1, 3, dtype=D), [_params(2.0, 6.0)],
                                   torch.tensor([[0.0, 0.0, -0.002]], dtype=D), push=[push])
            assert_close(a[r], a1[0], rtol=0, atol=0)
            assert logs[r] == logs1[0]
            assert_close(together.mppi.plan[r], single.mppi.plan[0], rtol=0, atol=0)
            assert bool(together.backing_off[r]) == bool(single.backing_off[0])
    assert together.backoffs.tolist() == [1, 1, 0]
    assert together.backing_off.tolist() == [True, True, False]


def test_a_subset_leaves_the_other_rows_untouched() -> None:
    ctl = _ctl(3, [1, 2, 3])
    _run(ctl, [0, 1, 2], 0, [False] * 3)
    plan2, over2, steps2 = ctl.mppi.plan[2].clone(), int(ctl._over[2]), int(ctl._steps[2])
    _run(ctl, [0, 1], 1, [False, False])
    assert_close(ctl.mppi.plan[2], plan2, rtol=0, atol=0)
    assert int(ctl._over[2]) == int(over2) and int(ctl._steps[2]) == int(steps2)


def test_backoff_commands_mid_band_then_lowers_while_the_force_stays_high() -> None:
    ctl = _ctl(1, [0])
    k_n = float(N @ KC @ N)
    for step, f in enumerate((9.0, 9.0, 7.5)):
        ctl.guard([0], torch.tensor([f], dtype=D), torch.tensor([0.01], dtype=D), torch.tensor([[2.0, 6.0]], dtype=D))
        a, logs = ctl.act([0], torch.zeros(1, 3, dtype=D), torch.zeros(1, 3, dtype=D), [_params(2.0, 6.0)],
                          torch.zeros(1, 3, dtype=D), push=[False])
        assert logs[0].get("safety_backoff") is True
        # the target force: the band's middle (4 N), then lowered by the excess over F_max
        target = {0: 4.0, 1: 4.0 - 3.0, 2: 1.0 - 1.5}[step]
        assert_close(float(a[0] @ N), max(target, 0.0) / k_n)


def test_a_latched_push_is_capped_at_the_safety_force() -> None:
    ctl = _ctl(1, [0])
    # an over-force latches the cap; the next reading in band ends the back-off
    for f in (9.0, 5.0):
        ctl.guard([0], torch.tensor([f], dtype=D), torch.tensor([0.01], dtype=D), torch.tensor([[2.0, 6.0]], dtype=D))
    prior = torch.tensor([[0.0, 0.0, -0.05]], dtype=D)  # a deep push
    a, logs = ctl.act([0], torch.zeros(1, 3, dtype=D), torch.zeros(1, 3, dtype=D), [_params(2.0, 6.0)], prior,
                      push=[False])
    k_n = float(N @ KC @ N)
    assert logs[0].get("safety_cap") is True
    # a point target (no contact set): the offset along n is capped
    assert_close(float(a[0] @ N), 1.2 * 6.0 / k_n)


def test_the_cap_reads_the_normal_force_of_the_whole_offset() -> None:
    """Where the face holds the hand, an offset along the face changes the normal force under
    a coupled K_c: the cap judges n^T K_c u there, and k_n u_n where the hand may slide. (It
    judged u_n everywhere, and on the wall lift a latched cap held u_n while the MPPI pushed
    up, so that the normal force fell to 3-4 N and the pad slipped.)"""
    kc = torch.tensor([[790.0, 0.0, -637.0], [0.0, 315.0, 0.0], [-637.0, 0.0, 782.0]], dtype=D)
    n = torch.tensor([1.0, 0.0, 0.0], dtype=D)
    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=8, horizon=4, dtype="float64"),
                          control=ControllerConfig(safety_cap=True), osc=OSCConfig(),
                          sigma0=200 * torch.eye(3, dtype=D).expand(2, 3, 3).clone(), seeds=[0, 1])
    ctl.hold_stiffness(kc)
    ctl.guard([0, 1], torch.tensor([5.0, 5.0], dtype=D), torch.tensor([0.01, 0.01], dtype=D),
              torch.tensor([[2.0, 10.0], [2.0, 10.0]], dtype=D))
    # row 0: in and up, u_n 30 mm (k_n u_n = 23.7 N) but n^T K_c u = 23.7 - 19.1 = 4.6 N: not capped;
    # row 1: straight in at 30 mm, 23.7 N: capped to 12 N
    u = torch.tensor([[0.030, 0.0, 0.030], [0.030, 0.0, 0.0]], dtype=D).numpy()
    held = np.array([True, True])
    out, capped = ctl._cap([0, 1], u, n.expand(2, 3).numpy(), held)
    assert capped.tolist() == [False, True]
    assert_close(torch.from_numpy(out[0]), torch.from_numpy(u[0]), rtol=0, atol=0)
    assert_close(float(n @ kc @ torch.from_numpy(out[1])), 1.2 * 10.0)
    assert_close(torch.from_numpy(out[1] - u[1]) @ torch.tensor([0.0, 1.0, 1.0], dtype=D),
                 torch.tensor(0.0, dtype=D))  # taken off along n only
    # a hand the face does not hold: the offset along n, k_n u_n = 23.7 N, is capped on both
    out, capped = ctl._cap([0, 1], u, n.expand(2, 3).numpy(), np.array([False, False]))
    assert capped.tolist() == [True, True]
    assert_close(torch.from_numpy(out[:, 0]), torch.full((2,), 1.2 * 10.0 / 790.0, dtype=D))


def test_act_without_a_robot_model_or_held_stiffness_is_refused() -> None:
    from forte_torch.exceptions import ConfigError

    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=8, horizon=4),
                          control=ControllerConfig(), osc=OSCConfig(), sigma0=200 * torch.eye(3, dtype=D))
    with pytest.raises(ConfigError, match="robot="):
        ctl.act([0], torch.zeros(1, 3, dtype=D), torch.zeros(1, 3, dtype=D), [_params(2.0, 6.0)],
                torch.zeros(1, 3, dtype=D), push=[False])
