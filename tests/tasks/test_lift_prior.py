"""The wall lift's template pushes with the force the object model says lifts this box."""

from __future__ import annotations

import math

import pytest
import torch

from forte_torch._registry import get_family
from forte_torch.control.config import OSCConfig
from forte_torch.control.object_model import lift_window
from forte_torch.planning.validators import GRAVITY
from forte_torch.sim.scenes import scene_facts
from forte_torch.tasks._box import BOX_HALF, LIFT_PRIOR_M, LIFT_V, robot_push_stiffness
from forte_torch.tasks.wall_lift import FIXED_LIFT_PRIOR, WINDOW_SHARE, lift_prior
from forte_torch.types import StiffnessLevel


def _facts(**params):
    fam = get_family("wall_lift")
    return fam, fam.robot_facts(scene_facts("wall_lift", **params), OSCConfig())


@pytest.mark.parametrize("mass, mu, mu_hand", [(0.09, 0.5, 1.0), (0.27, 0.25, 0.8), (0.175, 0.27, 0.93)])
def test_the_lift_prior_is_a_push_inside_the_lift_window(mass: float, mu: float, mu_hand: float) -> None:
    fam, facts = _facts(box_mass=mass, mu=mu, mu_hand=mu_hand)
    plan = fam.template(facts, StiffnessLevel.MEDIUM)
    lift = plan["phases"][-1]
    lo, hi = lift["force_band"]
    k_n = robot_push_stiffness(facts)
    assert k_n is not None and 100 < k_n < 5000
    f = [k_n * v for v in lift["action_prior"]]  # the force the push commands
    f_n = lo + 0.25 * (hi - lo)
    torch.testing.assert_close(torch.tensor(f[0]), torch.tensor(f_n), rtol=1e-4, atol=1e-3)
    assert f[1] == 0.0
    win = lift_window(f_n, weight=mass * GRAVITY, mu_wall=mu, mu_hand=mu_hand,
                      lever=0.5 * (LIFT_V[0] + LIFT_V[1]), half_height=BOX_HALF, depth=2 * BOX_HALF)
    assert win.ok and win.lo_n < f[2] < win.hi_n  # slides the box, within the hand's friction
    # the window's push, or the contract's least upward push where that is more
    want = max(win.lo_n + WINDOW_SHARE * (win.hi_n - win.lo_n), k_n * LIFT_PRIOR_M)
    torch.testing.assert_close(torch.tensor(f[2]), torch.tensor(want), rtol=1e-4, atol=1e-3)


def test_a_heavier_box_gets_a_harder_push_up() -> None:
    _, light = _facts(box_mass=0.09, mu=0.5, mu_hand=1.0)
    _, heavy = _facts(box_mass=0.25, mu=0.5, mu_hand=1.0)
    lo, hi = 2.0, 13.0
    assert lift_prior(heavy, lo, hi)[2] > lift_prior(light, lo, hi)[2]


def test_without_the_robots_stiffness_the_fixed_prior() -> None:
    facts = scene_facts("wall_lift", box_mass=0.09)  # no robot data in the facts
    assert robot_push_stiffness(facts) is None
    assert lift_prior(facts, 2.0, 10.0) == list(FIXED_LIFT_PRIOR)
    # a shut window (the hand's friction below the wall's) also falls back
    _, slick = _facts(box_mass=0.09, mu=0.8, mu_hand=0.75)
    assert lift_prior(slick, 2.0, 10.0) == list(FIXED_LIFT_PRIOR)
    assert all(math.isfinite(v) for v in lift_prior(slick, 2.0, 10.0))


def test_a_lift_window_too_narrow_to_raise_the_box_is_refused_before_motion() -> None:
    """200 g, mu_wall 0.67, mu_hand 1.05: the hand can just balance the wall at the
    template's contact height (10.2 N of the robot's 10.5 N), but the lift window there stays
    under LIFT_MARGIN_N within the robot's reach, and such points never lifted in the region
    sweep: the check refuses it, while the band's floor stays the least force that lifts."""
    from forte_torch.tasks.wall_lift import LIFT_MARGIN_N

    fam, facts = _facts(box_mass=0.2, mu=0.666, mu_hand=1.046)
    bare = fam.required_force(facts, None, margin_n=0.0)
    req = fam.required_force(facts, None)
    assert req["normal_n"] > bare["normal_n"] and req["up_n"] > bare["up_n"]
    torch.testing.assert_close(torch.tensor(req["floor_n"]), torch.tensor(bare["normal_n"]))
    feas = fam.feasibility(facts, None)
    assert not feas.feasible
    assert math.isfinite(feas.required_N) and feas.required_N > feas.budget_N > 0
    assert f"lift window of {LIFT_MARGIN_N:g} N" in feas.message
    # the 90 g box of the paper keeps a wide window
    fam, light = _facts(box_mass=0.09, mu=0.5, mu_hand=1.0)
    assert fam.feasibility(light, None).feasible


def test_the_push_phase_presses_past_the_lifts_force_trigger() -> None:
    from forte_torch.tasks.wall_lift import PUSH_FLOOR, TRIGGER_MARGIN

    for mass, mu, mu_hand in ((0.09, 0.5, 1.0), (0.2, 0.55, 1.1)):
        fam, facts = _facts(box_mass=mass, mu=mu, mu_hand=mu_hand)
        plan = fam.template(facts, StiffnessLevel.MEDIUM)
        push, lift = plan["phases"][1], plan["phases"][2]
        trigger = lift["trigger"]["target_N"]
        k_n = robot_push_stiffness(facts)
        assert push["action_prior"][0] >= PUSH_FLOOR
        assert k_n * push["action_prior"][0] >= TRIGGER_MARGIN * trigger - 1e-3
