"""The step log (``steps.jsonl``), field by field: one table, with units.

Each line of a run folder's ``steps.jsonl`` is one control step, written by
:class:`~forte_torch.runner.Episode` as the loop goes. :data:`STEP_FIELDS` is the one place
its fields are documented; ``experiments/README.md`` shows it (rendered by
:func:`step_fields_markdown`), and a test checks that every key the loop writes is in it and
every entry in it is written. Frames: world-aligned task frame; force is what the end
effector exerts on the environment and ``delta = x_ee - x_contact``, so ``force ≈ Σ delta``.

Nested objects are documented by dotted path (``gt.f_n``). An entry whose ``keys`` is
``"open"`` is a mapping whose keys depend on the scene or the task family (contact pairs,
scene joints, a family's extra metrics) or an opaque record (a revision).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["STEP_FIELDS", "StepField", "step_fields_markdown"]


@dataclass(frozen=True)
class StepField:
    """One field of the step log.

    Attributes:
        type: JSON type and shape, e.g. ``float``, ``(3,) float``, ``bool``.
        unit: physical unit (``-`` for none).
        doc: what it is.
        when: ``always``, or the condition under which the field is present.
        keys: ``fixed`` (a scalar, list, or a mapping documented by dotted sub-fields) or
            ``open`` (a mapping whose keys vary, or an opaque record).
    """

    type: str
    unit: str
    doc: str
    when: str = "always"
    keys: Literal["fixed", "open"] = "fixed"


_F = StepField

#: Every key of a ``steps.jsonl`` record, nested keys as dotted paths.
STEP_FIELDS: dict[str, StepField] = {
    "step": _F("int", "-", "control step index, from 0 (20 Hz by default)"),
    "time": _F("float", "s", "simulated time of the observation the step acted on"),
    "phase": _F("str", "-", "name of the active plan phase (after this step's monitor and revision)"),
    "phase_index": _F("int", "-", "index of the active phase in the plan"),
    "advanced": _F("bool", "-", "the monitor advanced the phase this step"),
    "events": _F("list[str]", "-", "monitor events this step (over_force, drop, stall, contact_lost, ...)"),
    "revision": _F("object or null", "-", "the plan revision made this step (trigger, outcome, repairs), else null",
                   keys="open"),
    "repairs": _F("list[object]", "-", "the validator's repairs of the first plan (step 0; [] after)"),
    "in_contact": _F("bool", "-", "depth and F_n past the contact gate (controller.contact_depth_m, contact_force_N)"),
    "depth": _F("float", "m", "penetration n·delta along the contact normal (positive past the surface)"),
    "f_n": _F("float or null", "N", "normal force n·force as the loop reads it: the force filter's estimate "
              "where the sensor shows noise, else the raw reading (null: a NaN reading)"),
    "f_n_raw": _F("float", "N", "the raw n·force where the force filter changed it",
                  when="control.force_filter acted this step"),
    "friction": _F("{mu_wall, mu_hand: float; wall, hand: str or null}", "-",
                   "the friction estimator after this step: the estimates, and which reading each interface gave "
                   "(slip, stick or null)", when="control.friction=estimated on a family that lifts a body"),
    "in_band": _F("bool", "-", "the step counts as in band for the evaluation (the family's band and predicate)"),
    "in_phase_band": _F("bool", "-", "the monitor saw F_n inside the active phase's band"),
    "consecutive": _F("int", "-", "current streak of in-band steps (success at success_consecutive)"),
    "force": _F("(3,) float", "N", "sensed force the end effector exerts on the environment, from joint torques"),
    "delta": _F("(3,) float", "m", "x_ee - x_contact"),
    "est_updated": _F("bool", "-", "the estimator updated Sigma_hat this step"),
    "valid_reading": _F("bool", "-", "the force reading was finite (a NaN reading is skipped and counted)"),
    "safety": _F("bool", "-", "the force safety layer is backing off"),
    "sigma_hat": _F("(3, 3) float", "N/m", "the stiffness estimate Sigma_hat after this step's update"),
    "sigma_eig": _F("(3,) float", "N/m", "eigenvalues of Sigma_hat, ascending"),
    "sigma_press": _F("float", "N/m", "n^T Sigma_hat n along the active contact normal"),
    "x_contact": _F("(3,) float", "m", "contact target point of the active phase (world)"),
    "topology": _F("list[str]", "-", "per-axis stiffness prior levels of the plan (LOW/MEDIUM/HIGH)"),
    "band_phase": _F("[float, float]", "N", "the active phase's force band [f_min, f_max]"),
    "action": _F("(3,) float", "m", "commanded EE target offset (zeros on the last step)"),
    "ee_pos": _F("(3,) float", "m", "sensed EE position (forward kinematics of the measured q)"),
    "ee_rot": _F("(3, 3) float", "-", "sensed EE rotation matrix (world)"),
    "gt.ee_pos": _F("(3,) float", "m", "simulator EE position (ground truth; logged, never fed back)"),
    "gt.contact_forces": _F("{pair: (3,) float}", "N", "simulator force per contact pair 'a->b' (a on b), world",
                            keys="open"),
    "gt.joint_qpos": _F("{joint: float}", "m or rad", "scene joint positions (e.g. the button slide, negative when pressed)",
                        keys="open"),
    "gt.f_n": _F("float", "N", "ground-truth hand-object normal force along the active normal"),
    "gt.task": _F("{name: float}", "family", "the family's ground-truth task metrics (box families: lift_m [m], "
                  "tilt_deg [deg], wall_gap_m [m], wall_force_n [N])", when="the family reports them",
                  keys="open"),
    "task": _F("{name: float or list}", "family", "the task family's extra metrics (keys and units: the family's metrics())",
               when="the family reports extras", keys="open"),
    "cost_terms.tracking": _F("float", "cost", "weighted eq. (3) tracking term of the MPPI samples (sum_n w_n S_n, over H)",
                              when="the MPPI ran (not on the last step)"),
    "cost_terms.energy": _F("float", "cost", "weighted eq. (3) energy term", when="the MPPI ran"),
    "cost_terms.force_upper": _F("float", "cost", "weighted eq. (3) over-force barrier term", when="the MPPI ran"),
    "cost_terms.contact": _F("float", "cost", "weighted eq. (3) contact (force-band) term", when="the MPPI ran"),
    "cost_terms.push_cone": _F("float", "cost", "weighted push-cone term of a contact set",
                               when="the phase's contact set has a push cone"),
    "cost_terms.motion": _F("float", "cost", "weighted object-model term: the body's rise still to go and its predicted tilt",
                            when="the phase's contact set states a motion goal (control.object_model)"),
    "expected_cost": _F("float", "cost", "sum_n w_n S_n, the MPPI's expected cost", when="the MPPI ran"),
    "ess": _F("float", "samples", "effective sample size 1 / sum_n w_n^2 of the MPPI weights", when="the MPPI ran"),
    "valid": _F("bool", "-", "some MPPI sample had a finite cost", when="the MPPI ran"),
    "temperature": _F("float", "cost", "the MPPI temperature lambda this step used", when="the MPPI ran"),
    "push": _F("bool", "-", "the MPPI planned in pushes (u = k_n K_c^-1 v; always true when present)",
               when="a contact set holds the hand (family push prior)"),
    "safety_backoff": _F("bool", "-", "the action is the safety layer's back-off (always true when present)",
                         when="the safety layer backs off"),
    "safety_cap": _F("bool", "-", "the push along n was capped by the safety layer (always true when present)",
                     when="the safety layer capped the action"),
    "kind": _F("str", "-", "'plan_error': the record of a run whose first plan failed (the only record)",
               when="no first plan"),
    "error": _F("str", "-", "why the first plan failed", when="no first plan"),
}


def step_fields_markdown() -> str:
    """:data:`STEP_FIELDS` as a Markdown table (what ``experiments/README.md`` shows)."""
    lines = ["| field | type | unit | when | what |", "| --- | --- | --- | --- | --- |"]
    for name, f in STEP_FIELDS.items():
        lines.append(f"| `{name}` | {f.type} | {f.unit} | {f.when} | {f.doc} |".replace("| always |", "| |"))
    return "\n".join(lines)
