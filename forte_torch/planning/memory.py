"""A memory of plans that worked (beyond the paper).

A :class:`PlanMemory` is a folder of validated plans that succeeded, each stored with the
scene facts a model may see (:func:`visible_facts`: the scene, its family, the contact
point, the press direction, the target depth, a declared force band, the force budget, the
object's mass and the wall's friction; never the declared stiffness, which prompts never
show). :meth:`PlanMemory.recall` returns the stored plan of the same task family whose
visible facts lie nearest the asking scene's, and a model planner with a memory
(``planner.memory=DIR``) shows that plan in its first-plan prompt as an example
(:attr:`~forte_torch.planning.prompts.PlanContext.example`).

What the example carries: a validated plan, so its numbers include what the validator
derived on the scene it ran on. On the spring family those are bands from that scene's
declared stiffness; the memory never indexes by stiffness, so a recalled plan may come from
a scene with another k, as the model's prompt would not tell them apart either. Measure what
the model adds beyond the recalled plan (``model_share(proposal, plan, template=recalled)``)
so that copying is not counted as planning.

Records are JSON files named by the hash of their content; :meth:`PlanMemory.add` never
overwrites one and writes nothing through a symlink.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from forte_torch.exceptions import ConfigError
from forte_torch.planning.schema import PhasePlan
from forte_torch.types import SceneFacts

__all__ = ["MEMORY_FORMAT", "MemoryRecord", "PlanMemory", "example_meta", "visible_facts", "with_example"]

MEMORY_FORMAT = 1

#: Scale [unit of the fact] by which a difference in each numeric visible fact counts as
#: one unit of distance in :meth:`PlanMemory.recall`.
_SCALES: Mapping[str, float] = {
    "contact_point": 0.05, "press_axis": 0.2, "target_depth": 0.01, "force_band": 2.0,
    "force_budget": 5.0, "object_mass": 0.1, "friction": 0.2,
}


def visible_facts(facts: SceneFacts) -> dict[str, Any]:
    """The facts of ``facts`` that a model's prompt may show (never the declared stiffness),
    as plain JSON values rounded to 6 significant digits (the same key on any CPU)."""

    def r(x: float) -> float:
        return float(f"{float(x):.6g}")

    return {
        "scene": facts.scene,
        "task_family": facts.task_family,
        "contact_point": [r(x) for x in facts.contact_point],
        "press_axis": [r(x) for x in facts.press_axis],
        "target_depth": None if facts.target_depth is None else r(facts.target_depth),
        "force_band": None if facts.force_band is None else [r(x) for x in facts.force_band],
        "force_budget": r(facts.force_budget),
        "object_mass": None if facts.object_mass is None else r(facts.object_mass),
        "friction": None if facts.friction is None else r(facts.friction),
    }


def _distance(a: Mapping[str, Any], b: Mapping[str, Any]) -> float:
    """Scaled Euclidean distance between two visible-fact records (another scene: +1; a
    fact one has and the other lacks: +1)."""
    total = 0.0 if a["scene"] == b["scene"] else 1.0
    for key, scale in _SCALES.items():
        x, y = a.get(key), b.get(key)
        if x is None and y is None:
            continue
        if x is None or y is None:
            total += 1.0
            continue
        xs, ys = (x, y) if isinstance(x, list) else ([x], [y])
        total += sum(((float(p) - float(q)) / scale) ** 2 for p, q in zip(xs, ys, strict=True))
    return math.sqrt(total)


@dataclass(frozen=True)
class MemoryRecord:
    """One remembered plan: the visible facts it succeeded on, the validated plan, where it
    came from (``source``: a run name or a cache entry) and what it reached (``outcome``)."""

    name: str
    facts: Mapping[str, Any]
    plan: PhasePlan
    source: str
    outcome: Mapping[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"format": MEMORY_FORMAT, "facts": dict(self.facts),
                "plan": self.plan.model_dump(mode="json"), "source": self.source,
                "outcome": dict(self.outcome)}


class PlanMemory:
    """Validated plans that succeeded, in a folder, recalled by the nearest visible facts.

    Args:
        directory: the memory folder (created by the first :meth:`add`).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and not self.directory.is_dir():
            raise ConfigError(f"plan memory {str(self.directory)!r} is a file; a memory is a "
                              "folder of JSON records")

    def records(self) -> list[MemoryRecord]:
        """Every record, sorted by name. A file that is not a record is an error naming it."""
        if not self.directory.is_dir():
            return []
        out = []
        for path in sorted(self.directory.glob("*.json")):
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                if data.get("format") != MEMORY_FORMAT:
                    raise ValueError(f"format {data.get('format')!r} is not {MEMORY_FORMAT}")
                out.append(MemoryRecord(path.stem, data["facts"],
                                        PhasePlan.model_validate(data["plan"]),
                                        str(data["source"]), data.get("outcome", {})))
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                raise ConfigError(f"plan memory record {path.name} is not a memory record "
                                  f"(facts, plan, source): {exc}") from None
        return out

    def add(self, facts: SceneFacts, plan: PhasePlan, *, source: str,
            outcome: Mapping[str, Any] | None = None) -> MemoryRecord:
        """Remember ``plan`` (validated, and successful on the scene of ``facts``). Returns
        the record; adding the same plan for the same facts again returns the stored one."""
        from forte_torch._safe_io import make_output_dir, refuse_symlink, write_new_text

        rec = {"format": MEMORY_FORMAT, "facts": visible_facts(facts),
               "plan": plan.model_dump(mode="json"), "source": source,
               "outcome": dict(outcome or {})}
        key = json.dumps({"facts": rec["facts"], "plan": rec["plan"]}, sort_keys=True)
        name = f"{facts.scene}-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
        path = self.directory / f"{name}.json"
        refuse_symlink(path, "plan memory record")
        if path.exists():
            return next(r for r in self.records() if r.name == name)
        make_output_dir(self.directory, "plan memory folder", use="a plan memory")
        write_new_text(path, json.dumps(rec, indent=1) + "\n", what="plan memory record")
        return MemoryRecord(name, rec["facts"], plan, source, rec["outcome"])

    def recall(self, facts: SceneFacts, *, exclude: Iterable[str] = ()) -> MemoryRecord | None:
        """The record of ``facts``' task family whose visible facts are nearest (ties: by
        name), skipping records whose ``source`` is in ``exclude``; None if there is none."""
        want, skip = visible_facts(facts), set(exclude)
        best: tuple[float, str] | None = None
        found = None
        for r in self.records():
            if r.facts.get("task_family") != facts.task_family or r.source in skip:
                continue
            key = (_distance(want, r.facts), r.name)
            if best is None or key < best:
                best, found = key, r
        return found


def with_example(context: Any, memory: str | Path | None) -> tuple[Any, MemoryRecord | None]:
    """``context`` with the nearest remembered plan of ``memory`` as its example (first plans
    without an example only; a revision, or no memory, or no record: ``context`` as is)."""
    import dataclasses

    if memory is None or context.is_revision or context.example is not None:
        return context, None
    rec = PlanMemory(memory).recall(context.facts)
    if rec is None:
        return context, None
    return dataclasses.replace(context, example=rec.plan), rec


def example_meta(context: Any, record: MemoryRecord | None) -> dict[str, Any]:
    """What a planner output's ``meta`` records of the example its prompt showed (the plan
    cache rebuilds the prompt from it): ``{}`` without one."""
    if context.example is None:
        return {}
    out: dict[str, Any] = {"example": context.example.model_dump(mode="json")}
    if record is not None:
        out["memory_record"] = record.name
    return out
