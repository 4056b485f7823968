"""Issue 22, bands that do not squeeze: a rule edit keeps a stated share of the validated
band's width and stays under the force the robot can exert, and a lower edge raised after
drops comes back down once they clear."""

from __future__ import annotations

import dataclasses

import pytest
from planning_helpers import scripted_plan_dict, wall_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning.monitor import (
    Metrics,
    MonitorConfig,
    MonitorEvent,
    SemanticMonitor,
    rule_edit,
)
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import validate_plan


def _foam_plan() -> PhasePlan:
    facts = wall_facts("force_hold")
    return validate_plan(PhasePlan.model_validate(scripted_plan_dict(facts)), facts).plan


def _hold(plan: PhasePlan) -> int:
    idx = plan.phase_index("hold")
    assert idx is not None
    return idx


def _band(plan: PhasePlan, idx: int) -> tuple[float, float]:
    ph = plan.phases[idx]
    lo, hi = sorted((ph.f_min, ph.f_max))
    return lo, hi


def _hold_monitor() -> tuple[SemanticMonitor, int, float, float]:
    """A monitor on the foam plan, in its hold phase, with the model budget spent; the
    phase index and its validated band."""
    plan = _foam_plan()
    idx = _hold(plan)
    lo0, hi0 = _band(plan, idx)
    mon = SemanticMonitor(plan, MonitorConfig(revision_period=10_000, max_model_revisions=0))
    mon.state = mon.state.__class__(phase_index=idx)
    return mon, idx, lo0, hi0


def _m(step: int, force: float) -> Metrics:
    return Metrics(step=step, ee_to_contact_m=0.0, force_n=force, in_contact=True)


def _drop_edit(mon: SemanticMonitor, step: int, force: float) -> None:
    """A drop at ``force`` and its rule edit (the model budget is spent)."""
    res = dataclasses.replace(mon.step(_m(step, force)), events=(MonitorEvent.DROP,))
    assert mon.apply_rule_edit(res, force)


def test_drops_never_squeeze_the_band_to_a_point() -> None:
    """On the foam wall the rule edits after each drop raised F_min from 3 to 8 N: the band
    [8, 8] that no force can be held in. Twenty drop edits now stop at half the validated
    width (through the monitor, as the plan manager applies them)."""
    mon, idx, lo0, hi0 = _hold_monitor()
    for t in range(20):
        res = dataclasses.replace(mon.step(_m(t, 0.0)), events=(MonitorEvent.DROP,))
        mon.apply_rule_edit(res, 0.0)
    lo, hi = _band(mon.plan, idx)
    assert hi == pytest.approx(hi0)
    assert hi - lo >= 0.5 * (hi0 - lo0) - 1e-9, (lo, hi)


def test_over_force_edits_keep_the_width_too() -> None:
    plan = _foam_plan()
    idx = _hold(plan)
    base = plan.phases[idx]
    lo0, hi0 = _band(plan, idx)
    for _ in range(20):
        plan, _ = rule_edit(plan, idx, [MonitorEvent.OVER_FORCE], 30.0, MonitorConfig(), base=base)
    lo, hi = _band(plan, idx)
    assert lo == pytest.approx(lo0) and hi - lo == pytest.approx(0.5 * (hi0 - lo0))


def test_a_raised_floor_stays_under_what_the_robot_can_push() -> None:
    plan = _foam_plan()
    idx = _hold(plan)
    base = plan.phases[idx]
    lo0, hi0 = _band(plan, idx)
    width = 0.5 * (hi0 - lo0)
    cap = lo0 + width + 1.0
    for _ in range(20):
        plan, _ = rule_edit(plan, idx, ["contact_lost"], 0.0, MonitorConfig(), base=base, cap_n=cap)
    lo, _ = _band(plan, idx)
    assert lo == pytest.approx(cap - width)
    # a floor already above the cap is never raised further, nor lowered by the rule
    same, none = rule_edit(plan, idx, ["drop"], 0.0, MonitorConfig(), base=base, cap_n=lo - 1.0)
    assert none == () and _band(same, idx)[0] == pytest.approx(lo)


def test_a_raised_floor_comes_back_down_when_the_drops_clear() -> None:
    mon, idx, lo0, hi0 = _hold_monitor()
    for _ in range(3):  # three drop edits at 0 N: F_min +1 N each (the cap of one edit)
        _drop_edit(mon, 0, 0.0)
    raised = _band(mon.plan, idx)[0]
    assert raised == pytest.approx(lo0 + 2.5)  # three edits of 1 N, stopped at half the width
    f_in = 0.5 * (raised + hi0)
    step = 1
    for _ in range(9):  # nine clear steps: not yet
        mon.step(_m(step, f_in))
        step += 1
    assert _band(mon.plan, idx)[0] == pytest.approx(raised)
    mon.step(_m(step, f_in))  # the tenth
    step += 1
    assert _band(mon.plan, idx)[0] == pytest.approx(raised - 0.5)
    assert mon.restores == 1 and mon.log[-1]["kind"] == "band_restore"
    for _ in range(200):  # back down to the validated floor, and no further
        mon.step(_m(step, f_in))
        step += 1
    assert _band(mon.plan, idx)[0] == pytest.approx(lo0)


def test_a_drop_restarts_the_count() -> None:
    mon, idx, _, hi0 = _hold_monitor()
    _drop_edit(mon, 0, 0.0)
    raised = _band(mon.plan, idx)[0]
    f_in = 0.5 * (raised + hi0)
    for t in range(1, 8):
        mon.step(_m(t, f_in))
    mon.step(_m(8, raised - 2.0))  # a drop below the floor: out of band, the count restarts
    for t in range(9, 18):
        mon.step(_m(t, f_in))
    assert _band(mon.plan, idx)[0] == pytest.approx(raised)
    mon.step(_m(18, f_in))
    assert _band(mon.plan, idx)[0] < raised


def test_band_rule_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="rule_band_min_share"):
        MonitorConfig(rule_band_min_share=0.0)
    with pytest.raises(ConfigError, match="rule_restore_steps"):
        MonitorConfig(rule_restore_steps=-1)
