"""Semantic monitor on synthetic metric streams."""

from __future__ import annotations

import pytest
from planning_helpers import scripted_plan_dict, spring_facts, wall_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning.monitor import (
    Metrics,
    MonitorConfig,
    MonitorEvent,
    RevisionMode,
    SemanticMonitor,
    resume_index,
    rule_edit,
)
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import validate_plan


def _spring_plan(k=200.0) -> PhasePlan:
    facts = spring_facts(k)
    return validate_plan(PhasePlan.model_validate(scripted_plan_dict(facts)), facts).plan


def _m(step, force=0.0, dist=0.1, contact=False, height=None):
    return Metrics(step=step, ee_to_contact_m=dist, force_n=force, in_contact=contact,
                   height_m=height)


def _run(mon, stream):
    return [mon.step(m) for m in stream]


def test_triggers_rotate_forward_only():
    plan = _spring_plan()  # approach -> press (F >= 0.5) -> hold (F >= 1.0)
    mon = SemanticMonitor(plan, MonitorConfig(revision_period=1000))
    forces = [0.0, 0.0, 0.6, 0.8, 1.5, 0.0, 3.0]
    res = _run(mon, [_m(i, f, contact=f > 0) for i, f in enumerate(forces)])
    assert [r.phase_name for r in res] == ["approach", "approach", "press", "press", "hold",
                                           "hold", "hold"]
    assert [r.advanced for r in res] == [False, False, True, False, True, False, False]


def test_one_phase_per_step_even_if_two_triggers_hold():
    mon = SemanticMonitor(_spring_plan(), MonitorConfig(revision_period=1000))
    r0 = mon.step(_m(0, 3.0, contact=True))
    r1 = mon.step(_m(1, 3.0, contact=True))
    assert (r0.phase_index, r1.phase_index) == (1, 2)


def test_in_band_and_over_force_after_k_consecutive_steps():
    plan = _spring_plan()  # press/hold band [2.8, 5.2] N
    cfg = MonitorConfig(over_force_steps=3, revision_period=1000)
    mon = SemanticMonitor(plan, cfg)
    mon.step(_m(0, 1.0, contact=True))  # -> press
    r = mon.step(_m(1, 4.0, contact=True))  # -> hold, in band
    assert r.in_band and r.phase_name == "hold"
    over = 1.2 * 5.2 + 0.1
    res = _run(mon, [_m(2 + i, over, contact=True) for i in range(5)])
    fired = [MonitorEvent.OVER_FORCE in r.events for r in res]
    assert fired == [False, False, True, False, False]
    assert res[2].revision.due and "over_force" in res[2].revision.reasons
    assert res[2].revision.mode is RevisionMode.MODEL
    # A short burst below k steps never fires.
    mon2 = SemanticMonitor(plan, cfg)
    stream = [_m(0, 1.0, contact=True), _m(1, 4.0, contact=True), _m(2, over, contact=True),
              _m(3, over, contact=True), _m(4, 4.0, contact=True), _m(5, over, contact=True)]
    assert not any(MonitorEvent.OVER_FORCE in r.events for r in _run(mon2, stream))


def test_drop_and_contact_lost():
    mon = SemanticMonitor(_spring_plan(), MonitorConfig(revision_period=1000))
    _run(mon, [_m(0, 1.0, contact=True), _m(1, 4.0, contact=True)])
    r = mon.step(_m(2, 2.0, contact=True))  # fall of 2 N to below F_min = 2.8
    assert r.events == (MonitorEvent.DROP,)
    r = mon.step(_m(3, 1.0, contact=True))  # < 0.5 * 2.8
    assert r.events == (MonitorEvent.CONTACT_LOST,)
    r = mon.step(_m(4, 0.5, contact=True))  # still lost: no new event
    assert r.events == ()
    assert not r.in_band


def test_periodic_revision_every_20_steps():
    mon = SemanticMonitor(_spring_plan())
    res = _run(mon, [_m(i) for i in range(61)])
    due = [r.step for r in res if r.revision.due]
    assert due == [20, 40, 60]
    assert all(r.revision.reasons == ("periodic",) for r in res if r.revision.due)


def test_box_stall_and_height_drop():
    facts = wall_facts("wall_lift", mass=0.09)
    plan = validate_plan(PhasePlan.model_validate(scripted_plan_dict(facts)), facts).plan
    cfg = MonitorConfig(revision_period=1000)
    mon = SemanticMonitor(plan, cfg)
    mon.step(_m(0, 0.0, dist=0.01))  # proximity -> push
    lo = plan.phases[1].f_min
    res = _run(mon, [_m(1 + i, lo + 0.1, dist=0.0, contact=True, height=0.08 + 1e-5 * i)
                     for i in range(9)])
    stalls = [MonitorEvent.STALL in r.events for r in res]
    assert stalls == [False] * 8 + [True]
    r = mon.step(_m(10, lo + 0.1, dist=0.0, contact=True, height=0.065))
    assert MonitorEvent.DROP in r.events


def test_budget_then_rule_edits():
    plan = _spring_plan()
    cfg = MonitorConfig(max_model_revisions=5, max_failures=3, revision_period=1000)
    mon = SemanticMonitor(plan, cfg)
    for _ in range(3):
        mon.record_failure("parse: garbage")
    assert not mon.model_allowed
    _run(mon, [_m(0, 1.0, contact=True), _m(1, 4.0, contact=True)])
    over = 8.0
    res = _run(mon, [_m(2 + i, over, contact=True) for i in range(3)])
    assert res[-1].revision.mode is RevisionMode.RULE
    repairs = mon.apply_rule_edit(res[-1], over)
    (r,) = repairs
    assert r.old == [2.8, 5.2] and r.new == [2.8, 4.2]  # moved by the 1 N cap
    assert mon.state.rule_edits == 1
    # The edit stays inside the validator's band, so re-validation keeps it.
    assert validate_plan(mon.plan, spring_facts(200.0)).repairs == ()


def test_rule_edit_bounds():
    plan = _spring_plan()
    cfg = MonitorConfig()
    _, (small,) = rule_edit(plan, 2, [MonitorEvent.OVER_FORCE], 5.25, cfg)
    assert small.new[1] == pytest.approx(5.2 - 0.5)  # at least 0.5 N
    _, (up,) = rule_edit(plan, 2, ["contact_lost"], 2.1, cfg)
    assert up.new[0] == pytest.approx(2.8 + 0.7)
    same, none = rule_edit(plan, 2, ["periodic"], 4.0, cfg)
    assert none == () and same == plan


def test_model_revisions_cap_and_resume_by_name():
    plan = _spring_plan()
    mon = SemanticMonitor(plan, MonitorConfig(max_model_revisions=2))
    _run(mon, [_m(0, 1.0, contact=True), _m(1, 1.5, contact=True)])
    assert mon.phase.name == "hold"
    data = plan.model_dump(mode="json")
    data["phases"] = [data["phases"][0], data["phases"][2], data["phases"][1]]
    new = PhasePlan.model_validate(data)
    assert mon.accept_revision(new) == 1  # "hold" is now index 1
    assert mon.phase.name == "hold"
    mon.accept_revision(new)
    assert not mon.model_allowed
    assert resume_index(new, "no_such", 5) == 2


def test_config_validation():
    with pytest.raises(ConfigError):
        MonitorConfig(over_force_steps=0)
    with pytest.raises(ConfigError):
        MonitorConfig(rule_edit_min_N=2.0, rule_edit_max_N=1.0)
    with pytest.raises(ConfigError):
        Metrics(step=0, ee_to_contact_m=0.0, force_n=-1.0, in_contact=False)


def test_leaving_the_face_is_an_event_once_contact_was_made():
    """Issue 21: the hand sliding off the face it presses is an event (a revision is due),
    raised once per excursion and only after contact was established in a force phase."""
    import dataclasses

    mon = SemanticMonitor(_spring_plan(), MonitorConfig(revision_period=1000))
    off = lambda m: dataclasses.replace(m, on_face=False)  # noqa: E731
    r = mon.step(off(_m(0, 0.0)))  # approach, beside the cap: nothing to leave yet
    assert MonitorEvent.OFF_FACE not in r.events
    _run(mon, [_m(1, 1.0, contact=True), _m(2, 4.0, contact=True)])  # pressing, in band
    r = mon.step(off(_m(3, 4.0, contact=True)))
    assert r.events == (MonitorEvent.OFF_FACE,) and r.revision.due and "off_face" in r.revision.reasons
    assert mon.step(off(_m(4, 4.0, contact=True))).events == ()  # still off: no new event
    assert mon.step(_m(5, 4.0, contact=True)).events == ()        # back on the face
    assert mon.step(off(_m(6, 4.0, contact=True))).events == (MonitorEvent.OFF_FACE,)
    quiet = SemanticMonitor(_spring_plan(), MonitorConfig(revision_period=1000, watchers=("drop",)))
    _run(quiet, [_m(1, 1.0, contact=True), _m(2, 4.0, contact=True)])
    assert quiet.step(off(_m(3, 4.0, contact=True))).events == ()


def test_a_force_trigger_does_not_fire_on_a_clear_reading():
    """A reading taken clear of the surface (the force filter marks it) is sensor noise: 1.2 N
    there does not start the press; the same force in contact does."""
    mon = SemanticMonitor(_spring_plan(), MonitorConfig(revision_period=1000))
    r = mon.step(Metrics(step=0, ee_to_contact_m=0.1, force_n=1.2, in_contact=False, clear=True))
    assert r.phase_name == "approach"
    r = mon.step(Metrics(step=1, ee_to_contact_m=0.0, force_n=1.2, in_contact=True))
    assert r.phase_name == "press"
