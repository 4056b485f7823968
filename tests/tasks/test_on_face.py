"""Issue 21: the estimator learns only while the hand is over the face it presses."""

from __future__ import annotations

import math

import pytest
import torch

from forte_torch.control import ControllerConfig, ForceController, MPPIConfig, OSCConfig
from forte_torch.estimation import EstimatorConfig
from forte_torch.sim.scenes import scene_facts
from forte_torch.tasks import family_of_scene
from forte_torch.tasks.geometry import FaceGeometry
from forte_torch.tasks.spring import CAP_RADIUS, ON_FACE_TOL_M

D = torch.float64
#: The loop's pushes switched off (planning offsets, clipped per axis, no tangent hold): the
#: hand then slides off the cap at k = 1600, seed 0 (Σ̂ -88.2 % without the gate, -13.6 %
#: with it), which these tests need. With the pushes on, it succeeds
#: (tests/runner/test_force_regulation.py), and so does the old N = 256 runaway case.
OFFSETS = {"push_in_contact": False, "push_fit": "clip", "tangent_gain": 0.0}


def _phase(scene: str):
    from forte_torch.planning.outcome import process_raw_text
    from forte_torch.planning.prompts import PlanContext
    from forte_torch.planning.scripted import ScriptedPlanner
    from forte_torch.sim.config import PlantConfig

    fam = family_of_scene(scene)
    facts = fam.robot_facts(scene_facts(scene), PlantConfig().osc)
    plan = process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text, facts).plan
    return facts, plan.phases[1]


@pytest.mark.parametrize("scene", ["spring_button"])
def test_the_site_is_over_the_cap_within_its_radius(scene: str) -> None:
    facts, phase = _phase(scene)
    label = family_of_scene(scene).manipulated_label(facts)
    half = (facts.extra or {}).get("half_extents", {}).get(label)
    pos = torch.tensor(facts.contact_point, dtype=D) if half is None else None
    geo = FaceGeometry(facts, pos, None, face_radius=family_of_scene(scene).face_radius(facts),
                       label=label)
    face = geo.of(phase)
    n = face.normal
    side = torch.linalg.cross(n, torch.tensor([0.0, 1.0, 0.0], dtype=D))
    side = side / side.norm()
    radius = CAP_RADIUS + ON_FACE_TOL_M
    for depth in (0.0, 0.01):  # above the surface and pressed into it: the same answer
        centre = face.point + depth * n
        assert geo.on_face(face, centre)
        assert geo.on_face(face, centre + 0.99 * radius * side)
        assert not geo.on_face(face, centre + 1.01 * radius * side)
        assert math.isclose(geo.face_offset(face, centre + 0.03 * side), 0.03, abs_tol=1e-12)


def test_box_families_and_the_tilted_cap_do_not_judge_the_face() -> None:
    """A box face is pushed at its edge by design; a tilted cap meets a finger's corner."""
    for scene in ("foam_wall", "wall_lift", "tilted_spring"):
        assert family_of_scene(scene).face_radius(scene_facts(scene)) is None


def test_off_the_face_the_gate_stays_shut() -> None:
    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(), control=ControllerConfig(),
                          osc=OSCConfig(), sigma0=800 * torch.eye(3, dtype=D))
    n = torch.tensor([0.0, 0.0, -1.0], dtype=D)
    pressed = torch.tensor([0.0, 0.0, 0.01], dtype=D) * -1   # 1 cm past the surface
    on = ctl.sense(n, pressed, torch.tensor([0.0, 0.0, -8.0], dtype=D))
    assert on.in_contact and on.gate and on.on_face
    off = ctl.sense(n, pressed, torch.tensor([0.0, 0.0, -8.0], dtype=D), on_face=False)
    assert off.in_contact and not off.gate and not off.on_face   # a real touch, not the face's
    predicted = ctl.sense(n, pressed, torch.zeros(3, dtype=D))   # no force, Σ̂ predicts 8 N
    assert predicted.gate and not ctl.sense(n, pressed, torch.zeros(3, dtype=D), on_face=False).gate
    assert not ctl.estimate(torch.zeros(3, dtype=D), pressed, off)
    torch.testing.assert_close(ctl.sigma[0], 800 * torch.eye(3, dtype=D))


def test_the_runaway_no_longer_learns_from_the_floor(tmp_path) -> None:
    """A hand that slips off the cap (k = 1600, seed 0, with :data:`OFFSETS`; first seen as
    the N = 256 runaway at k = 800, which no longer slips). Without the gate the
    update-on-prediction path kept learning from the cap's rim and then the floor, and Σ̂
    ended 88 % low; with it the updates stop at the rim, the monitor sees the slip, and Σ̂
    ends within 30 % of k."""
    import json

    from forte_torch.runner import run_episode

    s = run_episode({"scene_params": {"k": 1600.0}, "seed": 0,
                     "control": OFFSETS, "out_dir": str(tmp_path / "run"), "plots": False, "threads": 1})
    with (tmp_path / "run" / "steps.jsonl").open() as f:
        rows = [json.loads(line) for line in f]
    facts, _ = _phase("spring_button")
    axis = torch.tensor(facts.contact_point, dtype=D)
    radius = CAP_RADIUS + ON_FACE_TOL_M
    off = [r for r in rows if math.hypot(r["ee_pos"][0] - float(axis[0]), r["ee_pos"][1] - float(axis[1])) > radius]
    assert off, "the run no longer slips off the cap: pick another runaway case"
    assert not any(r["est_updated"] for r in off)
    assert s.events.get("off_face", 0) >= 1
    assert abs(s.sigma_press / 1600.0 - 1.0) <= 0.30, s.sigma_press


def test_the_ablation_without_the_face_gate_learns_from_beside_the_cap() -> None:
    """``control.face_gate=false`` with :data:`OFFSETS` is the pre-gate loop on this case: the
    estimator learns beside the cap and Σ̂ collapses."""
    from forte_torch.runner import run_episode

    cfg = {"scene_params": {"k": 1600.0}, "seed": 0, "plots": False, "threads": 1, "control": OFFSETS}
    off = run_episode({**cfg, "control": {**OFFSETS, "face_gate": False}})
    on = run_episode(cfg)
    assert off.sigma_press / 1600.0 - 1.0 < -0.5 < on.sigma_press / 1600.0 - 1.0
    assert "off_face" not in off.events and on.events.get("off_face", 0) >= 1
