"""How much of a plan is the model's: the *model share* of the cost-relevant values.

A validated plan mixes what the model wrote with what the validator set. This module counts
which is which, so a result carried by the validator (or a template) is reported as that.

Cost-relevant values (:func:`cost_relevant_values`), per phase, 17 of them: the tracking
weights ``Q`` (3), ``lambda_E``, ``rho``, ``gamma``, the force band (2), the contact's
``face_axis``, ``sign``, ``standoff_m`` and ``vertical_offset_m`` (4), the action prior (3)
and the trigger (its kind and its threshold: ``target_N`` or ``distance_m``; 2). A phase
with a contact set adds its ``body``, ``range_u`` (2), ``range_v`` (2), ``cone_deg`` and
``mode`` (7). A 3-phase spring plan has 51. Names, the gripper, the stiffness prior, the
task frame and the recovery hints are not counted: the MPPI's cost never reads them.

The model share (:func:`model_share`) of a final plan is the fraction of its cost-relevant
values that equal the model's own value at the same place in the model's proposal (the
schema-checked plan before any repair). A value the validator rewrote, or one in a phase
the proposal lacks, is not the model's. With a template plan given, ``beyond_template``
counts only the model's own values that also differ from the template's: what the model
contributed that a fixed template would not have.

    report = model_share(proposal, validated, template=scripted)
    report.share, report.beyond_template_share, report.n_values
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from forte_torch.planning.schema import PhasePlan

__all__ = ["ShareReport", "cost_relevant_values", "model_share"]

_MISSING = object()


def _trigger_value(trigger: Any) -> float | None:
    if trigger.kind == "force_threshold":
        return float(trigger.target_N)
    if trigger.kind == "proximity":
        return float(trigger.distance_m)
    return None


def cost_relevant_values(plan: PhasePlan) -> dict[str, Any]:
    """Every cost-relevant value of ``plan`` by its path, e.g. ``phases.1.force_band.0``."""
    out: dict[str, Any] = {}
    for i, ph in enumerate(plan.phases):
        p = f"phases.{i}."
        for a, q in enumerate(ph.Q):
            out[f"{p}Q.{a}"] = float(q)
        out[p + "lambda_E"] = float(ph.lambda_E)
        out[p + "rho"] = float(ph.rho)
        out[p + "gamma"] = float(ph.gamma)
        for j, f in enumerate(ph.force_band):
            out[f"{p}force_band.{j}"] = float(f)
        c = ph.contact
        out[p + "contact.face_axis"] = c.face_axis
        out[p + "contact.sign"] = c.sign
        out[p + "contact.standoff_m"] = float(c.standoff_m)
        out[p + "contact.vertical_offset_m"] = float(c.vertical_offset_m)
        for a, v in enumerate(ph.action_prior):
            out[f"{p}action_prior.{a}"] = float(v)
        out[p + "trigger.kind"] = ph.trigger.kind
        # the threshold's meaning depends on the kind: compare the pair
        out[p + "trigger.threshold"] = (ph.trigger.kind, _trigger_value(ph.trigger))
        cs = c.contact_set
        if cs is not None:
            q = p + "contact.contact_set."
            out[q + "body"] = cs.body
            for j, v in enumerate(cs.range_u):
                out[f"{q}range_u.{j}"] = float(v)
            for j, v in enumerate(cs.range_v):
                out[f"{q}range_v.{j}"] = float(v)
            out[q + "cone_deg"] = float(cs.cone_deg)
            out[q + "mode"] = cs.mode
    return out


@dataclass(frozen=True)
class ShareReport:
    """The model share of one final plan.

    Attributes:
        n_values: cost-relevant values in the final plan.
        model_values: those equal to the model's own proposal.
        beyond_template: those that are the model's and differ from the template's (None
            without a template).
        rewritten: the paths whose value is not the model's (validator or structure).
    """

    n_values: int
    model_values: int
    beyond_template: int | None
    rewritten: tuple[str, ...]

    @property
    def share(self) -> float:
        """model_values / n_values (0 for an empty plan)."""
        return self.model_values / self.n_values if self.n_values else 0.0

    @property
    def beyond_template_share(self) -> float | None:
        if self.beyond_template is None:
            return None
        return self.beyond_template / self.n_values if self.n_values else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"n_values": self.n_values, "model_values": self.model_values,
                "share": round(self.share, 4), "beyond_template": self.beyond_template,
                "beyond_template_share": None if self.beyond_template_share is None
                else round(self.beyond_template_share, 4)}


def model_share(proposal: PhasePlan | None, final: PhasePlan, *,
                template: PhasePlan | None = None) -> ShareReport:
    """The model share of ``final`` given the model's ``proposal`` (None: no model wrote
    anything, e.g. the template arm: share 0); see the module docstring."""
    values = cost_relevant_values(final)
    own: Mapping[str, Any] = cost_relevant_values(proposal) if proposal is not None else {}
    tmpl: Mapping[str, Any] | None = cost_relevant_values(template) if template is not None else None
    kept = [path for path, v in values.items() if own.get(path, _MISSING) == v]
    beyond = None if tmpl is None else sum(1 for path in kept if tmpl.get(path, _MISSING) != values[path])
    rewritten = tuple(path for path in values if path not in set(kept))
    return ShareReport(len(values), len(kept), beyond, rewritten)
