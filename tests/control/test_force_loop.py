"""Issue 21: the force loop plans pushes in contact, keeps a push's direction inside the
action box, and holds the hand on a point target's line along the face normal."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ControllerConfig, CostParams, ForceController, MPPIConfig, OSCConfig
from forte_torch.control.mppi import fit_box, mppi_step
from forte_torch.control.rollout import ContactState
from forte_torch.estimation import EstimatorConfig
from forte_torch.exceptions import ConfigError

D = torch.float64
# K_c of the spring button's pressing pose (rounded): the x-z coupling leans an offset's force
KC = torch.tensor([[194.0, -14.0, -215.0], [-14.0, 226.0, 48.0], [-215.0, 48.0, 1106.0]], dtype=D)
N = torch.tensor([0.0, 0.0, -1.0], dtype=D)
BOUND = torch.full((3,), 0.05, dtype=D)


def test_fit_box_shrinks_along_the_direction_and_leaves_the_inside_alone() -> None:
    u = torch.tensor([[0.01, -0.02, 0.03], [0.2, -0.05, 0.1], [-0.06, 0.0, 0.0]], dtype=D)
    out = fit_box(u, BOUND)
    assert_close(out[0], u[0], rtol=0, atol=0)
    assert_close(out[1], u[1] * (0.05 / 0.2))
    assert_close(out[2], torch.tensor([-0.05, 0.0, 0.0], dtype=D))
    assert bool((out.abs() <= 0.05 + 1e-15).all())


def _pushes(map_fit: str) -> tuple[torch.Tensor, torch.Tensor]:
    k_n = float(N @ KC @ N)
    amap = (k_n * torch.linalg.inv(KC)).unsqueeze(0)
    state = ContactState.create(x_ee=torch.tensor([0.0, 0.0, 0.005], dtype=D), x_contact=torch.zeros(3, dtype=D),
                                sigma_hat=800 * torch.eye(3, dtype=D), k_c=KC, alpha=0.26, dtype=D)
    params = CostParams.create(q=[400.0, 400.0, 50.0], lambda_e=1.0, rho=50.0, gamma=50.0, f_min=27.0,
                               f_max=37.0, normal=N.tolist(), goal=[0.0, 0.0, 0.02], dtype=D)
    plan = torch.tensor([0.0, 0.0, -0.045], dtype=D).expand(1, 6, 3).clone()  # a hard push along n
    g = torch.Generator().manual_seed(0)
    res = mppi_step(plan, plan[:, 0], state, params, noise_l=0.002 * torch.eye(3, dtype=D), max_offset=BOUND,
                    num_samples=64, num_warm=32, temperature=1.0, generator=g, action_map=amap, map_fit=map_fit)
    return res.samples, amap


def test_a_push_keeps_its_force_along_n_when_the_box_binds() -> None:
    """With ``scale`` every rolled-out offset commands a force parallel to its push; per-axis
    clipping leans the force off the normal where the x offset saturates (the drift that
    walked the hand off the cap at k = 1600)."""
    scaled, _ = _pushes("scale")
    clipped, _ = _pushes("clip")
    assert bool((scaled.abs() <= 0.05 + 1e-12).all())

    def lean(samples: torch.Tensor) -> torch.Tensor:  # tangential / normal force of K_c u
        f = torch.einsum("ij,bnhj->bnhi", KC, samples)
        fn = (f * N).sum(-1)
        ft = (f - fn.unsqueeze(-1) * N).norm(dim=-1)
        return ft / fn.abs()

    # the nominal push of 0.045 m along n needs u = (-0.063, 0.008, -0.058): clipping x and z
    # leaves 0.9 N of the 44 N sideways; scaling keeps it along n
    assert float(lean(scaled)[0, 0].max()) < 1e-9
    assert float(lean(clipped)[0, 0].max()) > 0.015


def _controller(**control) -> ForceController:
    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=32, horizon=6, dtype="float64"),
                          control=ControllerConfig(safety=False, **control), osc=OSCConfig(),
                          sigma0=800 * torch.eye(3, dtype=D), seeds=[3])
    ctl.hold_stiffness(KC)
    return ctl


def _act(ctl: ForceController, *, push: bool, x_ee: torch.Tensor, contact_set: bool = False,
         hold: bool | None = None) -> torch.Tensor:
    extra = {}
    if contact_set:
        extra = dict(face_axes=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], range_lo=[-0.01, -0.01],
                     range_hi=[0.01, 0.01], cone_tan=0.5, cone_weight=50.0)
    params = CostParams.create(q=[400.0, 400.0, 50.0], lambda_e=1.0, rho=50.0, gamma=50.0, f_min=12.0,
                               f_max=18.0, normal=N.tolist(), goal=[0.0, 0.0, -0.02], dtype=D, **extra)
    act, _ = ctl.act([0], x_ee.reshape(1, 3), torch.tensor([[x_ee[0], x_ee[1], 0.0]], dtype=D), [params],
                     torch.tensor([[0.0, 0.0, -0.004]], dtype=D), push=[push],
                     hold=None if hold is None else [hold])
    return act[0]


def test_the_tangent_hold_pulls_a_point_target_back_along_the_face_only() -> None:
    x = torch.tensor([0.03, -0.01, -0.01], dtype=D)  # 3 cm and 1 cm beside the goal's line
    held = _act(_controller(tangent_gain=0.5, tangent_ramp_steps=0, tangent_target="goal"), push=True, x_ee=x)
    free = _act(_controller(tangent_gain=0.0), push=True, x_ee=x)
    # the same MPPI step (same seed) plus 0.5 x the in-plane offset (-0.03, +0.01, 0), fitted
    want = free + torch.tensor([-0.015, 0.005, 0.0], dtype=D)
    assert_close(held, want / max(1.0, float((want.abs() / 0.05).max())))
    # ramped over 10 steps of the push: a tenth of that share on its first step
    ramped = _act(_controller(tangent_gain=0.5, tangent_ramp_steps=10, tangent_target="goal"), push=True, x_ee=x)
    want = free + torch.tensor([-0.0015, 0.0005, 0.0], dtype=D)
    assert_close(ramped, want / max(1.0, float((want.abs() / 0.05).max())))
    # offsets (not pushes) and contact sets are left to the MPPI
    assert_close(_act(_controller(tangent_gain=0.5), push=False, x_ee=x),
                 _act(_controller(tangent_gain=0.0), push=False, x_ee=x), rtol=0, atol=0)
    assert_close(_act(_controller(tangent_gain=0.5), push=True, x_ee=x, contact_set=True),
                 _act(_controller(tangent_gain=0.0), push=True, x_ee=x, contact_set=True), rtol=0, atol=0)
    # and so are rows whose EE site is not what meets the face (hold=False: the tilted cap)
    assert_close(_act(_controller(tangent_gain=0.5), push=True, x_ee=x, hold=False),
                 _act(_controller(tangent_gain=0.0), push=True, x_ee=x), rtol=0, atol=0)


def test_the_default_hold_keeps_the_hand_where_the_push_began() -> None:
    """``tangent_target="landing"``: on the push's first step the hand is where it landed (no
    pull, 3 cm off the goal's line or not); once it has slid 1 cm along the face, the hold
    pulls it back by half of that. With ``tangent_settle_steps`` the target then moves to
    the goal's line: a quarter of the way per step with 4."""
    x0 = torch.tensor([0.03, -0.01, -0.01], dtype=D)
    x1 = x0 + torch.tensor([0.01, 0.0, -0.002], dtype=D)  # slid 1 cm in x (and 2 mm deeper)

    def two_steps(**cfg: object) -> tuple[torch.Tensor, torch.Tensor]:
        ctl, ref = _controller(tangent_ramp_steps=0, **cfg), _controller(tangent_gain=0.0)
        assert_close(_act(ctl, push=True, x_ee=x0), _act(ref, push=True, x_ee=x0), rtol=0, atol=0)
        return _act(ctl, push=True, x_ee=x1), _act(ref, push=True, x_ee=x1)

    held, free = two_steps(tangent_settle_steps=0)
    want = free + torch.tensor([-0.005, 0.0, 0.0], dtype=D)
    assert_close(held, want / max(1.0, float((want.abs() / 0.05).max())))
    held, free = two_steps(tangent_settle_steps=4)
    # the target: x0 + (goal - x0) / 4 in the face plane, goal (0, 0, -0.02): (0.0225, -0.0075)
    want = free + 0.5 * torch.tensor([0.0225 - 0.04, -0.0075 + 0.01, 0.0], dtype=D)
    assert_close(held, want / max(1.0, float((want.abs() / 0.05).max())))
    with pytest.raises(ConfigError, match="tangent_target"):
        ControllerConfig(tangent_target="axis")
    with pytest.raises(ConfigError, match="tangent_settle_steps"):
        ControllerConfig(tangent_settle_steps=-1)


def test_pushes_in_contact_where_the_contact_point_is_known_unless_switched_off() -> None:
    from types import SimpleNamespace

    from forte_torch.runner.episode import plans_in_pushes

    point = SimpleNamespace(is_set=False, mode="press")
    slide = SimpleNamespace(is_set=True, mode="slide")
    on, off = ControllerConfig(), ControllerConfig(push_in_contact=False)
    assert plans_in_pushes(False, point, True, on, True) and not plans_in_pushes(False, point, False, on, True)
    assert not plans_in_pushes(True, point, True, on, False), "a finger's corner meets the face: offsets"
    assert not plans_in_pushes(True, point, True, off, True), "the pre-issue-21 rule: only contact sets"
    assert plans_in_pushes(True, slide, False, off, False) and not plans_in_pushes(False, slide, False, off, False)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("push_fit", "shrink", r"push_fit must be 'scale' or 'clip'"),
    ("tangent_gain", 1.5, r"tangent_gain must lie in \[0, 1\]"),
    ("tangent_gain", -0.1, r"tangent_gain must lie in \[0, 1\]"),
    ("tangent_ramp_steps", 2.5, r"tangent_ramp_steps must be an int in \[0, 1000\]"),
])
def test_bad_loop_settings_name_what_is_accepted(field: str, value, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ControllerConfig(**{field: value})


def test_rows_that_push_and_rows_that_do_not_share_one_call_bit_for_bit() -> None:
    """A batch mixing pushing and offset rows gives each row what it gets alone."""
    def ctl(b: int, seeds: list[int]) -> ForceController:
        c = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=32, horizon=6, dtype="float64"),
                            control=ControllerConfig(safety=False), osc=OSCConfig(),
                            sigma0=torch.stack([800 * torch.eye(3, dtype=D)] * b), seeds=seeds)
        c.hold_stiffness(KC)
        return c

    params = CostParams.create(q=[400.0, 400.0, 50.0], lambda_e=1.0, rho=50.0, gamma=50.0, f_min=12.0,
                               f_max=18.0, normal=N.tolist(), goal=[0.0, 0.0, -0.02], dtype=D)
    x = torch.tensor([[0.01, 0.0, -0.01], [0.0, -0.02, 0.004]], dtype=D)
    prior = torch.tensor([[0.0, 0.0, -0.004]] * 2, dtype=D)
    both, alone = ctl(2, [4, 9]), [ctl(1, [4]), ctl(1, [9])]
    for step in range(3):
        push = [True, False] if step != 1 else [False, True]
        got, _ = both.act([0, 1], x, torch.zeros(2, 3, dtype=D), [params, params], prior, push=push)
        for r in range(2):
            one, _ = alone[r].act([0], x[r:r + 1], torch.zeros(1, 3, dtype=D), [params], prior[r:r + 1],
                                  push=[push[r]])
            assert_close(got[r], one[0], rtol=0, atol=0)
